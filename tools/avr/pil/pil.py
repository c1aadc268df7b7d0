#!/usr/bin/env python3
"""Processor-in-the-loop: the real AVR image (build/avr/firmware.elf) on simavr, driven from Python.

:class:`PilBoard` starts ``pil_harness`` (tools/avr/pil/pil_harness.c against Debian's libsimavr),
wires it by the pin map of firmware/src/hal/pins.h (ports and bits from the Arduino Mega variant's
own pin table), and runs the simulated ATmega2560 in simulated time only: nothing moves between
two :meth:`PilBoard.run` calls, so a session is deterministic. UART0 carries the protocol of
docs/protocol.md (host.protocol encodes and decodes it); SPI bytes between DAC chip-select low and
high are DAC words; the debug pin gives the control step in cycles.

    python3 tools/avr/pil/pil.py hello      # boot the ELF, HELLO -> HELLO_INFO, GET_STATUS
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from host import protocol as proto  # noqa: E402

F_CPU = 16_000_000
TICK_CYCLES = F_CPU // 100
HARNESS_SRC = Path(__file__).with_name("pil_harness.c")
BUILD = ROOT / "build" / "avr"
HARNESS = BUILD / "pil_harness"
ELF = BUILD / "firmware.elf"
PINS_H = ROOT / "firmware" / "src" / "hal" / "pins.h"
MEGA_VARIANT = Path("/usr/share/arduino/hardware/arduino/avr/variants/mega/pins_arduino.h")

# simavr 1.6's SPI model takes 100 us per byte whatever the clock; the board's SPI at F_CPU/4
# takes 16 cycles per byte plus a few for the loop.
SIMAVR_SPI_CYCLES_PER_BYTE = 1600
BOARD_SPI_CYCLES_PER_BYTE = 18

VECTOR = {"INT4": 5, "INT5": 6, "WDT": 12, "TIMER1_COMPA": 17, "TIMER0_OVF": 23, "USART0_RX": 25, "USART0_UDRE": 26}


# ---- pin map -----------------------------------------------------------------------------------
def mega_pin_table(path: Path = MEGA_VARIANT) -> list[str]:
    """Arduino digital pin -> 'A0'..'L7' from the variant's digital_pin_to_port/bit tables."""
    s = path.read_text()

    def table(name):
        m = re.search(name + r"\[\]\s*=\s*\{(.*?)\};", s, re.S)
        body = re.sub(r"//.*", "", m.group(1))
        return [t.strip() for t in body.split(",") if t.strip()]

    ports = table("digital_pin_to_port_PGM")
    bits = table("digital_pin_to_bit_mask_PGM")
    return [p[1] + re.search(r"\d", b).group() for p, b in zip(ports, bits)]


def pins_h(path: Path = PINS_H) -> dict[str, str]:
    """#define PIN_* values of pins.h (numbers and the Gray port letter)."""
    out = {}
    for m in re.finditer(r"^#define\s+(PIN_\w+)\s+(\w+)", path.read_text(), re.M):
        out[m.group(1)] = m.group(2)
    return out


@dataclass
class PinMap:
    gray_port: str
    switch: dict[str, str]   # CORE_IN_* name -> port/bit, e.g. "LIMIT_NEG" -> "C0"
    quad_a: str
    quad_b: str
    dac_cs: str
    debug: str
    outputs: dict[str, str]  # direction, enable, lamps

    @classmethod
    def load(cls) -> "PinMap":
        table = mega_pin_table()
        d = pins_h()

        def pin(name):
            return table[int(d[name])]

        switches = {n[4:]: pin(n) for n in d if n.startswith(("PIN_LIMIT_", "PIN_BTN_"))}
        outputs = {"direction": pin("PIN_VFD_DIRECTION"), "enable": pin("PIN_VFD_ENABLE"),
                   "lamp_ready": pin("PIN_LAMP_READY"), "lamp_armed": pin("PIN_LAMP_ARMED"),
                   "lamp_running": pin("PIN_LAMP_RUNNING"), "lamp_fault": pin("PIN_LAMP_FAULT")}
        gray_first = table[int(d["PIN_GRAY_FIRST"])]
        assert gray_first == d["PIN_GRAY_PORT_NAME"] + "0", "Gray bit 0 must be bit 0 of the Gray port"
        return cls(d["PIN_GRAY_PORT_NAME"], switches, pin("PIN_QUAD_A"), pin("PIN_QUAD_B"),
                   pin("PIN_DAC_CS"), pin("PIN_DEBUG_STEP"), outputs)


# ---- harness -----------------------------------------------------------------------------------
def build_harness() -> Path:
    """Compiles pil_harness when missing or older than its source."""
    if HARNESS.exists() and HARNESS.stat().st_mtime >= HARNESS_SRC.stat().st_mtime:
        return HARNESS
    if not shutil.which("pkg-config"):
        raise SystemExit("pkg-config missing: apt-get install -y pkg-config libsimavr-dev libelf-dev")
    flags = subprocess.run(["pkg-config", "--cflags", "--libs", "simavr"], capture_output=True, text=True)
    if flags.returncode:
        raise SystemExit("libsimavr not found: apt-get install -y simavr libsimavr-dev libelf-dev\n" + flags.stderr)
    BUILD.mkdir(parents=True, exist_ok=True)
    cmd = ["cc", "-O2", "-Wall", "-Wextra", "-Werror", "-std=gnu11", str(HARNESS_SRC), *flags.stdout.split(),
           "-lelf", "-o", str(HARNESS)]
    subprocess.run(cmd, check=True)
    return HARNESS


@dataclass
class RunResult:
    cycle: int = 0
    awake: int = 0                       # cycles the CPU was not sleeping (cumulative)
    spi_bytes: int = 0                   # cumulative
    quad_count: int = 0                  # the harness's encoder position
    tx: bytes = b""
    dac: list[tuple[int, int]] = field(default_factory=list)          # (cycle, word)
    steps: list[tuple[int, int]] = field(default_factory=list)        # (rise, fall)
    pins: list[tuple[str, int, int]] = field(default_factory=list)    # (name, cycle, level)
    resets: list[int] = field(default_factory=list)
    halted: str | None = None


class PilBoard:
    """The firmware ELF on a simulated ATmega2560, wired by pins.h."""

    def __init__(self, elf: Path = ELF, profile_isrs=("INT4", "INT5", "TIMER1_COMPA")):
        if not Path(elf).exists():
            raise SystemExit(f"{elf} missing: python3 tools/avr/build.py")
        self.pins = PinMap.load()
        self.proc = subprocess.Popen([str(build_harness()), str(elf)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        self._expect("ready")
        self.decoder = proto.StreamDecoder()
        self.frames: list[proto.Frame] = []       # received, not yet taken
        self.dac_words: list[tuple[int, int]] = []
        self.steps: list[tuple[int, int]] = []
        self.pin_log: list[tuple[str, int, int]] = []
        self.levels: dict[str, int] = {}
        self.cycle = 0
        self.awake = 0
        self.spi_bytes = 0
        self.seq = 0
        p = self.pins
        self._cmd(f"step {p.debug}")
        self._cmd(f"cs {p.dac_cs}")
        for name, pin in p.outputs.items():
            self._cmd(f"watch {name} {pin}")
        self._cmd(f"quadpins {p.quad_a} {p.quad_b}")
        for name in profile_isrs:
            self._cmd(f"isr {VECTOR[name]}")
        self.set_switches(0)
        self.set_gray(0)

    # -- plumbing
    def _cmd(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")

    def _expect(self, word: str) -> str:
        line = self.proc.stdout.readline()
        if not line.startswith(word):
            raise RuntimeError(f"pil_harness: expected {word!r}, got {line!r}")
        return line

    def close(self) -> None:
        if self.proc.poll() is None:
            self._cmd("quit")
            self.proc.stdin.close()
            self.proc.wait(timeout=10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- the world
    def set_gray(self, gray_code: int) -> None:
        """The 8 raw Gray-code bits on the angle encoder's port."""
        self._cmd(f"setport {self.pins.gray_port} {gray_code & 0xFF:02x}")

    def set_switches(self, pressed: int) -> None:
        """CORE_IN_* bits of the switches closed (the inputs are active low)."""
        names = ["LIMIT_NEG", "LIMIT_POS", "BTN_JOG_NEG", "BTN_JOG_POS", "BTN_ZERO", "BTN_ARM", "BTN_STOP"]
        for bit, name in enumerate(names):
            self._cmd(f"set {self.pins.switch[name]} {0 if pressed & (1 << bit) else 1}")

    def quad(self, ab: int) -> None:
        self._cmd(f"quad {ab & 3}")

    def quad_to(self, count: int, interval_cycles: int) -> None:
        """Moves the cart encoder to `count` (x4 counts), one edge every `interval_cycles`."""
        self._cmd(f"quadto {int(count)} {max(1, int(interval_cycles))}")

    def uart_send(self, data: bytes) -> None:
        if data:
            self._cmd("rx " + data.hex())

    def send(self, msg: proto.Message) -> int:
        self.seq = (self.seq + 1) & 0xFF
        self.uart_send(proto.encode(msg, self.seq))
        return self.seq

    # -- time
    def run(self, cycles: int) -> RunResult:
        self._cmd(f"run {int(cycles)}")
        r = RunResult()
        tx = bytearray()
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError("pil_harness exited")
            w = line.split()
            kind = w[0]
            if kind == "tx":
                tx += bytes.fromhex(w[1])
            elif kind == "dac":
                r.dac.append((int(w[1]), int(w[2], 16)))
            elif kind == "step":
                r.steps.append((int(w[1]), int(w[2])))
            elif kind == "pin":
                r.pins.append((w[1], int(w[2]), int(w[3])))
                self.levels[w[1]] = int(w[3])
            elif kind == "reset":
                r.resets.append(int(w[1]))
            elif kind == "halt":
                r.halted = line.strip()
            elif kind == "done":
                r.cycle, r.awake, r.spi_bytes, r.quad_count = (int(v) for v in w[1:5])
                break
            elif kind == "err":
                raise RuntimeError(line.strip())
        r.tx = bytes(tx)
        self.cycle, self.awake, self.spi_bytes = r.cycle, r.awake, r.spi_bytes
        self.frames += self.decoder.feed(r.tx)
        self.dac_words += r.dac
        self.steps += r.steps
        self.pin_log += r.pins
        if r.halted:
            raise RuntimeError(f"firmware halted: {r.halted}")
        return r

    def run_ms(self, ms: float) -> RunResult:
        return self.run(int(ms * F_CPU / 1000))

    def isr_stats(self) -> dict[int, tuple[int, int, int, int]]:
        self._cmd("stats")
        out = {}
        while True:
            w = self.proc.stdout.readline().split()
            if w[0] == "end":
                return out
            out[int(w[1])] = tuple(int(v) for v in w[2:6])   # count, total, min, max

    # -- protocol
    def take(self, mtype: int | None = None, seq: int | None = None) -> list[proto.Message]:
        """Removes and returns the received messages of a type (and seq)."""
        keep, got = [], []
        for f in self.frames:
            if (mtype is None or f.type == mtype) and (seq is None or f.seq == seq):
                got.append(proto.parse(f))
            else:
                keep.append(f)
        self.frames = keep
        return got

    def request(self, msg: proto.Message, timeout_ms: float = 200.0, step_ms: float = 2.0) -> proto.Message:
        """Sends a command and runs until the reply with its seq arrives."""
        seq = self.send(msg)
        waited = 0.0
        while waited < timeout_ms:
            self.run_ms(step_ms)
            waited += step_ms
            for i, f in enumerate(self.frames):
                if f.seq == seq and f.type != proto.MSG["TELEMETRY"]:
                    del self.frames[i]
                    return proto.parse(f)
        raise TimeoutError(f"no reply to {msg.name} (seq {seq}) within {timeout_ms} ms of simulated time")


def hello() -> int:
    with PilBoard() as b:
        b.set_gray(gray_from_code(153))      # upright-ish: inside the valid window
        b.run_ms(50)                          # boot
        info = b.request(proto.Hello())
        print(f"HELLO_INFO after {b.cycle / F_CPU * 1000:.1f} ms simulated: {info}")
        status = b.request(proto.GetStatus())
        print(f"STATUS: state {status.state_name}, fault {status.fault_name}, tick {status.tick}, "
              f"step_us {status.step_us}, step_us_max {status.step_us_max}")
        steps = [f - r for r, f in b.steps]
        if steps:
            print(f"control steps seen: {len(steps)}, cycles min {min(steps)} max {max(steps)}")
        print(f"DAC words: {len(b.dac_words)}, last 0x{b.dac_words[-1][1]:04x}" if b.dac_words else "no DAC words")
    return 0


def gray_from_code(code: int) -> int:
    return code ^ (code >> 1)


if __name__ == "__main__":
    cmd = sys.argv[1] if len(sys.argv) > 1 else "hello"
    if cmd == "hello":
        sys.exit(hello())
    print(__doc__)
    sys.exit(2)
