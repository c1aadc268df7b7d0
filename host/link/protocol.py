"""The wire protocol of docs/protocol.md: frames, every message, a stream decoder.

    raw     = type u8 | seq u8 | payload (0..64 bytes) | crc16 LE (CRC-16/CCITT-FALSE over type..payload)
    on wire = COBS(raw) | 0x00

Message ids, error codes, states, fault reasons and every payload's fields (its LAYOUT/FIELD lines:
names, types, order, hence the struct formats) come from ``firmware/src/protocol_defs.def``, and the
parameter table from ``firmware/src/param_table.def`` (both through :mod:`host.firmware.defs`); nothing
here repeats them. A message class's dataclass fields are checked against its layout at import.

* :func:`encode_frame` / :func:`decode_frame` - the link layer (one frame, bytes on the wire).
* :func:`encode` / :func:`decode` - typed messages (both directions) to and from frames.
* :class:`StreamDecoder` - feed it bytes as they arrive, it yields whole, CRC-checked frames,
  counts every kind of bad input the way the board does and resynchronises on 0x00.
"""

from __future__ import annotations

import binascii
import math
import struct
from dataclasses import dataclass, fields
from typing import Any, Sequence, cast

from cobs import cobs

from host.firmware import defs as fd
from host.errors import ProtocolError

# ---- codes, from protocol_defs.def ----------------------------------------------------------
MSG: dict[str, int] = {m.name: m.id for m in fd.load_protocol()[0]}
MSG_NAME: dict[int, str] = {v: k for k, v in MSG.items()}
ERR: dict[str, int] = fd.codes("ERR")
ERR_NAME: dict[int, str] = {v: k for k, v in ERR.items()}
STATE: dict[str, int] = fd.codes("STATE")
STATE_NAME: dict[int, str] = {v: k for k, v in STATE.items()}
FAULT: dict[str, int] = fd.codes("FAULT")
FAULT_NAME: dict[int, str] = {v: k for k, v in FAULT.items()}
ERR_DESCRIPTION: dict[int, str] = {c.code: c.description for c in fd.load_protocol()[1]["ERR"]}

PROTOCOL_VERSION = 3  # the version of docs/protocol.md this module implements
MAX_PAYLOAD = 64
HEADER = 2
CRC_LEN = 2
MAX_RAW = HEADER + MAX_PAYLOAD + CRC_LEN  # 68
MAX_ENCODED = MAX_RAW + (MAX_RAW + 253) // 254  # 69: COBS worst case, without the delimiter
MAX_PAIRS = fd.layout("SET_PARAM").count_range[1]  # SET_PARAM pairs per frame (12)
TYPE_NAMES = {v: k for k, v in fd.TYPE_CODES.items()}  # 0 U8, 1 U16, 2 F32

# HELLO_INFO boot_flags, and the TELEMETRY / STATUS flags byte (names lower-cased), by bit
BOOT_DEFAULTED = 1 << fd.codes("BOOT")["PARAMS_DEFAULTED"]
BOOT_WATCHDOG = 1 << fd.codes("BOOT")["WATCHDOG_RESET"]
BOOT_MIGRATED = 1 << fd.codes("BOOT")["PARAMS_MIGRATED"]
_FLAG_BITS = {bit: name.lower() for name, bit in fd.codes("FLAG").items()}
FLAG_NAMES = tuple(_FLAG_BITS.get(i, f"bit{i}") for i in range(max(_FLAG_BITS) + 1))


def state_name(code: int) -> str:
    return STATE_NAME.get(code, f"STATE_{code}")


def fault_name(code: int) -> str:
    return FAULT_NAME.get(code, f"FAULT_{code}")


def err_name(code: int) -> str:
    return ERR_NAME.get(code, f"ERR_{code}")


def msg_name(code: int) -> str:
    return MSG_NAME.get(code, f"0x{code:02X}")


def flag_names(flags: int) -> list[str]:
    return [n for i, n in enumerate(FLAG_NAMES) if flags & (1 << i)]


def fault_mask_names(mask: int) -> list[str]:
    return [fault_name(code) for code in sorted(FAULT_NAME) if code and mask & (1 << (code - 1))]


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE; crc16(b'123456789') == 0x29B1."""
    return binascii.crc_hqx(data, 0xFFFF)


# ---- link layer ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    payload: bytes = b""

    @property
    def name(self) -> str:
        return msg_name(self.type)


def encode_frame(mtype: int, seq: int, payload: bytes = b"") -> bytes:
    """The bytes on the wire for one frame, delimiter included."""
    if not (0 <= mtype <= 255 and 0 <= seq <= 255):
        raise ValueError(f"type and seq are one byte each (got {mtype}, {seq})")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    raw = bytes((mtype, seq)) + bytes(payload)
    raw += struct.pack("<H", crc16(raw))
    return cobs.encode(raw) + b"\x00"


def decode_frame(wire: bytes) -> Frame:
    """One frame from its COBS bytes (with or without the trailing 0x00)."""
    if wire.endswith(b"\x00"):
        wire = wire[:-1]
    kind, frame = _decode_body(wire)
    if frame is None:
        raise ProtocolError(f"bad frame ({kind}): {wire.hex()}")
    return frame


def _decode_body(body: bytes) -> tuple[str, Frame | None]:
    """('ok', frame) or (error kind, None) for the bytes between two delimiters."""
    if len(body) > MAX_ENCODED:
        return "overflow", None
    try:
        raw = cobs.decode(body)
    except cobs.DecodeError:
        return "cobs", None
    if len(raw) < HEADER + CRC_LEN:
        return "too_short", None
    if len(raw) > MAX_RAW:  # cannot happen within MAX_ENCODED, kept for clarity
        return "overflow", None
    if crc16(raw[:-CRC_LEN]) != struct.unpack_from("<H", raw, len(raw) - CRC_LEN)[0]:
        return "crc", None
    return "ok", Frame(raw[0], raw[1], bytes(raw[HEADER:-CRC_LEN]))


@dataclass
class DecoderStats:
    ok: int = 0
    crc_errors: int = 0
    cobs_errors: int = 0
    too_short: int = 0
    overflows: int = 0

    @property
    def errors(self) -> int:
        return self.crc_errors + self.cobs_errors + self.too_short + self.overflows


class StreamDecoder:
    """Bytes in, whole frames out; the board's receiver (firmware/src/frame.cpp) mirrored.

    Empty frames (0x00 0x00) are idle line, not errors. More than MAX_ENCODED bytes before a
    delimiter counts one overflow and discards up to the next 0x00. A frame is yielded only
    when it is complete and its CRC matches, so a truncated frame is never seen.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.stats = DecoderStats()

    def reset(self) -> None:
        """Forget a partial frame (e.g. after reopening the port)."""
        self._buf.clear()
        self._discarding = False

    def feed(self, data: bytes) -> list[Frame]:
        """The frames completed by these bytes (a partial frame waits for more)."""
        out: list[Frame] = []
        start = 0
        while True:
            end = data.find(b"\x00", start)
            chunk = data[start:] if end < 0 else data[start:end]
            if not self._discarding:
                if len(chunk) > MAX_ENCODED - len(self._buf):
                    self.stats.overflows += 1
                    self._discarding = True
                    self._buf.clear()
                else:
                    self._buf += chunk
            if end < 0:
                return out
            if self._discarding:  # the oversized frame ends here: resynchronised
                self._discarding = False
            elif self._buf:  # empty frames between delimiters are idle line
                kind, frame = _decode_body(bytes(self._buf))
                if frame is None:
                    attr = _STAT_OF[kind]
                    setattr(self.stats, attr, getattr(self.stats, attr) + 1)
                else:
                    self.stats.ok += 1
                    out.append(frame)
            self._buf.clear()
            start = end + 1


_STAT_OF = {"cobs": "cobs_errors", "too_short": "too_short", "crc": "crc_errors", "overflow": "overflows"}


# ---- parameter values --------------------------------------------------------------------------
def param(ref: int | str) -> fd.Param:
    """A parameter by id or name (KeyError with a helpful message otherwise)."""
    if isinstance(ref, str):
        p = fd.params_by_name().get(ref)
    else:
        p = fd.params_by_id().get(ref)
    if p is None:
        raise KeyError(f"no parameter {ref!r} in firmware/src/param_table.def")
    return p


def value_to_raw(type_code: int, value: float) -> bytes:
    """4 bytes on the wire: the float32 for F32, the integer as u32 for U8/U16."""
    if type_code == fd.TYPE_CODES["F32"]:
        v = float(value)
        if math.isfinite(v) and abs(v) > 3.4028234663852886e38:
            raise ValueError(f"{v!r} does not fit a float32")
        return struct.pack("<f", v)
    if isinstance(value, float) and (not math.isfinite(value) or value != int(value)):
        raise ValueError(f"an integer parameter needs an integer value, got {value!r}")
    iv = int(value)
    if not 0 <= iv <= 0xFFFFFFFF:
        raise ValueError(f"{iv} does not fit the u32 an integer parameter travels as")
    return struct.pack("<I", iv)


def raw_to_value(type_code: int, raw: bytes) -> float | int:
    if type_code == fd.TYPE_CODES["F32"]:
        return struct.unpack("<f", raw)[0]
    return struct.unpack("<I", raw)[0]


def f32(value: float) -> float:
    """value rounded to the nearest float32 (what the board will store)."""
    return struct.unpack("<f", struct.pack("<f", float(value)))[0]


# ---- messages -----------------------------------------------------------------------------------
class Message:
    """Base of the typed messages. TYPE is the message id; payload() / from_payload() the body."""

    TYPE: int = -1
    LAYOUT: fd.Layout = fd.Layout("", ())  # the message's payload fields (protocol_defs.def), set by _msg
    _FMT: str | None = None  # struct format of fixed-layout payloads (fields in order): LAYOUT.fmt

    def payload(self) -> bytes:
        if self._FMT is None:
            return b""
        # every concrete message is a dataclass (_msg's @dataclass); the base itself has no fields
        return struct.pack(self._FMT, *(getattr(self, f.name) for f in fields(cast(Any, self))))

    @classmethod
    def from_payload(cls, payload: bytes):
        if cls._FMT is None:
            if payload:
                raise ProtocolError(f"{msg_name(cls.TYPE)}: expected an empty payload, got {len(payload)} bytes")
            return cls()
        size = struct.calcsize(cls._FMT)
        if len(payload) != size:
            raise ProtocolError(f"{msg_name(cls.TYPE)}: payload of {len(payload)} bytes, expected {size}")
        return cls(*struct.unpack(cls._FMT, payload))

    @property
    def name(self) -> str:
        return msg_name(self.TYPE)


class _StateFault:
    """Names for the `state` and `fault` fields of the board's status-carrying messages."""

    state: int  # declared by each dataclass that mixes this in (not a field here: no dataclass)
    fault: int

    @property
    def state_name(self) -> str:
        return state_name(self.state)

    @property
    def fault_name(self) -> str:
        return fault_name(self.fault)

    @property
    def faulted(self) -> bool:
        """A fault is latched: FAULT, or BRAKING on the way to it (a controlled stop of a fault)."""
        return self.state == STATE["FAULT"] or (self.state == STATE["BRAKING"] and self.fault != FAULT["NONE"])


def _msg(name: str):
    """Register a message class: its id from the MSG line, its payload from the message's LAYOUT.

    A fixed layout is coded generically (struct format LAYOUT.fmt), so the dataclass's fields must be the
    layout's, in order; a LAYOUT_REPEAT message (SET_PARAM) codes its own payload()/from_payload()."""

    def deco(cls):
        lay = fd.layout(name)
        cls.TYPE = MSG[name]
        cls.LAYOUT = lay
        cls._FMT = lay.fmt if lay.fields and lay.repeat is None else None
        if lay.repeat is None:
            got = tuple(f.name for f in fields(cls))
            if got != lay.names:
                raise fd.FirmwareDefsError(
                    f"host/link/protocol.py: {cls.__name__}'s fields {got} are not {name}'s "
                    f"FIELD lines {lay.names} (firmware/src/protocol_defs.def)"
                )
        elif cls.payload is Message.payload or cls.from_payload.__func__ is Message.from_payload.__func__:
            raise fd.FirmwareDefsError(f"host/link/protocol.py: {cls.__name__} codes no repeated payload")
        _REGISTRY[cls.TYPE] = cls
        return cls

    return deco


_REGISTRY: dict[int, type[Message]] = {}


# host to board
@_msg("HELLO")
@dataclass(frozen=True)
class Hello(Message):
    pass


@_msg("GET_PARAM")
@dataclass(frozen=True)
class GetParam(Message):
    id: int


@_msg("SET_PARAM")
@dataclass(frozen=True)
class SetParam(Message):
    """1..12 (id, raw 4 bytes) pairs; :meth:`from_values` builds them from names/ids and numbers."""

    pairs: tuple[tuple[int, bytes], ...]

    @classmethod
    def from_values(cls, values) -> "SetParam":
        items = values.items() if hasattr(values, "items") else values
        pairs = []
        for ref, v in items:
            p = param(ref)
            pairs.append((p.id, value_to_raw(p.type_code, v)))
        return cls(tuple(pairs))

    def payload(self) -> bytes:
        lo, hi = self.LAYOUT.count_range
        if not lo <= len(self.pairs) <= hi:
            raise ValueError(f"SET_PARAM carries {lo}..{hi} pairs, got {len(self.pairs)}")
        out = bytearray()
        for pid, raw in self.pairs:
            if len(raw) != 4:
                raise ValueError("a parameter value is 4 bytes")
            out += struct.pack(self.LAYOUT.fmt, pid, raw)
        return bytes(out)

    @classmethod
    def from_payload(cls, payload: bytes):
        (lo, hi), size = cls.LAYOUT.count_range, cls.LAYOUT.size
        if len(payload) % size or not lo <= len(payload) // size <= hi:
            raise ProtocolError(f"SET_PARAM: payload of {len(payload)} bytes is not {lo}..{hi} pairs of {size}")
        return cls(tuple((pid, bytes(raw)) for pid, raw in struct.iter_unpack(cls.LAYOUT.fmt, payload)))

    def values(self) -> dict[int, float | int]:
        """id -> value, decoded with the table's types (unknown ids as raw u32)."""
        out = {}
        for pid, raw in self.pairs:
            p = fd.params_by_id().get(pid)
            out[pid] = raw_to_value(p.type_code if p else 0, raw)
        return out


def _empty(name):
    @_msg(name)
    @dataclass(frozen=True)
    class _E(Message):
        pass

    _E.__name__ = _E.__qualname__ = "".join(w.capitalize() for w in name.split("_"))
    return _E


SaveParams = _empty("SAVE_PARAMS")
RestoreDefaults = _empty("RESTORE_DEFAULTS")
Arm = _empty("ARM")
Disarm = _empty("DISARM")
Stop = _empty("STOP")
ClearFault = _empty("CLEAR_FAULT")
ZeroCart = _empty("ZERO_CART")
Home = _empty("HOME")
GetStatus = _empty("GET_STATUS")


@_msg("HEARTBEAT")
@dataclass(frozen=True)
class Heartbeat(Message):
    timeout_ms: int


@_msg("TELEMETRY_CFG")
@dataclass(frozen=True)
class TelemetryCfg(Message):
    decimation: int


@_msg("EXCITE")
@dataclass(frozen=True)
class Excite(Message):
    """An identification experiment: signal 0 step, 1 chirp, 2 prbs, 3 fall (host.procedures.excite.SIGNALS)."""

    signal: int
    amplitude: float
    duration_s: float
    f_start: float
    f_end: float


# board to host
@_msg("HELLO_INFO")
@dataclass(frozen=True)
class HelloInfo(_StateFault, Message):
    protocol_version: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    param_table_hash: int
    param_count: int
    boot_flags: int
    state: int
    fault: int
    # what the boot did with the EEPROM image (docs/protocol.md, "Parameters in EEPROM")
    kept: int = 0  # saved values loaded
    dropped: int = 0  # saved records not loaded (parameter gone, type changed, out of range, broke a rule)
    defaulted: int = 0  # parameters of this table that took their default

    @property
    def firmware_version(self) -> str:
        return f"{self.fw_major}.{self.fw_minor}.{self.fw_patch}"

    @property
    def params_defaulted(self) -> bool:
        return bool(self.boot_flags & BOOT_DEFAULTED)

    @property
    def watchdog_reset(self) -> bool:
        return bool(self.boot_flags & BOOT_WATCHDOG)

    @property
    def params_migrated(self) -> bool:
        """The EEPROM image came from another parameter table or layout (a firmware update)."""
        return bool(self.boot_flags & BOOT_MIGRATED)

    def params_summary(self) -> str:
        """What the board did with its saved parameters at boot, in words."""
        if self.params_defaulted:
            return f"no valid saved parameters: all {self.defaulted} defaulted"
        if self.params_migrated:
            return (
                f"saved parameters migrated from another firmware: {self.kept} kept, {self.dropped} dropped, "
                f"{self.defaulted} defaulted"
            )
        return f"saved parameters loaded ({self.kept})"


@_msg("ACK")
@dataclass(frozen=True)
class Ack(Message):
    cmd: int


@_msg("NACK")
@dataclass(frozen=True)
class Nack(Message):
    cmd: int
    error: int
    detail: int

    @property
    def error_name(self) -> str:
        return err_name(self.error)

    @property
    def param(self) -> fd.Param | None:
        """The parameter the NACK names (param errors only)."""
        if self.cmd in (MSG["SET_PARAM"], MSG["GET_PARAM"]) and self.error in PARAM_ERRORS:
            return fd.params_by_id().get(self.detail)
        return None

    def describe(self) -> str:
        text = f"{msg_name(self.cmd)} refused: {self.error_name} ({ERR_DESCRIPTION.get(self.error, '?')})"
        if self.cmd in (MSG["SET_PARAM"], MSG["GET_PARAM"]) and self.error in PARAM_ERRORS:
            p = self.param
            text += f"; parameter {p.name} (id {p.id})" if p else f"; parameter id {self.detail}"
        return text


PARAM_ERRORS = {ERR[n] for n in ("UNKNOWN_PARAM", "OUT_OF_RANGE", "NOT_A_NUMBER", "BUSY", "PARAMS_INVALID")}


@_msg("PARAM_VALUE")
@dataclass(frozen=True)
class ParamValue(Message):
    id: int
    type: int
    raw: bytes

    @property
    def value(self) -> float | int:
        return raw_to_value(self.type, self.raw)

    @property
    def param(self) -> fd.Param | None:
        return fd.params_by_id().get(self.id)

    def payload(self) -> bytes:
        if len(self.raw) != 4:
            raise ValueError("a parameter value is 4 bytes")
        return super().payload()


@_msg("TELEMETRY")
@dataclass(frozen=True)
class Telemetry(_StateFault, Message):
    tick: int
    gray_raw: int
    quad_count: int
    x: float
    xdot: float
    theta: float
    thetadot: float
    u: float
    dac_code: int
    state: int
    fault: int
    flags: int
    step_us: int
    overruns: int
    quad_illegal: int
    rx_errors: int


@_msg("STATUS")
@dataclass(frozen=True)
class Status(_StateFault, Message):
    state: int
    fault: int
    fault_mask: int
    flags: int
    tick: int
    heartbeat_timeout_ms: int
    telemetry_decimation: int
    rx_ok: int
    rx_crc_errors: int
    rx_cobs_errors: int
    rx_overflows: int
    rx_too_short: int
    nacks_sent: int
    tx_dropped: int
    quad_illegal: int
    overruns: int
    step_us: int
    step_us_max: int
    quad_count: int

    @property
    def rx_errors(self) -> int:
        return self.rx_crc_errors + self.rx_cobs_errors + self.rx_overflows + self.rx_too_short


# every message of protocol_defs.def has a class, and no class lacks a message
_missing = set(MSG.values()) - set(_REGISTRY)
if _missing:  # pragma: no cover - a new MSG line without a codec
    raise fd.FirmwareDefsError(f"host/link/protocol.py has no codec for {sorted(msg_name(m) for m in _missing)}")

COMMANDS = {cls.TYPE: cls for cls in _REGISTRY.values() if cls.TYPE < 0x80}
REPLIES = {cls.TYPE: cls for cls in _REGISTRY.values() if cls.TYPE >= 0x80}


def message_class(mtype: int) -> type[Message]:
    try:
        return _REGISTRY[mtype]
    except KeyError:
        raise ProtocolError(f"unknown message type 0x{mtype:02X}") from None


def encode(msg: Message, seq: int = 0) -> bytes:
    """A typed message as bytes on the wire."""
    return encode_frame(msg.TYPE, seq, msg.payload())


def parse(frame: Frame) -> Message:
    """A frame's typed message (ProtocolError for unknown types or wrong payloads)."""
    return message_class(frame.type).from_payload(frame.payload)


def decode(wire: bytes) -> tuple[int, Message]:
    """(seq, message) from one frame's bytes on the wire."""
    frame = decode_frame(wire)
    return frame.seq, parse(frame)


def chunk_pairs(pairs: Sequence, size: int = MAX_PAIRS) -> list[list]:
    return [list(pairs[i : i + size]) for i in range(0, len(pairs), size)]
