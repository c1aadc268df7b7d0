"""Tuning while it balances: ``pendulum get`` (the board's current values) and ``pendulum set NAME=VALUE...``
(all or none, read back; LIVE parameters also while ARMED/RUNNING).  ``pendulum flash --live FILE`` and
``pendulum params --port`` are the whole-file and side-by-side views (host.cli.board, host.cli.design).
"""

from __future__ import annotations

import argparse
import difflib

from host.cli.common import emit, open_board
from host.errors import UserError
from host.firmware import defs as fd
from host.files import paramfile
from host.procedures import session


_open = open_board


def _param(name: str) -> fd.Param:
    table = fd.params_by_name()
    p = table.get(name)
    if p is None:
        close = difflib.get_close_matches(name, table, n=3)
        raise UserError(
            f"unknown parameter {name!r}"
            + (f" (did you mean {', '.join(close)}?)" if close else "")
            + "; pendulum params lists them"
        )
    return p


def cmd_get(args) -> int:
    ps = [_param(n) for n in args.names] if args.names else list(fd.load_params())
    with _open(args) as c:
        values = c.get_params([p.id for p in ps])
        state = c.status().state_name
    lines = [f"# board on {args.port or c.url}, state {state}: current values (TOML: pendulum flash reads it)"]
    for p in ps:
        lines.append(
            f"{p.name:<20} = {paramfile.fmt_value(p, values[p.name]):<14} # {p.unit}{', LIVE' if p.live else ''}"
        )
    emit(args, {"port": c.url, "state": state, "values": values}, lines)
    return 0


def parse_assignments(items: list[str]) -> dict:
    """['k_x=-70', 'u_max=25'] -> {'k_x': -70.0, 'u_max': 25.0}, names and ranges checked against the table."""
    raw: dict = {}
    for item in items:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name or not text.strip():
            raise UserError(f"{item!r}: expected NAME=VALUE, e.g. k_x=-70")
        _param(name)
        try:
            raw[name] = float(text)
        except ValueError:
            raise UserError(f"{item!r}: {text!r} is not a number") from None
    return paramfile.validate(raw)


def cmd_set(args) -> int:
    values = parse_assignments(args.assignments)
    with _open(args) as c:
        rep = session.flash(c, values, save=args.save, live=True)
    table = fd.params_by_name()
    lines = []
    for n in values:
        if n in rep["changed"]:
            a, b = rep["changed"][n]
            lines.append(f"{n}: {paramfile.fmt_value(table[n], a)} -> {paramfile.fmt_value(table[n], b)}")
        else:
            lines.append(f"{n}: {paramfile.fmt_value(table[n], values[n])} (unchanged)")
    lines.append(
        f"set {rep['written']} parameter(s) on {rep['port']} while {rep['state']}, read back identical; "
        + ("saved to EEPROM" if rep["saved"] else "RAM only until power-off (--save to keep)")
    )
    emit(args, rep, lines)
    return 0


def register(sub, shared) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser(
        "get",
        parents=[shared],
        formatter_class=fmt,
        help="the board's current parameter values (not the table's defaults)",
        description="Read parameters from the board (GET_PARAM), every one or the NAMEs given. "
        "The text output is a parameter file: redirect it to keep the board's set.",
        epilog="examples:\n  pendulum get --port /tmp/pendulum k_x k_theta\n"
        "  pendulum get --port /tmp/pendulum > board.toml      # all of them, flashable",
    )
    p.add_argument(
        "names", nargs="*", metavar="NAME", help="parameter names (default: all; pendulum params lists them)"
    )
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for each reply (default 1)")
    p.set_defaults(handler=cmd_get)

    p = sub.add_parser(
        "set",
        parents=[shared],
        formatter_class=fmt,
        help="change parameters on the board, all or none, read back (LIVE ones while RUNNING)",
        description="Set parameters on the board and read every one back. All or none: if the "
        "board refuses one (range, a cross-parameter rule), nothing changes and the "
        "reason is named. While ARMED or RUNNING only LIVE parameters can change "
        "(pendulum params shows which: gains, limits, capture window, u_max, ...); "
        "the others are refused with the reason and nothing changes. Values live in "
        "RAM until --save (only while IDLE: saving stops the loop).",
        epilog="examples:\n"
        "  pendulum set --port /tmp/pendulum k_x=-70 k_xdot=-140   # while it balances\n"
        "  pendulum set --port /tmp/pendulum u_max=25 --save       # IDLE: keep it in EEPROM",
    )
    p.add_argument("assignments", nargs="+", metavar="NAME=VALUE")
    p.add_argument("--save", action="store_true", help="also write the parameters to EEPROM (IDLE only)")
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for each reply (default 1)")
    p.set_defaults(handler=cmd_set)
