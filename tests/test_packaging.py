"""The host as a real package (issue 21, item 1): a wheel or ``pip install .`` runs every command without a checkout.

* fast: pyproject.toml's firmware table (force-included by hatch_build.py) carries every firmware file the
  runtime reads (recorded from the runtime itself, not listed by hand) to where host.firmware looks for it
  outside a checkout; a copy of the package outside the repository reads the packaged tables and builds its
  core into the user's cache; a missing compiler is one line naming it.
* slow: the wheel built from this tree lists every host/**/*.py, every data file of host/ and every
  firmware file the runtime reads (byte-identical copies); installed into a fresh venv it runs
  ``pendulum gains --no-reach``, ``pendulum identify --help``, a lockstep ``pendulum sim`` and
  ``pendulum status`` against a simulated board, from a directory outside the repository.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import time
import tomllib
import zipfile
from pathlib import Path

import pytest

from host.errors import CoreBuildError
from host.firmware import FIRMWARE_DIR, IS_CHECKOUT, PACKAGED_FIRMWARE_DIR, corelib
from host.firmware import defs as fd

ROOT = Path(__file__).resolve().parents[1]
HOST = ROOT / "host"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PACKAGED = PACKAGED_FIRMWARE_DIR.relative_to(HOST.parent).as_posix()  # host/_firmware


def _host_files() -> set[str]:
    """Every file of the host/ tree a wheel must carry: the .py modules and their data (no caches)."""
    return {
        p.relative_to(ROOT).as_posix()
        for p in HOST.rglob("*")
        if p.is_file()
        and "__pycache__" not in p.parts
        and p.suffix not in (".pyc", ".pyo")
        and not p.is_relative_to(PACKAGED_FIRMWARE_DIR)
    }


def runtime_firmware_files() -> set[Path]:
    """The firmware files the runtime reads: what host.firmware.defs' loaders open (recorded), the core's
    sources and headers the simulated board compiles, and platformio.ini (the native env's source filter)."""
    assert IS_CHECKOUT, "run from the repository"
    read: set[Path] = set()
    real = fd._read

    def recording(path: Path) -> str:
        read.add(Path(path))
        return real(path)

    loaders = [
        fd.load_params,
        fd.load_rules,
        fd.stop_categories,
        fd.load_protocol,
        fd.motion_states,
        fd.core_defines,
        fd.serial_baud,
    ]
    for f in loaders:
        f.cache_clear()
    fd._read = recording
    try:
        for f in loaders:
            f()
    finally:
        fd._read = real
        for f in loaders:
            f.cache_clear()
    files = read | {p for p in corelib.core_sources() + corelib._headers() if p.is_relative_to(FIRMWARE_DIR)}
    files |= {FIRMWARE_DIR / "platformio.ini", FIRMWARE_DIR / "src" / "hal" / "hal.h"}
    assert {"param_table.def", "protocol_defs.def", "core.h", "main.cpp", "supervisor.h"} <= {p.name for p in files}
    return files


def _packaged_name(path: Path) -> str:
    return f"{PACKAGED}/{path.relative_to(FIRMWARE_DIR).as_posix()}"


# ---------------------------------------------------------------- fast


def test_wheel_config_ships_host_tree_and_every_firmware_file_the_runtime_reads():
    wheel = PYPROJECT["tool"]["hatch"]["build"]["targets"]["wheel"]
    assert wheel["packages"] == ["host"]  # the whole tree: every subpackage, found, not listed
    forced = wheel["hooks"]["custom"]["firmware"]  # hatch_build.py force-includes it into a regular wheel
    for path in sorted(runtime_firmware_files()):
        rel = path.relative_to(ROOT).as_posix()
        sources = [s for s in forced if rel == s or rel.startswith(s.rstrip("/") + "/")]
        assert sources, f"{rel} is read at run time but not force-included into the wheel"
        src = max(sources, key=len)
        assert forced[src] + rel[len(src) :] == _packaged_name(path), (rel, forced[src])
    sdist = PYPROJECT["tool"]["hatch"]["build"]["targets"]["sdist"]["include"]
    for src in [*forced, "hatch_build.py"]:  # a wheel built from the sdist finds them, too
        assert "/" + src in sdist, src


def test_a_copy_outside_a_checkout_reads_the_packaged_tables(tmp_path):
    """host/ copied elsewhere with firmware/ as the wheel lays it out: the tables come from host/_firmware,
    and the core would be built into the user's cache, not into a build/ that is not there."""
    site = tmp_path / "site"
    shutil.copytree(HOST, site / "host", ignore=shutil.ignore_patterns("__pycache__", "_firmware"))
    for path in runtime_firmware_files():
        dest = site / _packaged_name(path)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, dest)
    code = (
        "import host.firmware as f, host.firmware.defs as fd, host.firmware.corelib as c\n"
        "print(f.IS_CHECKOUT, f.FIRMWARE_SRC, fd.table_hash(), fd.serial_baud(), fd.TICK_S, c.library_path())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(site), XDG_CACHE_HOME=str(tmp_path / "cache"))
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    checkout, src, table_hash, baud, tick, lib = out.stdout.split()
    assert checkout == "False"
    assert Path(src) == site / PACKAGED / "src"
    assert (int(table_hash), int(baud), float(tick)) == (fd.table_hash(), fd.serial_baud(), fd.TICK_S)
    assert Path(lib).parent.parent == tmp_path / "cache" / "pendulum"
    assert re.fullmatch(r"core-[0-9a-f]{16}", Path(lib).parent.name), lib  # keyed by the sources' hash


def test_no_compiler_is_one_line_naming_it(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))  # no g++, no c++
    monkeypatch.delenv("CXX", raising=False)
    with pytest.raises(CoreBuildError) as e:
        corelib.find_compiler()
    assert "\n" not in str(e.value) and "g++" in str(e.value)
    monkeypatch.setenv("CXX", "no-such-c++")
    with pytest.raises(CoreBuildError) as e:
        corelib.find_compiler()
    assert "\n" not in str(e.value) and "CXX=no-such-c++" in str(e.value)


# ---------------------------------------------------------------- slow: the wheel itself


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel of this tree: ``python -m build`` (sdist, then the wheel from it) when the build package
    is installed, else ``pip wheel``."""
    out = tmp_path_factory.mktemp("dist")
    try:
        importlib.metadata.distribution("build")  # not find_spec: the repository's build/ would answer
        cmd = [sys.executable, "-m", "build", "--outdir", str(out), str(ROOT)]
    except importlib.metadata.PackageNotFoundError:
        cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run(cmd, cwd=out, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    (whl,) = out.glob("*.whl")
    return whl


@pytest.mark.slow
def test_wheel_lists_the_source_tree(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        missing = sorted(_host_files() - names)
        assert not missing, f"host files not in the wheel: {missing}"
        for path in runtime_firmware_files():
            name = _packaged_name(path)
            assert name in names, f"{path.relative_to(ROOT)} not in the wheel as {name}"
            assert z.read(name) == path.read_bytes(), f"{name} is not a copy of {path.relative_to(ROOT)}"
        (entry,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
        assert "pendulum = host.bench:main" in z.read(entry).decode()
    assert all(n.startswith(("host/", "pendulum_host-")) for n in names), sorted(names)


def _fresh_venv(tmp_path: Path, wheel: Path) -> Path:
    """A venv with nothing but the wheel (--no-deps); its dependencies come from the dev venv's site-packages,
    appended to sys.path (a plain path line: the dev venv's own .pth files, its editable install among them,
    are not run)."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", "--no-index", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    site = Path(
        subprocess.run(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "zz_dev_venv_deps.pth").write_text("".join(f"{d}\n" for d in sorted(deps)))
    return venv


KERNELS_COMPILED = (
    "from host.model import plant_kernel; from host.identify import kernels; "
    "print(plant_kernel.compiled(), kernels.compiled())"
)


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
@pytest.mark.slow
def test_installed_wheel_runs_every_command_outside_the_repo(wheel, tmp_path):
    venv = _fresh_venv(tmp_path, wheel)
    pendulum = str(venv / "bin" / "pendulum")
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "CXX")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")

    def run(*args, timeout=180, **kw):
        return subprocess.run(
            [pendulum, *args], cwd=work, env=kw.pop("env", env), capture_output=True, text=True, timeout=timeout, **kw
        )

    where = subprocess.run(
        [str(venv / "bin" / "python"), "-c", "import host, host.firmware as f; print(host.__file__, f.IS_CHECKOUT)"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert Path(where[0]).is_relative_to(venv) and where[1] == "False", where

    r = run("gains", "--no-reach")
    assert r.returncode == 0, r.stderr
    assert "saturation check" in r.stdout

    r = run("identify", "--help")
    assert r.returncode == 0 and "usage: pendulum identify" in r.stdout, r.stderr

    # no compiler: the first simulated board says so in one line (and builds nothing)
    r = run("sim", "--lockstep", "--duration", "0.1", env=dict(env, PATH=str(venv / "bin")))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.count("\n") == 1 and "g++" in r.stderr, r.stderr

    # the first board compiles the core into the user's cache, once
    r = run("sim", "--lockstep", "--duration", "2")
    assert r.returncode == 0, r.stderr
    assert "stopped after 2.00 simulated s" in r.stdout + r.stderr
    built = list((tmp_path / "cache" / "pendulum").glob("core-*/libpendulum_core.so"))
    assert len(built) == 1, built
    # the hot loops' C kernels (their sources travel in the wheel) compile into the cache too
    kernels = subprocess.run(
        [str(venv / "bin" / "python"), "-c", KERNELS_COMPILED], cwd=work, env=env, capture_output=True, text=True
    )
    assert kernels.stdout.split() == ["True", "True"] and "pure Python" not in kernels.stderr, kernels
    assert len(list((tmp_path / "cache" / "pendulum").glob("native-*/lib*_kernel.so"))) == 3
    r = run("sim", "--lockstep", "--duration", "0.5")
    assert r.returncode == 0 and "compiling" not in r.stderr, r.stderr

    # a real-time board and a board command against it
    link = work / "board"
    sim = subprocess.Popen(
        [pendulum, "sim", "--link", str(link), "--duration", "60"],
        cwd=work,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while not link.exists():
            assert sim.poll() is None and time.monotonic() < deadline, "the simulated board did not start"
            time.sleep(0.05)
        r = run("status", "--port", str(link), timeout=60)
        assert r.returncode == 0, r.stderr
        assert "firmware" in r.stdout and "state" in r.stdout
    finally:
        sim.terminate()
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()
