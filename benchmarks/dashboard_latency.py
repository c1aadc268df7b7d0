"""The dashboard's figures: telemetry latency to the browser's chart, STOP latency, the server's CPU (issue 22).

    python -m benchmarks.dashboard_latency [--seconds 30] [--screenshot docs/dashboard.png]

Real processes in real time, as a user runs them: `pendulum sim` (speed 1) on a pty, `pendulum serve` owning
it, two headless Chromium pages on the dashboard (Playwright, Debian's chromium) and a `pendulum log` through
the server, the board balancing (armed from the first page).

* **frame -> drawn**: for every chart redraw, the age of the oldest frame it shows for the first time, from the
  server's read of it off the pty to the page's draw (Date.now() in the page; the same clock). The board's own
  part (the UART: a 70-byte frame is 6 ms at 115200 baud on the rig; a pty's copy here) is not in it.
* **STOP pressed -> STOP_REQUESTED**: from the click (Date.now() in the page) to the server's first frame in
  BRAKING/FAULT with fault STOP_REQUESTED (the board's reaction, seen at most one tick plus the line later:
  an upper bound).
* **server CPU**: its user + system time over the window (/proc/PID/stat), as a percentage of one core.

Figures, not assertions (tests/test_dashboard.py checks the behaviour).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
# what a closed network needs (no background connections, no first-run, no sandbox as root); the browser test's too
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _pendulum(*args: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "host", *args], cwd=REPO, capture_output=True, text=True, timeout=60, env=env
    )


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="measurement window [s] (default 30)")
    ap.add_argument("--screenshot", metavar="PNG", help="also save the first page's screenshot here")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp(prefix="dash-bench-"))
    env = dict(os.environ, PENDULUM_RUN_DIR=str(tmp / "run"), PYTHONUNBUFFERED="1")
    link = tmp / "board"
    sim = subprocess.Popen(
        [sys.executable, "-m", "host", "sim", "--link", str(link), "--theta0", "0.01"],
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    while not link.exists():
        time.sleep(0.05)
    srv = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "host",
            "serve",
            "--port",
            str(link),
            "--http-port",
            "0",
            "--json",
            "--log-dir",
            str(tmp / "logs"),
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    rec = json.loads(srv.stdout.readline())
    out: dict = {}
    try:
        _pendulum("clear", "--port", str(link), env=env)
        _pendulum("zero", "--port", str(link), env=env)
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
            pages = [b.new_page(viewport={"width": 1400, "height": 1000}) for _ in range(2)]
            for p in pages:
                p.goto(rec["url"])
            pages[0].wait_for_function("window.__dash.frames > 50", timeout=30000)
            pages[0].click("#arm")
            pages[0].wait_for_function("window.__dash.lastState === 'RUNNING'", timeout=30000)
            log = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "host",
                    "log",
                    "--port",
                    str(link),
                    "--duration",
                    str(args.seconds + 10),
                    "--out",
                    str(tmp / "cli.csv"),
                    "--no-progress",
                ],
                cwd=REPO,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            time.sleep(2.0)
            for p in pages:
                p.evaluate("window.__dash.latencies = []")
            c0, w0 = _cpu_seconds(rec["pid"]), time.monotonic()
            time.sleep(args.seconds)
            c1, w1 = _cpu_seconds(rec["pid"]), time.monotonic()
            per_page = [p.evaluate("window.__dash.latencies") for p in pages]
            lat = [v for page_lat in per_page for v in page_lat]
            if args.screenshot:
                pages[0].screenshot(path=args.screenshot)
            ctl_events = json.loads(_pendulum("status", "--port", str(link), "--json", env=env).stdout)
            pages[0].evaluate("window.__dash.stopPressedAt = null")
            pages[0].click("[data-testid=stop]")
            pressed = pages[0].evaluate("window.__dash.stopPressedAt")
            pages[0].wait_for_function("window.__dash.lastFault === 'STOP_REQUESTED'", timeout=10000)
            evs = pages[0].evaluate("Array.from(document.querySelectorAll('#events li')).map(li => li.textContent)")
            b.close()
            log.send_signal(signal.SIGINT)
            log.wait(30)
        from host.link.server_port import ControlConnection

        os.environ["PENDULUM_RUN_DIR"] = str(tmp / "run")
        info = ControlConnection(rec).request("info")
        stop_wall = _stop_seen_wall(rec)
        out = {
            "per_page_median_ms": [statistics.median(x) if x else None for x in per_page],
            "frames_drawn": len(lat),
            "draw_latency_ms_median": statistics.median(lat),
            "draw_latency_ms_p99": _pct(lat, 0.99),
            "draw_latency_ms_max": max(lat),
            "stop_to_stop_requested_ms": round(stop_wall * 1000.0 - pressed, 1) if stop_wall else None,
            "server_cpu_pct_of_one_core": round(100.0 * (c1 - c0) / (w1 - w0), 2),
            "window_s": args.seconds,
            "browsers": 2,
            "cli_log": True,
            "server_frames": info["frames"],
            "status_state": ctl_events.get("state"),
            "events_seen": len(evs),
        }
    finally:
        srv.send_signal(signal.SIGTERM)
        srv.wait(20)
        sim.send_signal(signal.SIGTERM)
        sim.wait(20)
    print(json.dumps(out, indent=1))
    return 0


def _stop_seen_wall(rec) -> float | None:
    """Wall time at which the server saw the board enter the stop (its 'state' event)."""
    from host.link.server_port import ControlConnection

    ctl = ControlConnection(rec)
    ctl.request("info")
    ctl.close()
    import urllib.request

    req = urllib.request.Request(rec["http"] + "api/events", headers={"X-Pendulum-Token": rec["token"]})
    with urllib.request.urlopen(req, timeout=5) as r:
        events = json.loads(r.read())["events"]
    for ev in events:
        if ev["kind"] == "state" and ev.get("fault") == "STOP_REQUESTED":
            return ev["wall"]
    return None


if __name__ == "__main__":
    sys.exit(main())
