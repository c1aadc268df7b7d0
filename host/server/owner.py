"""The port owner: one process holds the board's serial port and shares it (``pendulum serve``).

:class:`PortOwner` opens the port once and keeps it. A thread reads the line and one writes it (pyserial
blocks; the rest runs on one asyncio loop). Every frame from the board is decoded: TELEMETRY goes into a
ring of the last minutes (:attr:`PortOwner.history`) and out to every subscriber at the rate it asked for;
a reply goes back to whoever sent the command, found by the seq the owner gave that command on the line.
Commands from all clients are written in the order they arrive. Every command that changes the board (ARM,
STOP, SET_PARAM with its old and new values, ...), its refusal, and every change of the board's state and
fault become an *event* (:meth:`PortOwner.event`), time-stamped with the board's tick, which logs record
and the dashboard shows.

Failing safe: a command is never sent twice or reordered; a client that does not read its telemetry is
disconnected rather than allowed to hold up the others; the owner adds no heartbeat of its own to a run
that a command-line client armed (that client's HEARTBEAT frames pass through, so the board faults
HEARTBEAT when the client or the owner dies, as without a server); a run armed from the dashboard is kept
alive by the owner only while a dashboard is connected (:data:`DASHBOARD_HEARTBEAT_MS`). A board that
resets or is unplugged is reopened every second until it answers again.
"""

from __future__ import annotations

import asyncio
import collections
import json
import math
import os
import queue
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import serial

from host.firmware import defs as fd
from host.link import protocol as P
from host.link.client import check_compatible, open_port, resolve_port, _resets_on_open, _keep_dtr_on_close
from host.errors import BoardError, ProtocolMismatch

HISTORY_S = 300  # telemetry kept in memory [s of board time at 100 Hz]
DASHBOARD_HEARTBEAT_MS = 1000  # the board's heartbeat timeout for a run armed from the dashboard
# the dashboard's beat [s, wall clock]: the timeout is board time, 125 ms of wall clock on a sim at --speed 8, so a
# beat every 50 ms leaves 75 ms for this process's loop to be late (20 frames of 8 bytes a second)
BEAT_PERIOD_S = 0.05
CLIENT_BACKLOG_BYTES = 32 * 1024  # a client this far behind (plus its socket's buffer: ~9 s of 100 Hz) is dropped
CLIENT_SNDBUF = 32 * 1024
REQUEST_TIMEOUT_S = 1.0
RECONNECT_S = 1.0
RESET_WAIT_S = 2.0  # a Mega's bootloader window after the port opens

# commands that change the board: their ACK (or NACK) is an event
EVENT_COMMANDS = {
    P.MSG[n]
    for n in (
        "SET_PARAM",
        "SAVE_PARAMS",
        "RESTORE_DEFAULTS",
        "ARM",
        "DISARM",
        "STOP",
        "CLEAR_FAULT",
        "ZERO_CART",
        "HOME",
        "EXCITE",
        "HEARTBEAT",
    )
}
MOTION_STATES = {P.STATE[n] for n in fd.motion_states()} | {P.STATE["BRAKING"]}


def peer_label(sock: socket.socket | None) -> str:
    """'pendulum set (pid 1234)': the program at the other end of a Unix socket, from SO_PEERCRED."""
    if sock is None or not hasattr(socket, "SO_PEERCRED"):
        return "a client"
    try:
        pid, _, _ = struct.unpack("3i", sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i")))
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        words = [a.decode(errors="replace") for a in argv if a]
        name = "pendulum"
        for i, w in enumerate(words):
            if w.endswith("pendulum") or w == "host" or w.endswith("bench.py"):
                sub = next((x for x in words[i + 1 :] if not x.startswith("-")), "")
                name = f"pendulum {sub}".strip()
                break
        else:
            name = os.path.basename(words[0]) if words else "a client"
        return f"{name} (pid {pid})"
    except (OSError, struct.error, IndexError):
        return "a client"


def comes_back(url: str) -> bool:
    """Whether a lost port is worth reopening by its name: a device (/dev/ttyACM0 returns when the cable does) or
    a link (`pendulum sim --link` points it at the new board), not a bare pseudo-terminal (/dev/pts/N): once its
    board is gone the kernel gives the number to the next program that opens a terminal (a shell, another
    simulated board), whose line the server must not take."""
    return not url.startswith("/dev/pts/")


@dataclass
class Route:
    """Where the board's reply to one command goes."""

    msg: P.Message | None
    client: "MuxClient | None" = None
    client_seq: int = 0
    future: asyncio.Future | None = None
    source: str = "server"


@dataclass
class MuxClient:
    """One MUX connection: a command-line client that believes it talks to the board."""

    cid: int
    label: str
    writer: asyncio.StreamWriter
    decimation: int = 0
    open: bool = True

    def send(self, data: bytes) -> bool:
        if not self.open:
            return False
        try:
            if self.writer.transport.get_write_buffer_size() > CLIENT_BACKLOG_BYTES:
                return False
            self.writer.write(data)
            return True
        except (ConnectionError, RuntimeError):
            self.open = False
            return False


@dataclass
class Subscriber:
    """A consumer inside the server (the dashboard's websockets, a CTL event stream, a log)."""

    on_telemetry: Callable[[float, P.Telemetry], None] | None = None
    on_event: Callable[[dict], None] | None = None
    name: str = ""
    extra: dict = field(default_factory=dict)


class PortOwner:
    """Owns one board's port; see the module's docstring."""

    def __init__(self, url: str | None, baud: int = fd.serial_baud(), history_s: float = HISTORY_S):
        self.url = resolve_port(url)
        self.baud = baud
        self.history: collections.deque = collections.deque(maxlen=int(history_s / fd.TICK_S))
        self.events: collections.deque = collections.deque(maxlen=5000)
        self.params: dict[str, float | int] = {}
        self.info: P.HelloInfo | None = None
        self.connected = False
        self.released = False
        self.link_note = "not opened yet"
        self.last: P.Telemetry | None = None
        self.last_rx_wall = 0.0
        self.heartbeat_ms = 0
        self.heartbeat_owner: str | None = None  # "dashboard", or a client's label
        self.heartbeat_set_at = 0.0
        self.dashboards = 0  # websockets open now
        self.frames_in = 0
        self.subscribers: list[Subscriber] = []
        self.clients: dict[int, MuxClient] = {}
        self._routes: dict[int, Route] = {}
        self._seq = 0
        self._cid = 0
        self._ser: Any = None
        self._reader: threading.Thread | None = None  # the present port's reader thread
        self._gen = 0
        self._decoder = P.StreamDecoder()
        self._out: queue.Queue = queue.Queue()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: list[asyncio.Task] = []
        self._closing = False

    # ---- the line -------------------------------------------------------------------------------------
    async def start(self) -> None:
        """Opens the port (errors propagate: a busy or absent port ends ``serve`` at once) and brings the
        board up; then keeps it (reopening it when it goes)."""
        self._loop = asyncio.get_running_loop()
        threading.Thread(target=self._writer_thread, name="port-writer", daemon=True).start()
        self._open()
        await self._bring_up()
        self._tasks.append(asyncio.create_task(self._keeper()))

    def _open(self) -> None:
        ser = open_port(self.url, self.baud)
        if _resets_on_open(self.url):
            _keep_dtr_on_close(ser)
        self._gen += 1
        self._ser = ser
        self._decoder.reset()
        self._reader = threading.Thread(
            target=self._reader_thread, args=(ser, self._gen), name="port-reader", daemon=True
        )
        self._reader.start()

    def _reader_thread(self, ser, gen: int) -> None:
        loop = self._loop
        assert loop is not None
        while gen == self._gen and not self._closing:
            try:
                data = ser.read(max(1, ser.in_waiting))
            except Exception as e:  # unplugged, reset, closed under us
                if gen == self._gen:
                    loop.call_soon_threadsafe(self._lost, gen, str(e) or type(e).__name__)
                return
            if data:
                loop.call_soon_threadsafe(self._on_bytes, data, gen)

    def _writer_thread(self) -> None:
        while True:
            item = self._out.get()
            if item is None:
                return
            gen, data = item
            ser = self._ser
            if gen != self._gen or ser is None:
                continue
            try:
                ser.write(data)
                ser.flush()
            except Exception as e:
                if self._loop is not None:
                    self._loop.call_soon_threadsafe(self._lost, gen, f"write failed: {e}")

    def _write(self, data: bytes) -> None:
        self._out.put((self._gen, data))

    def _lost(self, gen: int, why: str) -> None:
        if gen != self._gen or not self.connected and self._ser is None:
            return
        self._close_port()
        self.connected = False
        self.link_note = f"board lost: {why}"
        if comes_back(self.url):
            self.event("link", f"board lost ({why}); reopening {self.url} every {RECONNECT_S:g} s", source="server")
        else:
            self.link_note += " (a pseudo-terminal's number is not reopened; start the board and a server anew)"
            self.event("link", f"board lost ({why}); {self.url} is a pseudo-terminal: not reopened", source="server")

    def _close_port(self) -> None:
        self._gen += 1
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:
                pass
        for seq, r in list(self._routes.items()):
            if r.future is not None and not r.future.done():
                r.future.set_exception(BoardError("the board's port closed"))
        self._routes.clear()

    async def _keeper(self) -> None:
        """Reopens a lost port; keeps a dashboard's run alive while a dashboard is connected."""
        next_beat = 0.0
        while not self._closing:
            await asyncio.sleep(BEAT_PERIOD_S)
            if not self.connected and not self.released:
                if not comes_back(self.url):
                    continue  # said when it was lost (_lost)
                try:
                    self._open()
                    await self._bring_up()
                except (BoardError, serial.SerialException, OSError) as e:
                    self._close_port()
                    self.link_note = f"board lost: {e}"
                    await asyncio.sleep(RECONNECT_S)
                continue
            if self.heartbeat_owner == "dashboard" and self.connected:
                now = time.monotonic()
                running = self.last is not None and self.last.state in MOTION_STATES
                if not running and now - self.heartbeat_set_at > 1.0:  # the run is over: heartbeat off
                    await self._set_heartbeat_quietly(0)
                elif self.dashboards > 0 and now >= next_beat:
                    self._send_internal(P.Heartbeat(DASHBOARD_HEARTBEAT_MS))
                    next_beat = now + BEAT_PERIOD_S

    async def _set_heartbeat_quietly(self, ms: int) -> None:
        try:
            await self.request(P.Heartbeat(ms), source="server")
        except BoardError:
            pass

    async def _bring_up(self) -> None:
        """HELLO (waiting out a Mega's reset), telemetry at every tick, the parameters read once."""
        info = None
        for wait in (0.3, RESET_WAIT_S + 1.0, 1.0):
            try:
                info = await self.request(P.Hello(), timeout=wait, source="server", quiet=True)
                break
            except BoardError:
                continue
        if not isinstance(info, P.HelloInfo):
            raise BoardError(f"{self.url}: the board does not answer HELLO")
        self.info = info
        try:
            check_compatible(info)
            mismatch = ""
        except ProtocolMismatch as e:
            mismatch = str(e)
        self.connected = True
        self.link_note = "connected"
        if mismatch:
            self.event("link", f"board connected but {mismatch}", source="server")
            return
        await self.request(P.TelemetryCfg(1), source="server", quiet=True)
        await self.refresh_params()
        st = await self.request(P.GetStatus(), source="server", quiet=True)
        if isinstance(st, P.Status):
            self.heartbeat_ms = st.heartbeat_timeout_ms
        self.event(
            "link", f"board connected: firmware {info.firmware_version}, state {info.state_name}", source="server"
        )

    async def refresh_params(self) -> None:
        values = {}
        for p in fd.load_params():
            r = await self.request(P.GetParam(p.id), source="server", quiet=True)
            if isinstance(r, P.ParamValue):
                values[p.name] = r.value
        self.params = values

    def release(self) -> None:
        """Lets go of the port (``pendulum upload`` needs it); :meth:`acquire` takes it back."""
        self.released = True
        self._close_port()
        # The reader thread may still be inside select() on the closed descriptor, which keeps the open file and
        # its lock alive until the call returns (up to its 50 ms timeout, longer under load): the port is free
        # for an upload only once the thread has seen the close.
        reader = self._reader
        if reader is not None and reader is not threading.current_thread():
            reader.join(2.0)
        self.connected = False
        self.link_note = "released (an upload has the port)"
        self.event("link", "port released for an upload", source="server")

    async def acquire(self) -> None:
        self.released = False
        self._open()
        try:
            await self._bring_up()
        except BaseException:
            self._close_port()  # the keeper tries again every second
            raise

    def close(self) -> None:
        self._closing = True
        self._close_port()
        self._out.put(None)
        for t in self._tasks:
            t.cancel()

    # ---- frames from the board ---------------------------------------------------------------------------
    def _on_bytes(self, data: bytes, gen: int) -> None:
        if gen != self._gen:
            return
        for frame in self._decoder.feed(data):
            if frame.type < 0x80:
                continue
            if frame.type == P.MSG["TELEMETRY"]:
                try:
                    t = P.parse(frame)
                except P.ProtocolError:
                    continue
                assert isinstance(t, P.Telemetry)
                self._on_telemetry(t, frame)
                continue
            route = self._routes.pop(frame.seq, None)
            if route is None:
                continue
            try:
                reply = P.parse(frame)
            except P.ProtocolError as e:
                if route.future is not None and not route.future.done():
                    route.future.set_exception(BoardError(f"bad reply: {e}"))
                continue
            self._note_reply(route, reply)
            if route.future is not None:
                if not route.future.done():
                    route.future.set_result(reply)
            elif route.client is not None:
                payload = frame.payload
                if isinstance(reply, P.Status):  # the client sees its own telemetry rate
                    payload = P.Status(**{**reply.__dict__, "telemetry_decimation": route.client.decimation}).payload()
                route.client.send(P.encode_frame(frame.type, route.client_seq, payload))

    def _on_telemetry(self, t: P.Telemetry, frame: P.Frame) -> None:
        now = time.time()
        self.frames_in += 1
        self.last_rx_wall = now
        prev, self.last = self.last, t
        self.history.append((now, t))
        if prev is None or prev.state != t.state or prev.fault != t.fault:
            was = "—" if prev is None else prev.state_name + (f" {prev.fault_name}" if prev.fault else "")
            now_s = t.state_name + (f" {t.fault_name}" if t.fault else "")
            if prev is not None:
                self.event("state", f"{was} -> {now_s}", source="board", state=t.state_name, fault=t.fault_name)
        for c in list(self.clients.values()):
            d = c.decimation
            if d and t.tick % d == 0:
                if not c.send(P.encode_frame(frame.type, (t.tick // d) & 0xFF, frame.payload)):
                    self._drop_client(c, "it does not read its telemetry")
        for s in list(self.subscribers):
            if s.on_telemetry is not None:
                s.on_telemetry(now, t)

    def _note_reply(self, route: Route, reply: P.Message) -> None:
        msg = route.msg
        if msg is None or msg.TYPE not in EVENT_COMMANDS:
            return
        name = P.msg_name(msg.TYPE)
        if isinstance(reply, P.Nack):
            self.event(
                "refused",
                f"{name} refused: {reply.error_name}" + (f" ({reply.param.name})" if reply.param else ""),
                source=route.source,
                command=name,
                error=reply.error_name,
            )
            return
        if not isinstance(reply, P.Ack):
            return
        if isinstance(msg, P.SetParam):
            changes = {}
            for pid, value in msg.values().items():
                p = P.param(pid)
                old = self.params.get(p.name)
                self.params[p.name] = value
                changes[p.name] = [old, value]
            text = ", ".join(f"{n} {_num(o)} -> {_num(v)}" for n, (o, v) in changes.items())
            self.event("command", f"SET_PARAM {text}", source=route.source, command=name, changes=changes)
            return
        if isinstance(msg, P.Heartbeat):
            changed = msg.timeout_ms != self.heartbeat_ms
            self.heartbeat_ms = msg.timeout_ms
            if changed:
                self.heartbeat_set_at = time.monotonic()
            if route.source != "server" or msg.timeout_ms == 0:
                self.heartbeat_owner = None if msg.timeout_ms == 0 else route.source
            if changed:
                self.event("command", f"HEARTBEAT {msg.timeout_ms} ms", source=route.source, command=name)
            return
        if isinstance(msg, P.RestoreDefaults):
            self._schedule(self.refresh_params())
        detail = ""
        if isinstance(msg, P.Excite):
            detail = f" signal {msg.signal} amplitude {msg.amplitude:g} for {msg.duration_s:g} s"
        self.event("command", name + detail, source=route.source, command=name)

    def _schedule(self, coro) -> None:
        self._tasks.append(asyncio.ensure_future(coro))

    # ---- commands ------------------------------------------------------------------------------------------
    def _next_seq(self) -> int:
        for _ in range(256):
            self._seq = (self._seq + 1) & 0xFF
            if self._seq not in self._routes:
                return self._seq
        raise BoardError("256 commands in flight: the board does not answer")

    def _send_internal(self, msg: P.Message) -> None:
        """A command whose reply nobody waits for (the dashboard's heartbeat)."""
        if not self.connected:
            return
        seq = self._next_seq()
        self._routes[seq] = Route(msg, source="server")
        self._write(P.encode(msg, seq))

    async def request(
        self, msg: P.Message, timeout: float = REQUEST_TIMEOUT_S, source: str = "dashboard", quiet: bool = False
    ) -> P.Message:
        """Sends msg in its turn and returns the board's reply (BoardError when there is none in time)."""
        if self._ser is None:
            raise BoardError(f"the board is not connected ({self.link_note})")
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        seq = self._next_seq()
        self._routes[seq] = Route(None if quiet else msg, future=fut, source=source)
        self._write(P.encode(msg, seq))
        try:
            return await asyncio.wait_for(fut, timeout)
        except asyncio.TimeoutError:
            self._routes.pop(seq, None)
            raise BoardError(f"no reply to {msg.name} within {timeout:g} s") from None

    # ---- clients ---------------------------------------------------------------------------------------------
    async def serve_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """One connection on the Unix socket: MUX (board frames) or CTL (JSON lines)."""
        sock = writer.get_extra_info("socket")
        label = peer_label(sock)
        try:  # a small kernel buffer, so a client that stops reading shows soon
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, CLIENT_SNDBUF)
        except (OSError, AttributeError):
            pass
        try:
            first = await asyncio.wait_for(reader.readline(), 5.0)
        except (asyncio.TimeoutError, ConnectionError):
            writer.close()
            return
        try:
            if first.strip() == b"MUX":
                await self._serve_mux(reader, writer, label)
            elif first.strip() == b"CTL":
                await self._serve_ctl(reader, writer, label)
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        finally:
            try:
                writer.close()
            except Exception:
                pass

    async def _serve_mux(self, reader, writer, label: str) -> None:
        self._cid += 1
        c = MuxClient(self._cid, label, writer)
        self.clients[c.cid] = c
        dec = P.StreamDecoder()
        try:
            while c.open:
                data = await reader.read(4096)
                if not data:
                    break
                for frame in dec.feed(data):
                    self._from_client(c, frame)
                if writer.transport.get_write_buffer_size() > 0:
                    await writer.drain()
        finally:
            self._drop_client(c, None)

    def _drop_client(self, c: MuxClient, why: str | None) -> None:
        if self.clients.pop(c.cid, None) is None:
            return
        c.open = False
        for seq, r in list(self._routes.items()):
            if r.client is c:
                r.client = None  # its reply still arrives; nobody gets it
        if why:
            self.event("link", f"{c.label} disconnected: {why}", source="server")
            try:
                c.writer.close()
            except Exception:
                pass
        if self.heartbeat_owner == c.label and self.heartbeat_ms:
            self.event(
                "link",
                f"{c.label} left with the board's heartbeat at {self.heartbeat_ms} ms: the board "
                "faults HEARTBEAT unless another client keeps it",
                source="server",
            )

    def _from_client(self, c: MuxClient, frame: P.Frame) -> None:
        if frame.type == P.MSG["TELEMETRY_CFG"] and len(frame.payload) == 1:
            c.decimation = frame.payload[0]  # this client's rate; the board stays at every tick
            c.send(P.encode(P.Ack(frame.type), frame.seq))
            return
        if self._ser is None:
            return  # no board: the client's request times out
        try:
            msg = P.parse(frame)
        except P.ProtocolError:
            msg = None  # the board answers a malformed command itself
        try:
            seq = self._next_seq()
        except BoardError:
            return  # 256 commands unanswered: this one times out too
        self._routes[seq] = Route(msg, client=c, client_seq=frame.seq, source=c.label)
        self._write(P.encode_frame(frame.type, seq, frame.payload))

    async def _serve_ctl(self, reader, writer, label: str) -> None:
        sub: Subscriber | None = None
        try:
            while True:
                try:
                    line = await reader.readline()
                except (ValueError, asyncio.LimitOverrunError):  # a line over the stream's 64 KiB limit
                    writer.write(b'{"ok": false, "error": "request line too long (at most 64 KiB); closed"}\n')
                    await writer.drain()
                    return
                if not line:
                    return
                try:
                    req = json.loads(line)
                    op = req["op"]
                except (ValueError, KeyError, TypeError):
                    writer.write(b'{"ok": false, "error": "expected a JSON object with an op"}\n')
                    continue
                reply: dict = {"ok": True}
                if op == "info":
                    reply.update(self.summary())
                elif op == "events":

                    def forward(ev, w=writer):
                        w.write((json.dumps({"event": ev}) + "\n").encode())

                    sub = Subscriber(on_event=forward, name=label)
                    self.subscribers.append(sub)
                elif op == "release":
                    self.release()
                elif op == "acquire":
                    try:
                        await self.acquire()
                    except (BoardError, serial.SerialException, OSError) as e:
                        reply = {"ok": False, "error": str(e)}
                elif op == "note":
                    self.event("note", str(req.get("text", ""))[:500], source=label)
                else:
                    reply = {"ok": False, "error": f"unknown op {op!r}"}
                writer.write((json.dumps(reply) + "\n").encode())
                await writer.drain()
        finally:
            if sub is not None:
                self.subscribers.remove(sub)

    # ---- events and state --------------------------------------------------------------------------------------
    def event(self, kind: str, text: str, source: str = "server", **extra) -> dict:
        """Records and broadcasts an event, stamped with the board's last tick."""
        ev = {
            "tick": self.last.tick if self.last is not None else None,
            "wall": round(time.time(), 3),
            "kind": kind,
            "source": source,
            "text": text,
            **extra,
        }
        self.events.append(ev)
        for s in list(self.subscribers):
            if s.on_event is not None:
                try:
                    s.on_event(ev)
                except Exception:
                    pass
        return ev

    def summary(self) -> dict:
        t = self.last
        return {
            "port": self.url,
            "connected": self.connected,
            "released": self.released,
            "link": self.link_note,
            "firmware_version": self.info.firmware_version if self.info else None,
            "state": t.state_name if t else None,
            "fault": t.fault_name if t else None,
            "tick": t.tick if t else None,
            "clients": len(self.clients),
            "dashboards": self.dashboards,
            "heartbeat_ms": self.heartbeat_ms,
            "heartbeat_owner": self.heartbeat_owner,
            "frames": self.frames_in,
        }


def _num(v) -> str:
    if v is None:
        return "?"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.7g}"
    return str(v)
