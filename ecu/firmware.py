"""The compiled C law (``firmware_c/build/libenmpc.so``) through ctypes, and the explicit controller block.

The ECU evaluates the C code, not a Python copy of it: :class:`FirmwareController` calls
``enmpc_step`` (references (17)-(19) -> x_p -> layer 0 (zero move) -> k-d tree -> critical region
-> affine law -> layer 3 check -> caliper pressures) once per tick. Every foreign function has its
argtypes and restype declared; the struct layouts are checked against the library's own ``sizeof`` values, and
the library must have been generated from the same law (same ``law_hash``) as the artifact in use —
otherwise a :class:`FirmwareError` says what to run.

``BRAKEHIL_FIRMWARE_LIB`` overrides the library path (the sanitizer build in tests).
"""

from __future__ import annotations

import ctypes
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ecu.explicit import artifact
from ecu.explicit.roads import DRY_MU, by_mu
from ecu.firmware_abi import ABI_VERSION, FLAG_FALLBACK, FLAGS, NP, NU
from ecu.interface import BrakeRequest, SensorData

DRY = by_mu(DRY_MU)  # the dry road's law and library (ecu.explicit.roads: where every law lives)
DEFAULT_LIB = DRY.lib_path
DEFAULT_LAW = DRY.law_path
LIB_ENV = "BRAKEHIL_FIRMWARE_LIB"
FLAG_NAMES = {name: bit for name, bit, _ in FLAGS}  # the diagnostics' keys
REBUILD = "run brakehil codegen && make -C firmware_c"


class FirmwareError(RuntimeError):
    """The C library is missing, incompatible, or built from another law."""


class EvalT(ctypes.Structure):
    _fields_ = [
        ("u", ctypes.c_double * NU),
        ("partition", ctypes.c_int32),
        ("region", ctypes.c_int32),
        ("flags", ctypes.c_uint32),
        ("nodes_visited", ctypes.c_uint32),
        ("rows_scanned", ctypes.c_uint32),
    ]


EVAL_DTYPE = np.dtype(
    [
        ("u", "<f8", (NU,)),
        ("partition", "<i4"),
        ("region", "<i4"),
        ("flags", "<u4"),
        ("nodes_visited", "<u4"),
        ("rows_scanned", "<u4"),
    ],
    align=True,
)  # the same layout as EvalT (checked in Firmware.__init__)


class InputT(ctypes.Structure):
    _fields_ = [
        ("yaw_rate_radps", ctypes.c_double),
        ("beta_rad", ctypes.c_double),
        ("v_mps", ctypes.c_double),
        ("swa_rad", ctypes.c_double),
    ]


class RefsT(ctypes.Structure):
    _fields_ = [
        ("delta_rad", ctypes.c_double),
        ("yaw_rate_lin_radps", ctypes.c_double),
        ("yaw_rate_max_radps", ctypes.c_double),
        ("yaw_rate_ref_radps", ctypes.c_double),
        ("e_radps", ctypes.c_double),
        ("alpha_r_rad", ctypes.c_double),
    ]


class StateT(ctypes.Structure):
    _fields_ = [
        ("u_prev", ctypes.c_double * NU),
        ("flags", ctypes.c_uint32),
        ("steps", ctypes.c_uint32),
        ("fallback_count", ctypes.c_uint32),
        ("fallback_run", ctypes.c_uint32),
        ("clamp_count", ctypes.c_uint32),
        ("nan_count", ctypes.c_uint32),
        ("inactive_count", ctypes.c_uint32),
    ]


class OutputT(ctypes.Structure):
    _fields_ = [
        ("p_bar", ctypes.c_double * NU),
        ("fx_n", ctypes.c_double * NU),
        ("x_p", ctypes.c_double * NP),
        ("refs", RefsT),
        ("partition", ctypes.c_int32),
        ("region", ctypes.c_int32),
        ("flags", ctypes.c_uint32),
        ("nodes_visited", ctypes.c_uint32),
        ("rows_scanned", ctypes.c_uint32),
    ]


class InfoT(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_uint32)
        for name in (
            "abi_version",
            "n_nodes",
            "n_partitions",
            "n_regions",
            "n_halfplanes",
            "n_laws",
            "depth_max",
            "rows_worst",
            "table_bytes",
            "storage_bytes",
            "sizeof_eval",
            "sizeof_state",
            "sizeof_output",
            "sizeof_input",
        )
    ]


@dataclass(frozen=True)
class BatchResult:
    """Results of :meth:`Firmware.evaluate_batch`, one row per point."""

    u: np.ndarray  # (n, 4)
    partition: np.ndarray  # (n,) int
    region: np.ndarray
    flags: np.ndarray
    nodes_visited: np.ndarray
    rows_scanned: np.ndarray


_DP = ctypes.POINTER(ctypes.c_double)


class Firmware:
    """The loaded library with its foreign functions declared and its identity checked."""

    def __init__(self, lib_path: Path | None = None, expected_law_hash: str | None = None) -> None:
        path = Path(lib_path or os.environ.get(LIB_ENV) or DEFAULT_LIB)
        if not path.is_file():
            raise FirmwareError(f"firmware library {path} not found: run make -C firmware_c")
        try:
            lib = ctypes.CDLL(str(path))
        except OSError as exc:
            raise FirmwareError(
                f"cannot load firmware library {path}: {exc}; run make -C firmware_c"
            ) from None
        self.path = path
        self._lib = lib
        lib.enmpc_law_hash.argtypes = []
        lib.enmpc_law_hash.restype = ctypes.c_char_p
        lib.enmpc_info.argtypes = [ctypes.POINTER(InfoT)]
        lib.enmpc_info.restype = ctypes.c_int
        lib.enmpc_law_evaluate.argtypes = [_DP, _DP, ctypes.POINTER(EvalT)]
        lib.enmpc_law_evaluate.restype = ctypes.c_int
        lib.enmpc_law_evaluate_batch.argtypes = [ctypes.c_uint32, _DP, _DP, ctypes.POINTER(EvalT)]
        lib.enmpc_law_evaluate_batch.restype = ctypes.c_int
        lib.enmpc_references.argtypes = [ctypes.POINTER(InputT), ctypes.POINTER(RefsT)]
        lib.enmpc_references.restype = ctypes.c_int
        lib.enmpc_init.argtypes = [ctypes.POINTER(StateT)]
        lib.enmpc_init.restype = ctypes.c_int
        lib.enmpc_step.argtypes = [ctypes.POINTER(StateT), ctypes.POINTER(InputT), ctypes.POINTER(OutputT)]
        lib.enmpc_step.restype = ctypes.c_int

        info = InfoT()
        self._check(lib.enmpc_info(ctypes.byref(info)), "enmpc_info")
        expected = {
            "abi_version": ABI_VERSION,
            "sizeof_eval": ctypes.sizeof(EvalT),
            "sizeof_state": ctypes.sizeof(StateT),
            "sizeof_output": ctypes.sizeof(OutputT),
            "sizeof_input": ctypes.sizeof(InputT),
        }
        if EVAL_DTYPE.itemsize != ctypes.sizeof(EvalT):
            raise FirmwareError("EVAL_DTYPE and EvalT disagree on the size of enmpc_eval_t")
        for name, value in expected.items():
            if getattr(info, name) != value:
                raise FirmwareError(
                    f"firmware library {path}: {name} is {getattr(info, name)}, "
                    f"this binding expects {value}; "
                    "rebuild with make -C firmware_c"
                )
        self.info = {name: int(getattr(info, name)) for name, *_ in InfoT._fields_}
        self.law_hash = lib.enmpc_law_hash().decode()
        if expected_law_hash is not None and expected_law_hash != self.law_hash:
            raise FirmwareError(
                f"firmware library {path} was generated from law {self.law_hash}, "
                f"but the law artifact in use is {expected_law_hash}: {REBUILD}"
            )

    @property
    def library(self) -> ctypes.CDLL:
        """The loaded library, its foreign functions declared (for timing a bare call)."""
        return self._lib

    @staticmethod
    def _check(rc: int, name: str) -> None:
        if rc != 0:
            raise FirmwareError(f"{name} returned {rc}")

    def evaluate(self, x_p: np.ndarray, u_prev: np.ndarray | None = None) -> EvalT:
        """One evaluation of the law (layers 0-3) at x_p; ``u_prev`` is returned on fallback."""
        x = (ctypes.c_double * NP)(*np.asarray(x_p, dtype=float).reshape(NP))
        up = (ctypes.c_double * NU)(
            *(np.zeros(NU) if u_prev is None else np.asarray(u_prev, float).reshape(NU))
        )
        res = EvalT()
        self._check(self._lib.enmpc_law_evaluate(x, up, ctypes.byref(res)), "enmpc_law_evaluate")
        return res

    def evaluate_batch(self, x_p: np.ndarray, u_prev: np.ndarray | None = None) -> BatchResult:
        """Evaluate the law at every row of ``x_p`` (n, 4) in one foreign call."""
        x = np.ascontiguousarray(x_p, dtype=np.float64).reshape(-1, NP)
        n = x.shape[0]
        up = np.zeros((n, NU)) if u_prev is None else np.ascontiguousarray(u_prev, dtype=np.float64)
        if up.shape != (n, NU):
            raise ValueError(f"u_prev must have shape ({n}, {NU}), got {up.shape}")
        rec = np.zeros(n, dtype=EVAL_DTYPE)
        self._check(
            self._lib.enmpc_law_evaluate_batch(
                n, x.ctypes.data_as(_DP), up.ctypes.data_as(_DP), rec.ctypes.data_as(ctypes.POINTER(EvalT))
            ),
            "enmpc_law_evaluate_batch",
        )
        return BatchResult(
            u=np.array(rec["u"]),
            partition=rec["partition"].astype(int),
            region=rec["region"].astype(int),
            flags=rec["flags"].astype(int),
            nodes_visited=rec["nodes_visited"].astype(int),
            rows_scanned=rec["rows_scanned"].astype(int),
        )

    def references(self, yaw_rate_radps: float, beta_rad: float, v_mps: float, swa_rad: float) -> RefsT:
        """The C references (17)-(19), yaw-rate error and rear slip angle."""
        refs = RefsT()
        inp = InputT(yaw_rate_radps, beta_rad, v_mps, swa_rad)
        self._check(self._lib.enmpc_references(ctypes.byref(inp), ctypes.byref(refs)), "enmpc_references")
        return refs

    def init(self, state: StateT) -> None:
        self._check(self._lib.enmpc_init(ctypes.byref(state)), "enmpc_init")

    def step(self, state: StateT, inp: InputT, out: OutputT) -> None:
        self._check(
            self._lib.enmpc_step(ctypes.byref(state), ctypes.byref(inp), ctypes.byref(out)), "enmpc_step"
        )


class FirmwareController:
    """Explicit NMPC controller block: the compiled C law at every tick (``Controller`` protocol).

    A missing sideslip (``beta_rad is None``) is passed to the C as NaN: the firmware then holds the
    previous control for at most :data:`ecu.firmware_abi.FALLBACK_HOLD_MAX` ticks, releases it to
    zero, and flags ``nan_input``/``fallback`` — the same path a bad sensor value takes on the vehicle.
    """

    def __init__(self, law_path: Path = DEFAULT_LAW, lib_path: Path | None = None) -> None:
        law = artifact.load(law_path)
        self.law_hash = law.law_hash
        self.firmware = Firmware(lib_path, expected_law_hash=self.law_hash)
        self.period_s = float(law.controller["ts_s"])
        self._state = StateT()
        self._out = OutputT()
        self.reset()

    def reset(self) -> None:
        """Zero previous control and counters (start of a run)."""
        self.firmware.init(self._state)

    def step(self, sensors: SensorData) -> BrakeRequest:
        """One tick: sensor signals in, caliper pressure requests out."""
        beta = math.nan if sensors.beta_rad is None else float(sensors.beta_rad)
        inp = InputT(float(sensors.yaw_rate_radps), beta, float(sensors.v_mps), float(sensors.swa_rad))
        t0 = time.perf_counter()
        self.firmware.step(self._state, inp, self._out)
        solve_ms = (time.perf_counter() - t0) * 1e3
        out, st = self._out, self._state
        p_bar = (out.p_bar[0], out.p_bar[1], out.p_bar[2], out.p_bar[3])
        fx = (out.fx_n[0], out.fx_n[1], out.fx_n[2], out.fx_n[3])
        flags = int(out.flags)
        diag = {name: float(bool(flags & bit)) for name, bit in FLAG_NAMES.items()}
        diag.update(
            partition=float(out.partition),
            region=float(out.region),
            flags=float(flags),
            e_radps=out.refs.e_radps,
            alpha_r_rad=out.refs.alpha_r_rad,
            nodes_visited=float(out.nodes_visited),
            rows_scanned=float(out.rows_scanned),
            fallback_count=float(st.fallback_count),
            clamp_count=float(st.clamp_count),
            nan_count=float(st.nan_count),
        )
        return BrakeRequest(
            p_bar=p_bar,
            active=any(p > 0.0 for p in p_bar),
            fallback=bool(flags & FLAG_FALLBACK),
            fx_n=fx,
            yaw_rate_ref_radps=out.refs.yaw_rate_ref_radps,
            solve_ms=solve_ms,
            diag=diag,
        )
