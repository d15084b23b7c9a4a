"""Explicit law vs implicit NMPC, side by side on the same parameter points; table and MCU sizes.

Points: the implicit benchmark's sample (:func:`hil.benchmarks.implicit.sample_points`, fixed
seed, the sine-with-dwell envelope), so the explicit and implicit figures of one ``brakehil bench``
run are measured on identical x_p; plus 100,000 (quick: 10,000) uniform points over the law's
whole box (widened by 10 % per side, so the clamping path is timed too) for the worst case.

- ``explicit_eval_ns_p50/p99/max``: ``enmpc_law_evaluate`` timed call by call in the native bench
  program (``firmware_c/build/enmpc_bench``, -O2, the library's own sources), each point's time
  the minimum over 7 passes spread over 6 s (a pass every second; the core spins in between),
  timer cost subtracted. A pass times the points chunk by chunk (8,192 points, each chunk
  visited once untimed first), so the tables stay in the L2 cache as in a control loop (on the
  whole 100,000-point list in one sweep the bench's own arrays would evict them, and the slowest
  points would time the bench's misses). Spreading the passes filters both preemption and the
  bursts, seconds long, in which other guests of a shared host slow every call by up to 1.8x.
- ``explicit_eval_ns_cold_p50/p90``: single calls on the first 128 points of the same sample,
  each after 16 MiB were written to push the tables out of the caches (the first call after the
  ECU process slept); not repeated, so preemption is not filtered out.
- ``explicit_eval_ns_worst_bound``: the slowest point measured, plus the tree nodes and
  half-planes the generator's worst-case operation count has beyond that point's, charged at the
  least-squares cost per operation (see ``firmware_c/bench/enmpc_bench.c``); the larger of the
  bounds from the two point sets.
- ``explicit_seq_*``: the same figures and the table size for the same law built with the
  sequential layer 2 everywhere (``brakehil codegen --search sequential``): what the search trees
  of the product build (``--search tree``, the default) buy, and what they cost in memory.
- ``explicit_nozero_*``: the same law without layer 0 (the artifact without its ``zero_move``
  block, built and timed in the same run on the same points): what the zero-move certificate
  costs where it does not answer and saves where it does; ``explicit_zero_move_fraction`` and
  ``explicit_box_zero_move_fraction``: the share of each point set layer 0 answers.
- ``explicit_artifact_eval_us_p50``: one call of the Python reference evaluator
  (:meth:`ecu.explicit.artifact.Law.evaluate`) on the first points of the same sample.
- ``explicit_compare_*`` (``brakehil bench --compare FILE``): another law artifact, generated and
  built in a temporary directory (the committed tables are not touched) and timed in the same
  run on the same points: its hash, regions, table bytes, worst-case operation count (tree nodes
  and half-planes), C and Python evaluator figures as above;
  ``explicit_eval_p50_ratio_vs_compare`` = ``explicit_eval_ns_p50`` / ``explicit_compare_eval_ns_p50``.
- ``ctypes_call_us_p50``: one ``enmpc_law_evaluate`` through ctypes from Python (what the ECU
  process pays per tick, arguments prepared); ``firmware_step_us_p50``: the whole
  ``FirmwareController.step`` (references, law, pressures, BrakeRequest).
- ``explicit_implicit_solve_ms_p50``: IPOPT (``ecu.ocp``) on the first points of the same sample,
  warm-started from a neighbouring point one tick away as in the closed loop (the implicit
  benchmark's method; its own ``implicit_solve_ms_*`` are the same quantity on more points).
  ``speedup_vs_implicit`` = that p50 / ``explicit_eval_ns_p50``.
- ``table_bytes``: the tables as compiled into the host library (16-bit, ``ecu.explicit.packed``);
  ``mcu_table_bytes``: the same tables in the MCU build;
  ``mcu_*``: the Cortex-M4F build from ``arm-none-eabi-size``: flash = text + data
  of the controller's objects (evaluator + tables), RAM = data + bss + the stack bound (sum of
  every controller function's frame, from -fstack-usage; no recursion) + the state struct.
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import re
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from ecu import codegen, references
from ecu.config import DEFAULT_PATH, ControllerConfig
from ecu.explicit import artifact, zero
from ecu.explicit.roads import REPO_ROOT
from ecu.firmware import DEFAULT_LAW, EvalT, Firmware, FirmwareController
from ecu.firmware_abi import FLAG_ZERO_MOVE
from ecu.interface import SensorData
from ecu.ocp import Ocp
from hil.benchmarks.implicit import BOX_HI, BOX_LO, TICK_STEP, sample_points
from hil.settings import load

FIRMWARE_DIR = REPO_ROOT / "firmware_c"


def _make(target: str, build_dir: Path | None = None, gen_dir: Path | None = None) -> str:
    cmd = ["make", "-s", "-C", str(FIRMWARE_DIR), target]
    if build_dir is not None:
        cmd.append(f"BUILD_DIR={build_dir}")
    if gen_dir is not None:
        cmd.append(f"GEN_DIR={gen_dir}")
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"make -C firmware_c {target} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


NATIVE_PASSES = 7
NATIVE_GAP_MS = 1000  # between two passes


def _native(points: np.ndarray, workdir: Path, build_dir: Path = FIRMWARE_DIR / "build") -> dict[str, float]:
    path = workdir / "points.txt"
    np.savetxt(path, points, fmt="%.17g")
    proc = subprocess.run(
        [str(build_dir / "enmpc_bench"), str(path), str(NATIVE_PASSES), str(NATIVE_GAP_MS)],
        capture_output=True,
        text=True,
        check=True,
    )
    timings: dict[str, float] = json.loads(proc.stdout)
    return timings


def _ctypes_us(fw: Firmware, points: np.ndarray) -> float:
    lib = fw.library
    x = (ctypes.c_double * 4)()
    up = (ctypes.c_double * 4)()
    res = EvalT()
    ref = ctypes.byref(res)
    times = []
    for row in points:
        x[:] = row.tolist()
        t0 = time.perf_counter_ns()
        lib.enmpc_law_evaluate(x, up, ref)
        times.append(time.perf_counter_ns() - t0)
    return float(np.percentile(times, 50)) / 1e3


def _step_us(ctl: FirmwareController, cfg: ControllerConfig, points: np.ndarray) -> float:
    """FirmwareController.step on sensor data whose x_p is each point (inverse transformation)."""
    times = []
    for xp in points:
        (beta, yaw), (v, delta) = references.state_from_xp(xp, cfg)
        s = SensorData(
            t_s=0.0,
            swa_rad=float(delta * cfg.vehicle.steering_ratio),
            yaw_rate_radps=float(yaw),
            ay_mps2=0.0,
            ax_mps2=0.0,
            v_mps=float(v),
            beta_rad=float(beta),
        )
        t0 = time.perf_counter_ns()
        ctl.step(s)
        times.append(time.perf_counter_ns() - t0)
    return float(np.percentile(times, 50)) / 1e3


def _implicit_ms(cfg: ControllerConfig, points: np.ndarray) -> tuple[float, int]:
    ocp = Ocp(cfg)
    rng = np.random.default_rng(21)
    warm_ms, failures = [], 0
    for xp in points:
        cold = ocp.solve(xp)
        nxt = np.clip(xp + TICK_STEP * rng.uniform(-1.0, 1.0, 4), BOX_LO, BOX_HI)
        warm = ocp.solve(nxt, z0=cold.z, lam0=(cold.lam_g, cold.lam_z))
        warm_ms.append(warm.solve_s * 1e3)
        failures += (not cold.success) + (not warm.success)
    return float(np.percentile(warm_ms, 50)), failures


def _built(
    gen: codegen.GeneratedLaw, name: str, workdir: Path, same: np.ndarray, box: np.ndarray
) -> tuple[dict[str, float], dict[str, float]]:
    """Native timings of generated tables built in ``workdir``/<name>-build: (same sample, box sample)."""
    gen.write(workdir / f"{name}-gen")
    _make("bench", workdir / f"{name}-build", workdir / f"{name}-gen")
    return _native(same, workdir, workdir / f"{name}-build"), _native(box, workdir, workdir / f"{name}-build")


def _artifact_us(law: artifact.Law, points: np.ndarray) -> float:
    """p50 of one Python reference evaluation (:meth:`artifact.Law.evaluate`), in microseconds."""
    times = []
    for xp in points:
        t0 = time.perf_counter_ns()
        law.evaluate(xp)
        times.append(time.perf_counter_ns() - t0)
    return float(np.percentile(times, 50)) / 1e3


def _sequential_build(
    law: artifact.Law, workdir: Path, same: np.ndarray, box: np.ndarray
) -> dict[str, object]:
    """The same law with the sequential layer 2 (``brakehil codegen --search sequential``), side by side."""
    gen = codegen.generate(law, search="sequential")
    a, b = _built(gen, "seq", workdir, same, box)
    return {
        "explicit_seq_table_bytes": gen.stats.table_bytes,
        "explicit_seq_ops_worst": int(a["ops_worst"]),
        "explicit_seq_eval_ns_p50": a["p50_ns"],
        "explicit_seq_eval_ns_p99": a["p99_ns"],
        "explicit_seq_eval_ns_worst_bound": max(a["worst_bound_ns"], b["worst_bound_ns"]),
    }


def _without_layer0_build(
    law: artifact.Law, workdir: Path, same: np.ndarray, box: np.ndarray
) -> dict[str, object]:
    """The same law without layer 0, built and timed side by side (empty for a law without one)."""
    if law.zero_move is None:
        return {}
    bare = dataclasses.replace(law, zero_move=None)
    a, b = _built(codegen.generate(bare), "nozero", workdir, same, box)
    return {
        "explicit_nozero_law_hash": bare.law_hash,
        "explicit_nozero_eval_ns_p50": a["p50_ns"],
        "explicit_nozero_eval_ns_p99": a["p99_ns"],
        "explicit_nozero_box_eval_ns_p50": b["p50_ns"],
        "explicit_nozero_box_eval_ns_p99": b["p99_ns"],
        "explicit_nozero_eval_ns_worst_bound": max(a["worst_bound_ns"], b["worst_bound_ns"]),
    }


def compare_build(
    other: artifact.Law, workdir: Path, same: np.ndarray, box: np.ndarray, python_points: int
) -> dict[str, object]:
    """Another law's figures (``explicit_compare_*``), its tables generated and built in ``workdir``."""
    gen = codegen.generate(other)
    a, b = _built(gen, "compare", workdir, same, box)
    return {
        "explicit_compare_law_hash": other.law_hash,
        "explicit_compare_regions": other.n_regions,
        "explicit_compare_partitions": len(other.partitions),
        "explicit_compare_table_bytes": gen.stats.table_bytes,
        "explicit_compare_ops_worst": int(a["ops_worst"]),
        "explicit_compare_ops_worst_nodes": gen.ops.depth_max,
        "explicit_compare_ops_worst_halfplanes": gen.ops.rows_worst,
        "explicit_compare_ops_max_seen": int(max(a["ops_max"], b["ops_max"])),
        "explicit_compare_zero_move": other.zero_move is not None,
        "explicit_compare_eval_ns_p50": a["p50_ns"],
        "explicit_compare_eval_ns_p99": a["p99_ns"],
        "explicit_compare_eval_ns_max": max(a["max_ns"], b["max_ns"]),
        "explicit_compare_box_eval_ns_p50": b["p50_ns"],
        "explicit_compare_box_eval_ns_p99": b["p99_ns"],
        "explicit_compare_eval_ns_worst_bound": max(a["worst_bound_ns"], b["worst_bound_ns"]),
        "explicit_compare_artifact_eval_us_p50": _artifact_us(other, same[:python_points]),
    }


def _zero_fraction(fw: Firmware, points: np.ndarray) -> float:
    return float(np.mean((fw.evaluate_batch(points).flags & FLAG_ZERO_MOVE) != 0))


def _mcu(workdir: Path) -> dict[str, object]:
    try:
        out = _make("mcu", workdir / "mcu-build")
    except RuntimeError as exc:
        note = "arm-none-eabi-gcc not installed" if "not found" in str(exc) else str(exc).splitlines()[0]
        return {"mcu_flash_bytes": None, "mcu_ram_bytes": None, "mcu_note": note}
    totals = re.search(r"^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+[0-9a-f]+\s+\(TOTALS\)", out, re.M)
    image = re.search(r"^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+[0-9a-f]+\s+\S*enmpc_mcu\.elf", out, re.M)
    stack = re.search(r"stack_bytes_bound (\d+)", out)
    if not (totals and image and stack):
        return {"mcu_flash_bytes": None, "mcu_ram_bytes": None, "mcu_note": f"unparsed size output: {out!r}"}
    text, data, bss = (int(v) for v in totals.groups())
    tables = re.search(r"^\s*(\d+)\s+(\d+)\s+\d+\s+\d+\s+[0-9a-f]+\s+\S*enmpc_law_data\.o", out, re.M)
    state = 4 * 8 + 7 * 4 + 4  # enmpc_state_t on the M4F: u_prev[4] double, 7 uint32, padding to 8
    return {
        "mcu_flash_bytes": text + data,
        "mcu_ram_bytes": data + bss + int(stack.group(1)) + state,
        "mcu_stack_bytes_bound": int(stack.group(1)),
        "mcu_table_bytes": int(tables.group(1)) + int(tables.group(2)) if tables else None,
        "mcu_image_flash_bytes": int(image.group(1)) + int(image.group(2)),
        "mcu_image_ram_bytes": int(image.group(2)) + int(image.group(3)),
        "mcu_note": (
            "Cortex-M4F, -Os, 16-bit tables, integer region tests, double elsewhere; "
            "image includes newlib start-up"
        ),
    }


def run(quick: bool, compare: artifact.Law | None = None) -> dict[str, object]:
    """The committed law's figures; with ``compare``, that law's too (``explicit_compare_*``)."""
    if not DEFAULT_LAW.exists():
        return {"explicit_note": "no ecu/explicit/law.json: run brakehil synth, then brakehil codegen"}
    return measure(DEFAULT_LAW, quick=quick, compare=compare)


def measure(law_path: Path, quick: bool, compare: artifact.Law | None = None) -> dict[str, object]:
    """All figures for the law artifact at ``law_path`` (the library must be built from it), and
    for ``compare`` (built in a temporary directory) on the same points in the same run."""
    cfg = load(ControllerConfig, DEFAULT_PATH)
    law = artifact.load(law_path)
    python_points = 200 if quick else 2000
    _make("all")
    _make("bench")
    fw = Firmware(expected_law_hash=law.law_hash)
    ctl = FirmwareController(law_path=law_path)
    same = sample_points(200 if quick else 2000)
    rng = np.random.default_rng(5)
    lo, hi = np.array(law.box_lo), np.array(law.box_hi)
    box = lo - 0.1 * (hi - lo) + 1.2 * (hi - lo) * rng.random((10_000 if quick else 100_000, 4))
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        a = _native(same, work)
        b = _native(box, work)
        seq = _sequential_build(law, work, same, box)
        nozero = _without_layer0_build(law, work, same, box)
        other = compare_build(compare, work, same, box, python_points) if compare is not None else {}
        mcu = _mcu(work)
    implicit_p50, failures = _implicit_ms(cfg, same[: 30 if quick else 300])
    explicit_p50 = a["p50_ns"]
    return {
        "explicit_law_hash": law.law_hash,
        "explicit_regions": law.n_regions,
        "explicit_partitions": len(law.partitions),
        "explicit_points": int(a["n"]),
        "explicit_eval_ns_p50": explicit_p50,
        "explicit_eval_ns_p99": a["p99_ns"],
        "explicit_eval_ns_max": max(a["max_ns"], b["max_ns"]),
        "explicit_eval_ns_loop": a["loop_ns"],
        "explicit_eval_ns_cold_p50": a["cold_p50_ns"],
        "explicit_eval_ns_cold_p90": a["cold_p90_ns"],
        "explicit_box_eval_ns_p50": b["p50_ns"],
        "explicit_box_eval_ns_p99": b["p99_ns"],
        "explicit_eval_ns_per_op": b["ns_per_op"],
        "explicit_ops_worst": int(a["ops_worst"]),
        "explicit_zero_move_flops": zero.flops(int(law.zero_move["np_steps"])) if law.zero_move else 0,
        "explicit_zero_move_fraction": _zero_fraction(fw, same),
        "explicit_box_zero_move_fraction": _zero_fraction(fw, box),
        "explicit_ops_max_seen": int(max(a["ops_max"], b["ops_max"])),
        "explicit_eval_ns_worst_bound": max(a["worst_bound_ns"], b["worst_bound_ns"]),
        "explicit_artifact_eval_us_p50": _artifact_us(law, same[:python_points]),
        "ctypes_call_us_p50": _ctypes_us(fw, same),
        "firmware_step_us_p50": _step_us(ctl, cfg, same[:500]),
        "explicit_implicit_points": min(len(same), 30 if quick else 300),
        "explicit_implicit_failures": failures,
        "explicit_implicit_solve_ms_p50": implicit_p50,
        "speedup_vs_implicit": implicit_p50 * 1e6 / explicit_p50 if explicit_p50 > 0 else None,
        "table_bytes": fw.info["table_bytes"],
        "table_storage_bytes": fw.info["storage_bytes"],
        **seq,
        **nozero,
        **other,
        **_ratio(explicit_p50, other),
        **mcu,
    }


def _ratio(p50_ns: float, other: dict[str, object]) -> dict[str, object]:
    """``explicit_eval_p50_ratio_vs_compare`` when a compared law was timed."""
    theirs = other.get("explicit_compare_eval_ns_p50")
    if not isinstance(theirs, (int, float)) or theirs <= 0:
        return {}
    return {"explicit_eval_p50_ratio_vs_compare": p50_ns / theirs}
