"""What every subcommand shares: the common options, number parsing, output formatting, the board connection.

One home for the CLI's formatting (complex numbers, matrices, JSON or text output) and for turning library
errors into the one-line messages of :mod:`host.bench`.
"""

from __future__ import annotations

import argparse
import json
import sys

from host.errors import UserError
from host.formatting import complex_pair, fmt_complex  # noqa: F401  (the CLI's formatting, one home)
from host.firmware import defs as fd

EXIT_USER = 2


def shared_parser() -> argparse.ArgumentParser:
    """The options on every subcommand: --port, --baud, --json, --verbose."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("shared options")
    g.add_argument(
        "--port",
        help="serial port or pyserial URL (/dev/ttyACM0, a pty, socket://, loop://); "
        "auto-detected when omitted (board commands)",
    )
    g.add_argument(
        "--baud", type=int, default=fd.serial_baud(), help=f"baud rate (default {fd.serial_baud()}, the firmware's)"
    )
    g.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    g.add_argument("--verbose", "-v", action="count", default=0, help="more detail (repeatable)")
    return p


def floats(text: str, n: int | None, what: str) -> list[float]:
    """'1, 2; 3' -> [1.0, 2.0, 3.0], exactly n of them when n is given."""
    try:
        vals = [float(t) for t in text.replace(";", ",").split(",") if t.strip()]
    except ValueError:
        raise UserError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if n is not None and len(vals) != n:
        raise UserError(f"{what}: expected {n} numbers, got {len(vals)}")
    return vals


def fmt_matrix(M, digits: int = 7, clean: bool = False) -> str:
    """Rows of a matrix, indented; with clean, rounding noise (|v| < 1e-12 max|M|) shows as 0."""
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy

    M = np.atleast_2d(np.asarray(M, dtype=float))
    if clean:
        M = np.where(np.abs(M) < 1e-12 * max(1e-300, float(np.max(np.abs(M), initial=0.0))), 0.0, M)
    M = M + 0.0
    return "\n".join("    [" + ", ".join(f"{v: .{digits}g}" for v in row) + "]" for row in M)


def emit(args, obj: dict, text: str | list[str]) -> None:
    """One JSON object with --json, else the text (a string or lines)."""
    if getattr(args, "json", False):
        print(json.dumps(obj))
    else:
        print(text if isinstance(text, str) else "\n".join(text))


def writable(path, what: str = "--out"):
    """Checks that ``path`` can be written before long work starts; returns it."""
    import os
    from pathlib import Path

    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise UserError(f"{what} {path}: is a directory; give a file name")
    if not parent.is_dir():
        raise UserError(f"{what} {path}: the folder {parent} does not exist; create it or choose another path")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise UserError(f"{what} {path}: not writable; choose another path")
    existed = p.exists()
    try:  # the real test (root passes os.access, /proc refuses anyway)
        with open(p, "a"):
            pass
    except OSError as e:
        raise UserError(f"{what} {path}: not writable ({e.strerror}); choose another path") from None
    if not existed:
        p.unlink()
    return path


def stdout_is_terminal() -> bool:
    return sys.stdout.isatty()


def open_board(args, check: bool = True):
    """A client on ``args.port`` (``args.baud``, ``args.timeout``) that has said HELLO; with ``check`` the board
    must speak this host's protocol and parameter table (a :class:`host.errors.ProtocolMismatch` otherwise)."""
    from host.link.client import Client

    c = Client(args.port, baud=args.baud, timeout=getattr(args, "timeout", 1.0))
    try:
        c.hello(check=check, attempts=3)
    except BaseException:
        c.close()
        raise
    return c
