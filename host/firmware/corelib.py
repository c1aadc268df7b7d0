"""The firmware core, compiled natively and loaded through ctypes.

The simulated board runs the firmware's own C++ (``firmware/src`` less ``main.cpp`` and the
AVR layer: the same files PlatformIO's ``native`` env builds) plus ``host/firmware/csrc/sim_hw.cpp``,
the simulated encoder. :func:`build` compiles them with the machine's C++ compiler; PlatformIO is
not needed. In a checkout the library is ``build/sim/libpendulum_core.so``, rebuilt by the set-up
and whenever a source is newer than it. An installed package (no checkout) compiles its copy of the
sources on first use into the user's cache, ``$XDG_CACHE_HOME/pendulum/core-<hash>/`` (else
``~/.cache/pendulum/...``), keyed by a hash of the sources and flags, so a new version builds anew.

Each :class:`CoreLib` loads its own copy of the library (the core keeps static state, one
board per process image), so several simulated boards can live in one Python process.
"""

from __future__ import annotations

import configparser
import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

from host.firmware import FIRMWARE_DIR as FIRMWARE, FIRMWARE_SRC as SRC, IS_CHECKOUT, REPO_ROOT as REPO
from host.cache import cache_dir
from host.errors import CoreBuildError

SIM_SRC = Path(__file__).resolve().parent / "csrc"
LIBRARY_NAME = "libpendulum_core.so"
CHECKOUT_BUILD_DIR = REPO / "build" / "sim"

# -Werror in a checkout only: a user's newer compiler may warn where ours does not.
CXXFLAGS = ["-std=gnu++17", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra"] + (["-Werror"] if IS_CHECKOUT else [])


def _native_excludes() -> set[str]:
    """The files PlatformIO's native env leaves out (its build_src_filter's -<...> entries)."""
    ini = configparser.ConfigParser()
    ini.read(FIRMWARE / "platformio.ini")
    filt = ini.get("env:native", "build_src_filter", fallback="+<*> -<main.cpp> -<hal/hal_avr.cpp>")
    return {tok[2:-1] for tok in filt.split() if tok.startswith("-<")}


def core_sources() -> list[Path]:
    excluded = _native_excludes()
    files = [p for p in sorted(SRC.rglob("*.cpp")) if p.relative_to(SRC).as_posix() not in excluded]
    return files + sorted(SIM_SRC.glob("*.cpp"))


def _headers() -> list[Path]:
    return sorted(SRC.rglob("*.h")) + sorted(SRC.rglob("*.def")) + sorted(SIM_SRC.glob("*.h"))


@lru_cache(maxsize=None)
def sources_hash() -> str:
    """A hash of everything that goes into the library: each source's path and bytes, and the flags."""
    h = hashlib.sha256(repr(CXXFLAGS).encode())
    for path in core_sources() + _headers():
        base = SRC if path.is_relative_to(SRC) else SIM_SRC.parent
        h.update(path.relative_to(base).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def build_dir() -> Path:
    """Where the library is built: build/sim in a checkout, else the user's cache (one dir per source hash)."""
    return CHECKOUT_BUILD_DIR if IS_CHECKOUT else cache_dir() / f"core-{sources_hash()}"


def library_path() -> Path:
    return build_dir() / LIBRARY_NAME


# In a checkout, the library's fixed path (tests and the set-up print it).
BUILD_DIR = CHECKOUT_BUILD_DIR
LIBRARY = CHECKOUT_BUILD_DIR / LIBRARY_NAME


def needs_build() -> bool:
    library = library_path()
    if not library.exists():
        return True
    if not IS_CHECKOUT:  # the directory's name is the sources' hash: present means current
        return False
    built = library.stat().st_mtime
    return any(p.stat().st_mtime > built for p in core_sources() + _headers())


def find_compiler() -> str:
    """$CXX, else g++, else c++; a one-line CoreBuildError naming what is missing when there is none."""
    want = os.environ.get("CXX")
    if want:
        found = shutil.which(want)
        if not found:
            raise CoreBuildError(
                f"the C++ compiler CXX={want} was not found; the simulated board needs it to "
                "compile the firmware core once (install it, or unset CXX to use g++)"
            )
        return found
    found = shutil.which("g++") or shutil.which("c++")
    if not found:
        raise CoreBuildError(
            "no C++ compiler found (g++ or c++, or $CXX): the simulated board compiles the "
            "firmware core once and needs one -- install g++ (Debian/Ubuntu: apt-get install g++)"
        )
    return found


# The library found current once in this process: a reach sweep creates hundreds of boards, and checking every
# source's mtime for each took longer than the rest of the board's creation. A process that outlives an edit of
# the core's sources (none of the bench's commands do) needs build(force=True).
_checked_current: Path | None = None


def build(force: bool = False, quiet: bool = True) -> Path:
    """Compiles the core into :func:`library_path` if it is missing or stale; returns its path."""
    global _checked_current
    library = library_path()
    if not force and (library == _checked_current or not needs_build()):
        _checked_current = library
        return library
    cxx = find_compiler()
    out_dir = library.parent
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkstemp(dir=out_dir, suffix=".so")[1])
    except OSError as e:
        raise CoreBuildError(
            f"cannot write the simulated board's core library into {out_dir} ({e.strerror}); "
            "set XDG_CACHE_HOME to a writable directory"
        ) from None
    if not IS_CHECKOUT:  # a few seconds, once per installed version: say why the first start waits
        print(
            f"pendulum: compiling the firmware core for the simulated board (once) into {out_dir}",
            file=sys.stderr,
            flush=True,
        )
    cmd = [cxx, *CXXFLAGS, f"-I{SRC}", f"-I{SRC / 'hal'}", *map(str, core_sources()), "-o", str(tmp)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise CoreBuildError("building the firmware core failed:\n" + res.stderr[-4000:])
    tmp.replace(library)  # atomic: a concurrent loader never sees half a library
    _checked_current = library
    if not quiet:
        print(f"built {library}")
    return library


class CoreInputs(ctypes.Structure):
    _fields_ = [
        ("gray_port", ctypes.c_uint8),
        ("switches", ctypes.c_uint8),
        ("overrun", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8),
        ("last_step_us", ctypes.c_uint16),
    ]


class CoreOutputs(ctypes.Structure):
    _fields_ = [
        ("dac_word", ctypes.c_uint16),
        ("dac_code", ctypes.c_uint16),
        ("direction", ctypes.c_uint8),
        ("drive_enable", ctypes.c_uint8),
        ("lamps", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8),
    ]


class CoreSnapshot(ctypes.Structure):
    _fields_ = [
        ("tick", ctypes.c_uint32),
        ("x", ctypes.c_float),
        ("xdot", ctypes.c_float),
        ("theta", ctypes.c_float),
        ("thetadot", ctypes.c_float),
        ("u", ctypes.c_float),
        ("quad_count", ctypes.c_int32),
        ("gray_raw", ctypes.c_uint8),
        ("gray_code", ctypes.c_uint8),
        ("state", ctypes.c_uint8),
        ("fault", ctypes.c_uint8),
        ("fault_mask", ctypes.c_uint16),
        ("sensor_ok", ctypes.c_uint8),
        ("params_defaulted", ctypes.c_uint8),
        ("step_us", ctypes.c_uint16),
        ("step_us_max", ctypes.c_uint16),
        ("overruns", ctypes.c_uint16),
        ("quad_illegal", ctypes.c_uint16),
        ("rx_ok", ctypes.c_uint16),
        ("rx_crc_errors", ctypes.c_uint16),
        ("rx_cobs_errors", ctypes.c_uint16),
        ("rx_overflows", ctypes.c_uint16),
        ("rx_too_short", ctypes.c_uint16),
        ("nacks_sent", ctypes.c_uint16),
        ("tx_dropped", ctypes.c_uint16),
    ]


def _header_constants() -> dict[str, int]:
    """core.h's CORE_IN_* / CORE_LAMP_* / CORE_BOOT_* bits and hal.h's HAL_EEPROM_SIZE, read from the
    headers themselves (their only home)."""
    import re

    text = (SRC / "core.h").read_text() + (SRC / "hal" / "hal.h").read_text()
    out = {name: 1 << int(bit) for name, bit in re.findall(r"\b(CORE_\w+)\s*=\s*1u\s*<<\s*(\d+)", text)}
    out.update({name: int(v) for name, v in re.findall(r"#define\s+(HAL_EEPROM_SIZE)\s+(\d+)u?", text)})
    return out


_CONSTANTS = _header_constants()
IN_LIMIT_NEG = _CONSTANTS["CORE_IN_LIMIT_NEG"]
IN_LIMIT_POS = _CONSTANTS["CORE_IN_LIMIT_POS"]
IN_BTN_JOG_NEG = _CONSTANTS["CORE_IN_BTN_JOG_NEG"]
IN_BTN_JOG_POS = _CONSTANTS["CORE_IN_BTN_JOG_POS"]
IN_BTN_ZERO = _CONSTANTS["CORE_IN_BTN_ZERO"]
IN_BTN_ARM = _CONSTANTS["CORE_IN_BTN_ARM"]
IN_BTN_STOP = _CONSTANTS["CORE_IN_BTN_STOP"]
BOOT_WATCHDOG_RESET = _CONSTANTS["CORE_BOOT_WATCHDOG_RESET"]
EEPROM_SIZE = _CONSTANTS["HAL_EEPROM_SIZE"]


class CoreLib:
    """One instance of the firmware core (its own copy of the shared library)."""

    def __init__(self) -> None:
        path = build()
        # dlopen shares a library loaded twice by the same path; a private copy gives private statics.
        self._dir = tempfile.TemporaryDirectory(prefix="pendulum-core-")
        private = Path(self._dir.name) / LIBRARY_NAME
        shutil.copy2(path, private)
        lib = ctypes.CDLL(str(private))
        self._lib = lib
        for name, res, args in [
            ("core_init", None, [ctypes.c_uint8]),
            ("core_tick", None, [ctypes.POINTER(CoreInputs), ctypes.POINTER(CoreOutputs)]),
            ("core_safe_outputs", None, [ctypes.POINTER(CoreOutputs)]),
            ("core_quad_edge", None, [ctypes.c_uint8]),
            ("core_rx", None, [ctypes.c_char_p, ctypes.c_uint16]),
            ("core_tx_pending", ctypes.c_uint16, []),
            ("core_tx_read", ctypes.c_uint16, [ctypes.c_char_p, ctypes.c_uint16]),
            ("core_get_snapshot", None, [ctypes.POINTER(CoreSnapshot)]),
            ("core_param_table_hash", ctypes.c_uint16, []),
            ("hal_native_eeprom", ctypes.POINTER(ctypes.c_uint8), []),
            ("hal_native_eeprom_set_write_budget", None, [ctypes.c_int32]),
            ("sim_quad_reset", None, [ctypes.c_int32]),
            ("sim_quad_move", ctypes.c_uint32, [ctypes.c_int32, ctypes.c_uint32]),
            ("core_background", None, []),
            ("sim_kalman_start_gain", ctypes.c_uint16, [ctypes.POINTER(ctypes.c_float)]),
            (
                "sim_tick",
                ctypes.c_uint16,
                [
                    ctypes.c_int32,
                    ctypes.POINTER(CoreInputs),
                    ctypes.POINTER(CoreOutputs),
                    ctypes.POINTER(CoreSnapshot),
                    ctypes.c_char_p,
                    ctypes.c_uint16,
                ],
            ),
            ("sim_core_sizeof_inputs", ctypes.c_uint32, []),
            ("sim_core_sizeof_outputs", ctypes.c_uint32, []),
            ("sim_core_sizeof_snapshot", ctypes.c_uint32, []),
        ]:
            fn = getattr(lib, name)
            fn.restype = res
            fn.argtypes = args
        for struct, fn in [
            (CoreInputs, lib.sim_core_sizeof_inputs),
            (CoreOutputs, lib.sim_core_sizeof_outputs),
            (CoreSnapshot, lib.sim_core_sizeof_snapshot),
        ]:
            if ctypes.sizeof(struct) != fn():
                raise CoreBuildError(f"{struct.__name__} does not match core.h ({ctypes.sizeof(struct)} != {fn()})")
        self._in = CoreInputs()
        self._out = CoreOutputs()
        self._tx = ctypes.create_string_buffer(4096)

    # -- EEPROM as a byte array
    def eeprom(self) -> bytes:
        return ctypes.string_at(self._lib.hal_native_eeprom(), EEPROM_SIZE)

    def load_eeprom(self, image: bytes) -> None:
        if len(image) != EEPROM_SIZE:
            raise ValueError(f"EEPROM image must be {EEPROM_SIZE} bytes, got {len(image)}")
        ctypes.memmove(self._lib.hal_native_eeprom(), image, EEPROM_SIZE)

    def set_eeprom_write_budget(self, writes: int) -> None:
        self._lib.hal_native_eeprom_set_write_budget(writes)

    # -- the core's surface
    def init(self, boot_flags: int = 0) -> None:
        self._lib.core_init(boot_flags)

    def tick(self, gray_port: int, switches: int = 0, overrun: bool = False, last_step_us: int = 0) -> CoreOutputs:
        self._in.gray_port = gray_port & 0xFF
        self._in.switches = switches & 0xFF
        self._in.overrun = 1 if overrun else 0
        self._in.last_step_us = max(0, min(0xFFFF, int(last_step_us)))
        self._lib.core_tick(ctypes.byref(self._in), ctypes.byref(self._out))
        self._lib.core_background()  # as the board's main loop: the step, then the work between ticks
        return self._out

    def safe_outputs(self) -> CoreOutputs:
        out = CoreOutputs()
        self._lib.core_safe_outputs(ctypes.byref(out))
        return out

    def rx(self, data: bytes) -> None:
        for i in range(0, len(data), 0xFFFF):
            chunk = data[i : i + 0xFFFF]
            self._lib.core_rx(chunk, len(chunk))

    def tx(self, max_bytes: int = 4096) -> bytes:
        n = self._lib.core_tx_read(self._tx, min(max_bytes, len(self._tx)))
        return self._tx.raw[:n]

    def tx_pending(self) -> int:
        return self._lib.core_tx_pending()

    def snapshot(self) -> CoreSnapshot:
        snap = CoreSnapshot()
        self._lib.core_get_snapshot(ctypes.byref(snap))
        return snap

    def param_table_hash(self) -> int:
        return self._lib.core_param_table_hash()

    def tick_moved(
        self, target: int, gray_port: int, switches: int, tx_max: int, last_step_us: int = 0
    ) -> tuple[CoreOutputs, CoreSnapshot, bytes]:
        """One simulated tick in one call: :meth:`quad_move` to ``target``, :meth:`tick`, :meth:`snapshot`, then
        :meth:`tx` of up to ``tx_max`` bytes (0: none), in that order; returns the outputs, the snapshot and the
        bytes. ``last_step_us``: the previous step's duration as the platform measured it (the core's delay)."""
        self._in.gray_port = gray_port & 0xFF
        self._in.switches = switches & 0xFF
        self._in.overrun = 0
        self._in.last_step_us = max(0, min(0xFFFF, int(last_step_us)))
        snap = CoreSnapshot()
        n = self._lib.sim_tick(
            int(target),
            ctypes.byref(self._in),
            ctypes.byref(self._out),
            ctypes.byref(snap),
            self._tx,
            min(tx_max, len(self._tx)),
        )
        return self._out, snap, self._tx.raw[:n] if n else b""

    def kalman_start_gain(self) -> tuple[int, list[list[float]]]:
        """The observer's time-varying start as the next RUNNING step finds it: how many gains the firmware has
        computed, and the latest (4 x 2, obs_l00's order; zeros when none)."""
        buf = (ctypes.c_float * 8)()
        ready = self._lib.sim_kalman_start_gain(buf)
        return ready, [[buf[2 * i], buf[2 * i + 1]] for i in range(4)]

    # -- simulated encoder
    def quad_reset(self, count: int = 0) -> None:
        self._lib.sim_quad_reset(count)

    def quad_move(self, target: int, skip_every: int = 0) -> int:
        return self._lib.sim_quad_move(int(target), skip_every)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m host.firmware.corelib", description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = ap.parse_args(argv)
    try:
        build(force=args.force, quiet=False)
    except CoreBuildError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
