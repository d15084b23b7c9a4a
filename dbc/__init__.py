"""The bus contract: one DBC file that describes every frame brakehil puts on CAN.

Both the plant process and the ECU process import this package (the plant still
never imports :mod:`ecu`). Frames are encoded and decoded only through
:mod:`dbc.codec`, which adds the E2E rolling counter and CRC of :mod:`dbc.e2e`.
"""

from __future__ import annotations

import functools
from pathlib import Path

import cantools
from cantools.database.can import Database

DBC_PATH = Path(__file__).with_name("brakehil.dbc")


@functools.cache
def load(path: str | Path = DBC_PATH) -> Database:
    """Load the DBC with cantools' strict checks (overlapping signals, signals outside the frame)."""
    db = cantools.database.load_file(str(path), strict=True)
    assert isinstance(db, Database)
    return db
