"""Controller blocks by name: ``passive``, ``implicit`` (CasADi/IPOPT NMPC), ``explicit`` (the C law),
``implicit_adaptive`` (experimental: the implicit NMPC scheduled on the ECU's road-friction estimate,
one OCP per friction level of :data:`ecu.friction.SCHEDULE_LEVELS`,
:class:`ecu.friction.FrictionScheduled`; its closed-loop results on low friction are mixed, better in
some runs and worse in others than the dry-calibrated NMPC, see the README), ``explicit_adaptive``
(the explicit law of every synthesised road, :mod:`ecu.explicit.roads`, each its own C library,
scheduled by the same :class:`ecu.friction.FrictionScheduled` rule over those roads' levels).

``explicit`` stays the dry law alone (the law the R13-H series and the fidelity measures judge);
``explicit_adaptive`` is its friction-scheduled counterpart, as ``implicit_adaptive`` is the
implicit NMPC's, so that a campaign compares like with like.

The harness is the layer that loads configurations and wires blocks, so the
factory lives here, not in ``ecu/``. An explicit law whose C library is not built
(or does not match its artifact) on this machine is a :class:`ControllerUnavailable`
error that says why — never a silent fallback to another controller.
"""

from __future__ import annotations

import math
from pathlib import Path

from ecu import firmware
from ecu.config import DEFAULT_PATH as CONTROLLER_CONFIG
from ecu.config import ControllerConfig
from ecu.explicit import artifact, roads
from ecu.friction import FrictionScheduled, config_for_friction
from ecu.implicit import ImplicitNmpc
from ecu.interface import Controller, PassiveController
from hil import settings

CONTROLLERS = ("passive", "implicit", "explicit", "implicit_adaptive", "explicit_adaptive")


class ControllerUnavailable(RuntimeError):
    """The named controller cannot be used here (its C library not compiled or not loadable)."""


def _controller_config(config_path: Path | None) -> ControllerConfig:
    return settings.load(ControllerConfig, config_path if config_path is not None else CONTROLLER_CONFIG)


def make_controller(name: str, *, config_path: Path | None = None) -> Controller:
    """A fresh controller block. ``config_path`` overrides ``ecu/controller.yaml`` for the implicit
    NMPC; the explicit law carries its own settings in its artifact (ecu/explicit/law.json).

    Raises ValueError for an unknown name, ControllerUnavailable when the block is not
    built, and ConfigError (from the loader) for a bad configuration file.
    """
    if name == "passive":
        return PassiveController()
    if name == "implicit":
        return ImplicitNmpc(_controller_config(config_path))
    if name == "implicit_adaptive":
        cfg = _controller_config(config_path)
        return FrictionScheduled(lambda mu: ImplicitNmpc(config_for_friction(cfg, mu)))
    if name == "explicit":
        try:
            return firmware.FirmwareController()
        except (firmware.FirmwareError, artifact.LawError, OSError) as exc:
            raise ControllerUnavailable(f"controller 'explicit' is not usable: {exc}") from None
    if name == "explicit_adaptive":
        return explicit_adaptive()
    raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}")


def road_controller(road: roads.Road) -> firmware.FirmwareController:
    """The C law of ``road`` from its own library; ControllerUnavailable says what to build."""
    try:
        return firmware.FirmwareController(road.law_path, road.lib_path)
    except (firmware.FirmwareError, artifact.LawError, OSError) as exc:
        raise ControllerUnavailable(
            f"controller 'explicit_adaptive': road {road.name} is not usable: {exc} "
            f"(brakehil codegen --road {road.name} && make -C firmware_c)"
        ) from None


def explicit_adaptive(available: tuple[roads.Road, ...] | None = None) -> FrictionScheduled:
    """The explicit laws of ``available`` (default: every synthesised road), each loaded now (a road
    that cannot be used is an error before the run, not at the tick that selects it), scheduled
    on the friction estimate over their levels."""
    use = roads.synthesised() if available is None else available
    if not any(r.mu == roads.DRY_MU for r in use):
        raise ControllerUnavailable(
            "controller 'explicit_adaptive' needs the dry law (ecu/explicit/law.json)"
        )
    members = {r.mu: road_controller(r) for r in use}
    return FrictionScheduled(members.__getitem__, levels=tuple(members))


def yaw_rate_error_bound_radps(name: str, *, config_path: Path | None = None) -> float:
    """The yaw-rate error bound e_max the NMPCs use (for plots), NaN for the passive car."""
    if name == "passive":
        return math.nan
    return float(_controller_config(config_path).ocp.e_max_radps)


def stability_bounds(*, config_path: Path | None = None) -> dict[str, float]:
    """The NMPC's bounds e_max and alphaR_max (deg/s, deg), drawn in every run's plots
    (the passive car too, to show how far it leaves them)."""
    cfg = _controller_config(config_path)
    return {"e_max_dps": float(cfg.ocp.e_max_dps), "alpha_r_max_deg": float(cfg.ocp.alpha_r_max_deg)}
