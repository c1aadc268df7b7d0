"""The ``pendulum`` command line: one console script, one subcommand per job.

This module is the parser and the dispatch only; the subcommands live in :mod:`host.cli` (design, board,
sim, analysis, demo), each with a ``register(subparsers, shared)`` that adds its parsers and handlers
``handler(args) -> int``.  The shared options (``--port``, ``--baud``, ``--json``, ``--verbose``) are on
every subcommand.  Any :class:`host.errors.PendulumError` becomes one line on stderr with exit code 2 --
never a traceback; output into a closed pipe (``pendulum gains | head -1``) ends quietly.
"""

from __future__ import annotations

import argparse
import os
import sys

import host
from host.cli import analysis, board, calibrate, commission, demo, design, identify, serve, session, sim, tune, upload
from host.cli.common import EXIT_USER, shared_parser
from host.errors import PendulumError

# Subcommand groups in the order `pendulum --help` lists them.
GROUPS = (design, sim, board, tune, session, serve, calibrate, commission, identify, upload, demo, analysis)


class _Version(argparse.Action):
    """argparse's version action, the version read only when asked (host.__version__ is lazy)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"pendulum {host.__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    shared = shared_parser()
    parser = argparse.ArgumentParser(
        prog="pendulum",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Host bench for the Arduino Mega 2560 inverted pendulum: design gains, "
        "talk to the board (or the simulated board).\nState order everywhere: "
        "(x, xdot, theta, thetadot), SI units, u = -K x, theta = 0 upright.",
        epilog="start with:  pendulum gains   (then: pendulum gains --help)\n"
        "no rig at hand:  pendulum demo   (the whole story on a simulated board)",
    )
    parser.add_argument("--version", action=_Version, help="show program's version number and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for group in GROUPS:
        group.register(sub, shared)
    return parser


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush stays silent."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_USER
    try:
        return int(args.handler(args) or 0)
    except PendulumError as e:
        print(f"pendulum {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USER
    except KeyboardInterrupt:
        print(f"pendulum {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `pendulum gains --json | head`
        _quiet_stdout()
        return 0


if __name__ == "__main__":
    sys.exit(main())
