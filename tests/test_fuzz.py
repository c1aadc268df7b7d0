"""The firmware core's fuzz target, a short fixed run (docs/fuzzing.md).

Builds firmware/fuzz/fuzz_core.cpp against the core as PlatformIO's native env builds it
(clang's libFuzzer with ASan + UBSan) and runs it with a fixed seed and a fixed number of inputs,
starting from the committed seed corpus. Any crash, sanitizer report or violated invariant fails
the test; the reproducer's path and bytes are printed. Where libFuzzer cannot be built (clang or
libclang-rt-14-dev missing) the test fails: the standalone driver, without coverage feedback, is no
substitute and runs only when chosen (FUZZ_ENGINE=standalone). `make fuzz` runs the long campaign.

The fast tests here hold the model's facts to docs/protocol.md, the independent truth it is
written from: the motion states of the BUSY rules and the drive's states. Its payload lengths and
the offsets it reads replies at come from protocol_defs.def's FIELD lines, checked by
tests/test_frame_layouts.py.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "firmware" / "fuzz" / "fuzz.py"
HARNESS = REPO / "firmware" / "fuzz" / "fuzz_core.cpp"
PROTOCOL = REPO / "docs" / "protocol.md"
WORK = REPO / "build" / "fuzz" / "ci-corpus"
SEED = 1
# 72 s wall on the project's 2-core machine at load 0.4-3.5; 827 of the 837 edges 20 000 reach (docs/fuzzing.md)
RUNS = 8000


@pytest.mark.slow
def test_fuzz_core_fixed_run_finds_nothing():
    env = dict(os.environ)
    env.pop("FUZZ_ENGINE", None)  # the CI run is libFuzzer's, never the fallback
    res = subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "run",
            "--runs",
            str(RUNS),
            "--seed",
            str(SEED),
            "--work",
            str(WORK),
            "--fresh",
            "--reproducible",
        ],
        capture_output=True,
        text=True,
        timeout=1800,
        env=env,
        # a fixed number of inputs, so it loses nothing at a lower priority: the real-time tests beside it
        # (heartbeats over ptys, the browser's) keep the CPU under pytest-xdist
        preexec_fn=lambda: os.nice(10),
    )
    out = res.stdout + res.stderr
    print(out[-8000:])
    assert "libFuzzer cannot be built" not in out, out[-2000:]
    assert res.returncode == 0, "the fuzz target found something (reproducer above):\n" + out[-8000:]
    assert re.search(r"fuzz: libfuzzer, exit 0", out), "the run was not libFuzzer's:\n" + out[-2000:]
    m = re.search(r"runs (\d+)", out)
    assert m and int(m.group(1)) >= RUNS, "the fuzz target did not run every input:\n" + out[-4000:]


def test_fuzz_model_motion_states_are_the_docs():
    text = PROTOCOL.read_text()
    # "NACK BUSY while ARMED, RUNNING, HOMING, EXCITE or FALL" and "BRAKING counts as a motion state"
    m = re.search(r"NACK BUSY while ([A-Z, ]+?) or ([A-Z]+)", text)
    assert m, "docs/protocol.md: the BUSY rule's states"
    docs = {s.strip() for s in m.group(1).split(",")} | {m.group(2)}
    if "BRAKING counts as a motion state" in text:
        docs.add("BRAKING")
    harness = HARNESS.read_text()
    m = re.search(r"const char \*motion\[\] = \{([^}]*)\}", harness)
    assert m, "fuzz_core.cpp: the motion states"
    model = set(re.findall(r'"([A-Z_]+)"', m.group(1)))
    assert model == docs, f"fuzz model's motion states {sorted(model)}, docs/protocol.md {sorted(docs)}"


def test_fuzz_model_drive_states_are_the_docs():
    # "`u` is the force of the DAC code written (0 with the drive off): nonzero only in RUNNING, HOMING, ..."
    text = " ".join(PROTOCOL.read_text().split())
    m = re.search(r"nonzero only in ([A-Z, ]+?) and a panel jog", text)
    assert m, "docs/protocol.md: the states TELEMETRY u may be nonzero in"
    docs = {s.strip() for s in m.group(1).split(",")}
    harness = HARNESS.read_text()
    m = re.search(r"const char \*drive\[\] = \{([^}]*)\}", harness)
    assert m, "fuzz_core.cpp: the drive states"
    model = set(re.findall(r'"([A-Z_]+)"', m.group(1)))
    assert model == docs, f"fuzz model's drive states {sorted(model)}, docs/protocol.md {sorted(docs)}"
