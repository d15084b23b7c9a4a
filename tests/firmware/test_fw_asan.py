"""The AddressSanitizer + UBSan build survives random and adversarial inputs (NaN, +-Inf, huge
values, signed zeros, denormals, box edges and corners one ulp in and out, exact split values).

The sanitizer runtime must be loaded first, so the library runs in a subprocess with
LD_PRELOAD=$(gcc -print-file-name=libasan.so)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fwlaws import REPO, adversarial_points, build, random_points

DRIVER = Path(__file__).with_name("asan_driver.py")


def _libasan() -> str:
    path = subprocess.run(
        ["gcc", "-print-file-name=libasan.so"], capture_output=True, text=True
    ).stdout.strip()
    if not os.path.isabs(path):
        pytest.fail("gcc has no libasan.so (Debian: libasan8, part of gcc); the sanitizer test needs it")
    return path


@pytest.fixture(scope="module")
def asan_lib(rand_law, tmp_path_factory) -> Path:
    return build(rand_law, tmp_path_factory.mktemp("asan"), target="asan") / "libenmpc_asan.so"


def _fuzz_points(law, n_random: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    adv = adversarial_points(law)
    rand = random_points(law, n_random, seed=seed, widen=0.5)
    # mix: random components replaced by adversarial values, whole adversarial rows, huge spreads
    mixed = rand[: n_random // 4].copy()
    mask = rng.uniform(size=mixed.shape) < 0.2
    mixed[mask] = rng.choice(adv.reshape(-1), size=int(mask.sum()))
    wild = rng.standard_cauchy(size=(n_random // 10, 4)) * 10.0
    return np.vstack([np.repeat(adv, 20, axis=0), rand, mixed, wild])


def _run(asan_lib: Path, points: np.ndarray, steps: int, tmp_path: Path) -> str:
    np.save(tmp_path / "points.npy", points)
    env = {
        **os.environ,
        "LD_PRELOAD": _libasan(),
        "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=1",
        "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
        "PYTHONPATH": str(REPO),
    }
    proc = subprocess.run(
        [sys.executable, str(DRIVER), str(asan_lib), str(tmp_path / "points.npy"), str(steps)],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=600,
    )
    assert proc.returncode == 0, f"sanitizer run failed:\n{proc.stderr[-4000:]}"
    assert "asan-ok" in proc.stdout and "ERROR: AddressSanitizer" not in proc.stderr
    assert "runtime error" not in proc.stderr, proc.stderr[-4000:]
    return proc.stdout


def test_sanitizer_build_survives_random_and_adversarial_inputs(rand_law, asan_lib, tmp_path):
    points = _fuzz_points(rand_law, 600_000, seed=1)
    assert len(points) >= 800_000
    out = _run(asan_lib, points, steps=30_000, tmp_path=tmp_path)
    assert f"evaluations={len(points)}" in out


@pytest.mark.slow
def test_sanitizer_build_long_fuzz(rand_law, asan_lib, tmp_path):
    points = _fuzz_points(rand_law, 8_000_000, seed=2)
    _run(asan_lib, points, steps=1_000_000, tmp_path=tmp_path)


def test_sanitizer_catches_an_out_of_bounds_read(tmp_path):
    """The harness is not vacuous: a library with a deliberate overflow makes the run fail."""
    src = tmp_path / "bad.c"
    src.write_text(
        "#include <stdint.h>\n"
        "static const double table[4] = {1.0, 2.0, 3.0, 4.0};\n"
        "double bad_read(uint32_t i);\n"
        "double bad_read(uint32_t i) { return table[i]; }\n"
    )
    lib = tmp_path / "libbad.so"
    subprocess.run(
        [
            "gcc",
            "-shared",
            "-fPIC",
            "-O1",
            "-fsanitize=address,undefined",
            "-fno-sanitize-recover=all",
            "-o",
            str(lib),
            str(src),
        ],
        check=True,
    )
    code = (
        f"import ctypes; lib = ctypes.CDLL({str(lib)!r}); lib.bad_read.restype = ctypes.c_double; "
        "lib.bad_read.argtypes = [ctypes.c_uint32]; print(lib.bad_read(9))"
    )
    env = {**os.environ, "LD_PRELOAD": _libasan(), "ASAN_OPTIONS": "detect_leaks=0"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode != 0
    assert "AddressSanitizer" in proc.stderr or "runtime error: index 9 out of bounds" in proc.stderr
