"""An in-process board for client tests: the firmware core (CoreLib) ticking in a thread,
its serial line a real pseudo-terminal. Not a model of the plant: the angle port holds a fixed
Gray code (upright by default) and the cart does not move, which is all the protocol needs.

The link is paced like the real UART: at most BYTES_PER_TICK bytes (115200 baud, 8N1, 10 ms)
leave the core per tick, so the core's own transmit-buffer accounting applies.

It ticks on the wall clock: only for tests that need a board behind a real pty or socket (a command opened
by port path, the client's serial transport, the heartbeat), each saying so in a "# Real time:" line;
everything else drives a SimBoard on simulated time (tests/lockstep_port.py, host.link.lockstep).
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time
import tty

from host.firmware.corelib import CoreLib
from host.sim_plant import accept_shipped_design, gray_from_code as gray

BYTES_PER_TICK = 115200 // 10 // 100


class InProcBoard:
    def __init__(
        self,
        tick_s: float = 0.01,
        code: int = 152,
        eeprom: bytes | None = None,
        transport: str = "pty",
        sim=None,
        accept_design: bool = True,
    ):
        """transport "pty" (self.path is the slave's path) or "socket" (self.url is socket://...).
        sim: a host.sim_plant.SimBoard to run instead of the bare core (the plant moves).
        accept_design: the bare core boots with design_id 1, so ARM is not refused NOT_DESIGNED (a SimBoard
        decides that itself: host.sim_plant.SimBoard.design_accepted)."""
        self.sim = sim
        self.core = sim.core if sim is not None else CoreLib()
        if sim is None:
            if eeprom is not None:
                self.core.load_eeprom(eeprom)
            self.core.init()
            if accept_design:  # the client tests arm the bare core; its gains are not the point
                accept_shipped_design(self.core)
        self.tick_s = tick_s
        self.gray_port = gray(code)
        self.switches = 0
        self.mangle = None  # callable(bytes) -> bytes applied to what the board sends
        self._lock = threading.Lock()
        self.transport = transport
        self.slave = None
        if transport == "pty":
            self.master, self.slave = os.openpty()
            tty.setraw(self.slave)
            tty.setraw(self.master)
            os.set_blocking(self.master, False)
            self.path = self.url = os.ttyname(self.slave)
        else:
            self._server = socket.create_server(("127.0.0.1", 0))
            self.url = "socket://127.0.0.1:%d" % self._server.getsockname()[1]
            self.path = self.url
            self.master = None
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

    def _read(self) -> bytes:
        try:
            if self.transport == "pty":
                return os.read(self.master, 4096)
            return self.master.recv(4096)
        except (BlockingIOError, OSError):
            return b""

    def _write(self, data: bytes) -> int:
        try:
            if self.transport == "pty":
                return os.write(self.master, data)
            return self.master.send(data)
        except (BlockingIOError, OSError):
            return 0

    def _run(self) -> None:
        if self.transport == "socket":
            self._server.settimeout(0.1)
            while not self._stop.is_set():
                try:
                    self.master, _ = self._server.accept()
                    self.master.setblocking(False)
                    break
                except socket.timeout:
                    continue
            else:
                return
        next_tick = time.monotonic()
        while not self._stop.is_set():
            timeout = max(0.0, next_tick - time.monotonic())
            r, _, _ = select.select([self.master], [], [], timeout)
            if r:
                data = self._read()
                if data:
                    with self._lock:
                        if self.sim is not None:
                            self.sim.write(data)
                        else:
                            self.core.rx(data)
            if time.monotonic() >= next_tick:
                next_tick += self.tick_s
                with self._lock:
                    if self.sim is not None:
                        self.sim.tick()
                        out = self.sim.read()
                    else:
                        self.core.tick(self.gray_port, self.switches)
                        out = self.core.tx(BYTES_PER_TICK) if not self._pending else b""
                    self.ticks += 1
                    if out and self.mangle is not None:
                        out = self.mangle(out)
                    self._pending += out
                if self._pending:
                    n = self._write(self._pending)
                    self._pending = self._pending[n:]
                if time.monotonic() - next_tick > 0.5:  # fell far behind (debugger, load)
                    next_tick = time.monotonic()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        if self.transport == "pty":
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass
        else:
            for s in (self.master, self._server):
                try:
                    s.close()
                except (OSError, AttributeError):
                    pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
