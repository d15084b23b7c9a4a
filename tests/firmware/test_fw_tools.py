"""Static analysis and the cross-build: cppcheck clean, the Cortex-M4F image links and reports its size.

Both tools are Debian packages the project installs in ``make setup`` (cppcheck,
gcc-arm-none-eabi); without them these tests fail rather than skip, so CI cannot pass silently
without the checks. Set BRAKEHIL_ALLOW_MISSING_TOOLS=1 to skip them on a developer machine.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest
from fwlaws import FIRMWARE_DIR, GOLDEN_DIR


def _need(tool: str, package: str) -> None:
    if shutil.which(tool) is None:
        if os.environ.get("BRAKEHIL_ALLOW_MISSING_TOOLS") == "1":
            pytest.skip(f"{tool} not installed (Debian package {package})")
        pytest.fail(f"{tool} not installed: apt-get install {package} (make setup installs it)")


def test_cppcheck_is_clean(tmp_path):
    """All hand-written C plus generated tables of the golden law: the generator writes the same code
    whatever the law, and analysing the committed law's megabytes of constants takes many minutes."""
    _need("cppcheck", "cppcheck")
    proc = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE_DIR), "cppcheck", f"BUILD_DIR={tmp_path}", f"GEN_DIR={GOLDEN_DIR}"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_every_suppression_is_justified():
    for path in [
        *FIRMWARE_DIR.glob("src/*.c"),
        *FIRMWARE_DIR.glob("bench/*.c"),
        *FIRMWARE_DIR.glob("mcu/*.c"),
    ]:
        lines = path.read_text().splitlines()
        for i, line in enumerate(lines):
            if "cppcheck-suppress" in line:
                assert i > 0 and lines[i - 1].strip().startswith("/*") and len(lines[i - 1]) > 30, (
                    f"{path.name}:{i + 1}: suppression without a justification on the line above"
                )
    entries = [
        ln
        for ln in (FIRMWARE_DIR / "cppcheck.supp").read_text().splitlines()
        if ln and not ln.startswith("//")
    ]
    text = (FIRMWARE_DIR / "cppcheck.supp").read_text()
    for entry in entries:
        assert re.search(rf"^// {re.escape(entry.split(':')[0])}\b.{{20,}}", text, re.M), (
            f"unjustified suppression {entry}"
        )


def test_mcu_cross_build_links_and_reports_size(tmp_path):
    _need("arm-none-eabi-gcc", "gcc-arm-none-eabi")
    proc = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE_DIR), "mcu", f"BUILD_DIR={tmp_path}"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    totals = re.search(r"^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+[0-9a-f]+\s+\(TOTALS\)", proc.stdout, re.M)
    assert totals, proc.stdout
    assert int(totals.group(1)) > 1000  # the evaluator and the tables are really in the image
    assert (tmp_path / "mcu" / "enmpc_mcu.elf").is_file()
