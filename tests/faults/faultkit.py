"""Helpers for the fault tests: a bus that keeps what is sent, and running the CLI as a user does."""

from __future__ import annotations

import subprocess
import sys

import can


class CaptureBus(can.BusABC):
    """A bus that only collects the frames sent on it."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []
        super().__init__(channel="capture")
        self._is_shutdown = True  # nothing to release

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.frames.append(msg)

    def _recv_internal(self, timeout):
        return None, False


def run_cli(*argv: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """``brakehil ARGV`` in a fresh interpreter (as a user runs it)."""
    return subprocess.run(
        [sys.executable, "-c", "import sys; from hil.cli import main; sys.exit(main())", *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
