"""The firmware core's fuzz target, a short fixed run (docs/fuzzing.md).

Builds firmware/fuzz/fuzz_core.cpp against the core as PlatformIO's native env builds it
(clang's libFuzzer with ASan + UBSan; g++ and the standalone random driver where clang is
missing) and runs it with a fixed seed and a fixed number of inputs, starting from the committed
seed corpus. Any crash, sanitizer report or violated invariant fails the test; the reproducer's
path and bytes are printed. `make fuzz` runs the long campaign.
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "firmware" / "fuzz" / "fuzz.py"
WORK = REPO / "build" / "fuzz" / "ci-corpus"
SEED = 1
RUNS = 20000  # about a minute of CPU on the project's 2-core machine


@pytest.mark.slow
def test_fuzz_core_fixed_run_finds_nothing():
    res = subprocess.run([sys.executable, str(SCRIPT), "run", "--runs", str(RUNS), "--seed", str(SEED),
                          "--work", str(WORK), "--fresh"],
                         capture_output=True, text=True, timeout=1800)
    out = res.stdout + res.stderr
    print(out[-8000:])
    assert res.returncode == 0, "the fuzz target found something (reproducer above):\n" + out[-8000:]
    m = re.search(r"runs (\d+)", out)
    assert m and int(m.group(1)) >= RUNS, "the fuzz target did not run every input:\n" + out[-4000:]
