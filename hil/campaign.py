"""Robustness campaigns: the cartesian product of manoeuvres, friction levels, controllers, speeds and
amplitudes, every run independent, on local processes or a Dask cluster, resumable.

:func:`plan` builds the runs (:class:`hil.scenarios.RunSpec`): each manoeuvre at each
``mu``, controller and speed (its own speed unless ``speeds_kph`` are given) and at
each amplitude item of its unit (``4.0A`` for ``swd``, ``40deg`` for the steering
manoeuvres, ``5degrms`` for the steering noise, ``0.5g``, ``80bar``; its own amplitude
when no item has its unit). A manoeuvre with a criterion relative to the implicit
NMPC gets the implicit run of every one of its cells even when ``implicit`` is not
among the controllers (marked ``reference_only``).

:func:`run_campaign` runs what is not already in ``DIR/runs/<id>.json`` (a finished run
is kept there with its spec and the hash of its manoeuvre file and settings; a run whose
file no longer matches runs again), on ``workers`` local processes (1: in this process)
or on the Dask scheduler at ``scheduler`` (``"local:N"``: a LocalCluster of N worker
processes), the most expensive runs first (:func:`longest_first`), prints a line per
finished run (flushed), then judges the relative criteria against the implicit run of the
same cell and writes ``DIR/summary.json`` and the report (:mod:`hil.campaign_report`).
Every run builds its own plant and controller (the explicit law's block is loaded once
per process and reset before every run) and its noise comes from its manoeuvre's seed,
so the results do not depend on the workers or the order. With a
``bus`` every run is a lockstep run with the ECU as its own process on that bus
(:class:`hil.scenarios.DrivenBusLoop`; its recording in ``DIR/bus/<id>/``); a finished
run is kept only when it ran on the same transport.
"""

from __future__ import annotations

import base64
import io
import json
import math
import os
import re
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_all_start_methods, get_context
from pathlib import Path
from typing import Any, TextIO

from hil import settings
from hil.r13h import json_safe
from hil.scenarios import (
    AMPLITUDE_UNITS,
    REFERENCE_CONTROLLER,
    BusOption,
    Manoeuvre,
    RunSpec,
    ScenarioResult,
    judge_relative,
    planned_drive_s,
    resolve,
    run_scenario,
)
from hil.settings import ConfigError
from hil.targets import SwdTargets, swd_table

DEFAULT_MU = (1.0, 0.7, 0.5, 0.3)
DEFAULT_CONTROLLERS = ("passive", "implicit", "explicit")
_AMP = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(A|deg|degrms|g|bar)\s*$")


class CampaignError(ValueError):
    """A campaign option or matrix file that cannot be run; the message names the item."""


def parse_amplitude_items(items: Iterable[str]) -> dict[str, list[float]]:
    """``["4.0A", "40deg", "5degrms"]`` -> values by unit; CampaignError names a bad item."""
    out: dict[str, list[float]] = {}
    for item in items:
        m = _AMP.match(item)
        if m is None:
            raise CampaignError(
                f"amplitude {item!r}: expected a number with a unit, one of {', '.join(AMPLITUDE_UNITS)} "
                "(4.0A, 40deg, 5degrms, 0.5g, 80bar)"
            )
        value = float(m.group(1))
        if not 0.0 < value <= 1000.0:
            raise CampaignError(f"amplitude {item!r}: must be > 0 and <= 1000")
        out.setdefault(m.group(2), []).append(value)
    return out


@dataclass(frozen=True)
class PlannedRun:
    """A run of the plan, with its manoeuvre; ``reference_only``: there for a relative criterion."""

    spec: RunSpec
    manoeuvre: Manoeuvre
    reference_only: bool = False


def plan(
    manoeuvres: list[Manoeuvre],
    *,
    mu: Iterable[float],
    controllers: Iterable[str],
    amplitudes: dict[str, list[float]] | None = None,
    speeds_kph: Iterable[float] | None = None,
) -> list[PlannedRun]:
    """The cartesian product (see the module docstring), in a fixed order, without duplicates."""
    mus, ctrls = list(mu), list(controllers)
    speeds = list(speeds_kph) if speeds_kph else None
    for v in mus:
        if not (math.isfinite(v) and 0.05 < v <= 1.5):
            raise CampaignError(f"mu {v!r}: must be in (0.05, 1.5] (the plant's road_friction_scale)")
    for v in speeds or []:
        if not (math.isfinite(v) and 5.0 < v <= 250.0):
            raise CampaignError(f"speed {v!r} km/h: must be in (5, 250]")
    runs: list[PlannedRun] = []
    seen: set[str] = set()
    for man in manoeuvres:
        amp = man.header.amplitude
        amps: list[float | None] = [None]
        if amp is not None:
            amps = list((amplitudes or {}).get(amp.unit, [])) or [amp.default]
        for m in mus:
            for v in speeds or [man.header.speed_kph]:
                for a in amps:
                    want = list(ctrls)
                    extra = man.relative and REFERENCE_CONTROLLER not in want
                    for c in [*want, *([REFERENCE_CONTROLLER] if extra else [])]:
                        spec = RunSpec(man.name, m, c, v, a, amp.unit if amp is not None else None)
                        if spec.run_id not in seen:
                            seen.add(spec.run_id)
                            ref_only = extra and c == REFERENCE_CONTROLLER
                            runs.append(PlannedRun(spec, man, reference_only=ref_only))
    return runs


@dataclass(frozen=True)
class Matrix:
    """A campaign matrix file: what ``--scenarios/--mu/--controller/--amplitudes/--speed-kph`` give."""

    scenarios: tuple[str, ...] = ("all",)
    mu: tuple[float, ...] = DEFAULT_MU
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    amplitudes: tuple[str, ...] = ()
    speed_kph: tuple[float, ...] = ()
    # the sine-with-dwell targets the campaign judges its ESC runs against (hil/targets.py)
    swd_targets: SwdTargets | None = None


def load_matrix(path: Path) -> Matrix:
    return settings.load(Matrix, path)


# CPU time per simulated second relative to the passive car's (the plant's share): the controllers'
# per-tick cost; an unknown name counts as an online NMPC
CONTROLLER_COST = {"passive": 1.0, "explicit": 1.2, "implicit": 2.2}


def expected_cost(run: PlannedRun) -> float:
    """A run's expected CPU time in units of a passive second: simulated seconds
    (:func:`hil.scenarios.planned_drive_s`) times its controller's ``CONTROLLER_COST``."""
    seconds = planned_drive_s(run.manoeuvre, run.spec.speed_kph)
    return seconds * CONTROLLER_COST.get(run.spec.controller, 2.2)


def longest_first(runs: list[PlannedRun]) -> list[PlannedRun]:
    """The runs in the order they are started: the most expensive first (the workers then finish
    together), ties in plan order."""
    return sorted(runs, key=lambda r: -expected_cost(r))


def _run_hash(run: PlannedRun) -> str:
    return run.manoeuvre.text_hash


def run_one(
    spec: RunSpec,
    manoeuvre: Manoeuvre,
    with_figure: bool = True,
    bus: BusOption | None = None,
    out_dir: Path | None = None,
) -> dict[str, Any]:
    """Execute one run (in whatever process) and return its record: the summary entry, the
    CSV of its time series, optionally its figure (PNG, base64), and the CPU time and process
    that made them (``task_cpu_s``, ``worker_pid``; outside the entry). Over ``bus``, the
    run's bus.log and the ECU's stderr and traces go to ``out_dir/bus/<id>/``."""
    cpu0 = time.process_time()
    record_dir = None if bus is None or out_dir is None else out_dir / "bus" / spec.run_id
    result = run_scenario(manoeuvre, spec, bus=bus, record_dir=record_dir)
    buf = io.StringIO()
    _write_csv(result, buf)
    record: dict[str, Any] = {
        "spec": asdict(spec),
        "bus": None if bus is None else asdict(bus),
        "manoeuvre_hash": manoeuvre.text_hash,
        "entry": {**result.entry(), "relative_pending": manoeuvre.relative},
        "extra": json_safe(result.extra),
        "csv": buf.getvalue(),
    }
    if with_figure:
        from hil.campaign_report import run_figure

        record["figure_png"] = base64.b64encode(run_figure(result)).decode()
    # where and at what cost it ran (the run, its CSV and figure): not part of its results
    record["task_cpu_s"] = time.process_time() - cpu0
    record["worker_pid"] = os.getpid()
    return record


def _write_csv(result: ScenarioResult, out: TextIO) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "run.csv"
        result.timeseries.write_csv(p)
        out.write(p.read_text())


@dataclass
class CampaignResult:
    """What a campaign did: every run's entry (judged), the counts, the timing."""

    entries: list[dict[str, Any]]
    ran: int
    skipped: int
    wall_s: float
    cpu_s_runs: float  # CPU time of the runs executed now (sum over the workers)
    executor: str
    summary: dict[str, Any] = field(default_factory=dict)
    bus: BusOption | None = None  # None: in-process


RunMap = Callable[[list[PlannedRun]], Iterator[dict[str, Any]]]


def _executor(
    workers: int, scheduler: str | None, bus: BusOption | None, out_dir: Path
) -> tuple[RunMap, str, Callable[[], None]]:
    """The map over runs (results as they finish), its name, and its shutdown."""
    if scheduler is not None:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed

        cluster = None
        if scheduler.startswith("local:"):
            n = int(scheduler.split(":", 1)[1])
            cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1"
            )
            client = Client(cluster)
            name = f"dask LocalCluster ({n} processes)"
        else:
            client = Client(scheduler)
            name = f"dask scheduler {scheduler}"
        sys_path = list(sys.path)

        def _prepare(paths: list[str] = sys_path) -> None:
            for p in reversed(paths):
                if p not in sys.path:
                    sys.path.insert(0, p)

        client.run(_prepare)

        def dask_map(runs: list[PlannedRun]) -> Iterator[dict]:
            futures = [  # the first submitted, the first started
                client.submit(run_one, r.spec, r.manoeuvre, True, bus, out_dir, pure=False, priority=-k)
                for k, r in enumerate(runs)
            ]
            for fut in dask_completed(futures):
                yield fut.result()

        def close() -> None:
            client.close()
            if cluster is not None:
                cluster.close()

        return dask_map, name, close
    if workers <= 1:
        return (
            (lambda runs: (run_one(r.spec, r.manoeuvre, True, bus, out_dir) for r in runs)),
            "in this process",
            lambda: None,
        )
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context(_start_method()))

    def pool_map(runs: list[PlannedRun]) -> Iterator[dict]:
        futures = [pool.submit(run_one, r.spec, r.manoeuvre, True, bus, out_dir) for r in runs]
        for fut in as_completed(futures):
            yield fut.result()

    return pool_map, f"{workers} local processes", lambda: pool.shutdown(cancel_futures=True)


def _start_method() -> str:
    """``fork`` where it is safe (a POSIX system, this process without other threads): the workers
    start with the harness, the controllers' modules and matplotlib already imported here (a
    spawned worker imports them again, seconds of CPU each); else ``spawn``."""
    if "fork" not in get_all_start_methods() or threading.active_count() > 1:
        return "spawn"
    import hil.campaign_report  # noqa: F401  (the figures' matplotlib, imported once for every worker)

    return "fork"


def _load_finished(out_dir: Path, run: PlannedRun, bus: BusOption | None) -> dict[str, Any] | None:
    path = out_dir / "runs" / f"{run.spec.run_id}.json"
    if not path.exists():
        return None
    try:
        record: dict[str, Any] = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if record.get("spec") != asdict(run.spec) or record.get("manoeuvre_hash") != _run_hash(run):
        return None
    if record.get("bus") != (None if bus is None else asdict(bus)):  # another transport: run again
        return None
    return record


def _store(out_dir: Path, record: dict[str, Any]) -> None:
    rid = record["entry"]["id"]
    runs = out_dir / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    (runs / f"{rid}.csv").write_text(record["csv"])
    if "figure_png" in record:
        (out_dir / "plots").mkdir(parents=True, exist_ok=True)
        (out_dir / "plots" / f"{rid}.png").write_bytes(base64.b64decode(record["figure_png"]))
    kept = {k: v for k, v in record.items() if k not in ("csv", "figure_png")}
    tmp = runs / f".{rid}.json.tmp"
    tmp.write_text(json.dumps(kept, indent=2) + "\n")
    os.replace(tmp, runs / f"{rid}.json")


def format_line(entry: dict[str, Any], index: int, total: int) -> str:
    """One finished run: index, id, result, key figures, reason of a failure, wall time."""
    head = f"[{index:>{len(str(total))}}/{total}] {entry['id']:<52}"
    figures = (
        f"beta {entry.get('max_beta_deg') or 0.0:6.1f} deg  brake {entry.get('brake_time_s') or 0.0:5.2f} s  "
        f"p {entry.get('max_request_bar') or 0.0:5.1f} bar"
    )
    verdict = "pass" if entry["pass"] else "FAIL " + "; ".join(entry["why"])
    if entry.get("relative_pending"):
        verdict += " (brake time vs implicit: judged at the end)"
    return f"{head} {figures}  {verdict}  {entry.get('wall_s', 0.0):5.1f} s"


def judge(entries: dict[str, dict[str, Any]], runs: list[PlannedRun]) -> None:
    """Add the relative checks (against the implicit run of the same cell) to every entry."""
    by_cell = {(r.spec.cell, r.spec.controller): r.spec.run_id for r in runs}
    for r in runs:
        if not r.manoeuvre.relative:
            continue
        e = entries[r.spec.run_id]
        ref_id = by_cell.get((r.spec.cell, REFERENCE_CONTROLLER))
        ref = entries.get(ref_id) if ref_id else None
        checks = judge_relative(r.manoeuvre, e, ref)
        e["checks"] = [c for c in e["checks"] if not c["relative"]] + [json_safe(asdict(c)) for c in checks]
        e["why"] = [w for w in e["why"] if "(implicit +" not in w] + [c.why() for c in checks if not c.ok]
        e["pass"] = bool(all(c["ok"] for c in e["checks"]) and not any("non-finite" in w for w in e["why"]))
        e["reference_run"] = ref_id
        e["relative_pending"] = False


def run_campaign(
    runs: list[PlannedRun],
    out_dir: Path,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    stream: TextIO | None = None,
    report: bool = True,
    bus: BusOption | None = None,
    swd_targets: SwdTargets | None = None,
) -> CampaignResult:
    """Run what is not finished yet (in-process, or over ``bus``: :class:`hil.scenarios.DrivenBusLoop`),
    judge (with ``swd_targets``: the sine-with-dwell table, :mod:`hil.targets`), write
    ``summary.json`` (and the report)."""
    stream = stream or sys.stdout
    started = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    records: dict[str, dict[str, Any]] = {}
    todo: list[PlannedRun] = []
    for r in runs:
        rec = _load_finished(out_dir, r, bus)
        if rec is None:
            todo.append(r)
        else:
            records[r.spec.run_id] = rec
    skipped = len(records)
    if skipped:
        print(f"{skipped} of {len(runs)} runs already finished in {out_dir}/runs: kept", file=stream)
        stream.flush()
    cpu = 0.0
    name = "nothing to run"
    if todo:
        run_map, name, close = _executor(workers, scheduler, bus, out_dir)
        try:
            for k, rec in enumerate(run_map(longest_first(todo)), start=1):
                _store(out_dir, rec)
                records[rec["entry"]["id"]] = rec
                cpu += float(rec["entry"].get("cpu_s") or 0.0)
                print(format_line(rec["entry"], skipped + k, len(runs)), file=stream, flush=True)
        finally:
            close()
    entries = {rid: dict(rec["entry"]) for rid, rec in records.items()}
    for r in runs:
        entries[r.spec.run_id]["reference_only"] = r.reference_only
    judge(entries, runs)
    ordered = [entries[r.spec.run_id] for r in runs]
    result = CampaignResult(ordered, len(todo), skipped, time.perf_counter() - started, cpu, name, bus=bus)
    result.summary = summary(result, runs)
    if swd_targets is not None:
        kinds = {r.manoeuvre.name: r.manoeuvre.header.kind for r in runs}
        rows = swd_table(ordered, kinds, swd_targets)
        result.summary["swd_targets"] = {
            "targets": asdict(swd_targets),
            "rows": rows,
            # judged only where an ESC ran: a table of passive rows meets nothing
            "met": any(r["met"] is not None for r in rows) and all(r["met"] is not False for r in rows),
        }
    (out_dir / "summary.json").write_text(json.dumps(json_safe(result.summary), indent=2) + "\n")
    if report:
        from hil.campaign_report import write_report

        extras = {r.spec.run_id: records[r.spec.run_id].get("extra", {}) for r in runs}
        write_report(result.summary, out_dir, extras)
    return result


def summary(result: CampaignResult, runs: list[PlannedRun]) -> dict[str, Any]:
    """``summary.json``: the runs, the pass rates per scenario (and per controller), the manoeuvres'
    key metrics and descriptions, the executor, the bus (None: in-process), the timing."""
    rates: dict[str, dict[str, Any]] = {}
    for e in result.entries:
        if e.get("reference_only"):
            continue
        s = rates.setdefault(e["scenario"], {"runs": 0, "passed": 0, "by_controller": {}})
        s["runs"] += 1
        s["passed"] += int(e["pass"])
        c = s["by_controller"].setdefault(e["controller"], {"runs": 0, "passed": 0})
        c["runs"] += 1
        c["passed"] += int(e["pass"])
    for s in rates.values():
        s["pass_rate"] = s["passed"] / s["runs"]
        for c in s["by_controller"].values():
            c["pass_rate"] = c["passed"] / c["runs"]
    key = {r.manoeuvre.name: r.manoeuvre.header.key_metric for r in runs}
    descriptions = {r.manoeuvre.name: r.manoeuvre.header.description for r in runs}
    return {
        "runs": result.entries,
        "pass_rates": rates,
        "key_metrics": key,
        "descriptions": descriptions,
        "executor": result.executor,
        "bus": None if result.bus is None else asdict(result.bus),
        "ran": result.ran,
        "kept": result.skipped,
        "wall_s": round(result.wall_s, 2),
        "cpu_s_runs": round(result.cpu_s_runs, 2),
    }


def resolve_manoeuvres(names: list[str]) -> list[Manoeuvre]:
    try:
        return resolve(names)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise CampaignError(str(exc)) from None
