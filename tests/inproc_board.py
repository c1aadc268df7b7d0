"""An in-process board for client tests: the firmware core (CoreLib) ticking in a thread,
its serial line a real pseudo-terminal. Not a model of the plant: the angle port holds a fixed
Gray code (upright by default) and the cart does not move, which is all the protocol needs.

The link is paced like the real UART: at most BYTES_PER_TICK bytes (115200 baud, 8N1, 10 ms)
leave the core per tick, so the core's own transmit-buffer accounting applies.
"""
from __future__ import annotations

import os
import select
import threading
import time
import tty

from host.corelib import CoreLib

BYTES_PER_TICK = 115200 // 10 // 100


def gray(code: int) -> int:
    return code ^ (code >> 1)


class InProcBoard:
    def __init__(self, tick_s: float = 0.01, code: int = 152, eeprom: bytes | None = None):
        self.core = CoreLib()
        if eeprom is not None:
            self.core.load_eeprom(eeprom)
        self.core.init()
        self.tick_s = tick_s
        self.gray_port = gray(code)
        self.switches = 0
        self._lock = threading.Lock()
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        tty.setraw(self.master)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self._stop = threading.Event()
        self._pending = b""
        self.ticks = 0
        self._thread = threading.Thread(target=self._run, name="inproc-board", daemon=True)

    def start(self) -> "InProcBoard":
        self._thread.start()
        return self

    def set_angle_code(self, code: int) -> None:
        self.gray_port = gray(code)

    def call(self, fn, *args):
        """Runs fn(core, *args) between ticks (the core is not thread-safe)."""
        with self._lock:
            return fn(self.core, *args)

    def _run(self) -> None:
        next_tick = time.monotonic()
        while not self._stop.is_set():
            timeout = max(0.0, next_tick - time.monotonic())
            r, _, _ = select.select([self.master], [], [], timeout)
            if r:
                try:
                    data = os.read(self.master, 4096)
                except (BlockingIOError, OSError):
                    data = b""
                if data:
                    with self._lock:
                        self.core.rx(data)
            if time.monotonic() >= next_tick:
                next_tick += self.tick_s
                with self._lock:
                    self.core.tick(self.gray_port, self.switches)
                    self.ticks += 1
                    if not self._pending:
                        self._pending = self.core.tx(BYTES_PER_TICK)
                if self._pending:
                    try:
                        n = os.write(self.master, self._pending)
                        self._pending = self._pending[n:]
                    except (BlockingIOError, OSError):
                        pass
                if time.monotonic() - next_tick > 0.5:    # fell far behind (debugger, load)
                    next_tick = time.monotonic()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
