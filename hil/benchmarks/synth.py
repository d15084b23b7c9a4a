"""Synthesis throughput: the same boxes evaluated by one and by two worker processes, side by side.

A full synthesis takes minutes; the benchmark runs a box of the real parameter space reduced
around 80 km/h (the same tolerances and rules as ecu/explicit/synth.yaml) with one worker and
with two, from an empty checkpoint each time, and reports both wall times and the speed-up.
"""

from __future__ import annotations

import dataclasses
import time

from ecu.config import DEFAULT_PATH as CONTROLLER_PATH
from ecu.config import ControllerConfig
from ecu.explicit import parallel, synth
from hil import settings


def _config(quick: bool) -> synth.SynthConfig:
    scfg = settings.load(synth.SynthConfig, synth.DEFAULT_PATH)
    box = synth.BoxConfig(
        e_max_radps=0.2 if quick else 0.3,
        alpha_r_max_rad=0.05 if quick else 0.1,
        v_min_mps=20.0,
        v_max_mps=23.0,
        delta_max_rad=0.05 if quick else 0.1,
    )
    return dataclasses.replace(scfg, box=box)


def run(quick: bool) -> dict[str, float | int]:
    ccfg = settings.load(ControllerConfig, CONTROLLER_PATH)
    scfg = _config(quick)
    chash = settings.config_hash(ccfg, scfg)
    t0 = time.perf_counter()
    law1, rep1 = synth.synthesize(ccfg, scfg, chash)
    t1 = time.perf_counter() - t0
    with parallel.ProcessPool(2) as pool:
        t0 = time.perf_counter()
        law2, _ = synth.synthesize(ccfg, scfg, chash, run_map=pool, workers=2)
        t2 = time.perf_counter() - t0
    if law1 is None or law2 is None or law1.dumps() != law2.dumps():
        raise RuntimeError("synthesis with 2 workers differs from 1 worker")
    return {
        "synth_reduced_boxes": rep1.boxes_evaluated,
        "synth_reduced_regions": rep1.regions,
        "synth_reduced_wall_s_1worker": round(t1, 2),
        "synth_reduced_wall_s_2workers": round(t2, 2),
        "synth_speedup_2workers": round(t1 / t2, 2),
    }
