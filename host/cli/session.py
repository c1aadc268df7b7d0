"""``pendulum run``: one supervised session -- arm under a heartbeat, live view and log, disarm at the end.

The library side is :mod:`host.procedures.supervise`; this module is the command line (options, the live line,
the summary).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time

from host.errors import BoardRefused, UserError
from host.procedures import supervise
from host.link.client import Client

DESCRIPTION = """\
Arm the board under a heartbeat and supervise the run from this one process: the board is told a
heartbeat timeout (--heartbeat MS) before it is armed, this process keeps it fed while it shows the live
state and logs every telemetry frame (--out), and however the session ends -- after --duration, on
Ctrl-C or SIGTERM, when the board latches a fault, on a link error -- it sends DISARM, turns telemetry
off and puts the heartbeat back as it was. If this process dies without a word (SIGKILL, a hung
machine, the USB cable pulled) the board latches FAULT HEARTBEAT within the timeout plus one 10 ms tick
and the drive is off (measured: python -m benchmarks.heartbeat_kill).

The heartbeat is the host's part of the safety chain only: the panel STOP and the independent E-stop
(docs/wiring.md, "Safety chain") cover what a host cannot."""

EPILOG = """\
examples:
  pendulum run --port /tmp/pendulum --out run.csv          # until Ctrl-C, heartbeat 500 ms
  pendulum run --port /dev/ttyACM0 --duration 30 --heartbeat 200 --out run.csv
  pendulum run --port /tmp/pendulum --duration 10 --json   # one JSON line per state change / 0.5 s
exit status: 0 when the session ended by --duration or Ctrl-C with the board disarmed; 2 when the board
latched a fault during the run (named, with the next step) or refused to arm."""


def register(sub, shared) -> None:
    p = sub.add_parser(
        "run",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="arm under a heartbeat, live view and log; disarm on exit, Ctrl-C or error",
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    p.add_argument(
        "--heartbeat",
        type=int,
        default=supervise.DEFAULT_HEARTBEAT_MS,
        metavar="MS",
        help=f"board's heartbeat timeout [ms] (default {supervise.DEFAULT_HEARTBEAT_MS}; "
        f"{supervise.MIN_HEARTBEAT_MS}..65535): host silence this long latches FAULT HEARTBEAT",
    )
    p.add_argument("--duration", type=float, metavar="S", help="end after S seconds (default: until Ctrl-C)")
    p.add_argument("--out", metavar="CSV", help="log every telemetry frame to this CSV (as pendulum log writes)")
    p.add_argument(
        "--decimation", type=int, default=1, metavar="N", help="one telemetry frame every N ticks (default 1 = 100 Hz)"
    )
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for each reply (default 1)")
    p.set_defaults(handler=cmd_run)


class _Live:
    """The live view: a rewritten line on a terminal, else a line per state change and every 0.5 s
    (JSON lines with --json)."""

    def __init__(self, as_json: bool):
        self.json = as_json
        self.tty = sys.stdout.isatty() and not as_json
        self.last = 0.0
        self.state = None
        self.width = 0

    def __call__(self, t, stats, elapsed) -> None:
        now = time.monotonic()
        changed = t.state_name != self.state
        if not changed and now - self.last < (0.1 if self.tty else 0.5):
            return
        self.state, self.last = t.state_name, now
        if self.json:
            print(
                json.dumps(
                    {
                        "t_s": round(elapsed, 2),
                        "tick": t.tick,
                        "state": t.state_name,
                        "fault": t.fault_name,
                        "theta": t.theta,
                        "x": t.x,
                        "u": t.u,
                        "dropped": stats.dropped,
                    }
                ),
                flush=True,
            )
            return
        line = (
            f"{elapsed:7.1f} s  {t.state_name:<7} theta {t.theta:+8.4f} rad  x {t.x:+7.3f} m  "
            f"u {t.u:+7.2f} N  fault {t.fault_name:<14} dropped {stats.dropped}"
        )
        if self.tty:
            sys.stdout.write("\r" + line.ljust(self.width))
            self.width = len(line)
            sys.stdout.flush()
        else:
            print(line, flush=True)

    def close(self) -> None:
        if self.tty:
            print()


def cmd_run(args) -> int:
    try:
        supervise.check_heartbeat(args.heartbeat)
    except ValueError as e:
        raise UserError(f"--heartbeat: {e}") from None
    if args.duration is not None and args.duration <= 0:
        raise UserError("--duration must be positive")
    if not 1 <= args.decimation <= 255:
        raise UserError("--decimation must be 1..255")
    if args.out:
        from host.cli.common import writable

        writable(args.out)

    def terminate(signum, frame):  # SIGTERM (a supervisor, `kill`) ends the session like Ctrl-C
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)
    live = _Live(args.json)
    try:
        c = Client(args.port, baud=args.baud, timeout=args.timeout)
        with c:
            c.hello(check=True, attempts=3)
            rep = supervise.run(
                c,
                args.out,
                heartbeat_ms=args.heartbeat,
                duration=args.duration,
                decimation=args.decimation,
                on_frame=live,
            )
    finally:
        live.close()
        signal.signal(signal.SIGTERM, previous)
    summary = (
        f"run ended ({rep['ended']}): {rep['running_s']} s RUNNING, {rep['frames']} frames, dropped "
        f"{rep['dropped']}; peak |theta| {rep['peak_abs_theta']:.4f} rad, peak |x| {rep['peak_abs_x']:.3f} m; "
        f"board {rep['state']}"
        + (f", fault {rep['fault']}" if rep["fault"] != "NONE" else "")
        + ("; disarmed" if rep["disarmed"] and rep["state"] == "IDLE" else "")
        + (f"; log {rep['out']}" if rep["out"] else "")
    )
    if args.json:
        print(json.dumps(dict(rep, summary=True)))
    else:
        print(summary)
    if rep["ended"] in ("fault", "left_running"):
        if rep["fault"] == "HEARTBEAT":
            raise BoardRefused(
                f"the board latched FAULT HEARTBEAT during the run (drive off): this host was silent "
                f"for more than {args.heartbeat} ms (a busy or suspended machine?); pendulum clear, "
                "then give a longer --heartbeat"
            )
        raise BoardRefused(
            f"the board latched FAULT {rep['fault']} during the run (drive off): remove the cause, then pendulum clear"
            if rep["fault"] != "NONE"
            else f"the board left the run by itself (state {rep['state']})"
        )
    return 0
