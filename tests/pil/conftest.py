"""Processor-in-the-loop fixtures: the AVR image is cross-built once per session (tools/avr/build.py,
which also holds it to the flash/RAM budget), then each test boots it on simavr."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "avr" / "pil"))
sys.path.insert(0, str(ROOT))

import pil  # noqa: E402


@pytest.fixture(scope="session")
def avr_build() -> dict:
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "avr" / "build.py")], capture_output=True, text=True)
    assert r.returncode == 0, f"AVR cross-build failed or over budget:\n{r.stdout}\n{r.stderr}"
    pil.build_harness()
    return json.loads((ROOT / "build" / "avr" / "size.json").read_text())


@pytest.fixture
def board(avr_build):
    b = pil.PilBoard()
    yield b
    b.close()


@pytest.fixture
def rig(avr_build):
    r = pil.PilRig(theta0=0.03)
    yield r
    r.close()
