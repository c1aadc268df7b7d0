#!/usr/bin/env python3
"""A simulated Arduino Mega 2560 as avrdude sees it: the stock stk500v2 bootloader on simavr, on a pty.

:class:`SimMega` starts ``boot_harness`` (tools/avr/pil/boot_harness.c against Debian's libsimavr):
the bootloader that arduino-core-avr ships (``bootloaders/stk500v2/stk500boot_v2_mega2560.hex``) in
the boot section, the chip started from the boot reset vector (the Mega's BOOTRST fuse), UART0
bridged to a pseudo-terminal one byte per byte time at 115200 baud, the simulation paced to the wall
clock, and a reset whenever a program opens the pty (the Mega's DTR auto-reset). The application
section starts erased unless an application hex is given.

    python3 tools/avr/pil/boot.py serve [--link /tmp/mega] [--app FILE.hex]
        # then, e.g.:  make flash PORT=/tmp/mega   or   pendulum hello --port /tmp/mega
"""

from __future__ import annotations

import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
SRC = Path(__file__).with_name("boot_harness.c")
BUILD = ROOT / "build" / "avr"
HARNESS = BUILD / "boot_harness"
BOOTLOADER = Path("/usr/share/arduino/hardware/arduino/avr/bootloaders/stk500v2/stk500boot_v2_mega2560.hex")
BOOT_START = 0x3E000  # byte address of the boot section (BOOTSZ = 4096 words)
F_CPU = 16_000_000


def build_harness() -> Path:
    """Compiles boot_harness into build/avr/ when missing or older than its source."""
    from pil import compile_simavr_program  # the one build recipe for simavr harnesses

    return compile_simavr_program(SRC, HARNESS, ("-lutil",))


class SimMega:
    """boot_harness as a context manager: ``events`` collects its event lines as (kind, cycle, rest)."""

    def __init__(self, link: Path | str, app: Path | str | None = None, bootloader: Path = BOOTLOADER):
        if not Path(bootloader).exists():
            raise SystemExit(f"{bootloader} missing: apt-get install -y arduino-core-avr")
        self.link = Path(link)
        cmd = [str(build_harness()), str(bootloader), "--link", str(self.link)]
        if app:
            cmd += ["--app", str(app)]
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1
        )
        self.events: list[tuple[str, int, str]] = []
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.pty = self.wait_for("pty")[2]

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.put(line.rstrip("\n"))
        self._lines.put(None)

    def _take(self, timeout: float) -> str | None:
        line = self._lines.get(timeout=timeout)
        if line is None:
            raise RuntimeError(f"boot_harness exited ({self.proc.wait()})")
        w = line.split(maxsplit=2)
        kind = w[0]
        if kind in ("pty", "dumped", "err"):
            ev = (kind, 0, " ".join(w[1:]))
        else:
            ev = (kind, int(w[1]) if len(w) > 1 and w[1].isdigit() else 0, w[2] if len(w) > 2 else "")
        self.events.append(ev)
        if kind == "halt":
            raise RuntimeError(f"the simulated chip stopped: {line}")
        return line

    def wait_for(self, kind: str, timeout: float = 10.0, after: int = -1) -> tuple[str, int, str]:
        """The first event of `kind` with index > `after` in :attr:`events`, waiting for it."""
        deadline = time.monotonic() + timeout
        while True:
            for i, ev in enumerate(self.events):
                if i > after and ev[0] == kind:
                    return ev
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"boot_harness: no '{kind}' event within {timeout} s (events: {self.events[-8:]})")
            try:
                self._take(remaining)
            except queue.Empty:
                pass

    def drain(self) -> None:
        """Collects the events reported so far."""
        while True:
            try:
                self._take(0.0)
            except queue.Empty:
                return

    def dump(self, path: Path | str) -> bytes:
        """The application section of the simulated flash (BOOT_START bytes)."""
        n = len(self.events)
        self.proc.stdin.write(f"dump {path}\n")
        self.proc.stdin.flush()
        ev = self.wait_for("dumped", after=n - 1)
        if ev[0] != "dumped":
            raise RuntimeError(ev)
        return Path(path).read_bytes()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.close()
                self.proc.wait(timeout=10)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()

    def __enter__(self) -> "SimMega":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def serve(link: str, app: str | None) -> int:
    with SimMega(link, app) as mega:
        print(f"simulated Mega 2560 (stk500v2 bootloader) on {mega.pty} -> {link}; Ctrl-C to stop", flush=True)
        try:
            while mega.proc.poll() is None:
                time.sleep(0.5)
                n = len(mega.events)
                mega.drain()
                for i, (kind, cycle, rest) in enumerate(mega.events[n:], n):
                    if kind == "blank" and mega.events[i - 1][0] == "blank":
                        continue  # a blank chip cycles through its bootloader every ~0.9 s
                    print(f"{cycle / F_CPU:9.3f} s  {kind} {rest}".rstrip(), flush=True)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=["serve"])
    ap.add_argument("--link", default="/tmp/mega", help="symlink to the pty (default /tmp/mega)")
    ap.add_argument("--app", help="an application hex file to start with (default: erased flash)")
    a = ap.parse_args()
    sys.exit(serve(a.link, a.app))
