"""The firmware's tests: its programs are built with make once per session.

Without the toolchain (gcc for the host programs, gcc-avr for the board image, libsimavr-dev
for the simulator harness) the tests that need it are skipped, unless
STEWART_REQUIRE_FIRMWARE=1 (CI), which makes a missing tool a failure.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
from fw_project import BOARD_ELF, FIRMWARE_DIR, HOST_DIR

REQUIRED = os.environ.get("STEWART_REQUIRE_FIRMWARE") == "1"
SIMAVR_HEADER = Path("/usr/include/simavr/sim_avr.h")


def _unavailable(why: str) -> None:
    if REQUIRED:
        pytest.fail(f"STEWART_REQUIRE_FIRMWARE=1 but {why}")
    pytest.skip(why)


def _make(*targets: str) -> None:
    run = subprocess.run(["make", "-C", str(FIRMWARE_DIR), *targets], capture_output=True,
                         text=True)
    if run.returncode != 0:
        pytest.fail(f"make {' '.join(targets)} failed:\n{run.stdout[-3000:]}\n{run.stderr[-3000:]}")


@pytest.fixture(scope="session")
def firmware_host() -> Path:
    """build/host/fw_host and fw_codec (the core with the simulated hardware layer)."""
    missing = [t for t in ("make", "cc") if shutil.which(t) is None]
    if missing:
        _unavailable(f"no {', '.join(missing)} to build the host firmware")
    _make("build/host/fw_host", "build/host/fw_codec")
    return HOST_DIR


@pytest.fixture(scope="session")
def board_image(firmware_host) -> Path:
    """build/mega2560/firmware.elf, the board image (gcc-avr, avr-libc)."""
    if shutil.which("avr-gcc") is None:
        _unavailable("no avr-gcc (Debian: gcc-avr avr-libc binutils-avr)")
    _make("board")
    return BOARD_ELF


@pytest.fixture(scope="session")
def simavr(board_image) -> Path:
    """build/host/mega_sim, the board image's simulator harness (libsimavr-dev)."""
    if not SIMAVR_HEADER.exists():
        _unavailable("no libsimavr-dev (Debian: simavr libsimavr-dev)")
    _make("build/host/mega_sim")
    return HOST_DIR / "mega_sim"
