#!/usr/bin/env python3
"""Build and run the firmware core's fuzz target (docs/fuzzing.md).

    python firmware/fuzz/fuzz.py build                 # build/fuzz/fuzz_core (clang, libFuzzer + ASan + UBSan)
    python firmware/fuzz/fuzz.py run --seconds 600     # a campaign; new inputs go to build/fuzz/corpus
    python firmware/fuzz/fuzz.py run --runs 20000 --seed 1 --reproducible   # what tests/test_fuzz.py runs
    python firmware/fuzz/fuzz.py seeds DIR             # write the generated seed inputs to DIR
    python firmware/fuzz/fuzz.py merge                 # regenerate firmware/fuzz/corpus (seeds, minimised)
    python firmware/fuzz/fuzz.py coverage              # llvm-cov over the corpora: the core's unreached code

The target links the portable core exactly as PlatformIO's native env builds it: every .cpp
under firmware/src less the native env's build_src_filter exclusions (read from
platformio.ini), with its build_flags (sanitizers, warnings as errors) less the GoogleTest
libraries. The engine is libFuzzer (clang with libclang-rt-14-dev, which tools/provision/setup.sh
installs); where it cannot be built the build fails and says why. --engine standalone (or
FUZZ_ENGINE=standalone), chosen explicitly, builds the same harness with g++ as a random-input
driver without coverage feedback: corpus inputs first, then seeded mutations.
Standard library only: runs from a fresh clone with any Python 3.8+.
"""

from __future__ import annotations

import argparse
import configparser
import functools
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
FIRMWARE = HERE.parent
REPO = FIRMWARE.parent
SRC = FIRMWARE / "src"
HARNESS = HERE / "fuzz_core.cpp"
CORPUS = HERE / "corpus"
GOLDEN = FIRMWARE / "test" / "golden_frames.txt"
BUILD = REPO / "build" / "fuzz"
MAX_LEN = 4096


# ----------------------------------------------------------------------------- build


def _native_env() -> tuple[set[str], list[str]]:
    ini = configparser.ConfigParser()
    ini.read(FIRMWARE / "platformio.ini")
    filt = ini.get("env:native", "build_src_filter", fallback="+<*> -<main.cpp> -<hal/hal_avr.cpp>")
    excluded = {tok[2:-1] for tok in filt.split() if tok.startswith("-<")}
    flags = ini.get("env:native", "build_flags", fallback="").split()
    return excluded, flags


def core_sources() -> list[Path]:
    excluded, _ = _native_env()
    return [p for p in sorted(SRC.rglob("*.cpp")) if p.relative_to(SRC).as_posix() not in excluded]


def _compile_flags() -> list[str]:
    _, flags = _native_env()
    out = []
    for f in flags:
        if f.startswith("-l") or f == "-pthread":
            continue  # GoogleTest's libraries: the fuzz target has its own main
        if f.startswith("-I") and not os.path.isabs(f[2:]):
            f = "-I" + str(FIRMWARE / f[2:])  # relative to the PlatformIO project, as pio resolves them
        out.append(f)
    return out


@functools.lru_cache(maxsize=None)
def libfuzzer_problem() -> str | None:
    """Why libFuzzer cannot be built here (None when it can): clang++ and the runtimes of
    -fsanitize=fuzzer,address,undefined (Debian: clang and libclang-rt-14-dev)."""
    cxx = shutil.which("clang++")
    if not cxx:
        return "no clang++ on PATH (Debian: apt-get install clang libclang-rt-14-dev)"
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "p.cpp"
        probe.write_text(
            '#include <stdint.h>\n#include <stddef.h>\nextern "C" int LLVMFuzzerTestOneInput'
            "(const uint8_t *, size_t) { return 0; }\n"
        )
        r = subprocess.run(
            [cxx, "-fsanitize=fuzzer,address,undefined", str(probe), "-o", str(Path(tmp) / "p")],
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            return (
                "clang++ cannot link -fsanitize=fuzzer,address,undefined (Debian: apt-get install "
                "libclang-rt-14-dev, or run tools/provision/setup.sh): " + r.stderr.strip()[-400:]
            )
    return None


def engine_available(engine: str) -> bool:
    if engine == "libfuzzer":
        return libfuzzer_problem() is None
    return bool(shutil.which("g++") or shutil.which("c++"))


def pick_engine(engine: str | None) -> str:
    """libFuzzer unless the standalone driver is asked for (--engine standalone, FUZZ_ENGINE=standalone).
    There is no silent fallback: without libFuzzer the run would lose its coverage feedback."""
    engine = engine or os.environ.get("FUZZ_ENGINE") or "libfuzzer"
    if engine not in ("libfuzzer", "standalone"):
        raise SystemExit(f"fuzz: unknown engine {engine!r} (libfuzzer or standalone)")
    if engine == "libfuzzer":
        problem = libfuzzer_problem()
        if problem:
            raise SystemExit(
                "fuzz: libFuzzer cannot be built: "
                + problem
                + "\nfuzz: the standalone driver (no coverage feedback) runs only when chosen: "
                "--engine standalone or FUZZ_ENGINE=standalone"
            )
    return engine


def target_path(engine: str) -> Path:
    return BUILD / ("fuzz_core" if engine == "libfuzzer" else "fuzz_core_standalone")


def build(engine: str | None = None, quiet: bool = False) -> Path:
    engine = pick_engine(engine)
    out = target_path(engine)
    stamp = BUILD / f"flags-{engine}.txt"
    flags_now = os.environ.get("FUZZ_CXXFLAGS", "")
    inputs = (
        core_sources()
        + [HARNESS]
        + sorted(SRC.rglob("*.h"))
        + sorted(SRC.rglob("*.def"))
        + [FIRMWARE / "platformio.ini"]
    )
    same_flags = stamp.exists() and stamp.read_text() == flags_now
    if out.exists() and same_flags and all(p.stat().st_mtime <= out.stat().st_mtime for p in inputs):
        return out
    BUILD.mkdir(parents=True, exist_ok=True)
    if engine == "libfuzzer":
        cxx = shutil.which("clang++")
        sanitize = ["-fsanitize=fuzzer,address,undefined"]
    else:
        cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
        sanitize = []  # -fsanitize=address,undefined comes from the native flags
    if not cxx:
        raise SystemExit("fuzz: no C++ compiler (install clang, or g++ for the standalone driver)")
    if not quiet:
        print("fuzz: building", out.relative_to(REPO), f"({engine}, {len(core_sources())} core sources)", flush=True)
    tmp = out.with_suffix(".tmp")
    objdir = BUILD / f"obj-{engine}"
    objdir.mkdir(parents=True, exist_ok=True)
    # Coverage instrumentation for the core only: the edges libFuzzer reports are the core's, and
    # the harness's own checks cost no tracing.
    core_cov = ["-fsanitize=fuzzer-no-link"] if engine == "libfuzzer" else []
    # FUZZ_CXXFLAGS: extra flags, e.g. -fno-sanitize=float-cast-overflow to look past a known finding
    extra_flags = os.environ.get("FUZZ_CXXFLAGS", "").split()
    base = [cxx, *_compile_flags(), "-O1", *extra_flags] + (["-DFUZZ_STANDALONE"] if engine != "libfuzzer" else [])
    objs = []
    for src in core_sources() + [HARNESS]:
        obj = objdir / (src.relative_to(FIRMWARE).as_posix().replace("/", "_") + ".o")
        extra = core_cov if src != HARNESS else []
        cmd = [*base, *extra, "-c", str(src), "-o", str(obj)]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            sys.stderr.write(" ".join(cmd) + "\n" + r.stderr[-6000:])
            raise SystemExit("fuzz: build failed")
        objs.append(str(obj))
    link = [cxx, *_compile_flags(), *extra_flags, *sanitize, *objs, "-o", str(tmp)]
    r = subprocess.run(link, capture_output=True, text=True)
    if r.returncode != 0:
        sys.stderr.write(" ".join(link) + "\n" + r.stderr[-6000:])
        raise SystemExit("fuzz: build failed")
    tmp.replace(out)
    stamp.write_text(flags_now)
    return out


# ----------------------------------------------------------------------------- seeds
# The input format is the harness's (fuzz_core.cpp, run_input): one prelude byte, then
# operations, each an opcode byte (o % 8) and its arguments.

OP_RX, OP_FRAME, OP_TICK, OP_QUAD, OP_TX, OP_REBOOT, OP_POWER = 0, 1, 3, 4, 5, 6, 7


def _defs() -> tuple[list[tuple[int, str, str]], dict[str, tuple[int, str, float]]]:
    text = (SRC / "protocol_defs.def").read_text()
    msgs = [(int(i, 16), n, d) for i, n, d in re.findall(r"^MSG\(\s*0x([0-9A-Fa-f]+),\s*(\w+),\s*(\w+),", text, re.M)]
    ptext = (SRC / "param_table.def").read_text()
    params = {}
    for pid, name, typ, default in re.findall(r"^PARAM\(\s*(\d+),\s*(\w+),\s*(\w+),\s*([-+0-9.eE]+)f?,", ptext, re.M):
        params[name] = (int(pid), typ, float(default))
    return msgs, params


def _h2b() -> list[tuple[int, str]]:
    msgs, _ = _defs()
    return [(i, n) for i, n, d in msgs if d == "H2B"]


def _frame_op(name: str, payload: bytes = b"", seq: int = 0x33) -> bytes:
    """An explicit frame: type by its index among the H2B messages, raw payload."""
    names = [n for _, n in _h2b()]
    return bytes([OP_FRAME, names.index(name), seq, 1, len(payload)]) + payload


def _tick(code: int, switches: int = 0, repeat: int = 1, overrun: bool = False) -> bytes:
    mode = ((repeat - 1) % 64) << 2 | (2 if overrun else 0)
    return bytes([OP_TICK, mode, code, switches, 50])


def _value(name: str, value: float) -> bytes:
    _, params = _defs()
    pid, typ, _ = params[name]
    raw = struct.pack("<f", value) if typ == "F32" else struct.pack("<I", int(value))
    return bytes([pid]) + raw


UPRIGHT = 152  # theta_zero_code 152.5: code 152 is 0.0023 rad
IN_LIMIT_NEG, IN_LIMIT_POS, IN_JOG_NEG, IN_JOG_POS, IN_ZERO, IN_ARM, IN_STOP = (1 << b for b in range(7))
TX_ALL = bytes([OP_TX, 0])


def seeds() -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    for line in GOLDEN.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        name, _t, _s, _p, framed = line.split()
        wire = bytes.fromhex(framed)
        out[f"golden-{name}"] = bytes([1, OP_RX, len(wire)]) + wire + TX_ALL
    _, params = _defs()
    first_id = next(iter(params.values()))[0]
    for mid, name in _h2b():
        out[f"msg-{name}"] = bytes([1, OP_FRAME, [n for _, n in _h2b()].index(name), 7, 0]) + bytes(16) + TX_ALL
    out["msg-GET_PARAM-first"] = bytes([1]) + _frame_op("GET_PARAM", bytes([first_id])) + TX_ALL
    # ZERO_CART first: a referenced cart, for firmware that arms only then
    run = _tick(UPRIGHT) + _frame_op("ZERO_CART") + _tick(UPRIGHT) + _frame_op("ARM") + _tick(UPRIGHT, repeat=25)
    out["scenario-run"] = (
        bytes([1])
        + run
        + bytes([OP_QUAD, 0, 200])
        + _tick(UPRIGHT, repeat=10)
        + TX_ALL
        + _frame_op("GET_STATUS")
        + _frame_op("DISARM")
        + _tick(UPRIGHT)
        + TX_ALL
    )
    out["scenario-first-boot"] = (
        bytes([0])
        + _tick(UPRIGHT)
        + _frame_op("CLEAR_FAULT")
        + _frame_op("ZERO_CART")
        + _tick(UPRIGHT)
        + _frame_op("ARM")
        + _tick(UPRIGHT, repeat=25)
        + _frame_op("STOP")
        + _tick(UPRIGHT)
        + TX_ALL
    )
    out["scenario-panel"] = (
        bytes([1])
        + _tick(UPRIGHT, IN_ZERO)
        + _tick(UPRIGHT)
        + _tick(UPRIGHT, IN_ARM)
        + _tick(UPRIGHT, repeat=25)
        + _tick(UPRIGHT, IN_STOP)
        + _tick(UPRIGHT)
        + _tick(UPRIGHT, IN_ARM)
        + _tick(UPRIGHT, IN_ZERO)
        + TX_ALL
    )
    out["scenario-jog"] = (
        bytes([1])
        + _tick(UPRIGHT, IN_JOG_POS, repeat=5)
        + bytes([OP_QUAD, 0x80, 200])
        + _tick(UPRIGHT, IN_JOG_POS, repeat=3)
        + _tick(UPRIGHT, IN_JOG_NEG | IN_LIMIT_NEG)
        + _tick(UPRIGHT, IN_JOG_NEG, repeat=3)
        + TX_ALL
    )
    out["scenario-faults"] = (
        bytes([1])
        + run
        + _tick(UPRIGHT, overrun=True)
        + _tick(UPRIGHT, IN_ARM)
        + _frame_op("CLEAR_FAULT")
        + _frame_op("ARM")
        + _tick(UPRIGHT, IN_LIMIT_POS)
        + _frame_op("CLEAR_FAULT")
        + _frame_op("ARM")
        + _tick(10)
        + _frame_op("CLEAR_FAULT")
        + _frame_op("ARM")
        + _tick(UPRIGHT, repeat=25)
        + _tick(UPRIGHT + 70)
        + TX_ALL
    )
    out["scenario-heartbeat"] = (
        bytes([1]) + _frame_op("HEARTBEAT", struct.pack("<H", 50)) + run + _tick(UPRIGHT, repeat=10) + TX_ALL
    )
    out["scenario-telemetry"] = (
        bytes([1])
        + _frame_op("TELEMETRY_CFG", b"\x01")
        + run
        + _tick(UPRIGHT, repeat=40)
        + bytes([OP_TX, 30])
        + _tick(UPRIGHT, repeat=3)
        + TX_ALL
    )
    pairs = _value("k_x", -50.0) + _value("capture_ticks", 3) + _value("u_max", 10.0)
    out["scenario-set-save-cut"] = (
        bytes([1])
        + _frame_op("SET_PARAM", pairs)
        + TX_ALL
        + bytes([OP_POWER])
        + struct.pack("<H", 40)
        + _frame_op("SET_PARAM", _value("k_x", -40.0))
        + bytes([OP_POWER])
        + struct.pack("<H", 260)
        + bytes([OP_POWER | 0x80])
    )
    out["scenario-set-rules"] = (
        bytes([1])
        + _frame_op("SET_PARAM", _value("gray_min_code", 230))
        + _frame_op("SET_PARAM", _value("gray_min_code", 10) + _value("gray_max_code", 250))
        + _frame_op("SET_PARAM", _value("u_max", 40.0))
        + _frame_op("SET_PARAM", struct.pack("<B", 99) + bytes(4))
        + run
        + _frame_op("SET_PARAM", _value("estimator", 0))
        + _frame_op("SET_PARAM", _value("u_max", 5.0))
        + _tick(UPRIGHT + 3, repeat=5)
        + TX_ALL
    )
    # RULE_SUM (cart_soft_limit + soft_limit_margin <= rail_switch_x): refused past the rail by either term, on
    # the edge accepted, a pair that breaks it together refused whole; the CI run's mutations reach it only late
    out["scenario-rule-sum"] = (
        bytes([1])
        + _frame_op("SET_PARAM", _value("cart_soft_limit", 0.44))
        + _frame_op("SET_PARAM", _value("soft_limit_margin", 0.06))
        + _frame_op("SET_PARAM", _value("cart_soft_limit", 0.43))
        + _frame_op("SET_PARAM", _value("soft_limit_margin", 0.03) + _value("cart_soft_limit", 0.40))
        + _frame_op("SET_PARAM", _value("rail_switch_x", 0.42))
        + TX_ALL
    )
    out["scenario-reboot"] = (
        bytes([3])
        + bytes([OP_REBOOT, 0x83, 0x00, 0x00, 0x00, 0x07, 0x00, 0x11, 0x02, 0x02, 0x05])
        + _frame_op("RESTORE_DEFAULTS")
        + TX_ALL
    )
    out["scenario-encoder"] = (
        bytes([1])
        + bytes([OP_QUAD, 2, 2, 0, 3, 1])
        + _tick(UPRIGHT)
        + _frame_op("ARM")
        + bytes([OP_QUAD, 2, 1, 0, 3])
        + _tick(UPRIGHT)
        + TX_ALL
    )
    # commands sent far ahead of reading: replies fill the transmit buffer, frames are held, then lost
    ahead = (
        b"".join(_frame_op("GET_STATUS", seq=i) for i in range(12))
        + _frame_op("HELLO")
        + bytes([OP_RX, 80])
        + bytes(range(1, 81))
    )
    out["scenario-hold"] = bytes([1]) + ahead + bytes([OP_TX, 100]) + ahead + _tick(UPRIGHT) + TX_ALL
    out["scenario-cut-sweep"] = bytes([1]) + b"".join(
        _frame_op("SET_PARAM", _value("k_x", -30.0 - i)) + bytes([OP_POWER]) + struct.pack("<H", b)
        for i, b in enumerate((0, 1, 7, 120, 200, 203, 205, 1000))
    )
    if "HOME" in [n for _, n in _h2b()]:
        # seek the -x switch, back off it, then the cart is carried to x = 0 and rests there
        out["scenario-homing"] = (
            bytes([1])
            + _tick(UPRIGHT)
            + _frame_op("HOME")
            + _tick(UPRIGHT, repeat=5)
            + bytes([OP_QUAD, 1, 40])
            + _tick(UPRIGHT, IN_LIMIT_NEG, repeat=3)
            + bytes([OP_QUAD, 0, 20])
            + _tick(UPRIGHT, repeat=3)
            + bytes([OP_QUAD, 0x80, 139])
            + _tick(UPRIGHT, repeat=40)
            + _frame_op("ARM")
            + _tick(UPRIGHT, repeat=25)
            + TX_ALL
        )
    if "EXCITE" in [n for _, n in _h2b()]:
        # a 2 N step for 0.5 s, a chirp, a PRBS, a fall (signals 0..3), each on a referenced cart
        for sig, name in enumerate(("step", "chirp", "prbs", "fall")):
            amp = 0.0 if sig == 3 else 2.0
            # a PRBS fits at least one bit: f_start >= 1 / duration_s; the chirp at 2 Hz wraps its phase
            f_start = {1: 2.0, 2: 4.0}.get(sig, 0.5)
            payload = bytes([sig]) + struct.pack("<ffff", amp, 0.5, f_start, 2.0)
            out[f"scenario-excite-{name}"] = (
                bytes([1])
                + _tick(UPRIGHT)
                + _frame_op("ZERO_CART")
                + _tick(UPRIGHT)
                + _frame_op("EXCITE", payload)
                + _tick(UPRIGHT, repeat=60)
                + TX_ALL
            )
        # EXCITE's refusals (protocol.md, the payload's checks in order): a chirp with f_start > f_end (field 5),
        # f_end above 10 Hz (5), f_start above 10 Hz (4), a PRBS above 50 bit/s (4), a fall with an amplitude (2)
        refused = [
            (1, 2.0, 3.0, 1.0),
            (1, 2.0, 1.0, 11.0),
            (1, 2.0, 12.0, 12.0),
            (2, 2.0, 60.0, 0.0),
            (3, 1.0, 0.5, 0.0),
        ]
        out["scenario-excite-refused"] = (
            bytes([1])
            + _tick(UPRIGHT)
            + _frame_op("ZERO_CART")
            + _tick(UPRIGHT)
            + b"".join(
                _frame_op("EXCITE", bytes([sig]) + struct.pack("<ffff", amp, 0.5, f0, f1)) + TX_ALL
                for sig, amp, f0, f1 in refused
            )
        )
        # a fall that ends on the angle (|theta| > angle_limit) before its duration
        fall = bytes([3]) + struct.pack("<ffff", 0.0, 2.0, 0.0, 0.0)
        out["scenario-excite-fall-falls"] = (
            bytes([1])
            + _tick(UPRIGHT)
            + _frame_op("ZERO_CART")
            + _tick(UPRIGHT)
            + _frame_op("EXCITE", fall)
            + _tick(UPRIGHT, repeat=5)
            + _tick(UPRIGHT + 40, repeat=3)
            + _tick(UPRIGHT + 70, repeat=3)
            + TX_ALL
        )
    # controlled stops: a moving cart when the run ends (DISARM, STOP, a fault), and commands during BRAKING
    moving = bytes([OP_QUAD, 0, 3])  # 4 counts a tick: 0.02 m/s at 5e-5 m per count, above the rest speed
    drift = (moving + _tick(UPRIGHT)) * 4
    while_braking = (
        _frame_op("DISARM")
        + _frame_op("CLEAR_FAULT")
        + _frame_op("ARM")
        + _frame_op("SAVE_PARAMS")
        + _frame_op("SET_PARAM", _value("k_x", -40.0))
        + _frame_op("SET_PARAM", _value("estimator", 0))
        + _frame_op("ZERO_CART")
        + moving
        + _tick(UPRIGHT)
        + _frame_op("STOP")
        + drift
        + TX_ALL
    )
    out["scenario-braking-disarm"] = (
        bytes([1]) + run + drift + _frame_op("DISARM") + drift + while_braking + _tick(UPRIGHT, repeat=30) + TX_ALL
    )
    out["scenario-braking-fault"] = (
        bytes([1])
        + run
        + drift
        + moving
        + _tick(UPRIGHT, IN_LIMIT_POS)
        + while_braking
        + bytes([OP_QUAD, 0, 40])
        + _tick(UPRIGHT)
        + bytes([OP_QUAD, 2, 1, 0, 3])
        + _tick(UPRIGHT)
        + TX_ALL
    )
    out["scenario-braking-stop"] = (
        bytes([1])
        + run
        + drift
        + _frame_op("STOP")
        + drift
        + _tick(UPRIGHT, repeat=20)
        + _tick(UPRIGHT, IN_ARM)
        + TX_ALL
    )
    out["scenario-jog-release"] = (
        bytes([1])
        + (moving + _tick(UPRIGHT, IN_JOG_POS)) * 5
        + drift
        + _frame_op("DISARM")
        + _tick(UPRIGHT, repeat=10)
        + TX_ALL
    )
    # the predictive soft limit: 0.39 m (inside 0.40) at speed, the stopping point past the limit; then in ARMED
    near = bytes([OP_QUAD, 0x80, 121])  # 7808 counts in one tick: 0.39 m at 5e-5 m per count
    out["scenario-predictive-limit"] = (
        bytes([1])
        + run
        + near
        + _tick(UPRIGHT)
        + TX_ALL
        + _frame_op("CLEAR_FAULT")
        + bytes([OP_QUAD, 0x81, 121])
        + _tick(UPRIGHT, repeat=3)
        + _frame_op("ZERO_CART")
        + _tick(UPRIGHT)
        + _frame_op("ARM")
        + near
        + _tick(UPRIGHT)
        + _tick(UPRIGHT, repeat=3)
        + TX_ALL
    )

    # issue 24's coverage round: the behaviours the seeds above never reached, each a documented path
    def quad(counts: int) -> bytes:  # one run of quadrature steps, + or - (at most 256 a call)
        return bytes([OP_QUAD, 0 if counts > 0 else 1, abs(counts) - 1]) if counts else b""

    def moved(counts_per_tick: list[int], code: int = UPRIGHT, switches: int = 0) -> bytes:
        return b"".join(quad(n) + _tick(code, switches) for n in counts_per_tick)

    def setp(*pairs: tuple[str, float]) -> bytes:
        return _frame_op("SET_PARAM", b"".join(_value(n, v) for n, v in pairs))

    if "HOME" in [n for _, n in _h2b()]:
        # a whole homing run at home_speed (16 counts a tick), the switch 0.05 m from the centre so that the
        # pull-off fits one input: seek, the switch, the locate (off it at a quarter speed), the pull-off to x = 0
        # at the speed loop's pace, rest; then ARM on the reference HOME set. Once on a force drive, once on a
        # speed drive (u is the speed itself), once from a referenced cart that HOME keeps until the locate.
        def homing(extra: bytes) -> bytes:
            return (
                extra
                + setp(("home_switch_x", -0.05))
                + _tick(UPRIGHT)
                + _frame_op("HOME")
                + _tick(UPRIGHT)
                + moved([-16] * 4)
                + moved([-16], switches=IN_LIMIT_NEG)
                + moved([4] * 3, switches=IN_LIMIT_NEG)
                + moved([4])
                + moved([16] * 60 + [10, 6, 3, 2, 1, 1])
                + _tick(UPRIGHT, repeat=14)
                + TX_ALL
                + _frame_op("GET_STATUS")
                + _frame_op("ARM")
                + _tick(UPRIGHT, repeat=25)
                + _frame_op("DISARM")
                + _tick(UPRIGHT, repeat=3)
                + TX_ALL
            )

        out["scenario-homing-full"] = bytes([1]) + homing(setp(("u_comp", 1.0)))  # HOMING never adds u_comp
        out["scenario-homing-speed-drive"] = bytes([1]) + homing(setp(("drive_kind", 1), ("u_max", 0.3)))
        out["scenario-homing-referenced"] = bytes([1]) + homing(_tick(UPRIGHT) + _frame_op("ZERO_CART"))
        # homing's faults (docs "Homing"): OVERSPEED, STALL (commanded, no count for 100 ticks), the travel
        # bound of the seek, a switch stuck closed in the pull-off, the timeout; HOME refused at the +x switch;
        # CART_LIMIT in a referenced homing's pull-off; each cleared before the next
        clear = _tick(UPRIGHT, repeat=8) + _frame_op("CLEAR_FAULT") + _tick(UPRIGHT) + TX_ALL
        home = _tick(UPRIGHT) + _frame_op("HOME") + _tick(UPRIGHT)
        far = bytes([OP_QUAD, 0x81, 0xFF]) * 2  # 32 768 counts back in one tick: past the seek's travel bound
        out["scenario-homing-faults"] = (
            bytes([1])
            + _tick(UPRIGHT, IN_LIMIT_POS)
            + _frame_op("HOME")
            + _tick(UPRIGHT, IN_STOP)
            + clear
            + home
            + moved([-16, -60])
            + clear
            + home
            + _tick(UPRIGHT, repeat=64)
            + _tick(UPRIGHT, repeat=40)
            + clear
            + home
            + far
            + _tick(UPRIGHT)
            + clear
            + home
            + moved([-16], switches=IN_LIMIT_NEG)
            + bytes([OP_QUAD, 0x80, 0x10])
            + _tick(UPRIGHT, IN_LIMIT_NEG)
            + clear
            + setp(("home_switch_x", -0.3))
            + _tick(UPRIGHT)
            + _frame_op("ZERO_CART")
            + home
            + moved([-16], switches=IN_LIMIT_NEG)
            + moved([4], switches=IN_LIMIT_NEG)
            + moved([4])
            + moved([34] * 3)
            + bytes([OP_QUAD, 0x80, 0x60])
            + _tick(UPRIGHT)
            + clear
        )
        # a referenced HOME with the cart carried past the soft limit (CART_LIMIT); a pull-off held still past
        # 100 ticks (no STALL there: the stall check is the seek's and the locate's)
        out["scenario-homing-limits"] = (
            bytes([1])
            + _tick(UPRIGHT)
            + _frame_op("ZERO_CART")
            + home
            + bytes([OP_QUAD, 0x80, 0x7F])
            + _tick(UPRIGHT)
            + clear
            + setp(("home_switch_x", -0.05))
            + home
            + moved([-16], switches=IN_LIMIT_NEG)
            + moved([4], switches=IN_LIMIT_NEG)
            + moved([4])
            + _tick(UPRIGHT, repeat=64)
            + _tick(UPRIGHT, repeat=50)
            + _frame_op("DISARM")
            + clear
        )
        # the timeout (home_timeout_ticks at its minimum, 100): a seek creeping one count a tick
        out["scenario-homing-timeout"] = (
            bytes([1]) + setp(("home_timeout_ticks", 100)) + home + moved([-1] * 110) + clear
        )

    # a balancing run with a given set: referenced, armed, captured, pushed about, a controlled stop
    def run_with(pairs: tuple[tuple[str, float], ...], code: int = UPRIGHT, after: bytes = b"") -> bytes:
        return (
            bytes([1])
            + setp(*pairs)
            + _tick(UPRIGHT)
            + _frame_op("ZERO_CART")
            + _tick(UPRIGHT)
            + _frame_op("ARM")
            + _tick(code, repeat=25)
            + moved([3, 5, -8, 2])
            + _tick(UPRIGHT + 2, repeat=5)
            + _tick(UPRIGHT - 3, repeat=5)
            + after
            + drift
            + _frame_op("DISARM")
            + drift
            + _tick(UPRIGHT, repeat=5)
            + TX_ALL
        )

    # u_comp (protocol.md "Actuator output"): its code added to u's, the ramp below an eighth of it, the sum
    # clipped at u_max's code; u_comp = u_max (every nonzero u at u_max, u reads +-0)
    # (theta_zero_code 152: the upright code reads 0, so u is small and the ramp is used too)
    out["scenario-u-comp"] = run_with(
        (("u_comp", 1.0), ("theta_zero_code", 152.0)),
        after=setp(("u_comp", 10.0))
        + moved([1, -1, 2, -2, 0, 1])
        + setp(("u_max", 5.0), ("u_comp", 5.0))
        + _tick(UPRIGHT + 1, repeat=5)
        + setp(("u_comp", 0.5))
        + _tick(UPRIGHT, repeat=5),
    )
    # the heartbeat bound (protocol.md "HEARTBEAT"): whole ticks rounded up, STATUS at most 65535 ms
    out["scenario-heartbeat-bound"] = bytes([1]) + b"".join(
        _frame_op("HEARTBEAT", struct.pack("<H", ms)) + _frame_op("GET_STATUS") + TX_ALL
        for ms in (65535, 65531, 65530, 1, 0)
    )
    # params_defaulted (protocol.md "Flag bits", STATUS): a first boot on defaults shows it from boot, before
    # any tick; a SAVE_PARAMS's ACK clears it at once in STATUS and from the next tick in TELEMETRY
    out["scenario-save-clears-defaulted"] = (
        bytes([0])
        + _frame_op("GET_STATUS")
        + _frame_op("HELLO")
        + TX_ALL
        + _frame_op("TELEMETRY_CFG", b"\x01")
        + _tick(UPRIGHT)
        + _frame_op("GET_STATUS")
        + _frame_op("SAVE_PARAMS")
        + _frame_op("GET_STATUS")
        + TX_ALL
        + _tick(UPRIGHT, repeat=2)
        + _frame_op("GET_STATUS")
        + _frame_op("HELLO")
        + TX_ALL
        + bytes([OP_REBOOT, 0])
        + _frame_op("GET_STATUS")
        + _frame_op("HELLO")
        + TX_ALL
    )
    # a speed drive (drive_kind 1: u in m/s, no compensation, braked with u = 0), a lower brake_decel
    out["scenario-speed-drive"] = run_with((("drive_kind", 1), ("u_max", 0.5), ("u_comp", 0.4), ("brake_decel", 1.0)))
    # every sign swapped: x_invert, theta_invert, dir_invert (the reference goes with x_invert; ZERO_CART again)
    # (and a coarser encoder, a brake_decel below what 0.8 u_max gives the cart)
    out["scenario-inverted"] = run_with(
        (("x_invert", 1), ("theta_invert", 1), ("dir_invert", 1), ("x_m_per_count", 1e-4), ("brake_decel", 1.0)),
        after=near + _tick(UPRIGHT),
    )
    # the finite-difference estimator in ARMED and RUNNING
    out["scenario-estimator-fd"] = run_with((("estimator", 0), ("u_deadband", 2.0)))  # and a dead band
    # the observer's time-varying start (protocol.md "Estimators"): held in ARMED, its gains computed between ticks
    # for 30 RUNNING ticks, then the steady obs_l; an angle noise and a force noise of its own
    out["scenario-kalman-start"] = run_with(
        (("held_start", 1), ("kf_start_ticks", 30), ("kf_theta_noise_std", 0.03), ("kf_force_std", 0.5)),
        after=_tick(UPRIGHT + 1, repeat=40),
    )
    # held_start's capture on the held mean (protocol.md "Estimators"): a noisy angle, every sample outside the
    # window and their mean inside; then the same without held_start, which never captures
    noisy = b"".join(_tick(UPRIGHT + (8 if k % 2 else -7)) for k in range(16))
    out["scenario-held-capture"] = (
        bytes([1])
        + setp(("held_start", 1), ("capture_window", 0.03), ("capture_ticks", 4))
        + _tick(UPRIGHT)
        + _frame_op("ZERO_CART")
        + _tick(UPRIGHT)
        + _frame_op("ARM")
        + noisy
        + _frame_op("DISARM")
        + drift
        + setp(("held_start", 0))
        + _frame_op("ARM")
        + noisy
        + _frame_op("DISARM")
        + _tick(UPRIGHT, repeat=5)
        + TX_ALL
    )
    # a diverging observer (|A| of 1000): the estimate overflows, u is not finite, FAULT ESTIMATOR
    out["scenario-estimator-diverges"] = run_with((("obs_a00", 1000.0), ("obs_a11", 1000.0)))
    # the catch (protocol.md "Catch"): captured at 0.026 rad (>= catch_theta_min), held upright until the
    # hand-over and the return of x_ref to the centre; then the wide catch from 0.035 rad, its run-out and turn
    upright_settle = _tick(UPRIGHT, repeat=64) + moved([1, 1, 0, -1, -1]) + _tick(UPRIGHT + 1, repeat=64)
    out["scenario-catch"] = run_with((("catch_max_ticks", 200),), code=UPRIGHT + 6, after=upright_settle)
    out["scenario-catch-wide"] = run_with(
        (("catch_wide_theta", 0.03), ("catch_exit_xdot", 0.02), ("catch_theta_min", 1.0)),
        code=UPRIGHT + 8,
        after=moved([6] * 6 + [2, -2, -6, -6]) + _tick(UPRIGHT, repeat=64),
    )
    out["scenario-catch-max-ticks"] = run_with((("catch_max_ticks", 5),), code=UPRIGHT + 6)  # handed over by time
    # braking's bounds: a cart slowing faster than the ramp, a stop that never rests (brake_max_ticks)
    out["scenario-braking-bounds"] = (
        bytes([1])
        + setp(("brake_max_ticks", 20))
        + run
        + moved([40, 40])
        + _frame_op("DISARM")
        + moved([40, 4, 0])
        + _tick(UPRIGHT, repeat=5)
        + TX_ALL
        + _frame_op("ZERO_CART")
        + _tick(UPRIGHT)
        + _frame_op("ARM")
        + _tick(UPRIGHT, repeat=25)
        + drift
        + _frame_op("DISARM")
        + moved([3] * 30)
        + TX_ALL
    )
    # a loss with no delimiter in the whole hold (a run of bytes longer than the hold): nothing held is kept
    out["scenario-hold-no-delimiter"] = (
        bytes([1])
        + b"".join(_frame_op("GET_STATUS", seq=i) for i in range(12))
        + bytes([OP_RX, 89])
        + bytes(range(1, 90))
        + bytes([OP_RX, 89])
        + bytes(range(90, 179))
        + TX_ALL
    )
    # ARM's gate on the shipped gains (protocol.md "The shipped gains"): RESTORE_DEFAULTS brings design_id 0 back,
    # ARM answers NOT_DESIGNED (after its other checks: an unreferenced cart first), a design's id lifts it
    out["scenario-not-designed"] = (
        bytes([1])
        + _frame_op("RESTORE_DEFAULTS")
        + _tick(UPRIGHT)
        + _frame_op("ARM")
        + _frame_op("ZERO_CART")
        + _tick(UPRIGHT)
        + _frame_op("ARM")
        + TX_ALL
        + setp(("design_id", 0xBEEF))
        + _frame_op("ARM")
        + _tick(UPRIGHT, repeat=25)
        + _frame_op("DISARM")
        + drift
        + TX_ALL
    )
    out["scenario-rx-garbage"] = (
        bytes([1, OP_RX, 89])
        + bytes(range(1, 90))
        + bytes([OP_RX, 5, 0, 0, 1, 0, 0])
        + bytes([OP_FRAME, 0xF8, 0x7F, 1, 3, 0, 1, 2, 0])
        + bytes([OP_FRAME, 0, 1, 3, 2, 0x55])
        + TX_ALL
    )
    return out


def write_seeds(directory: Path) -> int:
    directory.mkdir(parents=True, exist_ok=True)
    s = seeds()
    for name, data in s.items():
        (directory / name).write_bytes(data)
    return len(s)


# ----------------------------------------------------------------------------- run


def _stats(log: str) -> dict[str, float]:
    st: dict[str, float] = {}
    for key in ("number_of_executed_units", "average_exec_per_sec", "new_units_added", "peak_rss_mb"):
        m = re.findall(rf"stat::{key}:\s*(\d+)", log)
        if m:
            st[key] = float(m[-1])
    total = re.findall(r"\((\d+) inline 8-bit counters\)", log)
    if total:
        st["edges_total"] = float(total[0])
    cov = re.findall(r"cov: (\d+) ft: (\d+)", log)
    if cov:
        st["edges"] = float(cov[-1][0])
        st["features"] = float(cov[-1][1])
    m = re.findall(r"standalone: (\d+) random inputs passed", log)
    if m:
        st["number_of_executed_units"] = float(m[-1])
    return st


def _report_artifacts(artifacts: Path, since: float) -> list[Path]:
    found = [p for p in sorted(artifacts.glob("*")) if p.is_file() and p.stat().st_mtime >= since]
    for p in found:
        data = p.read_bytes()
        print(f"fuzz: reproducer {p} ({len(data)} bytes): {data.hex()}")
        print(f"fuzz: replay with: {target_path('libfuzzer' if 'standalone' not in p.name else 'standalone')} {p}")
    return found


def run(
    engine: str | None = None,
    seconds: int | None = None,
    runs: int | None = None,
    seed: int = 1,
    jobs: int = 1,
    work: Path | None = None,
    fresh: bool = False,
    extra: list[str] | None = None,
    reproducible: bool = False,
) -> int:
    engine = pick_engine(engine)
    exe = build(engine)
    work = (work or BUILD / "corpus").resolve()
    if fresh and work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    artifacts = BUILD / "artifacts"
    artifacts.mkdir(parents=True, exist_ok=True)
    started = time.time()
    if engine == "libfuzzer":
        cmd = [
            str(exe),
            f"-seed={seed}",
            f"-max_len={MAX_LEN}",
            "-timeout=20",
            "-rss_limit_mb=2048",
            "-print_final_stats=1",
            f"-artifact_prefix={artifacts}/",
        ]
        # --reproducible (the CI run): no comparison tracing. libFuzzer's CMP tracing and value profile see the
        # compared values, pointers among them, so stack and heap addresses (ASLR, the environment's size)
        # steer the mutations and the same seed explored differently on every machine. Without them one seed
        # gives the same inputs in any clone, directory and environment; a campaign keeps both (stronger).
        cmd += ["-use_cmp=0", "-use_value_profile=0"] if reproducible else ["-use_value_profile=1"]
        if runs is not None:
            cmd.append(f"-runs={runs}")
        if seconds is not None:
            cmd.append(f"-max_total_time={seconds}")
        if jobs > 1:
            cmd += [f"-jobs={jobs}", f"-workers={jobs}"]
        # The committed corpus as a sorted file list, not a directory: libFuzzer takes a directory in readdir
        # order, which differs between clones (ext4 hashes names per file system), and orders equal-sized inputs
        # as it read them, so one seed explored differently on every clone. The working corpus starts empty
        # under --fresh; a resumed campaign reads it as a directory (its order matters less than its contents).
        seeds = BUILD / "seed_inputs.txt"
        seeds.write_text(",".join(str(p) for p in sorted(CORPUS.iterdir()) if p.is_file()))
        cmd += (extra or []) + [f"-seed_inputs=@{seeds}", str(work)]
    else:
        n = runs if runs is not None else (seconds or 60) * 2000
        cmd = [
            str(exe),
            f"-runs={n}",
            f"-seed={seed}",
            f"-max_len={MAX_LEN}",
            f"-artifact_prefix={artifacts}/",
            str(CORPUS),
        ]
    print("fuzz:", " ".join(cmd), flush=True)
    env = dict(os.environ)
    # small quarantine and no allocation stacks: the core has no heap, the harness's is plain vectors
    env.setdefault(
        "ASAN_OPTIONS", "detect_leaks=0:abort_on_error=1:symbolize=1:quarantine_size_mb=16:malloc_context_size=0"
    )
    env.setdefault("UBSAN_OPTIONS", "print_stacktrace=1:halt_on_error=1")
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=BUILD)
    log = r.stdout + r.stderr
    if engine == "libfuzzer" and jobs > 1:  # each worker logs to build/fuzz/fuzz-N.log
        log += "".join(p.read_text(errors="replace") for p in sorted(BUILD.glob("fuzz-*.log")))
    (BUILD / "last_run.log").write_text(log)
    elapsed = time.time() - started
    st = _stats(log)
    if engine != "libfuzzer" and elapsed > 0:
        st["average_exec_per_sec"] = st.get("number_of_executed_units", 0) / elapsed
    print(
        f"fuzz: {engine}, exit {r.returncode}, {elapsed:.1f} s, "
        f"runs {int(st.get('number_of_executed_units', 0))}, exec/s {int(st.get('average_exec_per_sec', 0))}, "
        f"edges {int(st.get('edges', 0))} of {int(st.get('edges_total', 0))}, features {int(st.get('features', 0))}, "
        f"new units {int(st.get('new_units_added', 0))}"
    )
    if r.returncode != 0:
        tail = "\n".join(log.splitlines()[-60:])
        print(tail)
        _report_artifacts(artifacts, started - 1)
    return r.returncode


# ----------------------------------------------------------------------------- coverage


def _llvm_tool(name: str) -> str:
    for cand in (name, f"{name}-14"):
        path = shutil.which(cand) or (
            f"/usr/lib/llvm-14/bin/{name}" if Path(f"/usr/lib/llvm-14/bin/{name}").exists() else None
        )
        if path:
            return path
    raise SystemExit(f"fuzz: {name} not found (Debian: apt-get install llvm)")


def coverage(corpora: list[Path] | None = None) -> int:
    """Source coverage of the core over the corpora (the committed seeds, the campaign's and the CI run's
    working corpus, whichever exist): the harness built with clang's -fprofile-instr-generate
    -fcoverage-mapping and its standalone driver replaying every input once (no mutation). Writes
    build/fuzz/coverage/{summary.txt,functions.txt,show.txt} and prints the summary."""
    cxx = shutil.which("clang++")
    if not cxx:
        raise SystemExit("fuzz: clang++ not found (Debian: apt-get install clang)")
    profdata, cov = _llvm_tool("llvm-profdata"), _llvm_tool("llvm-cov")
    out_dir = BUILD / "coverage"
    if out_dir.exists():
        shutil.rmtree(out_dir)
    objdir = out_dir / "obj"
    objdir.mkdir(parents=True)
    exe = out_dir / "fuzz_core_coverage"
    flags = [*_compile_flags(), "-O0", "-DFUZZ_STANDALONE"]
    objs = []
    for src in core_sources() + [HARNESS]:
        obj = objdir / (src.relative_to(FIRMWARE).as_posix().replace("/", "_") + ".o")
        inst = ["-fprofile-instr-generate", "-fcoverage-mapping"] if src != HARNESS else []
        r = subprocess.run([cxx, *flags, *inst, "-c", str(src), "-o", str(obj)], capture_output=True, text=True)
        if r.returncode != 0:
            sys.stderr.write(r.stderr[-6000:])
            raise SystemExit("fuzz: coverage build failed")
        objs.append(str(obj))
    r = subprocess.run(
        [cxx, *_compile_flags(), "-fprofile-instr-generate", *objs, "-o", str(exe)], capture_output=True, text=True
    )
    if r.returncode != 0:
        sys.stderr.write(r.stderr[-6000:])
        raise SystemExit("fuzz: coverage link failed")
    dirs = [d.resolve() for d in (corpora or [CORPUS, BUILD / "corpus", BUILD / "ci-corpus"]) if d.exists()]
    n_inputs = sum(1 for d in dirs for p in d.rglob("*") if p.is_file())
    env = dict(
        os.environ,
        LLVM_PROFILE_FILE=str(out_dir / "fuzz-%p.profraw"),
        ASAN_OPTIONS="detect_leaks=0:abort_on_error=1",
        UBSAN_OPTIONS="halt_on_error=1",
    )
    started = time.time()
    r = subprocess.run([str(exe), "-runs=0", *map(str, dirs)], capture_output=True, text=True, env=env, cwd=out_dir)
    if r.returncode != 0:
        print((r.stdout + r.stderr)[-4000:])
        raise SystemExit("fuzz: an input of the corpora fails its invariants (run `fuzz.py run` to see it)")
    raws = [str(p) for p in out_dir.glob("*.profraw")]
    merged = out_dir / "fuzz.profdata"
    subprocess.run([profdata, "merge", "-sparse", *raws, "-o", str(merged)], check=True)
    srcs = [str(p) for p in core_sources()]
    base = [cov, "report", str(exe), f"-instr-profile={merged}"]
    summary = subprocess.run(base + srcs, capture_output=True, text=True, check=True).stdout
    functions = subprocess.run(base + ["-show-functions"] + srcs, capture_output=True, text=True, check=True).stdout
    show = subprocess.run(
        [
            cov,
            "show",
            str(exe),
            f"-instr-profile={merged}",
            "-show-branches=count",
            "-show-line-counts-or-regions",
            "-region-coverage-lt=100",
            *srcs,
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    (out_dir / "summary.txt").write_text(summary)
    (out_dir / "functions.txt").write_text(functions)
    (out_dir / "show.txt").write_text(show)
    print(
        f"fuzz: coverage of {len(srcs)} core sources over {n_inputs} inputs "
        f"({', '.join(os.path.relpath(d, REPO) for d in dirs)}), "
        f"{time.time() - started:.1f} s"
    )
    print(summary)
    print(
        f"fuzz: per function: {(out_dir / 'functions.txt').relative_to(REPO)}; unreached code, annotated: "
        f"{(out_dir / 'show.txt').relative_to(REPO)}"
    )
    return 0


def merge() -> int:
    exe = build("libfuzzer")
    with tempfile.TemporaryDirectory(dir=BUILD) as tmp:
        seeds_dir = Path(tmp) / "seeds"
        n = write_seeds(seeds_dir)
        new = Path(tmp) / "merged"
        new.mkdir()
        r = subprocess.run(
            [str(exe), "-merge=1", f"-max_len={MAX_LEN}", str(new), str(seeds_dir)],
            capture_output=True,
            text=True,
            cwd=BUILD,
        )
        if r.returncode != 0:
            print(r.stderr[-4000:])
            return r.returncode
        kept = {p.read_bytes() for p in new.iterdir()}
        # the reproducers of findings (regression-*) stay whatever the merge says: they are not seeds
        regressions = {p.name: p.read_bytes() for p in CORPUS.glob("regression-*")} if CORPUS.exists() else {}
        # keep the seeds' readable names for the inputs the merge kept
        if CORPUS.exists():
            shutil.rmtree(CORPUS)
        CORPUS.mkdir()
        for name, data in regressions.items():
            (CORPUS / name).write_bytes(data)
        for p in sorted(seeds_dir.iterdir()):
            if p.read_bytes() in kept:
                kept.discard(p.read_bytes())
                shutil.copy(p, CORPUS / p.name)
        print(f"fuzz: {n} seeds, {len(list(CORPUS.iterdir()))} kept in {CORPUS.relative_to(REPO)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--engine",
        choices=["libfuzzer", "standalone"],
        default=None,
        help="libfuzzer (the default; fails where it cannot be built) or standalone (g++, no coverage "
        "feedback); default from FUZZ_ENGINE",
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("build")
    rp = sub.add_parser("run")
    rp.add_argument("--seconds", type=int)
    rp.add_argument("--runs", type=int)
    rp.add_argument("--seed", type=int, default=1)
    rp.add_argument("--jobs", type=int, default=1)
    rp.add_argument("--work", type=Path, help="working corpus (default build/fuzz/corpus)")
    rp.add_argument("--fresh", action="store_true", help="empty the working corpus first")
    rp.add_argument(
        "--reproducible",
        action="store_true",
        help="the same inputs on every machine for one --seed (no comparison tracing): the CI run",
    )
    sp = sub.add_parser("seeds")
    sp.add_argument("dir", type=Path)
    sub.add_parser("merge")
    cp = sub.add_parser("coverage")
    cp.add_argument(
        "corpora",
        nargs="*",
        type=Path,
        help="directories of inputs (default: the committed corpus, build/fuzz/corpus, build/fuzz/ci-corpus)",
    )
    a = ap.parse_args(argv)
    if a.cmd == "build":
        print(build(a.engine))
        return 0
    if a.cmd == "run":
        return run(a.engine, a.seconds, a.runs, a.seed, a.jobs, a.work, a.fresh, reproducible=a.reproducible)
    if a.cmd == "coverage":
        return coverage(a.corpora or None)
    if a.cmd == "seeds":
        print(f"{write_seeds(a.dir)} seeds in {a.dir}")
        return 0
    return merge()


if __name__ == "__main__":
    sys.exit(main())
