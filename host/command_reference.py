"""docs/commands.md: every ``pendulum`` subcommand's ``--help``, generated from the parser itself.

    python -m host.command_reference            # rewrite docs/commands.md
    python -m host.command_reference --check    # exit 1 when it is stale (tests/test_command_reference.py)

The parser (:func:`host.bench.build_parser`) is the one home of the options; the page is its ``--help``
text at a fixed width, so the reference cannot drift from what the program accepts.
"""

from __future__ import annotations

import argparse
import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from host.bench import GROUPS, build_parser

DOC = Path(__file__).resolve().parents[1] / "docs" / "commands.md"
WIDTH = 110  # argparse wraps to $COLUMNS: fixed here, so the page is the same on every terminal

HEADER = """# Command reference

Every `pendulum` subcommand's `--help`, in the order `pendulum --help` lists them. This page is
generated from the program's own parser (`python -m host.command_reference`; a test fails when it
is stale), so it is exactly what this version accepts. How the commands fit together is in
[usage.md](usage.md); the options every board command shares (`--port`, `--baud`, `--json`,
`--verbose`) are listed under each.
"""


@contextmanager
def _columns(width: int) -> Iterator[None]:
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # argparse keeps its subcommands only here
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def render() -> str:
    """The whole page: the top-level help, then one section per subcommand."""
    with _columns(WIDTH):
        parser = build_parser()
        subs = _subparsers(parser)
        parts = [HEADER, "## pendulum\n", "```text\n" + parser.format_help().rstrip() + "\n```\n"]
        for name, sub in subs.items():
            sub.prog = f"pendulum {name}"
            parts.append(f"## pendulum {name}\n")
            parts.append("```text\n" + sub.format_help().rstrip() + "\n```\n")
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="exit 1 when docs/commands.md is stale")
    a = ap.parse_args(argv)
    text = render()
    if a.check:
        if not DOC.exists() or DOC.read_text() != text:
            print(f"{DOC} is stale: run python -m host.command_reference", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(text)
    print(f"wrote {DOC} ({len(GROUPS)} groups)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
