"""Laws over a friction grid: per-road tables and libraries, their budgets, and the ECU's choice of
library by the friction estimate (controller ``explicit_adaptive``).

The first tests build two synthetic laws (a dry one and one with the mu 0.3 controller constants)
as the Makefile builds the roads; the others check every committed road law
(ecu/explicit/roads), skipped for a road whose artifact does not exist."""

from __future__ import annotations

import dataclasses
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fwlaws import FIRMWARE_DIR, controller_block, random_law, random_points
from test_fw_eval import compare

from ecu import codegen
from ecu.config import DEFAULT_PATH, ControllerConfig
from ecu.explicit import artifact, local, packed, roads, validation
from ecu.explicit.synth import controller_constants
from ecu.firmware import Firmware, FirmwareController
from ecu.friction import FrictionScheduled, config_for_friction
from ecu.interface import SensorData
from hil import controllers
from hil.cli.law import road_figures
from hil.settings import load

COMMITTED = [r for r in roads.synthesised() if r.name != "dry"]
_GEN: dict[str, codegen.GeneratedLaw] = {}
_GENERATE_FILE = codegen.generate_file


def generated(law_path: Path) -> codegen.GeneratedLaw:
    """codegen.generate_file, once per artifact (packing a real law takes seconds)."""
    key = str(law_path)
    if key not in _GEN:
        _GEN[key] = _GENERATE_FILE(law_path)
    return _GEN[key]


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> tuple[roads.Road, roads.Road]:
    """A dry and a mu 0.3 synthetic road built by one ``make`` (GEN_DIR/mu0.3 -> BUILD_DIR/roads/mu0.3)."""
    out = tmp_path_factory.mktemp("roads")
    cfg = load(ControllerConfig, DEFAULT_PATH)
    gen, build = out / "generated", out / "build"
    made = []
    for mu, seed, sub in ((1.0, 7, ""), (0.3, 8, "mu0.3")):
        law = random_law(seed=seed, controller=controller_block(config_for_friction(cfg, mu)))
        law_path = out / f"law{sub}.json"
        law.save(law_path)
        codegen.generate(law, source=str(law_path)).write(gen / sub if sub else gen)
        lib = build / "roads" / sub / "libenmpc.so" if sub else build / "libenmpc.so"
        made.append(replace(roads.by_mu(mu), law_path=law_path, generated_dir=gen / sub, lib_path=lib))
    subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE_DIR), f"GEN_DIR={gen}", f"BUILD_DIR={build}"],
        check=True,
        capture_output=True,
        text=True,
    )
    return made[0], made[1]


def _sensors(mu_est: float | None, v: float = 20.0) -> SensorData:
    return SensorData(
        t_s=0.0, swa_rad=1.2, yaw_rate_radps=0.45, ay_mps2=3.0, ax_mps2=0.0, v_mps=v, beta_rad=-0.08,
        mu_est=mu_est,
    )


def test_make_builds_every_road_against_its_own_tables(grid):
    dry, low = grid
    a, b = Firmware(dry.lib_path), Firmware(low.lib_path)  # both in one process
    assert a.law_hash == artifact.load(dry.law_path).law_hash
    assert b.law_hash == artifact.load(low.law_path).law_hash != a.law_hash
    # each library computes the references from its own law's constants (ay_max scales with mu)
    ra, rb = a.references(0.45, -0.08, 20.0, 1.2), b.references(0.45, -0.08, 20.0, 1.2)
    assert rb.yaw_rate_max_radps == pytest.approx(0.3 * ra.yaw_rate_max_radps)


def test_the_adaptive_explicit_controller_steps_the_library_of_the_selected_road(grid):
    sched = controllers.explicit_adaptive(grid)
    assert isinstance(sched, FrictionScheduled) and sched.levels == (1.0, 0.3)
    ref = {r.mu: FirmwareController(r.law_path, r.lib_path) for r in grid}
    for mu_est, level in ((None, 1.0), (1.0, 1.0), (0.36, 0.3)):  # 0.8 * 0.36 = 0.288: below 0.3
        got = sched.step(_sensors(mu_est))
        want = ref[level].step(_sensors(mu_est))
        assert got.diag["friction_level"] == level and got.p_bar == want.p_bar
        assert got.diag["alpha_r_rad"] == want.diag["alpha_r_rad"]
    assert ref[1.0].step(_sensors(None)).p_bar != ref[0.3].step(_sensors(None)).p_bar  # they differ here
    # back to dry only after the estimate has stayed clear of it for raise_ticks ticks
    levels = [sched.step(_sensors(1.0)).diag["friction_level"] for _ in range(sched.raise_ticks)]
    assert levels[:-1] == [0.3] * (sched.raise_ticks - 1) and levels[-1] == 1.0


def test_the_adaptive_explicit_controller_needs_every_road_usable(grid, tmp_path):
    dry, low = grid
    missing = replace(low, lib_path=tmp_path / "none.so")
    with pytest.raises(controllers.ControllerUnavailable, match=r"road mu0\.3 is not usable"):
        controllers.explicit_adaptive((dry, missing))
    with pytest.raises(controllers.ControllerUnavailable, match="needs the dry law"):
        controllers.explicit_adaptive((low,))


def _flat(obj: object, key: str = "") -> dict[str, object]:
    if dataclasses.is_dataclass(obj):
        out: dict[str, object] = {}
        for f in dataclasses.fields(obj):
            out.update(_flat(getattr(obj, f.name), f"{key}.{f.name}"))
        return out
    return {key: obj}


def test_every_road_configuration_is_the_dry_one_at_its_friction():
    """Each road's controller.yaml is config_for_friction of the dry one (to the last decimal written)."""
    dry = load(ControllerConfig, DEFAULT_PATH)
    for r in roads.ROADS[1:]:
        got, want = _flat(load(ControllerConfig, r.controller_path)), _flat(config_for_friction(dry, r.mu))
        assert got == pytest.approx(want, rel=1e-12), r.name
        assert got[".references.ay_max_mps2"] == pytest.approx(r.mu * dry.references.ay_max_mps2)


# ------------------------------------------------------------------ the committed road laws


@pytest.fixture(scope="module", params=COMMITTED, ids=[r.name for r in COMMITTED])
def road(request) -> roads.Road:
    return request.param


@pytest.fixture(scope="module")
def road_law(road) -> artifact.Law:
    return artifact.load(road.law_path)


@pytest.fixture(scope="module")
def road_fw(road, road_law) -> Firmware:
    subprocess.run(["make", "-s", "-C", str(FIRMWARE_DIR)], check=True, capture_output=True)
    return Firmware(road.lib_path, expected_law_hash=road_law.law_hash)


def test_road_law_carries_its_own_controller_constants_and_layer_0(road, road_law):
    cfg = load(ControllerConfig, road.controller_path)
    assert road_law.controller == controller_constants(cfg)
    assert road_law.zero_move is not None
    assert max(road_law.box_hi[1], -road_law.box_lo[1]) >= 0.15  # alpha_R box


def test_road_tables_are_current_and_the_library_is_that_law(road, road_law, road_fw):
    gen = generated(road.law_path)
    assert gen.is_current(road.generated_dir), f"run brakehil codegen --road {road.name}"
    assert road_fw.info["n_regions"] == road_law.n_regions
    assert "#define ENMPC_ZERO_MOVE (1)" in gen.header


def test_every_road_and_all_roads_together_are_within_the_table_budget(monkeypatch):
    """What brakehil law roads reports (its exit status 1 when a budget is exceeded)."""
    monkeypatch.setattr(codegen, "generate_file", generated)
    info = road_figures()
    assert {r["road"] for r in info["roads"]} == {r.name for r in roads.synthesised()}
    for r in info["roads"]:
        assert r["table_bytes"] <= roads.ROAD_BUDGET_BYTES, r
    assert info["total_table_bytes"] <= roads.TOTAL_BUDGET_BYTES and info["within_budget"]


@pytest.mark.parametrize("each_road", roads.synthesised(), ids=[r.name for r in roads.synthesised()])
def test_every_committed_law_is_within_the_worst_case_budget(each_road):
    """The worst case of one evaluation of each committed law's tables (the dry law's and every
    road's), k-d nodes plus half-planes as brakehil law roads reports it: a road law's few large
    partitions need search trees deeper than their row count's logarithm to meet the row budget."""
    pk = packed.pack(artifact.load(each_road.law_path))
    worst = pk.ops.depth_max + pk.ops.rows_worst
    assert worst <= packed.WORST_CASE_BUDGET, f"{each_road.name}: {pk.ops}, tree depth {pk.search_depth}"


def test_road_c_equals_python(road_law, road_fw):
    seen = compare(road_law, road_fw, random_points(road_law, 5000, seed=21))
    assert seen["ok"] > 3000


def test_road_c_law_against_the_nlp_at_a_handful_of_points(road, road_law, road_fw):
    """brakehil validate --road on the C tables at the road's friction. In the box: an output
    everywhere, the errors within the synthesis tolerances, few missed interventions (the law's
    solution tolerance rho, a fraction of full force, admits a law below 100 N where the NLP
    brakes with up to rho times full force). Near-nominal driving: no nuisance braking (layer 0
    answers, 0 N)."""
    cfg = load(ControllerConfig, road.controller_path)
    from ecu.ocp import Ocp

    lm = local.LocalModel(Ocp(cfg))
    ev = validation.LawEvaluator(road_law, "c", road.lib_path)
    res = validation.validate(road_law, lm, samples=60, seed=5, evaluator=ev)
    assert res.nlp_failures == 0 and res.no_output == 0
    assert res.within_tolerance_fraction >= 0.9, res
    assert res.missed_interventions <= 0.05 * res.nlp_braking_points, res
    nominal = validation.validate(road_law, lm, samples=20, seed=6, set_name="nominal", evaluator=ev)
    assert nominal.nlp_zero_points == 20 and nominal.nuisance_points == 0 and nominal.zero_move_points == 20
    u, zero_move = ev(validation.sample(road_law, "nominal", 2000, seed=6))
    assert np.mean(zero_move) > 0.9 and np.all(u[zero_move] == 0.0)
