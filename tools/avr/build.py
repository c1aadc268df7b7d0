#!/usr/bin/env python3
"""Cross-build the Arduino Mega 2560 image with Debian's gcc-avr, avr-libc and arduino-core-avr.

One list of sources and flags: the project's part (build_flags, build_src_flags,
build_src_filter, build_unflags) is read from the PlatformIO board env in
firmware/platformio.ini, exactly as `pio run -e megaatmega2560` uses it. The toolchain part
below mirrors the Arduino AVR core's platform.txt (which PlatformIO's framework-arduino-avr
build script reproduces) for the board `megaatmega2560`.

Outputs in build/avr/: firmware.elf, firmware.hex, firmware.eep.hex, firmware.map,
size.json, and libcore.a (the Arduino core, archived so that only what is used is linked:
otherwise the unused Serial1..3 objects and their 4 x 128 B buffers come along).

    python3 tools/avr/build.py            # build, print avr-size, check the budget
    python3 tools/avr/build.py --clean    # from scratch

Exit status 1 when a compile fails or flash > 32 KiB or static RAM > 2 KiB (the budget of
issue 5; the ATmega2560 has 256 KiB and 8 KiB).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import configparser
import fnmatch
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_INI = ROOT / "firmware" / "platformio.ini"
DEFAULT_OUT = ROOT / "build" / "avr"
DEFAULT_ARDUINO = Path("/usr/share/arduino/hardware/arduino/avr")
ENV = "megaatmega2560"

# The board (boards.txt: mega.menu.cpu.atmega2560.*)
MCU = "atmega2560"
F_CPU = "16000000L"
BOARD_DEFINES = [f"-DF_CPU={F_CPU}", "-DARDUINO=10807", "-DARDUINO_AVR_MEGA2560", "-DARDUINO_ARCH_AVR"]
VARIANT = "mega"

# platform.txt (compiler.*.flags), less -g/-MMD handled below.
COMMON = ["-Os", "-ffunction-sections", "-fdata-sections", "-flto", f"-mmcu={MCU}"]
CFLAGS = ["-std=gnu11", "-fno-fat-lto-objects"]
CXXFLAGS = ["-std=gnu++11", "-fpermissive", "-fno-exceptions", "-fno-threadsafe-statics", "-Wno-error=narrowing"]
ASFLAGS = ["-x", "assembler-with-cpp"]
LINKFLAGS = ["-Os", "-flto", "-fuse-linker-plugin", "-Wl,--gc-sections", f"-mmcu={MCU}"]
# Verified pitfall: WString.cpp uses DECIMAL_DIG, which avr-libc's float.h does not define
# for gcc-avr 5.4 in C++ mode.
CORE_EXTRA = ["-w", "-DDECIMAL_DIG=__DECIMAL_DIG__"]

BUDGET_FLASH = 32 * 1024
BUDGET_RAM = 2 * 1024


# ---- platformio.ini -------------------------------------------------------------------------


def read_ini(path: Path) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(
        interpolation=None, inline_comment_prefixes=(";",), comment_prefixes=(";", "#"), strict=False
    )
    cp.optionxform = str  # keys are case sensitive in PlatformIO
    with open(path, encoding="utf-8") as f:
        cp.read_file(f)
    return cp


def ini_get(cp: configparser.ConfigParser, section: str, key: str, default: str = "", depth: int = 0) -> str:
    """A value with PlatformIO's `extends` and ${section.key} / ${sysenv.X} references."""
    if depth > 10:
        raise SystemExit(f"platformio.ini: reference loop at [{section}] {key}")
    value = None
    if cp.has_option(section, key):
        value = cp.get(section, key)
    else:
        for parent in cp.get(section, "extends", fallback="").replace(",", " ").split():
            parent = parent.strip()
            if cp.has_section(parent) and (cp.has_option(parent, key) or cp.has_option(parent, "extends")):
                value = ini_get(cp, parent, key, None, depth + 1)
                if value is not None:
                    break
        if value is None and section.startswith("env:") and cp.has_option("env", key):
            value = cp.get("env", key)
    if value is None:
        return default

    def ref(m: re.Match) -> str:
        sec, _, k = m.group(1).rpartition(".")
        if sec == "sysenv":
            return os.environ.get(k, "")
        if sec == "this":
            sec = section
        return ini_get(cp, sec, k, "", depth + 1)

    return re.sub(r"\$\{([^}]+)\}", ref, value)


def split_flags(text: str) -> list[str]:
    return shlex.split(text.replace("\n", " "))


def src_filter(src_dir: Path, spec: str) -> list[Path]:
    """PlatformIO's build_src_filter: +<glob> / -<glob> applied in order to src_dir."""
    spec = spec.strip() or "+<*>"
    rules = re.findall(r"([+-])<([^>]*)>", spec)
    if not rules:
        raise SystemExit(f"platformio.ini: cannot parse build_src_filter {spec!r}")
    selected: set[Path] = set()
    all_files = [p for p in src_dir.rglob("*") if p.is_file()]
    for sign, pattern in rules:
        matched = set()
        for p in all_files:
            rel = p.relative_to(src_dir).as_posix()
            pat = pattern.rstrip("/")
            # a pattern names files, or directories whose whole subtree it then covers
            if fnmatch.fnmatchcase(rel, pat) or any(
                fnmatch.fnmatchcase(rel[:i], pat) for i, ch in enumerate(rel) if ch == "/"
            ):
                matched.add(p)
        if sign == "+":
            selected |= matched
        else:
            selected -= matched
    return sorted(p for p in selected if p.suffix in (".c", ".cpp", ".cc", ".S"))


class Project:
    def __init__(self, ini: Path, env: str):
        cp = read_ini(ini)
        section = f"env:{env}"
        if not cp.has_section(section):
            raise SystemExit(f"{ini}: no [{section}]")
        self.project_dir = ini.parent
        src = ini_get(cp, "platformio", "src_dir", "src")
        self.src_dir = (self.project_dir / src).resolve()
        self.board = ini_get(cp, section, "board")
        if self.board != "megaatmega2560":
            raise SystemExit(f"{ini}: [{section}] board = {self.board!r}; this build knows megaatmega2560 only")
        self.build_flags = self._paths(split_flags(ini_get(cp, section, "build_flags")))
        self.src_flags = self._paths(split_flags(ini_get(cp, section, "build_src_flags")))
        self.unflags = set(split_flags(ini_get(cp, section, "build_unflags")))
        self.sources = src_filter(self.src_dir, ini_get(cp, section, "build_src_filter", "+<*>"))

    def _paths(self, flags: list[str]) -> list[str]:
        """-I/-L relative to the project directory, as pio runs from there."""
        out = []
        for f in flags:
            for opt in ("-I", "-L"):
                if f.startswith(opt) and len(f) > 2 and not os.path.isabs(f[2:]):
                    f = opt + str((self.project_dir / f[2:]).resolve())
            out.append(f)
        return out


# ---- building -------------------------------------------------------------------------------


def tool(name: str) -> str:
    path = shutil.which(name)
    if not path:
        raise SystemExit(f"{name} not found: apt-get install -y gcc-avr binutils-avr avr-libc arduino-core-avr")
    return path


def needs_rebuild(obj: Path, dep: Path, flags_file: Path, cmd: list[str]) -> bool:
    sig = " ".join(cmd)
    if not obj.exists() or not dep.exists() or not flags_file.exists() or flags_file.read_text() != sig:
        return True
    t = obj.stat().st_mtime
    text = dep.read_text().replace("\\\n", " ")
    _, _, deps = text.partition(":")
    for d in deps.split():
        p = Path(d)
        if not p.exists() or p.stat().st_mtime > t:
            return True
    return False


def compile_one(src: Path, obj: Path, flags: list[str]) -> tuple[Path, bool, str]:
    obj.parent.mkdir(parents=True, exist_ok=True)
    dep = obj.with_suffix(".d")
    sig_file = obj.with_suffix(".cmd")
    if src.suffix == ".c":
        cmd = [tool("avr-gcc")] + COMMON + CFLAGS + flags
    elif src.suffix == ".S":
        cmd = [tool("avr-gcc")] + COMMON + ASFLAGS + flags
    else:
        cmd = [tool("avr-g++")] + COMMON + CXXFLAGS + flags
    cmd += ["-MMD", "-MF", str(dep), "-c", str(src), "-o", str(obj)]
    if not needs_rebuild(obj, dep, sig_file, cmd):
        return src, True, ""
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode == 0:
        sig_file.write_text(" ".join(cmd))
    return (
        src,
        r.returncode == 0,
        (" ".join(shlex.quote(c) for c in cmd) + "\n" + r.stdout + r.stderr if r.returncode else r.stdout + r.stderr),
    )


def apply_unflags(flags: list[str], unflags: set[str]) -> list[str]:
    return [f for f in flags if f not in unflags]


def sizes(elf: Path) -> dict:
    out = subprocess.run([tool("avr-size"), "-A", str(elf)], capture_output=True, text=True, check=True).stdout
    sec = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sec[parts[0]] = int(parts[1])
    flash = sec.get(".text", 0) + sec.get(".data", 0)
    ram = sec.get(".data", 0) + sec.get(".bss", 0) + sec.get(".noinit", 0)
    return {
        "text": sec.get(".text", 0),
        "data": sec.get(".data", 0),
        "bss": sec.get(".bss", 0),
        "noinit": sec.get(".noinit", 0),
        "eeprom": sec.get(".eeprom", 0),
        "flash": flash,
        "ram": ram,
        "flash_budget": BUDGET_FLASH,
        "ram_budget": BUDGET_RAM,
    }


def build(args) -> int:
    proj = Project(Path(args.ini).resolve(), args.env)
    arduino = Path(args.arduino)
    core_dir = arduino / "cores" / "arduino"
    variant_dir = arduino / "variants" / VARIANT
    if not core_dir.is_dir():
        raise SystemExit(f"{core_dir}: missing (apt-get install -y arduino-core-avr)")
    out = Path(args.out).resolve()
    if args.clean and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)

    includes = [f"-I{core_dir}", f"-I{variant_dir}"]
    global_flags = apply_unflags(BOARD_DEFINES + proj.build_flags + includes, proj.unflags)
    project_flags = apply_unflags(global_flags + proj.src_flags, proj.unflags)
    core_flags = global_flags + CORE_EXTRA

    core_sources = sorted(p for p in core_dir.iterdir() if p.suffix in (".c", ".cpp", ".S"))
    core_sources += sorted(p for p in variant_dir.iterdir() if p.suffix in (".c", ".cpp", ".S"))

    jobs = []
    for s in core_sources:
        jobs.append((s, out / "core" / (s.name + ".o"), core_flags))
    proj_objs = []
    for s in proj.sources:
        o = out / "src" / (s.relative_to(proj.src_dir).as_posix() + ".o")
        proj_objs.append(o)
        jobs.append((s, o, project_flags))

    ok = True
    with concurrent.futures.ThreadPoolExecutor(max_workers=args.jobs or os.cpu_count() or 2) as ex:
        for src, good, msg in ex.map(lambda j: compile_one(*j), jobs):
            if msg.strip():
                print(msg.rstrip(), file=sys.stderr)
            if not good:
                print(f"FAILED: {src}", file=sys.stderr)
                ok = False
    if not ok:
        return 1

    lib = out / "libcore.a"
    core_objs = [out / "core" / (s.name + ".o") for s in core_sources]
    if not lib.exists() or any(o.stat().st_mtime > lib.stat().st_mtime for o in core_objs):
        lib.unlink(missing_ok=True)
        subprocess.run([tool("avr-gcc-ar"), "rcs", str(lib)] + [str(o) for o in core_objs], check=True)

    elf = out / "firmware.elf"
    link = (
        [tool("avr-g++")]
        + apply_unflags(LINKFLAGS, proj.unflags)
        + [f"-Wl,-Map={out / 'firmware.map'}", "-o", str(elf)]
        + [str(o) for o in proj_objs]
        + [str(lib), f"-L{out}", "-lm"]
    )
    r = subprocess.run(link, capture_output=True, text=True)
    if r.returncode:
        print(" ".join(link), file=sys.stderr)
        print(r.stdout + r.stderr, file=sys.stderr)
        return 1
    objcopy = tool("avr-objcopy")
    subprocess.run([objcopy, "-O", "ihex", "-R", ".eeprom", str(elf), str(out / "firmware.hex")], check=True)
    subprocess.run(
        [
            objcopy,
            "-O",
            "ihex",
            "-j",
            ".eeprom",
            "--set-section-flags=.eeprom=alloc,load",
            "--no-change-warnings",
            "--change-section-lma",
            ".eeprom=0",
            str(elf),
            str(out / "firmware.eep.hex"),
        ],
        check=True,
    )

    s = sizes(elf)
    s["sources"] = [p.relative_to(ROOT).as_posix() for p in proj.sources]
    (out / "size.json").write_text(json.dumps(s, indent=2) + "\n")
    print(subprocess.run([tool("avr-size"), str(elf)], capture_output=True, text=True).stdout.rstrip())
    print(
        f"project sources ({len(proj.sources)}): "
        + " ".join(p.relative_to(proj.src_dir).as_posix() for p in proj.sources)
    )
    print(
        f"flash  {s['flash']:6d} B  (.text {s['text']} + .data {s['data']})   budget {BUDGET_FLASH} B  "
        f"{100.0 * s['flash'] / BUDGET_FLASH:5.1f} %"
    )
    print(
        f"RAM    {s['ram']:6d} B  (.data {s['data']} + .bss {s['bss']} + .noinit {s['noinit']})   "
        f"budget {BUDGET_RAM} B  "
        f"{100.0 * s['ram'] / BUDGET_RAM:5.1f} %   (stack not included; 8192 B on the chip)"
    )
    print(f"ELF    {elf.relative_to(ROOT) if elf.is_relative_to(ROOT) else elf}")
    over = []
    if s["flash"] > BUDGET_FLASH:
        over.append(f"flash {s['flash']} > {BUDGET_FLASH}")
    if s["ram"] > BUDGET_RAM:
        over.append(f"static RAM {s['ram']} > {BUDGET_RAM}")
    if over:
        print("OVER BUDGET: " + ", ".join(over), file=sys.stderr)
        return 1
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ini", default=str(DEFAULT_INI), help="platformio.ini (default: firmware/platformio.ini)")
    ap.add_argument("--env", default=ENV, help="PlatformIO env to read (default: megaatmega2560)")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="output directory (default: build/avr)")
    ap.add_argument("--arduino", default=str(DEFAULT_ARDUINO), help="Arduino AVR core (arduino-core-avr)")
    ap.add_argument("--clean", action="store_true", help="remove the output directory first")
    ap.add_argument("-j", "--jobs", type=int, default=0)
    ap.add_argument("--print-sources", action="store_true", help="list the project sources and flags, build nothing")
    args = ap.parse_args()
    if args.print_sources:
        proj = Project(Path(args.ini).resolve(), args.env)
        print("\n".join(str(p) for p in proj.sources))
        print("build_flags:", " ".join(proj.build_flags))
        print("build_src_flags:", " ".join(proj.src_flags))
        return 0
    return build(args)


if __name__ == "__main__":
    sys.exit(main())
