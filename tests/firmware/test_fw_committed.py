"""The committed law: its generated C is current, the built library is that law, and the C evaluator
agrees with the Python reference evaluator on random and adversarial points."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
from fwlaws import FIRMWARE_DIR, adversarial_points, random_points
from test_fw_eval import compare

from ecu import codegen, references
from ecu import firmware_abi as abi
from ecu.config import DEFAULT_PATH, ControllerConfig
from ecu.explicit import artifact, packed, validation, zero
from ecu.firmware import DEFAULT_LAW, Firmware, InputT, OutputT, StateT
from hil.settings import load

pytestmark = pytest.mark.skipif(
    not DEFAULT_LAW.exists(), reason="no committed law artifact ecu/explicit/law.json"
)


@pytest.fixture(scope="module")
def law() -> artifact.Law:
    return artifact.load(DEFAULT_LAW)


@pytest.fixture(scope="module")
def gen(law) -> codegen.GeneratedLaw:
    return codegen.generate(law)


@pytest.fixture(scope="module")
def fw(law) -> Firmware:
    subprocess.run(["make", "-s", "-C", str(FIRMWARE_DIR)], check=True, capture_output=True)
    return Firmware(expected_law_hash=law.law_hash)


def test_generated_tables_are_current(law, gen):
    assert gen.is_current(codegen.DEFAULT_OUT), (
        f"firmware_c/generated is stale for {law.law_hash}: run brakehil codegen"
    )


def test_entry_grid_shortens_the_descent(law, gen):
    assert gen.ops.depth_max < law.tree.depth_max() + 1
    # one entry per cell, in the smallest type that holds a node index
    n_nodes = int(re.search(r"#define ENMPC_N_NODES \((\d+)u\)", gen.header).group(1))
    ctype = "uint8_t" if n_nodes <= 1 << 8 else "uint16_t"
    assert f"extern const {ctype} enmpc_grid_node[" in gen.header


def test_library_describes_the_law(law, fw):
    assert fw.info["n_regions"] == law.n_regions and fw.info["n_partitions"] == len(law.partitions)


def test_c_equals_python_on_random_points(law, fw):
    seen = compare(law, fw, random_points(law, 4000, seed=11))
    assert seen["ok"] > 3000


def test_c_equals_python_on_adversarial_points(law, fw):
    compare(law, fw, adversarial_points(law))


@pytest.mark.slow
def test_c_equals_python_on_200k_random_points(law, fw):
    seen = compare(law, fw, random_points(law, 200_000, seed=12))
    assert seen["ok"] > 150_000


def test_the_law_is_within_the_size_target_and_the_row_budget(gen):
    assert gen.search == "tree"
    budget = packed.TABLE_BUDGET_BYTES
    assert gen.stats.table_bytes <= budget, f"{gen.stats.table_bytes} table bytes (target {budget})"
    # worst case: k-d nodes plus half-planes (a leaf of candidates no face divides further can
    # exceed the tree budget TREE_ROWS), at most WORST_CASE_BUDGET
    assert gen.ops.depth_max + gen.ops.rows_worst <= packed.WORST_CASE_BUDGET, gen.ops


def test_packed_tables_reproduce_the_committed_law(law):
    """What 16-bit storage costs on the real law: the same region except within the face slack
    (where the larger region, stored first, wins), and the outputs within a few newtons
    everywhere (the law is continuous across those faces; full braking is about 7 kN)."""
    from test_fw_packed import packing_error

    err = packing_error(law, random_points(law, 5000, seed=13, widen=0.0))
    assert err["same_region"] > 0.995 and err["du_max_n"] < 5.0, err
    assert err["no_output"] <= err["artifact_no_output"], err  # the packing opens no hole of its own


def _layer_0_on_nominal_points(law: artifact.Law, fw: Firmware, n: int, seed: int) -> None:
    x = validation.sample(law, "nominal", n, seed=seed)
    seen = compare(law, fw, x)
    assert seen["zero_move"] == len(x)
    assert all(law.evaluate(p).flags & abi.FLAG_ZERO_MOVE for p in x[:500])


def test_layer_0_is_the_same_in_c_and_python_on_nominal_points(law, fw):
    """Near-nominal states: every point answered by layer 0, alike in C and in both Python evaluators."""
    _layer_0_on_nominal_points(law, fw, 4000, seed=13)


@pytest.mark.slow
def test_layer_0_is_the_same_in_c_and_python_on_100k_nominal_points(law, fw):
    _layer_0_on_nominal_points(law, fw, 100_000, seed=19)


def test_c_and_python_agree_at_the_boundary_of_layer_0(law, fw):
    """Points bracketing the layer-0 boundary to 1e-12: the C and the packed model answer alike."""
    rng = np.random.default_rng(14)
    a = validation.sample(law, "box", 4000, seed=15)
    width = np.array(law.box_hi) - np.array(law.box_lo)
    b = np.clip(a + rng.normal(size=a.shape) * 0.05 * width, law.box_lo, law.box_hi)
    za = fw.evaluate_batch(a).flags & abi.FLAG_ZERO_MOVE != 0
    zb = fw.evaluate_batch(b).flags & abi.FLAG_ZERO_MOVE != 0
    a, b, za = a[za != zb], b[za != zb], za[za != zb]
    assert len(a) > 50
    for _ in range(40):
        mid = 0.5 * (a + b)
        same = (fw.evaluate_batch(mid).flags & abi.FLAG_ZERO_MOVE != 0) == za
        a, b = np.where(same[:, None], mid, a), np.where(same[:, None], b, mid)
    seen = compare(law, fw, np.vstack([a, b]))
    assert seen["zero_move"] == len(a)


def test_step_brakes_nothing_in_steady_cornering(law, fw):
    """The full C step at x_p = [-0.0008, -0.0039, 15.86, -0.045] (0.33 g): 0 bar on every wheel."""
    ccfg = load(ControllerConfig, DEFAULT_PATH)
    xp = np.array([-0.0008, -0.0039, 15.86, -0.045])
    (beta, psidot), _ = references.state_from_xp(xp, ccfg)
    state, out = StateT(), OutputT()
    fw.init(state)
    inp = InputT(float(psidot), float(beta), 15.86, -0.045 * ccfg.vehicle.steering_ratio)
    for _ in range(3):
        fw.step(state, inp, out)
    np.testing.assert_allclose(list(out.x_p), xp, atol=1e-12)
    assert list(out.p_bar) == [0.0] * 4 and out.flags & abi.FLAG_ZERO_MOVE


def test_worst_case_counts_layer_0(law, gen):
    assert law.zero_move is not None
    assert gen.ops.zero_move_flops == zero.flops(int(law.zero_move["np_steps"])) > 0
    assert "#define ENMPC_ZERO_MOVE (1)" in gen.header


def test_law_is_continuous_across_the_boundary_of_layer_0(law, fw):
    """Across layer 0's boundary the C law moves by at most the bound (50 N) on any wheel; near-nominal
    states have no jump at all, neither across e = 0 nor across partition faces."""
    ev = validation.LawEvaluator(law, "c")
    box = validation.jumps(law, ev, validation.sample(law, "box", 3000, seed=16), 16, "box")
    zl = box["zero_layer"]
    assert zl.measured > 30
    assert zl.max <= law.zero_move["bound_n"] / min(abs(v) for v in law.u_lo) + 1e-6, zl
    nominal = validation.jumps(law, ev, validation.sample(law, "nominal", 3000, seed=17), 17, "nominal")
    assert all(j.max == 0.0 for j in nominal.values()), nominal
    assert nominal["partition_faces"].measured > 1000


def test_region_law_is_limited_to_the_bound_of_layer_0(law, fw):
    x = validation.sample(law, "box", 20_000, seed=18)
    res = fw.evaluate_batch(x)
    limited = (res.flags & abi.FLAG_ZERO_BOUND) != 0
    assert limited.sum() > 20
    for i in np.flatnonzero(limited)[:200]:
        b = zero.wheel_bounds(x[i], law.zero_move)
        assert np.all(res.u[i] >= -np.array(b)) and np.any(res.u[i] == -np.array(b))
