"""The HIL harness: plant and ECU as separate OS processes on one CAN bus, every frame recorded.

:class:`BusLoop` is a closed loop for :func:`hil.series.run_series` (same
``run(profile, v0_mps=..., stop=...) -> Timeseries`` as the in-process loop), so
the series, the R13-H evaluation, the summary and the report are shared:

1. ``start``: spawns ``brakehil plant`` and ``brakehil ecu`` (``--control
   stdio``), opens a recording bus with a python-can ``Notifier`` feeding a
   ``can.Logger`` (``DIR/bus.log``, candump ``-L`` format; ``.asc``/``.blf``
   by suffix) and an in-memory copy for the checks.
2. ``run``: HIL_Run START on the bus, the ECU armed, the plant driven through
   the steering profile (lockstep or realtime), the ECU stopped, HIL_Run STOP;
   then the recording is compared with what each sender says it sent (lost
   frames), the run's frames are checked (:mod:`hil.checks`), and the plant's
   and the ECU's traces become the run's :class:`Timeseries`.
3. ``finish``: stops the processes and returns the series' ``timing``,
   ``pressure_checks``, lost-frame and estimator figures for ``summary.json``.

The two processes and their run flow are a :class:`NodeSession` (shared with the
fault campaign); a bus segment's recording is a :class:`Recording`. Control (start
a run, its report) goes over the nodes' stdin/stdout as the typed JSON lines of
:mod:`dbc.control`; the data only over the bus, authenticated (SecOC, :mod:`dbc.secoc`: the
session's key file, a session seed drawn at random, announced after each START marker). At
start-up the tick period of plant/node.yaml, ecu/node.yaml, the DBC and the NMPC's YAML are checked to agree
(:func:`check_periods`). In realtime mode both nodes run under
SCHED_FIFO (``rt_priority``) on a shared monotonic epoch: the plant's sensor
slots at ``t0 + j * 10 ms``, the ECU's ticks 0.5 ms after every second one.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
import yaml

from dbc import control
from dbc.bus import BusError, BusSpec, open_bus, resolve
from dbc.codec import Codec, SurvivingListener
from dbc.contract import (
    AUTHENTICATED,
    RUN_MARKER,
    SESSION,
    PeriodMismatch,
    auth_message,
    check_same_period,
    run_marker_signals,
)
from dbc.secoc import TEST_KEY_PATH, KeyFileError, load_key, session_signals
from ecu.config import DEFAULT_PATH as CONTROLLER_CONFIG
from ecu.config import ControllerConfig
from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import settings
from hil.checks import CheckLimits, RunCheck, check_run, save_timing_samples, summarize
from hil.closedloop import (
    LoopUnavailable,
    SteeringProfile,
    StopCondition,
    Timeseries,
    Trace,
    steering_samples,
    timeseries_from_traces,
)
from plant.node import DEFAULT_PATH as PLANT_NODE_CONFIG
from plant.node import PlantNodeConfig
from plant.params import DEFAULT_PATH as PLANT_CONFIG
from plant.params import PlantParams

MODES = control.SCHEDULES
REALTIME_PRIORITY = 10  # SCHED_FIFO priority of the nodes in realtime runs (low among real-time tasks)


class HarnessError(LoopUnavailable):
    """A node process failed or did not answer; the message names it and shows its stderr tail.

    A :class:`hil.closedloop.LoopUnavailable`, so ``brakehil series`` reports it as a clean error."""


def node_argv(spec: BusSpec, mode: str, rt_priority: int) -> list[str]:
    """The options every node process gets from a harness: bus, schedule, stdio control, priority."""
    return [*spec.cli_args(), "--mode", mode, "--control", "stdio", "--rt-priority", str(rt_priority)]


class NodeProcess:
    """A node (``brakehil plant``/``ecu``) as a child process, commanded with :mod:`dbc.control` lines."""

    def __init__(self, name: str, argv: list[str], log_path: Path) -> None:
        self.name = name
        self.log_path = log_path
        log_path.parent.mkdir(parents=True, exist_ok=True)
        self._stderr = log_path.open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", f"hil.cli.{argv[0]}", *argv[1:]],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            bufsize=1,
        )
        self._events: queue.Queue[control.Event | None] = queue.Queue()  # None: the process exited
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                self._events.put(control.parse_event(line))
            except control.ProtocolError:
                continue  # not a control line (a library printing to stdout)
        self._events.put(None)

    def send(self, cmd: control.Command) -> None:
        try:
            assert self.proc.stdin is not None
            self.proc.stdin.write(control.to_line(cmd))
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            raise self._error("is not running") from None

    def wait(self, kind: type[control.Event], timeout_s: float) -> control.Event:
        """The next event of type ``kind`` (others are skipped); HarnessError on exit, error or timeout."""
        name = kind.__name__.lower()
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise self._error(f"did not report {name!r} within {timeout_s:.0f} s")
            try:
                event = self._events.get(timeout=remaining)
            except queue.Empty:
                continue
            if isinstance(event, kind):
                return event
            if event is None or isinstance(event, control.Error):
                reason = event.reason if event is not None else "exited"
                raise self._error(f"stopped before {name!r}: {reason}")

    def report(self, timeout_s: float) -> dict:
        """The report of the ``done`` event that ends the current run."""
        event = self.wait(control.Done, timeout_s)
        assert isinstance(event, control.Done)
        return event.report

    def kill(self) -> None:
        """kill -9 (a fault of the campaign); the process is reaped."""
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait()

    def _error(self, what: str) -> HarnessError:
        self._stderr.flush()
        tail = self.log_path.read_text(errors="replace").strip().splitlines()[-15:]
        return HarnessError(
            f"{self.name} process {what} (exit {self.proc.poll()}); {self.log_path}:\n" + "\n".join(tail)
        )

    def close(self, timeout_s: float = 5.0) -> int | None:
        if self.proc.poll() is None:
            try:
                self.send(control.QuitCommand())
                self.proc.stdin.close()  # type: ignore[union-attr]
            except (HarnessError, OSError):
                pass
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._stderr.close()
        return self.proc.returncode


class MemoryRecorder(SurvivingListener):
    """Keeps the frames of the current run (for the checks) and counts every frame per identifier;
    an exception while receiving is counted (``rx_errors``) and the recording goes on."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.frames: list[can.Message] = []
        self.counts: dict[int, int] = {}

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self.frames.append(msg)
            self.counts[msg.arbitration_id] = self.counts.get(msg.arbitration_id, 0) + 1

    def holds(self, want: Mapping[int, int]) -> bool:
        """True when at least ``want[id]`` frames of every identifier have been recorded."""
        with self._lock:
            return all(self.counts.get(i, 0) >= n for i, n in want.items())

    def take(self) -> tuple[list[can.Message], dict[int, int]]:
        with self._lock:
            frames, counts = self.frames, self.counts
            self.frames, self.counts = [], {}
        return frames, counts


class Recording:
    """One bus segment recorded: a python-can ``Logger`` (candump ``-L``; ``.asc``/``.blf`` by
    suffix) and a :class:`MemoryRecorder`, fed by one ``Notifier``."""

    def __init__(self, spec: BusSpec, log_path: Path) -> None:
        self.log_path = log_path
        self.bus = open_bus(spec)
        self.memory = MemoryRecorder()
        self.logger = can.Logger(str(log_path))
        self.notifier = can.Notifier(self.bus, [self.logger, self.memory], timeout=0.05)

    def wait_for(self, want: Mapping[int, int], deadline: float) -> bool:
        """Wait until the recorder holds ``want`` (identifier -> frames) or the monotonic ``deadline``."""
        while not self.memory.holds(want):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def close(self) -> None:
        self.notifier.stop()
        self.logger.stop()
        self.bus.shutdown()


@dataclass(frozen=True)
class RunPlan:
    """A run as launched: its commands, its epoch and the trace files the nodes write."""

    index: int
    t0: float  # monotonic epoch of the run (realtime: the first sensor slot)
    wall0: float  # the same instant on the wall clock (the recording's timestamps)
    duration_s: float
    ecu_cmd: control.RunCommand
    plant_cmd: control.RunCommand
    plant_trace: Path | None
    ecu_trace: Path | None


class NodeSession:
    """The plant and the ECU as OS processes (``--control stdio``) on their bus segments, one run at a time.

    The harness's :class:`BusLoop` (one segment) and the fault campaign's loop (two segments
    joined by the gateway) drive their runs through it: :meth:`launch` (run marker START,
    the ECU armed, the plant started), :meth:`finish_run` (the plant's report, the ECU
    stopped and its report, run marker STOP). Run markers go on the plant's segment.
    """

    def __init__(
        self,
        *,
        controller: str,
        mode: str,
        plant_spec: BusSpec,
        ecu_spec: BusSpec,
        work_dir: Path,
        plant_config: Path = PLANT_CONFIG,
        plant_node_config: Path = PLANT_NODE_CONFIG,
        ecu_config: Path = ECU_CONFIG,
        controller_config: Path | None = None,
        rt_priority: int = 0,
        start_timeout_s: float = 120.0,
        input_step_s: float,
        tick_period_s: float,
        key_file: Path = TEST_KEY_PATH,
    ) -> None:
        self.controller, self.mode = controller, mode
        self.key_file = key_file  # SecOC key file of both nodes (dbc.secoc)
        try:
            self.key = load_key(key_file)  # checked here: a node that cannot use it would not start
        except KeyFileError as exc:
            raise HarnessError(f"--key-file: {exc}") from None
        self.session_seed = os.urandom(4).hex()  # this session's SecOC freshness seed (with the run index)
        self.plant_spec, self.ecu_spec = plant_spec, ecu_spec
        self.work_dir = work_dir
        self.paths = (plant_config, plant_node_config, ecu_config, controller_config)
        self.rt_priority = rt_priority
        self.start_timeout_s = start_timeout_s
        self.input_step_s, self.tick_period_s = input_step_s, tick_period_s
        self.codec = Codec()
        self.plant: NodeProcess | None = None
        self.ecu: NodeProcess | None = None
        self.tx_bus: can.BusABC | None = None
        self._starts = {"ECU": 0, "plant": 0}

    def _stderr(self, name: str) -> Path:
        self._starts[name] += 1
        n = self._starts[name]
        return self.work_dir / f"{name.lower()}{'' if n == 1 else f'.{n}'}.stderr"

    def start_ecu(self) -> NodeProcess:
        """Spawn the ECU process (not yet ready: wait for :class:`dbc.control.Ready`)."""
        _, _, ecu_config, controller_config = self.paths
        argv = ["ecu", *node_argv(self.ecu_spec, self.mode, self.rt_priority)]
        argv += ["--controller", self.controller, "--config", str(ecu_config)]
        argv += ["--key-file", str(self.key_file)]
        if controller_config is not None:
            argv += ["--controller-config", str(controller_config)]
        self.ecu = NodeProcess("ECU", argv, self._stderr("ECU"))
        return self.ecu

    def start_plant(self) -> NodeProcess:
        """Spawn the plant process (not yet ready: wait for :class:`dbc.control.Ready`)."""
        plant_config, plant_node_config, _, _ = self.paths
        argv = ["plant", *node_argv(self.plant_spec, self.mode, self.rt_priority)]
        argv += ["--plant-config", str(plant_config), "--config", str(plant_node_config)]
        argv += ["--key-file", str(self.key_file)]
        self.plant = NodeProcess("plant", argv, self._stderr("plant"))
        return self.plant

    def start(self, *, plant: bool = True) -> NodeSession:
        """Spawn the nodes and wait until they are ready; ``plant=False``: the ECU process only
        (the caller runs the plant node on ``plant_spec`` itself, e.g. with a driver in the loop)."""
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.tx_bus = open_bus(self.plant_spec)
        ecu, plant_process = self.start_ecu(), self.start_plant() if plant else None
        ecu.wait(control.Ready, self.start_timeout_s)
        if plant_process is not None:
            plant_process.wait(control.Ready, self.start_timeout_s)
        time.sleep(0.1)  # udp: every socket in its group before the first frame
        return self

    def restart_plant(self) -> None:
        """A fresh plant process after the old one died (ready when this returns)."""
        assert self.plant is not None
        self.plant.close()
        self.start_plant().wait(control.Ready, self.start_timeout_s)
        time.sleep(0.1)

    def restart_ecu(self, plan: RunPlan) -> None:
        """kill -9 of the ECU, a fresh ECU process, armed for the run ``plan`` again."""
        assert self.ecu is not None
        self.ecu.kill()
        self.ecu.close()
        ecu = self.start_ecu()
        ecu.wait(control.Ready, self.start_timeout_s)
        ecu.send(plan.ecu_cmd)
        ecu.wait(control.Started, 30.0)

    def close(self) -> None:
        for node in (self.plant, self.ecu):
            if node is not None:
                node.close()
        if self.tx_bus is not None:
            self.tx_bus.shutdown()
            self.tx_bus = None

    def marker(self, index: int, *, start: bool) -> None:
        """HIL_Run START/STOP of run ``index`` (the 16-bit index of the DBC wraps); after START the
        run's SecOC session (HIL_Session), so that the recording can be verified (dbc.secoc)."""
        assert self.tx_bus is not None
        signals = run_marker_signals(index, start=start, realtime=self.mode == "realtime")
        self.tx_bus.send(self.codec.encode(RUN_MARKER, signals))
        if start:
            seed = bytes.fromhex(self.session_seed)
            self.tx_bus.send(self.codec.encode(SESSION, session_signals(index, seed)))

    def launch(
        self, index: int, swa: np.ndarray, v0_mps: float, *, traces: tuple[bool, bool] = (True, True)
    ) -> RunPlan:
        """Start run ``index`` with the steering samples ``swa``: START marker, the ECU armed
        (realtime: with the epoch and its tick count), the plant started. ``traces``: whether
        the (plant, ECU) write their trace files."""
        assert self.plant is not None and self.ecu is not None
        stem = self.work_dir / f"run{index:03d}"
        profile = stem.with_suffix(".profile.npy")
        np.save(profile, swa)
        plant_trace = stem.with_suffix(".plant.npz") if traces[0] else None
        ecu_trace = stem.with_suffix(".ecu.npz") if traces[1] else None
        duration_s = swa.size * self.input_step_s
        n_ticks = math.ceil(duration_s / self.tick_period_s - 1e-9)
        self.marker(index, start=True)
        time.sleep(0.02)  # the marker reaches every receiver (and the gateway) before the run's frames
        t0 = time.monotonic() + 0.5  # realtime: both nodes armed before the epoch, even on a loaded host
        wall0 = time.time() - time.monotonic() + t0
        session = self.session_seed
        ecu_cmd = control.RunCommand(run=index, t0=t0, ticks=n_ticks, trace=_str(ecu_trace), session=session)
        plant_cmd = control.RunCommand(
            run=index, t0=t0, profile=str(profile), v0_mps=v0_mps, trace=_str(plant_trace), session=session
        )
        self.ecu.send(ecu_cmd)
        self.ecu.wait(control.Started, 30.0)
        self.plant.send(plant_cmd)
        return RunPlan(index, t0, wall0, duration_s, ecu_cmd, plant_cmd, plant_trace, ecu_trace)

    def plant_report(self, plan: RunPlan) -> dict:
        """Wait for the plant to finish the run (a generous multiple of its span)."""
        assert self.plant is not None
        return self.plant.report(60.0 + 3.0 * plan.duration_s)

    def stop_ecu(self, plan: RunPlan) -> dict:
        """End the ECU's run (realtime: after its last tick) and return its report; STOP marker."""
        assert self.ecu is not None
        self.ecu.send(control.StopCommand(wait=True))
        report = self.ecu.report(30.0)
        self.marker(plan.index, start=False)
        return report

    def finish_run(self, plan: RunPlan) -> tuple[dict, dict]:
        """The (plant, ECU) reports of a run that ran to its end."""
        plant = self.plant_report(plan)
        return plant, self.stop_ecu(plan)


def _str(path: Path | None) -> str | None:
    return None if path is None else str(path)


def check_periods(
    plant_node: PlantNodeConfig,
    plant_node_path: Path,
    ecu_node: NodeConfig,
    ecu_path: Path,
    controller: str,
    controller_config: Path | None,
) -> None:
    """The tick period at harness start-up: the plant's HIL_Clock period and the ECU's tick (each
    already checked against the DBC when loaded) and the NMPC's sample time in the controller's
    YAML must agree (the explicit law's own period is checked by the ECU process at start-up).
    A mismatch is a ConfigError naming both files and values."""
    try:
        check_same_period(
            ecu_node.period_s,
            f"{ecu_path} period_s",
            plant_node.tick_period_s,
            f"{plant_node_path} tick_period_s",
        )
        if controller == "implicit":
            path = controller_config or CONTROLLER_CONFIG
            ocp = settings.load(ControllerConfig, path).ocp
            check_same_period(ocp.ts_s, f"{path} ocp.ts_s", ecu_node.period_s, f"{ecu_path} period_s")
    except PeriodMismatch as exc:
        raise settings.ConfigError(ecu_path, "period_s", str(exc)) from None


@dataclass
class BusRun:
    """One run over the bus: reports of both nodes, the checks, and lost frames."""

    index: int
    check: RunCheck
    lost_frames: dict[str, int]  # sender's count - recorded count, per message
    plant: dict
    ecu: dict
    beta_est_error_deg: dict[str, float]
    unexpected_faults: dict[str, int] = field(default_factory=dict)

    @property
    def authenticators(self) -> int:
        """The SecOC authenticator frames of the run: one after every authenticated frame sent."""
        sent = {**self.plant["sent"], **self.ecu["sent"]}
        return sum(sent.get(n, 0) for n in AUTHENTICATED)

    def failures(self) -> list[tuple[str, str]]:
        """(check, why) for every failed check of the run: the recording's checks (timing,
        pressure, invalid frames), frames lost by the recording, faults the ECU reported."""
        out = self.check.failures()
        lost = {k: v for k, v in self.lost_frames.items() if v > 0}
        if lost:
            out.append(("frames", "lost frames: " + ", ".join(f"{k} {v}" for k, v in sorted(lost.items()))))
        faults = {k: v for k, v in self.unexpected_faults.items() if v}
        if faults:
            ticks = ", ".join(f"{k} at {v} ticks" for k, v in sorted(faults.items()))
            out.append(("ecu_faults", f"ECU faults: {ticks}"))
        return out

    def verdict(self) -> dict:
        """The run's verdicts for summary.json: ``pass`` is the conjunction of every part."""
        fails = self.failures()
        return {
            "pass": not fails,
            "timing_pass": self.check.timing.passed,
            "pressure_pass": self.check.pressure.passed,
            "frames_pass": not any(c == "frames" for c, _ in fails),
            "faults_pass": not any(c == "ecu_faults" for c, _ in fails),
            "failures": [{"check": c, "why": w} for c, w in fails],
        }


class BusLoop:
    """The closed loop over a CAN bus, for :func:`hil.series.run_series`.

    ``plant_params`` (else ``plant_config``) are the plant's parameters, written to the
    work directory for the plant process; ``record_dir`` receives ``bus.log`` and the
    nodes' traces and stderr under ``bus/`` (default: a new temporary directory).
    ``key_file`` (default: dbc/bench_test.key, the bench's documented test key) is the SecOC key
    of both nodes: every run is authenticated, and its recording's authenticators are verified
    with it (:func:`hil.checks.check_run`; a failure fails the run's frames check).
    """

    PLANT_PROCESS = True  # False: a subclass runs the plant node in this process
    DRAIN_TIMEOUT_S = 2.0  # a run's recording waits this long for the frames the senders sent

    def __init__(
        self,
        controller: str,
        *,
        bus: str,
        mode: str,
        channel: str | None = None,
        record_dir: Path | None = None,
        log_name: str = "bus.log",
        plant_params: PlantParams | None = None,
        plant_config: Path = PLANT_CONFIG,
        plant_node_config: Path = PLANT_NODE_CONFIG,
        ecu_config: Path = ECU_CONFIG,
        controller_config: Path | None = None,
        yaw_rate_bound_radps: float = math.nan,
        start_timeout_s: float = 120.0,
        rt_priority: int | None = None,
        key_file: Path = TEST_KEY_PATH,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: expected one of {', '.join(MODES)}")
        self.controller, self.mode = controller, mode
        try:
            self.spec: BusSpec = resolve(bus, channel)
            open_bus(self.spec).shutdown()  # fail here, with the reason, rather than mid-series
        except BusError as exc:
            raise LoopUnavailable(f"--bus {bus}: {exc}") from None
        self.record_dir = (
            Path(record_dir) if record_dir is not None else Path(tempfile.mkdtemp(prefix="brakehil-"))
        )
        self.log_path = self.record_dir / log_name
        self.work_dir = self.record_dir / "bus"
        self.plant_params = (
            plant_params if plant_params is not None else settings.load(PlantParams, plant_config)
        )
        if plant_params is not None:  # the plant process loads exactly these parameters
            self.work_dir.mkdir(parents=True, exist_ok=True)
            plant_config = self.work_dir / "plant_params.yaml"
            plant_config.write_text(yaml.safe_dump(settings.to_mapping(plant_params), sort_keys=False))
        self.plant_node = settings.load(PlantNodeConfig, plant_node_config)
        self.ecu_node = settings.load(NodeConfig, ecu_config)
        check_periods(
            self.plant_node, plant_node_config, self.ecu_node, ecu_config, controller, controller_config
        )
        self.limits = CheckLimits.from_configs(self.plant_params, self.ecu_node)
        self.yaw_rate_bound_radps = yaw_rate_bound_radps
        # realtime runs schedule both nodes SCHED_FIFO (as a HIL bench would); lockstep needs no priority
        self.rt_priority = (
            (REALTIME_PRIORITY if mode == "realtime" else 0) if rt_priority is None else rt_priority
        )
        try:
            self.key = load_key(key_file)  # the nodes' key, to verify the recording's authenticators
        except KeyFileError as exc:
            raise LoopUnavailable(f"--key-file: {exc}") from None
        self.session = NodeSession(
            controller=controller,
            mode=mode,
            plant_spec=self.spec,
            ecu_spec=self.spec,
            work_dir=self.work_dir,
            plant_config=plant_config,
            plant_node_config=plant_node_config,
            ecu_config=ecu_config,
            controller_config=controller_config,
            rt_priority=self.rt_priority,
            key_file=key_file,
            start_timeout_s=start_timeout_s,
            input_step_s=self.plant_node.input_step_s,
            tick_period_s=self.ecu_node.period_s,
        )
        self.codec = self.session.codec
        self.runs: list[BusRun] = []
        self._started = False

    @property
    def plant(self) -> NodeProcess | None:
        return self.session.plant

    @property
    def ecu(self) -> NodeProcess | None:
        return self.session.ecu

    @property
    def memory(self) -> MemoryRecorder:
        return self.recording.memory

    # -- lifecycle ------------------------------------------------------------------------
    def start(self) -> BusLoop:
        if self._started:
            return self
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.recording = Recording(self.spec, self.log_path)
        self._started = True
        self.session.start(plant=self.PLANT_PROCESS)
        return self

    def finish(self) -> dict:
        """Stop the processes, close the recording; the series' bus figures for summary.json."""
        self.close()
        save_timing_samples(self.work_dir / "timing.npz", [r.check for r in self.runs])
        return self.summary()

    def close(self) -> None:
        if not self._started:
            return
        self._started = False
        self.session.close()
        self.recording.close()

    def __enter__(self) -> BusLoop:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- one run --------------------------------------------------------------------------
    def run(
        self, profile: SteeringProfile, *, v0_mps: float, stop: StopCondition | None = None
    ) -> Timeseries:
        self.start()
        index = len(self.runs)
        swa = steering_samples(profile, self.plant_node.input_step_s)
        self.memory.take()  # frames between runs are in bus.log but belong to no run
        plan = self.session.launch(index, swa, v0_mps)
        plant_report, ecu_report = self.session.finish_run(plan)
        assert plan.plant_trace is not None and plan.ecu_trace is not None
        p, e = np.load(plan.plant_trace), np.load(plan.ecu_trace)
        self.check_recording(index, plant_report, ecu_report, p, e)
        return timeseries_from_traces(p, e, yaw_rate_bound_radps=self.yaw_rate_bound_radps, stop=stop)

    def check_recording(
        self, index: int, plant_report: dict, ecu_report: dict, plant_trace: Trace, ecu_trace: Trace
    ) -> BusRun:
        """Run ``index``'s frames from the recording (up to every frame the senders say they sent),
        checked (:func:`hil.checks.check_run`), lost frames counted, as a :class:`BusRun` kept in ``runs``."""
        expected = {**plant_report["sent"], **ecu_report["sent"], RUN_MARKER: 2, SESSION: 1}
        expected |= {auth_message(n): expected[n] for n in AUTHENTICATED if n in expected}  # one each
        frames, counts = self._drain(expected, self.DRAIN_TIMEOUT_S)
        run_frames = _between_markers(frames, self.codec)
        check = check_run(run_frames, self.limits, self.codec, run=index, mode=self.mode, key=self.key)
        lost = {name: n - counts.get(self.codec.message(name).frame_id, 0) for name, n in expected.items()}
        unexpected = {k: v for k, v in ecu_report["fault_ticks"].items() if v}
        run = BusRun(
            index=index,
            check=check,
            lost_frames=lost,
            plant=plant_report,
            ecu=ecu_report,
            beta_est_error_deg=sideslip_estimator_error(plant_trace, ecu_trace),
            unexpected_faults=unexpected,
        )
        self.runs.append(run)
        return run

    def _drain(
        self, expected: dict[str, int], timeout_s: float = 2.0
    ) -> tuple[list[can.Message], dict[int, int]]:
        """Wait until the recorder has every frame the senders sent (or the time is up)."""
        want = {self.codec.message(n).frame_id: c for n, c in expected.items()}
        self.recording.wait_for(want, time.monotonic() + timeout_s)
        time.sleep(0.02)  # a frame beyond the senders' counts would show as a negative loss
        return self.memory.take()

    # -- the series' figures --------------------------------------------------------------
    def summary(self) -> dict:
        """The bus sections of summary.json; ``per_run[i]`` (with its verdicts) is the i-th ``run``."""
        checks = [r.check for r in self.runs]
        out = summarize(checks)
        lost = sum(max(v, 0) for r in self.runs for v in r.lost_frames.values())
        extra = sum(max(-v, 0) for r in self.runs for v in r.lost_frames.values())
        errs = [r.beta_est_error_deg for r in self.runs if r.beta_est_error_deg]
        out["recording"] = {
            "log": str(self.log_path),
            "runs": len(self.runs),
            "lost_frames": lost,
            "unaccounted_frames": extra,
            "frames_sent": sum(
                sum(r.plant["sent"].values()) + sum(r.ecu["sent"].values()) + 3 + r.authenticators
                for r in self.runs
            ),
        }
        out["transport"] = {"kind": self.spec.kind, "channel": self.spec.channel, "mode": self.mode}
        out["sideslip_estimator"] = {
            "source_used_by_controller": self.ecu_node.sideslip_source,
            "rms_deg_max": max((e["rms_deg"] for e in errs), default=None),
            "max_abs_deg": max((e["max_abs_deg"] for e in errs), default=None),
        }
        out["ecu"] = {
            "fault_ticks": _sum_dicts([r.ecu["fault_ticks"] for r in self.runs]),
            "rejected_frames": _sum_dicts([r.ecu["rejected"] for r in self.runs]),
            "degraded_ticks": sum(r.ecu["degraded_ticks"] for r in self.runs),
            "unanswered_ticks": sum(r.plant["unanswered_ticks"] for r in self.runs),
            "plant_failsafe_steps": sum(r.plant["failsafe_steps"] for r in self.runs),
        }
        out["per_run"] = [
            {
                "run": r.index,
                **r.verdict(),
                "lost_frames": sum(max(v, 0) for v in r.lost_frames.values()),
                "unexpected_faults": {k: v for k, v in r.unexpected_faults.items() if v},
                "timing": r.check.timing.summary(),
                "pressure_checks": r.check.pressure.summary(),
                "sideslip_estimator_error": r.beta_est_error_deg,
            }
            for r in self.runs
        ]
        return out


def _sum_dicts(ds: list[dict[str, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for d in ds:
        for k, v in d.items():
            out[k] = out.get(k, 0) + int(v)
    return out


def _between_markers(frames: list[can.Message], codec: Codec) -> list[can.Message]:
    """The frames from this run's START marker to its STOP marker, markers included."""
    run_id = codec.message("HIL_Run").frame_id
    marks = [i for i, f in enumerate(frames) if f.arbitration_id == run_id]
    if len(marks) >= 2:
        return frames[marks[0] : marks[-1] + 1]
    return frames


def sideslip_estimator_error(
    plant: Mapping[str, np.ndarray], ecu: Mapping[str, np.ndarray]
) -> dict[str, float]:
    """The on-board sideslip estimator against the plant's truth at the ECU's ticks (deg); empty
    when the ECU never ticked or never estimated."""
    if not ecu["t_s"].size:
        return {}
    truth = np.interp(ecu["t_s"], plant["t_s"], plant["beta_rad"])
    err = np.degrees(ecu["beta_est_rad"] - truth)
    err = err[np.isfinite(err)]
    if not err.size:
        return {}
    return {
        "rms_deg": float(np.sqrt(np.mean(err**2))),
        "max_abs_deg": float(np.max(np.abs(err))),
        "max_abs_truth_deg": float(np.degrees(np.max(np.abs(truth)))),
    }
