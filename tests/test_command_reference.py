"""docs/commands.md is the program's own --help (host/command_reference.py): fresh, and complete."""

from __future__ import annotations

import re

from host.bench import build_parser
from host import command_reference


def test_the_command_reference_is_fresh():
    assert command_reference.main(["--check"]) == 0, "docs/commands.md is stale: python -m host.command_reference"


def test_every_subcommand_has_a_section():
    text = command_reference.DOC.read_text()
    listed = set(re.findall(r"^## pendulum (\S+)$", text, re.M))
    names = set(command_reference._subparsers(build_parser()))
    assert names and listed == names
