"""The R13-H test series: SIS to find A, then the SWD amplitude series, judged and written out.

:func:`run_series` is the one entry point for every loop: it picks the loop for
``bus`` and ``mode`` in :func:`make_loop` (in-process for ``bus="none"``, else the
bus harness), drives the manoeuvres through it, prints a line per finished run
(:class:`Progress`), and judges every record with :mod:`hil.r13h`.
:func:`write_outputs` writes ``summary.json`` and one CSV per run.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np
from tqdm import tqdm

from dbc.bus import KINDS
from dbc.secoc import TEST_KEY_PATH
from ecu import node as ecu_node
from hil import controllers, settings
from hil.closedloop import InProcessLoop, Loop, LoopUnavailable, RunResult, StopCondition
from hil.harness import MODES, BusLoop, sideslip_estimator_error
from hil.r13h import (
    DIRECTIONS,
    Amplitude,
    Direction,
    MetricsError,
    SisFit,
    SwdMetrics,
    amplitude_series,
    evaluate_sis,
    evaluate_swd,
    json_safe,
    parse_amplitude,
    sis_profile,
    steering_amplitude,
    swd_profile,
)
from hil.testconfig import G_MPS2, SwdSettings, TestSettings
from plant.params import PlantParams

BUSES = KINDS  # every name dbc.bus opens, and none (the in-process loop)
# the parts of a verdict; all but r13h_pass come from the bus recording (null without a bus)
VERDICT_PARTS = ("r13h_pass", "timing_pass", "pressure_pass", "frames_pass", "faults_pass")


class AmplitudeError(ValueError):
    """An amplitude that is malformed or outside (0, cap]; the message names the item."""


def make_loop(
    controller: str,
    *,
    bus: str,
    mode: str,
    plant_params: PlantParams,
    test: TestSettings,
    channel: str | None = None,
    controller_config: Path | None = None,
    record_dir: Path | None = None,
    key_file: Path = TEST_KEY_PATH,
) -> Loop:
    """The closed loop for ``bus`` and ``mode``.

    ``bus="none"`` is the in-process loop, lockstep by construction. Any other name
    (with ``channel``) is a :class:`hil.harness.BusLoop`: plant and ECU as OS processes
    on that bus, every frame recorded, the same :class:`Timeseries` from the recording.
    python-can's ``virtual`` bus connects threads of one process only, so it cannot carry
    the bus loop. Either loop authenticates its frames with ``key_file`` (dbc.secoc).
    """
    if bus not in BUSES:
        raise LoopUnavailable(f"--bus {bus}: unknown; expected one of {', '.join(BUSES)}")
    if mode not in MODES:
        raise LoopUnavailable(f"--mode {mode}: unknown; expected one of {', '.join(MODES)}")
    if bus == "none":
        if mode != "lockstep":
            raise LoopUnavailable(
                f"--mode {mode} needs a bus; with --bus none the loop runs in-process, in lockstep"
            )
        return InProcessLoop(
            plant_params,
            controllers.make_controller(controller, config_path=controller_config),
            test.closed_loop,
            yaw_rate_bound_radps=controllers.yaw_rate_error_bound_radps(
                controller, config_path=controller_config
            ),
            key_file=key_file,
        )
    if bus == "virtual":
        raise LoopUnavailable(
            "--bus virtual: python-can's virtual bus connects threads of one process, and the bus loop "
            "runs the plant and the ECU as two processes; use udp, socketcan or a CAN interface"
        )
    return BusLoop(
        controller,
        bus=bus,
        channel=channel,
        mode=mode,
        plant_params=plant_params,
        record_dir=record_dir,
        controller_config=controller_config,
        yaw_rate_bound_radps=controllers.yaw_rate_error_bound_radps(
            controller, config_path=controller_config
        ),
        key_file=key_file,
    )


def parse_amplitudes(texts: list[str], a_deg: float | None, swd: SwdSettings) -> list[Amplitude]:
    """``"4.0A"``/``"103.2deg"`` items -> amplitudes, each in (0, ``swd.cap_deg``].

    With ``a_deg`` None (A not known yet) only what does not need A is checked: the
    syntax, the sign, and the cap of the items given in degrees. AmplitudeError names
    the item and the limit.
    """
    steps = []
    for text in texts:
        try:
            amp = parse_amplitude(text, 1.0 if a_deg is None else a_deg)
        except ValueError as exc:
            raise AmplitudeError(str(exc)) from None
        known = a_deg is not None or text.strip().endswith("deg")
        if known and amp.amplitude_deg > swd.cap_deg + 1e-9:
            given = "" if text.strip().endswith("deg") else f" ({amp.amplitude_A:g} x A = {a_deg:.1f} deg)"
            raise AmplitudeError(
                f"amplitude {text!r}: {amp.amplitude_deg:.1f} deg{given} is above the series cap of "
                f"{swd.cap_deg:g} deg (swd.cap_deg of the R13-H settings)"
            )
        steps.append(amp)
    return steps


@dataclass(frozen=True)
class SisResult:
    """The slowly-increasing-steer runs and the amplitude A they give."""

    runs: list[RunResult]
    fits: list[SisFit]
    A_mean_deg: float  # before rounding
    A_spread_deg: float  # max - min over the runs (0 for identical, deterministic runs)
    A_deg: float  # rounded


@dataclass(frozen=True)
class SeriesResult:
    """A whole series (or a single run): what ran, A, every run with its evaluation."""

    controller: str
    bus: str
    mode: str
    A_deg: float
    A_source: str  # "sis" (determined here), "given" (--a-deg) or "compare:DIR" (a compared series' A)
    sis: SisResult | None
    runs: list[RunResult]
    wall_s: float
    config_hash: str
    criteria: dict[str, float] = field(default_factory=dict)  # the thresholds the runs were judged by
    bounds: dict[str, float] = field(default_factory=dict)  # e_max_dps, alpha_r_max_deg for plots
    bus_figures: dict = field(default_factory=dict)  # bus loops: timing, pressure_checks, recording
    run_figures: dict[str, dict] = field(default_factory=dict)  # per SWD run: degraded ticks, beta error
    sensors: dict = field(default_factory=dict)  # the sensor set the series ran with

    @property
    def passed(self) -> bool:
        """Every run passed R13-H and every check that ran over the bus (``summary()["pass"]``)."""
        return bool(self.summary()["pass"])

    def summary(self) -> dict:
        """The content of ``summary.json`` (CSV paths relative to the output directory).

        ``pass`` is the conjunction of every check that ran: ``r13h_pass`` (every SWD run),
        ``faults_pass`` (no ECU fault: in-process from the ECU node's report of every SWD run),
        and for a bus loop ``timing_pass``, ``pressure_pass``, ``frames_pass`` (no invalid
        or lost frame) and ``faults_pass`` over every run, SIS runs included; without a bus
        the recording's parts are null and not part of ``pass``. The bus figures of run i
        (``per_run[i]``) belong to the i-th run the loop ran: the SIS runs, then the SWD runs.
        ``failures`` lists every failed check of every run with the reason.
        """
        swd = [r.summary_entry() | self.run_figures.get(r.name, {}) for r in self.runs]
        disp = [e["lateral_displacement_m"] for e in swd if e["responsiveness_required"]]
        summary: dict = {
            "controller": self.controller,
            "bus": self.bus,
            "mode": self.mode,
            "A_deg": self.A_deg,
            "A_source": self.A_source,
            "pass": None,  # filled in below, once every part is known
            **dict.fromkeys(VERDICT_PARTS),
            "failed_runs": [],
            "failures": [],
            "worst": {
                "J1_pct": _nanmax([e["J1_pct"] for e in swd]),
                "J2_pct": _nanmax([e["J2_pct"] for e in swd]),
                "min_lateral_displacement_m": _nanmin(disp),
            },
            "criteria": self.criteria,
            "bounds": self.bounds,
            "sensors": self.sensors,
            "degraded_ticks": sum(int(e.get("degraded_ticks", 0)) for e in swd),
            "beta_est_error_max_deg": _nanmax([e.get("beta_est_error_max_deg", math.nan) for e in swd]),
            "wall_s": round(self.wall_s, 3),
            "config_hash": self.config_hash,
            "runs": swd,
        }
        sis: list[dict] = []
        if self.sis is not None:
            sis = [
                {**json.loads(fit.to_json()), "name": run.name, "timeseries": f"runs/{run.name}.csv"}
                for run, fit in zip(self.sis.runs, self.sis.fits, strict=True)
            ]
            summary["sis"] = {
                "A_mean_deg": self.sis.A_mean_deg,
                "A_spread_deg": self.sis.A_spread_deg,
                "runs": sis,
            }
        summary.update(self.bus_figures)
        failures: list[dict] = []
        bus_runs = self.bus_figures.get("per_run")
        for e in swd:
            e["r13h_pass"] = e["pass"]
            e["failures"] = _r13h_failures(e, self.criteria)
            faults = e.pop("ecu_faults", None)
            if faults and bus_runs is None:  # in-process: the ECU node reported them
                ticks = ", ".join(f"{k} at {v} ticks" for k, v in sorted(faults.items()))
                e["failures"].append({"check": "ecu_faults", "why": f"ECU faults: {ticks}"})
        if bus_runs is not None:
            entries = [*sis, *swd]  # the order the loop ran them
            if len(bus_runs) == len(entries):
                for e, b in zip(entries, bus_runs, strict=True):
                    e.update({k: b[k] for k in VERDICT_PARTS if k != "r13h_pass"})
                    e["bus_run"] = b["run"]
                    e.setdefault("failures", []).extend(b["failures"])
            else:
                failures.append(
                    {
                        "run": "-",
                        "check": "bus",
                        "why": f"{len(bus_runs)} bus runs for {len(entries)} runs: cannot join them",
                    }
                )
                failures += [{"run": f"bus run {b['run']}", **f} for b in bus_runs for f in b["failures"]]
        judged = [*(e for e in sis if "timing_pass" in e), *swd]
        for e in judged:
            e["pass"] = e.get("r13h_pass") is not False and all(e.get(k) is not False for k in VERDICT_PARTS)
        run_failures = [{"run": e["name"], **f} for e in judged for f in e.get("failures", [])]
        summary["failures"] = run_failures + failures
        summary["failed_runs"] = [e["name"] for e in judged if not e["pass"]]
        summary["r13h_pass"] = bool(swd) and all(e["r13h_pass"] for e in swd)
        for part in VERDICT_PARTS[1:]:
            if bus_runs is not None:
                summary[part] = all(b[part] for b in bus_runs)
            elif part == "faults_pass" and any(part in e for e in swd):  # in-process: the ECU's report
                summary[part] = all(e.get(part) is not False for e in swd)
            else:
                summary[part] = None
        summary["pass"] = (
            summary["r13h_pass"]
            and not summary["failures"]
            and all(summary[k] is not False for k in VERDICT_PARTS)
        )
        summary["not_judged"] = {
            k: "in-process loop: no bus recording" for k in VERDICT_PARTS if summary[k] is None
        }
        safe = json_safe(summary)
        assert isinstance(safe, dict)  # json_safe copies a dict into a dict
        return safe

    def to_json(self) -> str:
        return json.dumps(self.summary(), indent=2)


def _r13h_failures(entry: dict, criteria: dict[str, float]) -> list[dict]:
    """The R13-H checks an SWD run failed, each with its figure against the criterion."""
    if "error" in entry:
        return [{"check": "evaluation", "why": entry["error"]}]
    def num(key: str, fmt: str) -> str:
        v = entry.get(key, criteria.get(key))
        return "-" if v is None or not math.isfinite(v) else format(v, fmt)

    out = []
    for j in ("J1", "J2"):
        if entry.get(f"{j}_pass") is False:
            out.append({"check": j, "why": f"{j} {num(f'{j}_pct', '.1f')} % > {num(f'{j}_max_pct', 'g')} %"})
    if entry.get("displacement_pass") is False:
        why = (
            f"lateral displacement {num('lateral_displacement_m', '.2f')} m < "
            f"{num('lateral_displacement_min_m', 'g')} m"
        )
        out.append({"check": "disp", "why": why})
    if not entry.get("all_finite", True):
        out.append({"check": "record", "why": "the record has non-finite values"})
    if not entry["pass"] and not out:
        out.append({"check": "r13h", "why": "not passed"})
    return out


def _nanmax(values: list) -> float:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return max(v) if v else math.nan


def _nanmin(values: list) -> float:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return min(v) if v else math.nan


def _sis_stop(limit_mps2: float) -> StopCondition:
    return lambda meas: abs(meas.ay_mps2) >= limit_mps2


def run_sis(
    loop: Loop, test: TestSettings, directions: tuple[Direction, ...], progress: Progress | None = None
) -> SisResult:
    """SIS runs_per_direction times in each direction (all run; the plant is deterministic,
    so repeats are identical and the spread shows it), A = rounded mean of the fits."""
    runs: list[RunResult] = []
    fits: list[SisFit] = []
    v0 = test.sis.speed_kph / 3.6
    for direction in directions:
        for k in range(1, test.sis.runs_per_direction + 1):
            name = f"sis_{direction}_{k}"
            if progress is not None:
                progress.starting(name)
            profile = sis_profile(test.sis, direction)
            t0 = time.perf_counter()
            ts = loop.run(profile, v0_mps=v0, stop=_sis_stop(test.sis.ay_stop_g * G_MPS2))
            fit = evaluate_sis(
                ts.t_s,
                ts.swa_rad,
                ts.ay_mps2,
                direction=direction,
                t_steer_s=profile.t_start_s,
                filters=test.filters,
                sis=test.sis,
            )
            run = RunResult(name, "sis", direction, math.nan, math.nan, ts, fit, time.perf_counter() - t0)
            runs.append(run)
            fits.append(fit)
            if progress is not None:
                progress.finished(run)
    a = [f.A_deg for f in fits]
    return SisResult(
        runs, fits, float(np.mean(a)), float(np.ptp(a)), steering_amplitude(fits, test.sis.rounding_deg)
    )


def run_figures(loop: Loop, ts: object) -> dict:
    """The ECU's figures of the loop's last run: degraded ticks, and the on-board sideslip
    estimator's largest error against the plant's truth (deg; NaN without an estimate)."""
    runs = getattr(loop, "runs", None)
    if not runs:
        return {}
    last = runs[-1]
    if isinstance(loop, InProcessLoop):
        truth = {"t_s": ts.t_s, "beta_rad": ts.beta_rad}  # type: ignore[attr-defined]
        err = sideslip_estimator_error(truth, ecu_node.trace_arrays(loop.ecu.records))
    else:
        err = getattr(last, "beta_est_error_deg", {})
    ecu = last.ecu
    figures: dict[str, object] = {
        "degraded_ticks": int(ecu.get("degraded_ticks", 0)),
        "beta_est_error_max_deg": err.get("max_abs_deg", math.nan),
    }
    if isinstance(loop, InProcessLoop):  # the ECU node's own fault report (a bus run's is in its verdict)
        faults = {k: v for k, v in ecu.get("fault_ticks", {}).items() if v}
        figures["faults_pass"] = not faults
        if faults:
            figures["ecu_faults"] = faults
    return figures


def sensor_setup(loop: Loop) -> dict:
    """The sensor configuration of the loop: the plant's sensor errors and the ECU's sideslip source."""
    if isinstance(loop, InProcessLoop):
        plant, ecu = loop.plant.config, loop.ecu.config
    elif isinstance(loop, BusLoop):
        plant, ecu = loop.plant_node, loop.ecu_node
    else:
        return {}
    return {
        "sideslip_source": ecu.sideslip_source,
        "offset_learning": ecu.offset_learning.enabled,
        "sideslip_frame_sent": plant.send_sideslip,
        "plant_sensors": plant.sensors.summary(),
    }


def run_swd(
    loop: Loop,
    test: TestSettings,
    amplitude: Amplitude,
    direction: Direction,
    progress: Progress | None = None,
    figures: dict[str, dict] | None = None,
) -> RunResult:
    """One sine-with-dwell run, judged. A record that cannot be evaluated is a failed run
    that carries the reason (never an exception that loses the rest of the series).
    ``figures`` receives the run's :func:`run_figures` under its name."""
    name = f"{direction}_{amplitude.label}"
    if progress is not None:
        progress.starting(name)
    profile = swd_profile(test.swd, test.criteria, amplitude.amplitude_deg, direction)
    t0 = time.perf_counter()
    ts = loop.run(profile, v0_mps=test.swd.speed_kph / 3.6)
    if figures is not None:
        figures[name] = run_figures(loop, ts)
    metrics: object
    try:
        metrics = evaluate_swd(
            ts.t_s,
            ts.swa_rad,
            ts.yaw_rate_radps,
            ts.ay_mps2,
            amplitude_A=amplitude.amplitude_A,
            filters=test.filters,
            criteria=test.criteria,
        )
    except MetricsError as exc:
        metrics = exc
    run = RunResult(
        name,
        "swd",
        direction,
        amplitude.amplitude_A,
        amplitude.amplitude_deg,
        ts,
        metrics,
        time.perf_counter() - t0,
    )
    if progress is not None:
        progress.finished(run)
    return run


class Progress:
    """Progress of a series: one line per finished run on ``stream`` (flushed, so a pipe or
    a log shows it as it happens) and, on a terminal only, a tqdm bar on stderr."""

    def __init__(self, title: str, total: int, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stdout
        self.done = 0
        self.bar = tqdm(total=total, desc=title, unit="run", leave=False, disable=not sys.stderr.isatty())

    def starting(self, name: str) -> None:
        self.bar.set_postfix_str(name)

    def finished(self, run: RunResult) -> None:
        self.done += 1
        self.bar.update()
        tqdm.write(format_run_line(run, self.done, int(self.bar.total or self.done)), file=self.stream)
        self.stream.flush()

    def close(self) -> None:
        self.bar.close()


def format_run_line(run: RunResult, index: int, total: int) -> str:
    """One finished run as a line: name, steering amplitude, J1, J2, result, wall time."""
    head = f"[{index:>{len(str(total))}}/{total}] {run.name:<14}"
    if run.kind == "sis":
        m = run.metrics
        fit = f"SWA {m.A_deg:6.1f} deg at the target ay (SIS fit)" if isinstance(m, SisFit) else "no fit"
        return f"{head} {fit:<46} {run.wall_s:6.1f} s"
    m = run.metrics
    if not isinstance(m, SwdMetrics):
        return f"{head} SWA {run.amplitude_deg:6.1f} deg  FAIL {m}  {run.wall_s:.1f} s"
    failed = [n for n, ok in (("J1", m.J1_pass), ("J2", m.J2_pass), ("disp", m.displacement_pass)) if not ok]
    if not failed and not run.passed:
        failed = ["not finite"]
    result = "FAIL " + ",".join(failed) if failed else "pass"
    return (
        f"{head} SWA {run.amplitude_deg:6.1f} deg  J1 {_pct(m.J1_pct)} %  J2 {_pct(m.J2_pct)} %  "
        f"{result:<12} {run.wall_s:6.1f} s"
    )


def _pct(value: float) -> str:
    text = f"{value:5.1f}"
    return f"{0.0:5.1f}" if float(text) == 0.0 else text  # no "-0.0"


def run_series(
    controller: str,
    *,
    bus: str = "none",
    channel: str | None = None,
    mode: str = "lockstep",
    directions: tuple[Direction, ...] = DIRECTIONS,
    amplitudes: list[str] | None = None,
    a_deg: float | None = None,
    test: TestSettings,
    plant_params: PlantParams,
    controller_config: Path | None = None,
    progress: bool = True,
    record_dir: Path | None = None,
    key_file: Path = TEST_KEY_PATH,
) -> SeriesResult:
    """SIS (unless ``a_deg`` is given), then the SWD series in each direction.

    ``amplitudes`` are strings like ``"4.0A"`` or ``"103.2deg"`` (AmplitudeError names a
    bad one, or one above the series cap); None runs the regulation's series for the A
    found. ``progress``: a line per finished run on stdout (and a bar on a terminal).
    """
    started = time.perf_counter()
    if a_deg is not None and not (math.isfinite(a_deg) and a_deg > 0.0):
        raise ValueError(f"A = {a_deg!r} deg: must be a positive number")
    loop = make_loop(
        controller,
        bus=bus,
        channel=channel,
        mode=mode,
        plant_params=plant_params,
        test=test,
        controller_config=controller_config,
        record_dir=record_dir,
        key_file=key_file,
    )
    n_sis = 0 if a_deg is not None else len(DIRECTIONS) * test.sis.runs_per_direction
    shown = Progress(f"R13-H {controller}", n_sis) if progress else None
    try:
        sis: SisResult | None = None
        if a_deg is None:
            sis = run_sis(loop, test, DIRECTIONS, shown)
            a = sis.A_deg
        else:
            a = a_deg
        steps = parse_amplitudes(amplitudes, a, test.swd) if amplitudes else amplitude_series(test.swd, a)
        if shown is not None:
            shown.bar.total = n_sis + len(steps) * len(directions)
            shown.bar.refresh()
        figures: dict[str, dict] = {}
        runs = [
            run_swd(loop, test, step, direction, shown, figures) for direction in directions for step in steps
        ]
    except BaseException:
        loop.finish()  # never leave bus processes behind, whatever went wrong
        raise
    finally:
        if shown is not None:
            shown.close()
    bus_figures = loop.finish()  # bus loops: stop the processes; their timing and pressure checks
    return SeriesResult(
        controller=controller,
        bus=bus,
        mode=mode,
        A_deg=a,
        A_source="sis" if sis is not None else "given",
        sis=sis,
        runs=runs,
        wall_s=time.perf_counter() - started,
        config_hash=settings.config_hash(test, plant_params),
        criteria={
            "J1_max_pct": test.criteria.j1_max_pct,
            "J2_max_pct": test.criteria.j2_max_pct,
            "lateral_displacement_min_m": test.criteria.displacement_min_m,
            "responsiveness_min_A": test.criteria.responsiveness_min_A,
        },
        bounds=controllers.stability_bounds(config_path=controller_config),
        bus_figures=bus_figures,
        run_figures=figures,
        sensors=sensor_setup(loop),
    )


def write_outputs(result: SeriesResult, out_dir: Path) -> dict:
    """``out_dir/summary.json`` and ``out_dir/runs/<name>.csv`` for every run (SIS included)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for run in (*(result.sis.runs if result.sis else ()), *result.runs):
        run.timeseries.write_csv(out_dir / "runs" / f"{run.name}.csv")
    summary = result.summary()
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def format_table(summary: dict) -> str:
    """The summary as a plain-text table (what the CLI prints): one row per run with the checks it
    failed, then ``overall:``, PASS only when ``pass`` is true, else every failed check and why."""
    lines = [
        f"R13-H sine with dwell: controller {summary['controller']}, bus {summary['bus']}, "
        f"mode {summary['mode']}, A = {summary['A_deg']:.1f} deg ({summary['A_source']})",
        f"{'run':<14}{'SWA deg':>9}{'J1 %':>8}{'J2 %':>8}{'disp m':>8}{'|beta|':>8}{'|aR|':>7}"
        f"{'v end':>7}  result",
    ]

    def num(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    def result(r: dict) -> str:
        if r["pass"]:
            return "pass"
        return "FAIL " + ", ".join(_short(f) for f in r.get("failures", ())) if r.get("failures") else "FAIL"

    for r in summary.get("sis", {}).get("runs", []):
        if "pass" in r:  # judged over the bus
            lines.append(f"{r['name']:<14}{'(SIS)':>9}{'':>53}  {result(r)}")
    for r in summary["runs"]:
        disp = num(r["lateral_displacement_m"], ".2f") + ("" if r["responsiveness_required"] else " ")
        lines.append(
            f"{r['name']:<14}{r['amplitude_deg']:>9.1f}"
            f"{num(r['J1_pct'], '.1f'):>8}{num(r['J2_pct'], '.1f'):>8}"
            f"{disp:>9}{num(r['max_abs_beta_deg'], '.1f'):>7}{num(r['max_abs_alpha_r_deg'], '.1f'):>7}"
            f"{num(r['final_speed_kph'], '.1f'):>7}  {result(r)}"
        )
    worst = summary["worst"]
    parts = ", ".join(
        f"{k.removesuffix('_pass')} {'n/a' if summary.get(k) is None else 'pass' if summary[k] else 'FAIL'}"
        for k in VERDICT_PARTS
    )
    n_runs = len(summary["runs"]) + sum(1 for r in summary.get("sis", {}).get("runs", []) if "pass" in r)
    line = (
        f"overall: {'PASS' if summary['pass'] else 'FAIL'}  (worst J1 {num(worst['J1_pct'], '.1f')} %, "
        f"worst J2 {num(worst['J2_pct'], '.1f')} %, min displacement "
        f"{num(worst['min_lateral_displacement_m'], '.2f')} m; {len(summary['failed_runs'])} of "
        f"{n_runs} runs fail; {parts})"
    )
    if not summary["pass"]:
        by_run: dict[str, list[str]] = {}
        for f in summary.get("failures", []):
            by_run.setdefault(f["run"], []).append(_long(f))
        line += " — " + "; ".join(f"{run}: {', '.join(w)}" for run, w in by_run.items()) if by_run else ""
    lines.append(line)
    return "\n".join(lines)


def _short(f: dict) -> str:
    """A failed check for the table's result column: R13-H criteria by name, bus checks with why."""
    check: str = f["check"]
    if check in ("J1", "J2", "disp", "record", "r13h"):
        return check
    return _long(f)


def _long(f: dict) -> str:
    why: str = f["why"]
    return f"{f['check']}: {why}" if f["check"] in ("timing", "pressure") else why
