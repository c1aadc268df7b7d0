"""Hatchling build hook: the firmware files the host reads at run time travel in the wheel.

firmware/ stays their one home; a regular wheel gets copies under host/_firmware/ (the mapping is
pyproject.toml's [tool.hatch.build.targets.wheel.hooks.custom] firmware table). An editable install
gets none: it runs from the checkout, whose own firmware/ host.firmware reads.
"""
import re
from pathlib import Path

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

CORE_H = Path(__file__).resolve().parent / "firmware" / "src" / "core.h"


def core_version(core_h: Path = CORE_H) -> str:
    """The package's version: the firmware's CORE_FW_VERSION_MAJOR.MINOR.PATCH in core.h, its one home
    (pyproject.toml's [tool.hatch.version] evaluates this)."""
    text = core_h.read_text()
    parts = []
    for part in ("MAJOR", "MINOR", "PATCH"):
        m = re.search(rf"^#define\s+CORE_FW_VERSION_{part}\s+(\d+)\b", text, re.MULTILINE)
        if m is None:
            raise ValueError(f"{core_h}: no #define CORE_FW_VERSION_{part} <number>")
        parts.append(m.group(1))
    return ".".join(parts)


class FirmwareFiles(BuildHookInterface):
    def initialize(self, version, build_data):
        if version == "editable":
            return
        build_data["force_include"].update(self.config.get("firmware", {}))
