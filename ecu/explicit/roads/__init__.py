"""Explicit laws over a friction grid: one law per road friction level, and where each one lives.

The dry law is ``ecu/explicit/law.json`` (settings ``ecu/explicit/synth.yaml`` and
``ecu/controller.yaml``; tables ``firmware_c/generated/``; library
``firmware_c/build/libenmpc.so``). Every other road ``mu<level>`` has a folder here with

- ``controller.yaml``: the controller's settings on that road, exactly
  :func:`ecu.friction.config_for_friction` of ``ecu/controller.yaml`` (tyre peaks and ay_max
  scaled by the level; a test checks it);
- ``synth.yaml``: the synthesis settings: the parameter box covers the states the car reaches
  while that level is selected; the rest is the dry law's, except where the file says otherwise
  (its tolerances);
- ``law.json``: the law artifact ``brakehil synth`` writes from these two files,

its generated tables in ``firmware_c/generated/mu<level>/`` (``brakehil codegen --road
mu<level>``) and its library in ``firmware_c/build/roads/mu<level>/libenmpc.so`` (the same C
sources compiled against that road's tables; ``make -C firmware_c`` builds every road that has
generated tables). Each library carries its own law's controller constants, so the references,
layer 0 (zero-move certificate) and layer 3 of each road's C step are that road's.

The ECU switches between the laws with :class:`ecu.friction.FrictionScheduled` (the rule of the
friction-scheduled implicit NMPC): controller ``explicit_adaptive`` in :mod:`hil.controllers`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

ROADS_DIR = Path(__file__).resolve().parent
EXPLICIT_DIR = ROADS_DIR.parent
REPO_ROOT = ROADS_DIR.parents[2]
GENERATED_DIR = REPO_ROOT / "firmware_c" / "generated"
BUILD_DIR = REPO_ROOT / "firmware_c" / "build"
DRY_MU = 1.0
# The friction levels below dry that have a law (each a folder mu<level> here).
LEVELS = (0.7, 0.5, 0.3)
ROAD_BUDGET_BYTES = 1 << 20  # tables of one road's law (ecu.explicit.packed.TABLE_BUDGET_BYTES)
TOTAL_BUDGET_BYTES = 4 << 20  # tables of all roads together


@dataclass(frozen=True)
class Road:
    """One road's law: its friction level and the paths of its inputs, artifact, tables and library."""

    name: str  # "dry" or "mu<level>"
    mu: float
    law_path: Path
    synth_path: Path
    controller_path: Path
    generated_dir: Path
    lib_path: Path


def _road(mu: float) -> Road:
    if mu == DRY_MU:
        return Road(
            name="dry",
            mu=DRY_MU,
            law_path=EXPLICIT_DIR / "law.json",
            synth_path=EXPLICIT_DIR / "synth.yaml",
            controller_path=EXPLICIT_DIR.parent / "controller.yaml",
            generated_dir=GENERATED_DIR,
            lib_path=BUILD_DIR / "libenmpc.so",
        )
    name = f"mu{mu:g}"
    folder = ROADS_DIR / name
    return Road(
        name=name,
        mu=mu,
        law_path=folder / "law.json",
        synth_path=folder / "synth.yaml",
        controller_path=folder / "controller.yaml",
        generated_dir=GENERATED_DIR / name,
        lib_path=BUILD_DIR / "roads" / name / "libenmpc.so",
    )


ROADS: tuple[Road, ...] = tuple(_road(mu) for mu in (DRY_MU, *LEVELS))
NAMES = tuple(r.name for r in ROADS)


def by_name(name: str) -> Road:
    """The road called ``name`` (``dry`` or ``mu<level>``); KeyError names the known ones."""
    for r in ROADS:
        if r.name == name:
            return r
    raise KeyError(f"unknown road {name!r}; expected one of {', '.join(NAMES)}")


def by_mu(mu: float) -> Road:
    """The road of friction level ``mu`` (one of 1.0 and :data:`LEVELS`)."""
    for r in ROADS:
        if r.mu == mu:
            return r
    levels = ", ".join(f"{r.mu:g}" for r in ROADS)
    raise KeyError(f"no law for friction level {mu:g}; the levels are {levels}")


def synthesised() -> tuple[Road, ...]:
    """The roads whose law artifact exists, dry first, then by falling friction."""
    return tuple(r for r in ROADS if r.law_path.is_file())
