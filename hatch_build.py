"""Hatchling build hook: the firmware files the host reads at run time travel in the wheel.

firmware/ stays their one home; a regular wheel gets copies under host/_firmware/ (the mapping is
pyproject.toml's [tool.hatch.build.targets.wheel.hooks.custom] firmware table). An editable install
gets none: it runs from the checkout, whose own firmware/ host.firmware reads.
"""
from hatchling.builders.hooks.plugin.interface import BuildHookInterface


class FirmwareFiles(BuildHookInterface):
    def initialize(self, version, build_data):
        if version == "editable":
            return
        build_data["force_include"].update(self.config.get("firmware", {}))
