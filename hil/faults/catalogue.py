"""The fault campaign's catalogue: every case of ``hil/faults/catalogue.yaml`` as a :class:`Fault`.

The file lists the frame faults (injected by the gateway, :mod:`hil.faults.injector`) and the
sensor faults (in the plant's sensor model, :class:`plant.sensors.SensorFault`), each with its
window and the reaction it must cause (ecu/SAFETY.md); the campaign's manoeuvre and its common
timings (onset, run span, settling time) are hil/r13h.yaml's ``campaign`` section. A malformed
case is a :class:`hil.settings.ConfigError` naming the file and the case's key
(``frame_faults[3].message``): unknown kinds, messages or signals of the DBC, duplicate names,
an onset outside the case's run, a quick case that is not in the catalogue.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from dbc import load as load_dbc
from dbc.fieldmeta import meta
from hil import settings
from hil.faults.injector import SENSOR_KINDS, Fault
from hil.settings import ConfigError
from hil.testconfig import CampaignSettings
from plant.sensors import SensorFault

DEFAULT_PATH = Path(__file__).with_name("catalogue.yaml")

Mode = Literal["lockstep", "realtime"]
Reaction = Literal["discard", "degraded", "failsafe", "none_defined"]


@dataclass(frozen=True)
class FrameCase:
    """A fault of the frames (or of the nodes: flood, kill -9) injected by the gateway."""

    name: str
    kind: str  # hil.faults.injector.KINDS
    mode: Mode
    reaction: Reaction
    window_s: float = field(metadata=meta("s", gt=0.0, le=30.0))
    message: str | None = None  # None: every sensor message of the plant
    signal: str | None = None
    share: float = field(default=1.0, metadata=meta("-", gt=0.0, le=1.0))
    delay_s: float = field(default=0.0, metadata=meta("s", ge=0.0, le=1.0))
    length: int = field(default=6, metadata=meta("B", ge=0, le=8))
    raw_value: int = 0
    load: float = field(default=0.0, metadata=meta("-", ge=0.0, le=1.0))
    seed: int = 1
    reaction_if_sideslip_estimated: Reaction | None = None
    onset_s: float | None = field(default=None, metadata=meta("s", gt=0.0, le=30.0))
    run_s: float | None = field(default=None, metadata=meta("s", gt=0.0, le=60.0))


@dataclass(frozen=True)
class SensorCase:
    """A sensor's fault in the plant's sensor model (``value`` in the signal's unit)."""

    name: str
    kind: str  # plant.sensors.SENSOR_FAULT_KINDS
    signal: str  # plant.sensors.SENSOR_FAULT_SIGNALS
    window_s: float = field(metadata=meta("s", gt=0.0, le=30.0))
    value: float = 0.0
    wheel: str = "FL"
    seed: int = 1
    onset_s: float | None = field(default=None, metadata=meta("s", gt=0.0, le=30.0))
    settle_s: float | None = field(default=None, metadata=meta("s", ge=0.0, le=30.0))


@dataclass(frozen=True)
class CatalogueFile:
    """Everything ``hil/faults/catalogue.yaml`` holds."""

    frame_faults: tuple[FrameCase, ...]
    sensor_faults: tuple[SensorCase, ...]
    quick: tuple[str, ...]


@dataclass(frozen=True)
class Catalogue:
    """The cases as the campaign runs them, in the file's order (frame faults first)."""

    cases: tuple[Fault, ...]
    quick: tuple[str, ...]
    run_s: dict[str, float]  # run span of every case, by name

    @property
    def sensor_cases(self) -> tuple[Fault, ...]:
        """The faults in the plant's sensor model (the tail of ``cases``)."""
        return tuple(c for c in self.cases if c.kind in SENSOR_KINDS)


@contextmanager
def _named(path: Path, key: str) -> Iterator[None]:
    """A ValueError of a case's own checks (hil.faults.injector.Fault, plant.sensors.SensorFault)
    as a ConfigError at the case's key."""
    try:
        yield
    except ValueError as exc:
        raise ConfigError(path, key, str(exc)) from None


def load(
    campaign: CampaignSettings, *, sideslip_required: bool, path: str | Path = DEFAULT_PATH
) -> Catalogue:
    """The catalogue of ``path`` with ``campaign``'s timings; ``sideslip_required``: the ECU
    supervises the optical sideslip sensor's frame (its reactions, not the estimate's)."""
    path = Path(path)
    data = settings.load(CatalogueFile, path)
    db = load_dbc()
    signals = {m.name: {s.name for s in m.signals} for m in db.messages}
    cases: list[Fault] = []
    run_s: dict[str, float] = {}

    def add(key: str, fault: Fault, case_run_s: float) -> None:
        if fault.name in run_s:
            raise ConfigError(path, f"{key}.name", f"{fault.name!r} is listed twice")
        if not fault.start_s < case_run_s:
            raise ConfigError(
                path, key, f"onset {fault.start_s} s is not within the case's run of {case_run_s} s"
            )
        cases.append(fault)
        run_s[fault.name] = case_run_s

    for i, fc in enumerate(data.frame_faults):
        key = f"frame_faults[{i}]"
        if fc.message is not None and fc.message not in signals:
            raise ConfigError(path, f"{key}.message", f"{fc.message!r} is not a message of the DBC")
        if fc.signal is not None and (fc.message is None or fc.signal not in signals[fc.message]):
            raise ConfigError(path, f"{key}.signal", f"{fc.signal!r} is not a signal of {fc.message}")
        if fc.kind in SENSOR_KINDS:
            raise ConfigError(path, f"{key}.kind", "a sensor fault belongs in sensor_faults")
        reaction = fc.reaction
        if not sideslip_required and fc.reaction_if_sideslip_estimated is not None:
            reaction = fc.reaction_if_sideslip_estimated
        with _named(path, key):
            fault = Fault(
                fc.name,
                fc.kind,
                fc.mode,
                reaction,
                campaign.onset_s if fc.onset_s is None else fc.onset_s,
                fc.window_s,
                message=fc.message,
                share=fc.share,
                delay_s=fc.delay_s,
                length=fc.length,
                signal=fc.signal,
                raw_value=fc.raw_value,
                load=fc.load,
                seed=fc.seed,
            )
        add(key, fault, campaign.run_s if fc.run_s is None else fc.run_s)

    for i, sc in enumerate(data.sensor_faults):
        key = f"sensor_faults[{i}]"
        onset = campaign.onset_s if sc.onset_s is None else sc.onset_s
        settle = campaign.settle_s if sc.settle_s is None else sc.settle_s
        with _named(path, key):
            sensor = SensorFault(
                sc.kind, sc.signal, onset, sc.window_s, sc.value, wheel=sc.wheel, seed=sc.seed
            )
            fault = Fault(sc.name, "sensor", "lockstep", "degraded", onset, sc.window_s, sensor=sensor)
        add(key, fault, max(campaign.run_s, round(onset + sc.window_s + settle, 6)))

    for i, name in enumerate(data.quick):
        if name not in run_s:
            raise ConfigError(path, f"quick[{i}]", f"{name!r} is not a case of the catalogue")
    return Catalogue(tuple(cases), data.quick, run_s)
