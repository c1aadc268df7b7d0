"""``pendulum serve``: one process owns the board's port; the other commands and a browser dashboard share it."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys

from host.errors import BoardError, UserError

DESCRIPTION = """\
Open the board's port once and keep it. While it runs, every board command (hello, status, get, set,
flash, params, arm, disarm, stop, clear, zero, home, log, monitor, run, excite, calibrate, commission) given the same
--port goes through it, so `pendulum stop` works while `pendulum log` records, and a log records every
command any client sent (SET_PARAM with old and new values, ARM, STOP, ...) and every state change and
fault as `# event` lines. `pendulum upload` borrows the port from it and gives it back.

It also serves a dashboard in the browser: a live strip chart of theta, x and u (xdot, thetadot on
demand) with the limits drawn, the state and fault in large type, a STOP button, ARM / DISARM / CLEAR,
the LIVE parameters with the firmware's answer, and logs (start, stop, download, plot). It listens on
127.0.0.1 only unless --host says otherwise; the address it prints carries a token that every request
needs (docs/dashboard.md: reaching it over ssh, what the token protects)."""

EPILOG = """\
examples:
  pendulum serve --port /tmp/pendulum               # then open the printed address in a browser
  pendulum serve --port /dev/ttyACM0 --http-port 9000 --log-dir ~/runs
  ssh -L 8765:127.0.0.1:8765 lab-pc                  # from your laptop: the lab PC's dashboard locally
exit status: 0 after Ctrl-C or SIGTERM; 2 when the port cannot be opened or the address is taken."""


def register(sub, shared) -> None:
    p = sub.add_parser(
        "serve",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="own the board's port: share it with other commands and a browser dashboard",
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    p.add_argument(
        "--host", default="127.0.0.1", help="address the dashboard listens on (default 127.0.0.1: this machine only)"
    )
    p.add_argument(
        "--http-port",
        type=int,
        default=8765,
        metavar="N",
        help="the dashboard's TCP port (default 8765; 0 picks a free one)",
    )
    p.add_argument(
        "--log-dir",
        default="pendulum-logs",
        metavar="DIR",
        help="where the dashboard's logs go (default ./pendulum-logs)",
    )
    p.add_argument("--token", help="the dashboard's token (default: a new random one, printed)")
    p.set_defaults(handler=cmd_serve)


def cmd_serve(args) -> int:
    from host.server.run import serve

    if not 0 <= args.http_port <= 65535:
        raise UserError("--http-port must be 0..65535")

    def ready(rec: dict) -> None:
        if args.json:
            print(
                json.dumps({k: rec[k] for k in ("pid", "port", "socket", "http", "url", "token", "log_dir")}),
                flush=True,
            )
        else:
            print(
                f"pendulum serve: owning {rec['port']} (pid {rec['pid']})\n"
                f"  dashboard: {rec['url']}\n"
                f"  board commands with --port {rec['port']} go through this server; Ctrl-C stops it",
                flush=True,
            )

    try:
        asyncio.run(
            serve(
                args.port,
                args.baud,
                host=args.host,
                http_port=args.http_port,
                log_dir=args.log_dir,
                token=args.token,
                on_ready=ready,
            )
        )
    except OSError as e:
        raise BoardError(str(e)) from None
    if not args.json:
        print("pendulum serve: stopped; the port is free", file=sys.stderr)
    return 0
