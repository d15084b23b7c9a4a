"""Compile the plant's numba kernels on the host, for a generic x86-64 CPU, before a vcan guest run.

Run with NUMBA_CPU_NAME=generic (``make test-vcan`` does). numba's cache then holds
code that is valid on any x86-64 CPU, and tools/vcan-vm starts its guest with the
same setting: the plant processes in the guest load that code instead of compiling
it on the emulated CPU, which takes minutes there and seconds here.
"""

from __future__ import annotations

import os
import sys
import time

from hil import settings
from plant.interface import PlantInput
from plant.params import DEFAULT_PATH, PlantParams
from plant.vehicle import Plant


def main() -> int:
    if os.environ.get("NUMBA_CPU_NAME") != "generic":
        print("warm_numba: set NUMBA_CPU_NAME=generic (the guest loads only generic code)", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    plant = Plant(settings.load(PlantParams, DEFAULT_PATH))
    plant.step(PlantInput(0.1, (10.0, 0.0, 5.0, 0.0)), 0.01)
    print(f"warm_numba: plant kernels ready for a generic CPU in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
