#!/usr/bin/env python3
"""Processor-in-the-loop: the real AVR image (build/avr/firmware.elf) on simavr, driven from Python.

:class:`PilBoard` starts ``pil_harness`` (tools/avr/pil/pil_harness.c against Debian's libsimavr),
wires it by the pin map of firmware/src/hal/pins.h (ports and bits from the Arduino Mega variant's
own pin table), and runs the simulated ATmega2560 in simulated time only: nothing moves between
two :meth:`PilBoard.run` calls, so a session is deterministic. UART0 carries the protocol of
docs/protocol.md (host.link.protocol encodes and decodes it); SPI bytes between DAC chip-select low and
high are DAC words; the debug pin gives the control step in cycles.

    python3 tools/avr/pil/pil.py hello              # boot the ELF, HELLO -> HELLO_INFO, GET_STATUS
    python3 tools/avr/pil/pil.py closed-loop [s]    # gains over the UART, arm, balance s seconds
    python3 tools/avr/pil/pil.py serve-pty          # the PIL rig on a pty (/tmp/pendulum-pil), real time
"""

from __future__ import annotations

import math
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

from host.link import protocol as proto  # noqa: E402
from host.sim_plant import gray_from_code  # noqa: E402,F401  (one Gray encoder for both simulated boards)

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
    switch: dict[str, str]  # CORE_IN_* name -> port/bit, e.g. "LIMIT_NEG" -> "C0"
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
        outputs = {
            "direction": pin("PIN_VFD_DIRECTION"),
            "enable": pin("PIN_VFD_ENABLE"),
            "lamp_ready": pin("PIN_LAMP_READY"),
            "lamp_armed": pin("PIN_LAMP_ARMED"),
            "lamp_running": pin("PIN_LAMP_RUNNING"),
            "lamp_fault": pin("PIN_LAMP_FAULT"),
        }
        gray_first = table[int(d["PIN_GRAY_FIRST"])]
        assert gray_first == d["PIN_GRAY_PORT_NAME"] + "0", "Gray bit 0 must be bit 0 of the Gray port"
        return cls(
            d["PIN_GRAY_PORT_NAME"],
            switches,
            pin("PIN_QUAD_A"),
            pin("PIN_QUAD_B"),
            pin("PIN_DAC_CS"),
            pin("PIN_DEBUG_STEP"),
            outputs,
        )


# ---- harness -----------------------------------------------------------------------------------
def compile_simavr_program(src: Path, out: Path, extra: tuple[str, ...] = ()) -> Path:
    """Compiles a simavr harness ``src`` into ``out`` when missing or older than its source (both harnesses:
    pil_harness for the processor in the loop, boot_harness for the upload test)."""
    if out.exists() and out.stat().st_mtime >= src.stat().st_mtime:
        return out
    flags = ["-I/usr/include/simavr", "-lsimavr"]  # Debian's layout, if pkg-config is missing
    if shutil.which("pkg-config"):
        r = subprocess.run(["pkg-config", "--cflags", "--libs", "simavr"], capture_output=True, text=True)
        if r.returncode == 0:
            flags = r.stdout.split()
    if not Path("/usr/include/simavr/sim_avr.h").exists() and "-I/usr/include/simavr" in flags:
        raise SystemExit("libsimavr not found: apt-get install -y simavr libsimavr-dev libelf-dev")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    subprocess.run(
        ["cc", "-O2", "-Wall", "-Wextra", "-Werror", "-std=gnu11", str(src), *flags, "-lelf", *extra, "-o", str(tmp)],
        check=True,
    )
    tmp.replace(out)
    return out


def build_harness() -> Path:
    """Compiles pil_harness when missing or older than its source."""
    return compile_simavr_program(HARNESS_SRC, HARNESS)


@dataclass
class RunResult:
    cycle: int = 0
    awake: int = 0  # cycles the CPU was not sleeping (cumulative)
    spi_bytes: int = 0  # cumulative
    quad_count: int = 0  # the harness's encoder position
    tx: bytes = b""
    dac: list[tuple[int, int]] = field(default_factory=list)  # (cycle, word)
    steps: list[tuple[int, int, int]] = field(default_factory=list)  # (rise, fall, isr cycles inside)
    pins: list[tuple[str, int, int]] = field(default_factory=list)  # (name, cycle, level)
    resets: list[int] = field(default_factory=list)
    isr_entries: list[tuple[int, int]] = field(default_factory=list)  # (vector, cycle) of logged vectors
    isr_from: list[int] = field(default_factory=list)  # per entry: pc (bytes) of the last instruction before it
    halted: str | None = None


class PilBoard:
    """The firmware ELF on a simulated ATmega2560, wired by pins.h."""

    def __init__(self, elf: Path = ELF, niceness: int = 0):
        """``niceness`` > 0 runs the simulator at that lower priority: it counts simulated cycles, so it loses
        nothing by yielding the CPU to what runs beside it in real time (the test suite's pty sessions)."""
        if not Path(elf).exists():
            raise SystemExit(f"{elf} missing: python3 tools/avr/build.py")
        self.pins = PinMap.load()
        self.proc = subprocess.Popen(
            [str(build_harness()), str(elf)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
            preexec_fn=(lambda: os.nice(niceness)) if niceness > 0 else None,
        )
        self._expect("ready")
        self.decoder = proto.StreamDecoder()
        self.frames: list[proto.Frame] = []  # received, not yet taken
        self.dac_words: list[tuple[int, int]] = []
        self.steps: list[tuple[int, int, int]] = []
        self.pin_log: list[tuple[str, int, int]] = []
        self.isr_entries: list[tuple[int, int]] = []  # vectors logged with log_isr()
        self.isr_from: list[int] = []  # per entry: pc of the instruction it interrupted after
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
                r.steps.append((int(w[1]), int(w[2]), int(w[3])))
            elif kind == "pin":
                r.pins.append((w[1], int(w[2]), int(w[3])))
                self.levels[w[1]] = int(w[3])
            elif kind == "reset":
                r.resets.append(int(w[1]))
            elif kind == "ientry":
                r.isr_entries.append((int(w[1]), int(w[2])))
                r.isr_from.append(int(w[3]))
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
        self.isr_entries += r.isr_entries
        self.isr_from += r.isr_from
        if r.halted:
            raise RuntimeError(f"firmware halted: {r.halted}")
        return r

    def run_ms(self, ms: float) -> RunResult:
        return self.run(int(ms * F_CPU / 1000))

    def stack_peak(self) -> int:
        """Bytes of stack used at most since the harness started (RAMEND - the lowest SP seen)."""
        self._cmd("sp")
        w = self.proc.stdout.readline().split()
        return int(w[2]) - int(w[1])

    def watchdog_kicks(self, reset: bool = False) -> tuple[int, int]:
        """(WDR instructions executed, longest gap in cycles between two kicks, or from the last kick to now)
        since the last call with reset=True; reset starts a new window from the last kick."""
        self._cmd("wdr")
        w = self.proc.stdout.readline().split()
        assert w[0] == "wdr", w
        count, gap, last = (int(v) for v in w[1:4])
        if reset:
            self._cmd("wdrreset")
        return count, max(gap, self.cycle - last)

    def interrupts_off(self, reset: bool = False) -> tuple[int, int, int]:
        """(cycles, first pc, last pc): the longest stretch the main program held interrupts off (I clear
        outside an ISR) since the last call with reset=True; pcs are byte addresses (avr-addr2line -e ELF)."""
        self._cmd("ioff")
        w = self.proc.stdout.readline().split()
        assert w[0] == "ioff", w
        if reset:
            self._cmd("ioffreset")
        return int(w[1]), int(w[2]), int(w[3])

    def profile(self, on: bool) -> None:
        """Start (True) or stop adding every instruction's cycles to its address (profile_dump)."""
        self._cmd(f"profile {1 if on else 0}")

    def profile_dump(self, reset: bool = False) -> dict[int, int]:
        """Cycles per instruction address (bytes) since the last reset, interrupts included."""
        self._cmd("profdump")
        out = {}
        while True:
            w = self.proc.stdout.readline().split()
            if w[0] == "end":
                break
            out[int(w[1])] = int(w[2])
        if reset:
            self._cmd("profreset")
        return out

    def log_isr(self, vector: int) -> None:
        """Record the cycle of every entry of an interrupt vector (in isr_entries)."""
        self._cmd(f"isrlog {int(vector)}")

    def isr_stats(self, reset: bool = False) -> dict[int, tuple[int, int, int, int]]:
        """Per interrupt vector served: (count, total cycles, min, max)."""
        self._cmd("stats")
        if reset:
            self._cmd("statsreset")
        out = {}
        while True:
            w = self.proc.stdout.readline().split()
            if w[0] == "end":
                return out
            out[int(w[1])] = tuple(int(v) for v in w[2:6])  # count, total, min, max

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


# ---- closed loop: the simulated board's plant against the real binary -------------------------
# SAVE_PARAMS blocks the firmware for the EEPROM writes: ~3.3 ms per changed byte (pil_harness
# models the chip's programming time), about 0.7 s for a whole image.
SAVE_TIMEOUT_MS = 3000.0

SUB_MS = 1.0  # plant step and sensor update period
SUB_CYCLES = int(F_CPU * SUB_MS / 1000)


class PilRig:
    """The real firmware on simavr in closed loop with host.sim_plant's nonlinear cart-pendulum.

    Every SUB_MS of simulated time: the plant's cart position becomes quadrature edges spread
    evenly over the interval, its angle the Gray code on the port (same quantisation as
    host.sim_plant.SimBoard), its position the rail-end switches; the AVR runs SUB_MS; the last
    DAC word, direction and enable pins become the force (code / 4095 * actuator_full_scale) held
    over the next SUB_MS. A hand holds the pendulum at theta0 until the RUNNING lamp lights.
    """

    def __init__(
        self,
        model: str = "seed002",
        theta0: float = 0.02,
        x0: float = 0.0,
        hold: bool = True,
        elf: Path = ELF,
        **plant_overrides,
    ):
        from host.sim_plant import Plant, PlantConfig

        self.cfg = PlantConfig.from_model(model, **plant_overrides)
        self.plant = Plant(self.cfg, (x0, 0.0, theta0, 0.0))
        self.plant.hold_theta = theta0 if hold else None
        self.board = PilBoard(elf)
        self.switches = 0  # CORE_IN_* bits pressed by the test (limits come from x)
        self.sensor_override: int | None = None  # raw Gray port value forced by a test
        self.code = 0
        self._origin = self._count()
        self._last_gray = None
        self._last_sw = None
        self.time_s = 0.0
        self.released = not hold
        self._apply_sensors()

    def close(self) -> None:
        self.board.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- wiring (as host.sim_plant.SimBoard)
    def _count(self) -> int:
        return math.floor(self.plant.state[0] / self.cfg.x_m_per_count)

    def gray_port(self) -> int:
        c = self.cfg
        code = math.floor(self.plant.state[2] / c.theta_rad_per_count + c.theta_zero_code + 0.5)
        code = max(c.gray_min_code, min(c.gray_max_code, code))
        return gray_from_code(code & 0xFF)

    def limit_switches(self) -> int:
        x, at = self.plant.state[0], self.cfg.limit_switch_at
        return (CORE_IN["LIMIT_NEG"] if x <= -at else 0) | (CORE_IN["LIMIT_POS"] if x >= at else 0)

    def drive(self) -> float:
        lv = self.board.levels
        if not lv.get("enable", 0):
            return 0.0
        f = self.code / 4095.0 * self.cfg.actuator_full_scale
        return f if lv.get("direction", 0) else -f

    def _apply_sensors(self) -> None:
        target = self._count() - self._origin
        delta = target - self._quad_now
        if delta:
            self.board.quad_to(target, SUB_CYCLES // (abs(delta) + 1))
            self._quad_now = target
        g = self.gray_port() if self.sensor_override is None else self.sensor_override
        if g != self._last_gray:
            self.board.set_gray(g)
            self._last_gray = g
        sw = self.switches | self.limit_switches()
        if sw != self._last_sw:
            self.board.set_switches(sw)
            self._last_sw = sw

    _quad_now = 0

    # -- time
    def step(self) -> RunResult:
        self._apply_sensors()
        r = self.board.run(SUB_CYCLES)
        if r.dac:
            self.code = r.dac[-1][1] & 0x0FFF
        if not self.released and self.board.levels.get("lamp_running"):
            self.plant.hold_theta = None
            self.released = True
        self.plant.step(SUB_MS / 1000.0, self.drive())
        self.time_s += SUB_MS / 1000.0
        return r

    def run(self, seconds: float, every=None) -> None:
        for _ in range(int(round(seconds * 1000.0 / SUB_MS))):
            self.step()
            if every:
                every(self)

    def request(self, msg: proto.Message, timeout_ms: float = 200.0) -> proto.Message:
        """A command and its reply, with the plant running meanwhile."""
        seq = self.board.send(msg)
        for _ in range(int(timeout_ms / SUB_MS)):
            self.step()
            for i, f in enumerate(self.board.frames):
                if f.seq == seq and f.type != proto.MSG["TELEMETRY"]:
                    del self.board.frames[i]
                    return proto.parse(f)
        raise TimeoutError(f"no reply to {msg.name} within {timeout_ms} ms of simulated time")

    def command(self, msg: proto.Message, timeout_ms: float = 200.0) -> proto.Message:
        reply = self.request(msg, timeout_ms)
        if not isinstance(reply, proto.Ack):
            raise RuntimeError(f"{msg.name}: {reply.describe() if isinstance(reply, proto.Nack) else reply}")
        return reply

    def set_params(self, values: dict) -> None:
        pairs = list(values.items())
        for chunk in proto.chunk_pairs(pairs):
            self.command(proto.SetParam.from_values(dict(chunk)))


CORE_IN = {
    "LIMIT_NEG": 1,
    "LIMIT_POS": 2,
    "BTN_JOG_NEG": 4,
    "BTN_JOG_POS": 8,
    "BTN_ZERO": 16,
    "BTN_ARM": 32,
    "BTN_STOP": 64,
}


def telemetry_gaps(frames: list[proto.Frame]) -> int:
    """TELEMETRY frames missing from a sequence, from their seq numbers (mod 256)."""
    seqs = [f.seq for f in frames if f.type == proto.MSG["TELEMETRY"]]
    return sum(((b - a) & 0xFF) - 1 for a, b in zip(seqs, seqs[1:]))


def closed_loop(seconds: float = 10.0) -> int:
    from host import gains
    from host.model import catalog

    d = gains.design(catalog.load_model("seed002"))
    with PilRig(theta0=0.03) as rig:
        rig.run(0.05)
        info = rig.request(proto.Hello())
        print(f"boot: {info.state_name} {info.fault_name} (boot_flags {info.boot_flags})")
        rig.set_params(gains.firmware_params(d))
        rig.command(proto.SaveParams(), timeout_ms=SAVE_TIMEOUT_MS)
        if info.state == proto.STATE["FAULT"]:
            rig.command(proto.ClearFault())
        rig.command(proto.TelemetryCfg(1))
        rig.command(proto.ZeroCart())  # the rig's cart starts at the centre: referenced there
        rig.command(proto.Arm())
        rig.board.frames.clear()
        worst = [0.0, 0.0]

        def watch(r):
            worst[0] = max(worst[0], abs(r.plant.state[0]))
            worst[1] = max(worst[1], abs(r.plant.state[2]))

        t0 = rig.time_s
        rig.run(seconds, every=watch)
        tl = [proto.parse(f) for f in rig.board.frames if f.type == proto.MSG["TELEMETRY"]]
        gaps = telemetry_gaps(rig.board.frames)
        status = rig.request(proto.GetStatus())
        print(
            f"{rig.time_s - t0:.1f} s closed loop: state {status.state_name}, fault {status.fault_name}; "
            f"max |x| {worst[0]:.3f} m, max |theta| {worst[1]:.4f} rad; final x {rig.plant.state[0]:+.4f} "
            f"theta {rig.plant.state[2]:+.4f}"
        )
        print(
            f"telemetry frames {len(tl)}, missing {gaps}, decoder errors {rig.board.decoder.stats.errors}, "
            f"tx_dropped {status.tx_dropped}, overruns {status.overruns}, step_us max {status.step_us_max}"
        )
        return 0 if status.state == proto.STATE["RUNNING"] and gaps == 0 else 1


def serve_pty(
    link: str | None = "/tmp/pendulum-pil", seconds: float | None = None, realtime: bool = True, theta0: float = 0.02
) -> int:
    """The PIL rig on a pseudo-terminal: point the bench CLI (or any client) at the printed path.

    Paced to the wall clock (simavr runs the closed loop at roughly 2x real time here), so host
    timeouts and heartbeats mean what they mean on the real board; --fast drops the pacing."""
    import errno
    import select
    import time
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    path = os.ttyname(slave)
    if link:
        if os.path.islink(link) or os.path.exists(link):
            os.unlink(link)
        os.symlink(path, link)
    print(f"PIL board (real firmware on simavr) on {path}" + (f" -> {link}" if link else ""), flush=True)
    rig = PilRig(theta0=theta0)
    t_wall = time.monotonic()
    try:
        while seconds is None or rig.time_s < seconds:
            if realtime:
                delay = t_wall + rig.time_s - time.monotonic()
                if delay > 0:
                    select.select([master], [], [], delay)
            try:
                data = os.read(master, 4096)
                rig.board.uart_send(data)
            except OSError as e:
                if e.errno not in (errno.EAGAIN, errno.EIO):
                    raise
            r = rig.step()
            rig.board.frames.clear()  # the client decodes; keep nothing here
            if r.tx:
                try:
                    os.write(master, r.tx)
                except OSError as e:
                    if e.errno not in (errno.EAGAIN, errno.EIO):
                        raise
    except KeyboardInterrupt:
        pass
    finally:
        rig.close()
        os.close(master)
        os.close(slave)
        if link and os.path.islink(link):
            os.unlink(link)
    return 0


def hello() -> int:
    with PilBoard() as b:
        b.set_gray(gray_from_code(153))  # upright-ish: inside the valid window
        b.run_ms(50)  # boot
        info = b.request(proto.Hello())
        print(f"HELLO_INFO after {b.cycle / F_CPU * 1000:.1f} ms simulated: {info}")
        status = b.request(proto.GetStatus())
        print(
            f"STATUS: state {status.state_name}, fault {status.fault_name}, tick {status.tick}, "
            f"step_us {status.step_us}, step_us_max {status.step_us_max}"
        )
        steps = [f - r for r, f, _ in b.steps]
        if steps:
            print(f"control steps seen: {len(steps)}, cycles min {min(steps)} max {max(steps)}")
        print(f"DAC words: {len(b.dac_words)}, last 0x{b.dac_words[-1][1]:04x}" if b.dac_words else "no DAC words")
    return 0


if __name__ == "__main__":
    cmd = sys.argv[1] if len(sys.argv) > 1 else "hello"
    if cmd == "hello":
        sys.exit(hello())
    if cmd == "serve-pty":
        import argparse

        ap = argparse.ArgumentParser(prog="pil.py serve-pty")
        ap.add_argument("--link", default="/tmp/pendulum-pil", help="symlink to the pty ('' for none)")
        ap.add_argument("--seconds", type=float, default=None, help="stop after this much simulated time")
        ap.add_argument("--fast", action="store_true", help="do not pace to the wall clock")
        a = ap.parse_args(sys.argv[2:])
        sys.exit(serve_pty(a.link or None, a.seconds, not a.fast))
    if cmd == "closed-loop":
        sys.exit(closed_loop(float(sys.argv[2]) if len(sys.argv) > 2 else 10.0))
    print(__doc__)
    sys.exit(2)
