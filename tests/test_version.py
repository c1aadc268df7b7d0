"""One home for the version: firmware/src/core.h's CORE_FW_VERSION_MAJOR/MINOR/PATCH.

The package's version is built from it (pyproject.toml's [tool.hatch.version] runs hatch_build.py's
core_version()), so the installed metadata, host.__version__ and what `pendulum --version` prints must all
be core.h's. A failure here after a version bump in core.h means the installed package is older than the
tree: re-run `make setup` (it re-installs when the CORE_FW_VERSION_* lines change)."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import host
from host.firmware import defs as fd

ROOT = Path(__file__).resolve().parent.parent


def core_version() -> str:
    d = fd.core_defines()
    return ".".join(str(int(d[f"CORE_FW_VERSION_{part}"])) for part in ("MAJOR", "MINOR", "PATCH"))


def test_installed_metadata_is_core_h_version():
    assert importlib.metadata.version("pendulum-host") == core_version()


def test_host_version_is_core_h_version():
    assert host.__version__ == core_version()


def test_build_reads_the_same_version_as_the_host():
    # hatch_build.py's own reader (what the build evaluates) against host.firmware's
    text = (ROOT / "hatch_build.py").read_text()
    assert 'CORE_H = Path(__file__).resolve().parent / "firmware" / "src" / "core.h"' in text
    pattern = re.search(r'rf"(\^#define[^"]+)"', text)
    assert pattern is not None
    core_h = (ROOT / "firmware" / "src" / "core.h").read_text()
    got = []
    for part in ("MAJOR", "MINOR", "PATCH"):
        m = re.search(pattern.group(1).replace("{part}", part), core_h, re.MULTILINE)
        assert m is not None, part
        got.append(m.group(1))
    assert ".".join(got) == core_version()


def test_pyproject_has_no_version_of_its_own():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project.get("dynamic", [])


def test_no_version_literal_in_the_tests():
    # the version is written in core.h only: a test compares against it, not against a copy
    literal = re.compile(r"""["']""" + re.escape(core_version()) + r"""["']""")
    offenders = [p.name for p in (ROOT / "tests").rglob("*.py") if literal.search(p.read_text())]
    assert offenders == []
