"""A client for the board (or the simulated board) over any pyserial URL.

    with Client("/dev/ttyACM0") as b:          # or a pty path, socket://host:port, loop://
        info = b.hello()                        # refuses a protocol or parameter-table mismatch
        b.set_params({"k_x": -3.2, "k_theta": -190.0})
        b.arm()
        b.telemetry(1)
        for t in b.telemetry_frames(duration=5):
            print(t.theta)

Replies are matched to commands by seq while TELEMETRY frames interleave; every wait has a
deadline (:class:`BoardTimeout`), every refusal becomes a :class:`NackError` naming the error
(and the parameter for parameter errors). Nothing here blocks without a timeout.
"""

from __future__ import annotations

import collections
import errno
import os
import re
import time
from dataclasses import dataclass, field
from typing import Iterable, Iterator, Mapping

import serial
import serial.tools.list_ports

try:
    import termios

    _PTY_ERRORS: tuple = (termios.error,)  # tcdrain on a pty whose board is gone
except ImportError:  # no termios (Windows): pyserial's own errors cover it
    _PTY_ERRORS = ()

from host.firmware import defs as fd
from host.link import protocol as P
from host.errors import BoardError, BoardTimeout, BoardNotFound, PortBusy, ProtocolMismatch
from host.link.server_port import ServerPort, find_server

DEFAULT_BAUD = fd.serial_baud()  # the firmware's (main.cpp SERIAL_BAUD)
DEFAULT_TIMEOUT = 1.0
# a braking stop lasts at most brake_max_ticks (its largest value), then the drive is cut: plus a margin
BRAKE_WAIT_S = fd.params_by_name()["brake_max_ticks"].max * fd.TICK_S + 2.0
SAVE_TIMEOUT = 5.0  # an EEPROM write of the whole set takes ~1 s on the AVR
RESET_DELAY = 2.0  # opening a Mega's USB port resets it (DTR); its bootloader then waits

# USB ids of an Arduino Mega 2560 (and the common CH340 clones).
MEGA_USB_IDS = {
    (0x2341, 0x0042): "Arduino Mega 2560 R3",
    (0x2341, 0x0010): "Arduino Mega 2560",
    (0x1A86, 0x7523): "CH340 USB serial (Mega clone)",
}

# Cross-parameter rules of firmware/src/params.cpp (params_check_set): members of one group
# are checked against each other, so they travel in the same SET_PARAM frame.
# Parameters tied by the firmware's cross-parameter rules (RULE lines of param_table.def):
# they travel in the same SET_PARAM frame.
RELATED_PARAMS = fd.related_groups()


# ---- errors ------------------------------------------------------------------------------------


class NackError(BoardError):
    """The board refused a command. ``error`` is the name from protocol_defs.def (e.g. BUSY);
    ``param`` the parameter's name for parameter errors."""

    def __init__(self, nack: P.Nack, context: str = ""):
        self.nack = nack
        self.cmd = P.msg_name(nack.cmd)
        self.error = nack.error_name
        self.detail = nack.detail
        p = nack.param
        self.param = p.name if p else None
        prefix = context + ": " if context and context != self.cmd else ""
        # the error descriptions carry notes for implementers ("(detail = id)"): not for the user
        super().__init__(prefix + re.sub(r"\s*\(detail = [^)]*\)", "", nack.describe()))


# ---- port discovery -------------------------------------------------------------------------------
def find_boards() -> list:
    """Serial ports whose USB VID:PID is a Mega's (serial.tools.list_ports entries)."""
    return [p for p in serial.tools.list_ports.comports() if (p.vid, p.pid) in MEGA_USB_IDS]


def resolve_port(port: str | None) -> str:
    """port itself, or the single Mega plugged in (BoardNotFound when none or several)."""
    if port:
        return port
    found = find_boards()
    if not found:
        ids = ", ".join(f"{v:04x}:{p:04x}" for v, p in MEGA_USB_IDS)
        raise BoardNotFound(
            f"no Arduino Mega found (USB ids {ids}); give --port (a device, a pty "
            "path such as the one `pendulum sim` prints, or a pyserial URL)"
        )
    if len(found) > 1:
        raise BoardNotFound("several boards found (" + ", ".join(p.device for p in found) + "); choose one with --port")
    return found[0].device


def open_port(url: str, baud: int = DEFAULT_BAUD, write_timeout: float = DEFAULT_TIMEOUT):
    """Opens url with pyserial; a device or pty path exclusively (POSIX ``flock``, what pyserial's
    ``exclusive=True`` does), so a second client gets :class:`PortBusy` instead of stealing the
    replies and telemetry of the first. URLs (socket://, loop://) are opened as they are."""
    kwargs = {} if "://" in url else {"exclusive": True}
    try:
        ser = serial.serial_for_url(
            url, baudrate=baud, timeout=0.05, write_timeout=write_timeout, do_not_open=True, **kwargs
        )
        if _resets_on_open(url):
            _quiet_modem_lines(ser)
        ser.open()
        return ser
    except (serial.SerialException, OSError, ValueError) as e:
        if "exclusively lock" in str(e) or getattr(e, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK):
            raise PortBusy(
                f"port busy: {url} is open in another program (another pendulum command, a "
                "serial monitor); close that one first"
            ) from None
        if "://" not in url and not os.path.exists(url):
            raise BoardError(
                f"cannot open {url}: no such port; check --port (a plugged-in Mega, or the link of a "
                "running pendulum sim), or omit it to find a Mega by its USB id"
            ) from None
        why = getattr(e, "strerror", None) or str(e)
        raise BoardError(
            f"cannot open {url}: {why}; check --port and that you may use it (the dialout group on Linux)"
        ) from None


def _resets_on_open(url: str) -> bool:
    """A real USB serial device (DTR resets the Mega), as opposed to a pty or a URL."""
    if "://" in url:
        return False
    real = os.path.realpath(url)
    return bool(re.search(r"(ttyACM|ttyUSB|cu\.usb|tty\.usb)", real) or re.fullmatch(r"COM\d+", url, re.I))


def _quiet_modem_lines(ser) -> None:
    """Before opening a Mega's USB port: ask pyserial not to toggle DTR (the Mega's auto-reset line).

    Windows: DTR and RTS off in the port's settings before it opens, so they are never asserted and the
    board does not reset (pyserial applies them when it opens the port). Linux and macOS: the kernel
    asserts DTR when the port opens, which no program can prevent; pyserial is told to keep DTR and RTS
    asserted (as the kernel left them), so it adds no toggle of its own, and after the open the client
    clears HUPCL (:func:`_keep_dtr_on_close`) so that closing leaves DTR asserted and the next open does
    not reset the board. The first open after the board is plugged in still resets it; the hardware fix
    (auto-reset disabled after flashing) is in docs/wiring.md."""
    quiet = os.name == "nt"
    ser.dtr = not quiet
    ser.rts = not quiet


def _keep_dtr_on_close(ser) -> None:
    """POSIX: clear HUPCL so closing the port leaves DTR asserted (no reset at the next open)."""
    try:
        import termios

        fd = ser.fileno()
        attrs = termios.tcgetattr(fd)
        attrs[2] &= ~termios.HUPCL
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except Exception:
        pass  # Windows, or not a tty: nothing to do


# ---- telemetry accounting ---------------------------------------------------------------------------
@dataclass
class TelemetryStats:
    received: int = 0
    dropped: int = 0  # telemetry frames the seq (or tick) sequence says never arrived
    corrupted: int = 0  # link-layer errors seen while receiving (CRC, COBS, short, overflow)
    bad_payload: int = 0  # frames with a valid CRC but an unparsable payload
    first_tick: int | None = None
    last_tick: int | None = None
    started: float = field(default_factory=time.monotonic)

    @property
    def ticks(self) -> int:
        """Board ticks from the first frame received to the last (0 before any)."""
        if self.first_tick is None or self.last_tick is None:
            return 0
        return self.last_tick - self.first_tick

    @property
    def rate_hz(self) -> float:
        """Frames received per second of the board's time (its tick) from the first frame to the last: a
        burst that waited in a buffer does not inflate it; nan before two frames."""
        if self.ticks <= 0:
            return float("nan")
        return (self.received - 1) / (self.ticks * fd.TICK_S)


# ---- the client ---------------------------------------------------------------------------------------
class Client:
    def __init__(
        self,
        url: str | None = None,
        baud: int = DEFAULT_BAUD,
        timeout: float = DEFAULT_TIMEOUT,
        reset_delay: float | None = None,
        port=None,
    ):
        """Opens url (a device, pty path or pyserial URL; auto-detected when None).

        Opening a Mega's USB port pulses DTR, which resets the board into its bootloader for
        about 2 s. For a USB device (reset_delay None) the client therefore probes with a quick
        HELLO and, only when that goes unanswered, waits RESET_DELAY and tries again; it also
        clears HUPCL so that closing the port does not drop DTR, and the next command's open does
        not reset the board again (so ``pendulum arm`` then ``pendulum log`` keeps the run).
        A number forces that wait right after opening; 0 disables it. ``port``: an already
        open pyserial-like object to use instead of url (tests)."""
        self.timeout = timeout
        self._boot_wait = 0.0
        self.server: dict | None = None  # the record of the port owner we talk through, if any
        owner = None if port is not None else find_server(url)
        if port is not None:
            self.url = url or getattr(port, "name", "port")
            self._ser = port
        elif owner is not None:  # `pendulum serve` holds the port: go through it
            self.server = owner
            self.url = url or owner.get("port", "server")
            try:
                self._ser = ServerPort(owner)
            except serial.SerialException as e:
                raise BoardError(str(e) + "; stop that server, or start it again") from None
        else:
            self.url = resolve_port(url)
            self._ser = open_port(self.url, baud, timeout)
            usb = _resets_on_open(self.url)
            if usb:
                _keep_dtr_on_close(self._ser)
            if reset_delay is None:
                self._boot_wait = RESET_DELAY if usb else 0.0
            elif reset_delay:
                time.sleep(reset_delay)
                self._ser.reset_input_buffer()
        self.decoder = P.StreamDecoder()
        self._seq = 0
        self._pending: dict[int, P.Message | None] = {}  # seq -> the reply we are waiting for
        self._telemetry: collections.deque = collections.deque(maxlen=4096)
        self.stale_replies = 0  # replies nobody was waiting for
        self.bad_payloads = 0
        self.info: P.HelloInfo | None = None
        self.heartbeat_ms = 0
        self.decimation: int | None = None
        self.last_telemetry_seq: int | None = None

    # -- context manager
    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        try:
            self._ser.close()
        except Exception:
            pass

    # -- transport
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def _write(self, data: bytes) -> None:
        try:
            self._ser.write(data)
            self._ser.flush()
        except serial.SerialTimeoutException:
            raise BoardTimeout(f"{self.url}: write timed out") from None
        except (serial.SerialException, OSError, *_PTY_ERRORS) as e:
            raise BoardError(f"{self.url}: write failed: {e}") from None

    def write_raw(self, data: bytes) -> None:
        """Bytes straight onto the line (fault injection in tests)."""
        self._write(data)

    def send(self, msg: P.Message) -> int:
        """Sends msg without waiting; returns its seq (its reply will be discarded)."""
        seq = self._next_seq()
        self._write(P.encode(msg, seq))
        return seq

    def _pump(self, until: float) -> None:
        """Reads what arrives before `until` (at most ~50 ms) and sorts the frames."""
        remaining = until - time.monotonic()
        if remaining <= 0:
            return
        try:
            self._ser.timeout = min(0.05, remaining)
            waiting = self._ser.in_waiting
            data = self._ser.read(max(1, waiting))
        except (serial.SerialException, OSError) as e:
            raise BoardError(f"{self.url}: read failed: {e}") from None
        if not data:
            return
        for frame in self.decoder.feed(data):
            if frame.type < 0x80:
                continue  # a command (e.g. our own bytes on loop://): not for us
            try:
                msg = P.parse(frame)
            except P.ProtocolError:
                self.bad_payloads += 1
                continue
            if isinstance(msg, P.Telemetry):
                self._telemetry.append((frame.seq, msg))
            elif frame.seq in self._pending and self._pending[frame.seq] is None:
                self._pending[frame.seq] = msg
            else:
                self.stale_replies += 1

    def request(self, msg: P.Message, timeout: float | None = None) -> P.Message:
        """Sends msg and returns the board's reply to it (its seq, and its cmd for ACK/NACK)."""
        seq = self._next_seq()
        self._pending = {seq: None}
        self._write(P.encode(msg, seq))
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            reply = self._pending.get(seq)
            if reply is not None:
                if isinstance(reply, (P.Ack, P.Nack)) and reply.cmd != msg.TYPE:
                    self._pending[seq] = None  # an old reply that happens to share the seq
                    self.stale_replies += 1
                else:
                    self._pending = {}
                    return reply
            if time.monotonic() >= deadline:
                self._pending = {}
                raise BoardTimeout(
                    f"{self.url}: no reply to {msg.name} within {self.timeout if timeout is None else timeout:g} s"
                )
            self._pump(deadline)

    def command(self, msg: P.Message, context: str = "", timeout: float | None = None) -> P.Ack:
        """A command answered by ACK; NACK raises NackError."""
        reply = self.request(msg, timeout)
        if isinstance(reply, P.Nack):
            raise NackError(reply, context)
        if not isinstance(reply, P.Ack):
            raise BoardError(f"{msg.name}: unexpected reply {reply.name}")
        return reply

    def _expect(self, msg: P.Message, cls, timeout: float | None = None):
        reply = self.request(msg, timeout)
        if isinstance(reply, P.Nack):
            raise NackError(reply)
        if not isinstance(reply, cls):
            raise BoardError(f"{msg.name}: unexpected reply {reply.name}")
        return reply

    # -- identification
    def hello(self, check: bool = True, attempts: int = 1) -> P.HelloInfo:
        """HELLO_INFO; with check, ProtocolMismatch unless the board speaks our protocol version
        and has our parameter table (same hash as firmware/src/param_table.def here)."""
        last: Exception | None = None
        info = None
        if self._boot_wait:  # a USB board: maybe just reset by our open
            wait, self._boot_wait = self._boot_wait, 0.0
            try:
                info = self._expect(P.Hello(), P.HelloInfo, timeout=min(self.timeout, 0.3))
            except BoardTimeout:
                time.sleep(wait)  # the bootloader's window
                self._ser.reset_input_buffer()
                self.decoder.reset()
        for _ in range(0 if info is not None else max(1, attempts)):
            try:
                info = self._expect(P.Hello(), P.HelloInfo)
                break
            except BoardTimeout as e:
                last = e
        else:
            if info is None:
                raise BoardTimeout(f"{self.url}: the board does not answer HELLO ({last})")
        self.info = info
        if check:
            check_compatible(info)
        return info

    def connect(self, attempts: int = 3) -> P.HelloInfo:
        """hello() with retries: a board just reset may miss the first frame."""
        return self.hello(check=True, attempts=attempts)

    # -- parameters
    def get_param(self, ref: int | str):
        p = P.param(ref)
        reply = self._expect(P.GetParam(p.id), P.ParamValue)
        if reply.id != p.id:
            raise BoardError(f"GET_PARAM {p.name}: the board answered for id {reply.id}")
        if reply.type != p.type_code:
            raise ProtocolMismatch(f"parameter {p.name}: board says type {reply.type}, table says {p.type}")
        return reply.value

    def get_params(self, refs: Iterable[int | str] | None = None) -> dict[str, float | int]:
        """name -> value for refs (default: every parameter of the table)."""
        refs = [p.id for p in fd.load_params()] if refs is None else list(refs)
        return {P.param(r).name: self.get_param(r) for r in refs}

    def set_params(
        self, values: Mapping[str | int, float], rollback: bool = True, before: Mapping[str, float] | None = None
    ) -> int:
        """Sets values in as few SET_PARAM frames as possible (related parameters together).

        Each frame is applied all-or-none by the board. With rollback, when a later frame is
        refused the frames already applied are put back to the values read before, so the
        board ends up with none of the new values; NackError then names the parameter.
        ``before``: name -> current value, when the caller has already read them.
        Returns the number of frames sent."""
        frames = plan_frames(values)
        known = {P.param(k).id: v for k, v in (before or {}).items()}
        prior: dict[int, float] = {}  # id -> the value to roll back to
        if rollback and len(frames) > 1:
            prior = {
                pid: known[pid] if pid in known else self.get_param(pid) for frame in frames[:-1] for pid, _ in frame
            }
        applied: list[list] = []
        for i, frame in enumerate(frames):
            try:
                self.command(P.SetParam.from_values(frame), context="SET_PARAM")
            except NackError as e:
                if applied and rollback:
                    for done in reversed(applied):
                        self.command(P.SetParam.from_values([(pid, prior[pid]) for pid, _ in done]), context="rollback")
                    e.args = (
                        e.args[0] + f" (frame {i + 1} of {len(frames)}; the {len(applied)} frame(s) "
                        "before it were rolled back, nothing changed)",
                    )
                raise
            applied.append(frame)
        return len(frames)

    def save(self) -> None:
        self.command(P.SaveParams(), context="SAVE_PARAMS", timeout=max(self.timeout, SAVE_TIMEOUT))

    def restore_defaults(self) -> None:
        self.command(P.RestoreDefaults(), context="RESTORE_DEFAULTS")

    # -- supervisor
    def arm(self) -> None:
        self.command(P.Arm(), context="ARM")

    def disarm(self, wait: bool = True) -> None:
        """DISARM; a moving cart is braked to rest first (state BRAKING, docs/protocol.md "Stopping"): with
        wait, returns once the board has left BRAKING."""
        self.command(P.Disarm(), context="DISARM")
        if wait:
            self.wait_stopped()

    def stop(self, wait: bool = True) -> None:
        """STOP: a controlled stop (BRAKING to rest, then FAULT STOP_REQUESTED); with wait, returns once the
        cart is at rest and the drive off."""
        self.command(P.Stop(), context="STOP")
        if wait:
            self.wait_stopped()

    def wait_stopped(self, poll: float = 0.02) -> P.Status:
        """Polls STATUS while the board is BRAKING (at most brake_max_ticks on the board, plus a margin);
        returns the first STATUS outside it."""
        deadline = time.monotonic() + BRAKE_WAIT_S
        while True:
            st = self.status()
            if st.state_name != "BRAKING" or time.monotonic() > deadline:
                return st
            time.sleep(poll)

    def clear_fault(self) -> None:
        self.command(P.ClearFault(), context="CLEAR_FAULT")

    clear = clear_fault

    def zero_cart(self) -> None:
        """x := 0 here. Also references the cart (ARM needs that): do it with the cart at the centre."""
        self.command(P.ZeroCart(), context="ZERO_CART")

    def home(self, wait: bool = True, poll: float = 0.2) -> P.Status:
        """HOME: the board drives slowly to the -x limit switch, backs off, sets x from the switch's
        position (home_switch_x) and moves to x = 0, then stands IDLE, referenced. With wait, polls
        STATUS until homing ends (at most home_timeout_ticks on the board, plus a margin) and raises
        BoardError when it ended in a fault; returns the last STATUS."""
        self.command(P.Home(), context="HOME")
        if not wait:
            return self.status()
        # the deadline on the board's own clock (its tick), so a simulated board in lockstep is timed alike
        limit = int(self.get_param("home_timeout_ticks")) + int(round(5.0 / fd.TICK_S))
        start = None
        while True:
            s = self.status()
            start = s.tick if start is None else start
            if s.state not in (P.STATE["HOMING"], P.STATE["BRAKING"]):
                break
            if (s.tick - start) & 0xFFFFFFFF > limit:
                self.stop()
                raise BoardError(f"HOME: still homing after {limit * fd.TICK_S:.0f} s; STOP sent")
            if poll > 0:
                time.sleep(poll)
        if s.state == P.STATE["FAULT"]:
            raise BoardError(f"HOME: homing ended in FAULT {s.fault_name}")
        return s

    def heartbeat(self, timeout_ms: int = 0) -> None:
        if not 0 <= timeout_ms <= 0xFFFF:
            raise ValueError("heartbeat timeout is 0..65535 ms")
        self.command(P.Heartbeat(int(timeout_ms)), context="HEARTBEAT")
        self.heartbeat_ms = int(timeout_ms)

    def status(self) -> P.Status:
        return self._expect(P.GetStatus(), P.Status)

    # -- telemetry
    def telemetry(self, decimation: int) -> None:
        """0 = off, N = one TELEMETRY frame every N ticks (1 = 100 Hz)."""
        if not 0 <= decimation <= 255:
            raise ValueError("telemetry decimation is 0..255")
        self.command(P.TelemetryCfg(int(decimation)), context="TELEMETRY_CFG")
        self.decimation = int(decimation)
        if decimation == 0:
            self._telemetry.clear()

    def telemetry_frames(
        self,
        duration: float | None = None,
        count: int | None = None,
        idle_timeout: float | None = None,
        stats: TelemetryStats | None = None,
        keepalive: bool = True,
    ) -> Iterator[P.Telemetry]:
        """TELEMETRY frames as they arrive, until duration seconds passed or count frames came.

        ``stats`` (or the attribute ``last_stats``) counts received, dropped (gaps in the
        telemetry seq, or in tick when more than 255 went missing) and corrupted frames.
        No frame for idle_timeout seconds (default max(1 s, 3 x timeout)) raises BoardTimeout.
        With keepalive and a heartbeat set by this client, a HEARTBEAT is sent in time."""
        st = stats if stats is not None else TelemetryStats()
        self.last_stats = st
        idle = idle_timeout if idle_timeout is not None else max(1.0, 3 * self.timeout)
        end = None if duration is None else time.monotonic() + duration
        errors0 = self.decoder.stats.errors
        bad0 = self.bad_payloads
        last_seq = None
        last_rx = time.monotonic()
        next_beat = time.monotonic()
        while True:
            now = time.monotonic()
            if end is not None and now >= end:
                return
            if keepalive and self.heartbeat_ms and now >= next_beat:
                self.send(P.Heartbeat(self.heartbeat_ms))
                next_beat = now + self.heartbeat_ms / 3000.0
            while self._telemetry:
                seq, t = self._telemetry.popleft()
                if last_seq is not None:
                    gap = (seq - last_seq - 1) & 0xFF
                    if self.decimation and st.last_tick is not None:
                        by_tick = round((t.tick - st.last_tick) / self.decimation) - 1
                        if by_tick > 255:
                            gap = by_tick
                    st.dropped += gap
                last_seq = seq
                self.last_telemetry_seq = seq
                if st.first_tick is None:
                    st.first_tick = t.tick
                st.last_tick = t.tick
                st.received += 1
                st.corrupted = self.decoder.stats.errors - errors0
                st.bad_payload = self.bad_payloads - bad0
                last_rx = time.monotonic()
                yield t
                if count is not None and st.received >= count:
                    return
                if end is not None and time.monotonic() >= end:
                    return
            now = time.monotonic()
            if now - last_rx > idle:
                raise BoardTimeout(
                    f"{self.url}: no telemetry for {idle:g} s (is it enabled? decimation {self.decimation})"
                )
            limit = now + 0.05
            if end is not None:
                limit = min(limit, end)
            self._pump(limit)
            st.corrupted = self.decoder.stats.errors - errors0
            st.bad_payload = self.bad_payloads - bad0


def check_compatible(info: P.HelloInfo) -> None:
    """ProtocolMismatch unless info's protocol version and parameter table are ours."""
    if info.protocol_version != P.PROTOCOL_VERSION:
        raise ProtocolMismatch(
            f"board speaks protocol version {info.protocol_version}, this host speaks {P.PROTOCOL_VERSION} "
            f"(firmware {info.firmware_version}); update the firmware or the host so they match"
        )
    ours = fd.table_hash()
    if info.param_table_hash != ours or info.param_count != len(fd.load_params()):
        raise ProtocolMismatch(
            f"board's parameter table (hash 0x{info.param_table_hash:04X}, {info.param_count} parameters) "
            f"differs from firmware/src/param_table.def here (hash 0x{ours:04X}, {len(fd.load_params())} "
            f"parameters); flash the firmware built from this tree, or use the host matching the board"
        )


def plan_frames(values: Mapping[str | int, float] | Iterable) -> list[list[tuple[int, float]]]:
    """(id, value) pairs in SET_PARAM frames of at most 12, table order, RELATED_PARAMS together."""
    items: Iterable = values.items() if hasattr(values, "items") else values
    by_id: dict[int, float] = {}
    for ref, v in items:
        by_id[P.param(ref).id] = v
    group_of: dict[int, int] = {}
    for gi, names in enumerate(RELATED_PARAMS):
        for n in names:
            group_of[P.param(n).id] = gi
    units: list[list[int]] = []
    seen_groups: dict[int, list[int]] = {}
    for pid in sorted(by_id):
        g = group_of.get(pid)
        if g is None:
            units.append([pid])
        elif g in seen_groups:
            seen_groups[g].append(pid)
        else:
            seen_groups[g] = [pid]
            units.append(seen_groups[g])
    frames: list[list[int]] = []
    for unit in units:  # first fit, keeping each unit whole
        for f in frames:
            if len(f) + len(unit) <= P.MAX_PAIRS:
                f.extend(unit)
                break
        else:
            frames.append(list(unit))
    return [[(pid, by_id[pid]) for pid in f] for f in frames]
