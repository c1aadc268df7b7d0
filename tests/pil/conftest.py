"""Processor-in-the-loop fixtures: the AVR image is cross-built once per test run (tools/avr/build.py,
which also holds it to the flash/RAM budget), then each test boots it on simavr.

Under pytest-xdist every worker asks for the image; build/avr is one directory and build.py relinks
firmware.elf each time, so the build is done once per run (``testrunuid``, shared by the workers) under
an exclusive lock on build/avr.lock, and a worker that comes later finds the stamp and only reads the
size report: no worker rewrites the ELF while another's simavr is loading it."""

from __future__ import annotations

import fcntl
import json
import uuid
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "avr" / "pil"))
sys.path.insert(0, str(ROOT))

import pil  # noqa: E402


_RUN_ID = uuid.uuid4().hex  # without xdist: this process is the whole run


@pytest.fixture(scope="session")
def avr_build(request) -> dict:
    run_id = getattr(request.config, "workerinput", {}).get("testrunuid", _RUN_ID)
    out = ROOT / "build" / "avr"
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(ROOT / "build" / "avr.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        stamp = out / ".built-by-run"
        if not (stamp.exists() and stamp.read_text() == run_id):
            stamp.unlink(missing_ok=True)
            r = subprocess.run(
                [sys.executable, str(ROOT / "tools" / "avr" / "build.py")], capture_output=True, text=True
            )
            assert r.returncode == 0, f"AVR cross-build failed or over budget:\n{r.stdout}\n{r.stderr}"
            pil.build_harness()
            stamp.write_text(run_id)
        return json.loads((out / "size.json").read_text())


@pytest.fixture
def board(avr_build):
    # simulated cycles at a lower priority: the real-time tests beside it (heartbeats over ptys) keep the CPU
    b = pil.PilBoard(niceness=10)
    yield b
    b.close()


@pytest.fixture
def rig(avr_build):
    r = pil.PilRig(theta0=0.03)
    yield r
    r.close()
