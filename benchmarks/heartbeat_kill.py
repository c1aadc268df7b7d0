"""How long the drive stays on after the host process is killed with SIGKILL (issue #11, 2e).

    python -m benchmarks.heartbeat_kill [--heartbeat 100,200,500] [--repeat 3]

The simulated board runs in this process on a pseudo-terminal in real time (serve_pty, the firmware's
own core); `pendulum run --heartbeat MS` runs in a child process on it, arms, and balances. Once the
child reports RUNNING for a second, it is killed with SIGKILL (no clean-up possible). Every tick the
board's outputs are recorded with the wall clock, so the figures are:

* kill -> drive off: from os.kill to the first tick with the VFD enable low and DAC code 0;
* last frame -> drive off: from the last byte the host sent to that tick (what the firmware's timer
  measures: it must be at most the timeout plus one 10 ms tick, rounded up to whole ticks).

Figures, not assertions (tests/test_session.py asserts the state and fault after a SIGKILL).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from host.link.client import Client
from host.sim_plant import FAULT_NAMES, STATE_NAMES, SimBoard, serve_pty

REPO = Path(__file__).resolve().parent.parent


class RecordingBoard(SimBoard):
    """A SimBoard that notes the wall time of every tick's outputs and of the host's last bytes."""

    def __post_init__(self) -> None:
        self.log: list[tuple[float, int, int, int]] = []  # (time, drive_enable, dac_code, state)
        self.last_rx = 0.0
        super().__post_init__()

    def write(self, data: bytes) -> None:
        if data:
            self.last_rx = time.monotonic()
        super().write(data)

    def tick(self):
        out = super().tick()
        self.log.append((time.monotonic(), out.drive_enable, out.dac_code, self.core.snapshot().state))
        if len(self.log) > 20000:
            del self.log[:10000]
        return out


def prepare(path: str) -> None:
    with Client(path, timeout=2) as c:
        c.connect()
        if c.status().state_name == "FAULT":
            c.clear_fault()
        c.zero_cart()


def one(board: RecordingBoard, path: str, heartbeat_ms: int) -> dict:
    time.sleep(1.5)  # the hand puts the pendulum back after a run
    prepare(path)
    child = subprocess.Popen(
        [sys.executable, "-m", "host", "run", "--port", path, "--heartbeat", str(heartbeat_ms), "--json"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    running = 0
    for line in child.stdout:
        if json.loads(line).get("state") == "RUNNING":
            running += 1
            if running >= 3:
                break
    if running < 3:
        raise RuntimeError(f"pendulum run did not reach RUNNING: {child.stderr.read()}")
    t_kill = time.monotonic()
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    deadline = t_kill + heartbeat_ms / 1000.0 + 2.0
    off = None
    while time.monotonic() < deadline and off is None:
        time.sleep(0.02)
        for t, enable, code, state in list(board.log):
            if t >= t_kill and not enable and code == 0:
                off = (t, state)
                break
    snap = board.snapshot()
    if off is None:
        return {"heartbeat_ms": heartbeat_ms, "drive_off": False, "state": STATE_NAMES.get(snap.state)}
    last_rx = board.last_rx
    return {
        "heartbeat_ms": heartbeat_ms,
        "drive_off": True,
        "kill_to_off_ms": (off[0] - t_kill) * 1000.0,
        "last_frame_to_off_ms": (off[0] - last_rx) * 1000.0,
        "state": STATE_NAMES.get(snap.state),
        "fault": FAULT_NAMES.get(snap.fault),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--heartbeat", default="100,200,500", help="timeouts to try [ms] (default 100,200,500)")
    ap.add_argument("--repeat", type=int, default=3, help="kills per timeout (default 3)")
    args = ap.parse_args(argv)
    board = RecordingBoard(theta0=0.02)
    ready = threading.Event()
    where: dict = {}

    def on_ready(p):
        where["path"] = p
        ready.set()

    threading.Thread(target=serve_pty, kwargs=dict(board=board, realtime=True, on_ready=on_ready), daemon=True).start()
    ready.wait(10)
    path = where["path"]
    print("SIGKILL of `pendulum run` -> drive off, simulated board in real time (this machine; not a test)")
    print(f"{'heartbeat':>10} {'kill->off ms (min/mean/max)':>30} {'last frame->off ms (max)':>26}  board after")
    for hb in (int(v) for v in args.heartbeat.split(",")):
        rows = [one(board, path, hb) for _ in range(args.repeat)]
        done = [r for r in rows if r["drive_off"]]
        if len(done) < len(rows):
            print(f"{hb:>8} ms  drive NOT off in {len(rows) - len(done)} of {len(rows)} runs: {rows}")
            continue
        k = [r["kill_to_off_ms"] for r in done]
        f = [r["last_frame_to_off_ms"] for r in done]
        after = sorted({f"{r['state']} {r['fault']}" for r in done})
        print(
            f"{hb:>8} ms  {min(k):8.0f} / {statistics.fmean(k):5.0f} / {max(k):5.0f}       "
            f"{max(f):12.0f} (limit {hb + 10})   {', '.join(after)}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
