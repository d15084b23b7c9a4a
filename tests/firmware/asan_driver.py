"""Run inside a process with the sanitizer runtime preloaded: feed the ASan/UBSan build of the
firmware the points in POINTS (.npy, n x 4) through the batch evaluator and, as physical signals,
through enmpc_step. Any memory error or undefined behaviour aborts the process (the library is
built with -fno-sanitize-recover=all); at the end it prints a one-line summary.

usage: python asan_driver.py LIB POINTS STEPS
"""

from __future__ import annotations

import sys

import numpy as np

from ecu.firmware import Firmware, InputT, OutputT, StateT


def main() -> int:
    lib, points, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
    fw = Firmware(lib)
    x = np.load(points)
    u_prev = np.where(np.arange(x.size).reshape(x.shape) % 7 == 0, np.nan, -500.0)
    r = fw.evaluate_batch(x, u_prev)
    assert np.all(np.isfinite(r.u)), "non-finite control"
    st, out = StateT(), OutputT()
    fw.init(st)
    for row in x[:steps]:
        fw.step(st, InputT(*row), out)
        assert all(0.0 <= p <= 180.0 for p in out.p_bar), "pressure out of range"
    print(f"asan-ok evaluations={len(x)} steps={min(steps, len(x))} fallbacks={int(st.fallback_count)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
