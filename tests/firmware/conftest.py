"""Fixtures that build the firmware for a given law in a temporary directory (make GEN_DIR= BUILD_DIR=),
and one that packs each committed law once per session."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fwlaws import build, committed_law_hashes, controller_block, random_law

from ecu.config import DEFAULT_PATH, ControllerConfig
from ecu.explicit import artifact, packed
from hil.settings import load


@pytest.fixture(scope="session")
def controller_cfg() -> ControllerConfig:
    return load(ControllerConfig, DEFAULT_PATH)


@pytest.fixture(scope="session")
def rand_law(controller_cfg: ControllerConfig) -> artifact.Law:
    """A random law (16 partitions) with the controller constants of ecu/controller.yaml."""
    return random_law(seed=7, controller=controller_block(controller_cfg), infeasible=True)


@pytest.fixture(scope="session")
def rand_law_lib(rand_law: artifact.Law, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build(rand_law, tmp_path_factory.mktemp("randlaw")) / "libenmpc.so"


@pytest.fixture(scope="session")
def gap_law() -> artifact.Law:
    return random_law(seed=3, depth=3, gap=True)


@pytest.fixture(scope="session")
def gap_law_lib(gap_law: artifact.Law, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build(gap_law, tmp_path_factory.mktemp("gaplaw")) / "libenmpc.so"


@pytest.fixture(scope="session", autouse=True)
def _pack_each_committed_law_once() -> Iterator[None]:
    """packed.pack of a committed law artifact (the dry law or a road's), once per session.

    The generator (codegen.generate), the comparisons of the C with the packed tables' Python model
    and the packing checks all pack the same committed law, and packing a real law (its search
    trees) takes tens of seconds. The key is the law's content hash, so a law that differs in
    anything is packed anew; every other law (the synthetic ones) is packed at every call."""
    committed = committed_law_hashes()
    cache: dict[tuple[str, str, int], packed.PackedLaw] = {}
    pack = packed.pack

    def pack_once(
        law: artifact.Law, *, search: str = packed.DEFAULT_SEARCH, tree_rows: int = packed.TREE_ROWS
    ) -> packed.PackedLaw:
        key = (law.law_hash, search, tree_rows)
        if key[0] not in committed:
            return pack(law, search=search, tree_rows=tree_rows)
        if key not in cache:
            cache[key] = pack(law, search=search, tree_rows=tree_rows)
        return cache[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(packed, "pack", pack_once)
        yield
