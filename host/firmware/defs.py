"""Parse the firmware's X-macro tables (the single source of truth).

* ``firmware/src/param_table.def``  -> :data:`PARAMS` (list of :class:`Param`)
* ``firmware/src/protocol_defs.def`` -> message / error / state / fault tables, and every message's
  payload layout (its LAYOUT/FIELD lines: :func:`load_layouts`, :class:`Layout`)

and compute the parameter-table hash exactly as the firmware does:
CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout) over,
for each row in table order: id (u8), type (u8: U8=0, U16=1, F32=2), the name's
ASCII bytes, a NUL byte, then default, min and max as float32 little-endian.

The files are a checkout's ``firmware/src``, or the installed package's copy of it
(``host/_firmware/src``): :data:`host.firmware.FIRMWARE_SRC` says which.
"""

from __future__ import annotations

import binascii
import re
import struct
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Iterable


from host.firmware import FIRMWARE_SRC, IS_CHECKOUT
from host.errors import FirmwareDefsError

PARAM_TABLE_PATH = FIRMWARE_SRC / "param_table.def"
PROTOCOL_DEFS_PATH = FIRMWARE_SRC / "protocol_defs.def"
SUPERVISOR_H_PATH = FIRMWARE_SRC / "supervisor.h"

TYPE_CODES = {"U8": 0, "U16": 1, "F32": 2}
TYPE_RANGES = {"U8": (0, 255), "U16": (0, 65535)}


@dataclass(frozen=True)
class Param:
    id: int
    name: str
    type: str  # "U8" | "U16" | "F32"
    default: float
    min: float
    max: float
    unit: str
    live: bool  # may be changed while RUNNING
    description: str
    new_off: bool = False  # an EEPROM image saved without it loads its max (the feature off), not its default

    @property
    def type_code(self) -> int:
        return TYPE_CODES[self.type]

    @property
    def is_integer(self) -> bool:
        return self.type != "F32"


@dataclass(frozen=True)
class Rule:
    """A cross-parameter rule: lhs (+ plus) < rhs (LT) or <= rhs (LE); a violation names `blame`.

    Evaluated in float32 as the firmware does (0.43 + 0.02 > 0.45 there)."""

    lhs: str
    op: str  # "LT" | "LE"
    rhs: str
    blame: str
    why: str = ""  # the line's trailing comment
    plus: str = ""  # RULE_SUM: a second parameter added to lhs

    @property
    def names(self) -> tuple[str, ...]:
        return (self.lhs, self.plus, self.rhs) if self.plus else (self.lhs, self.rhs)

    def holds(self, values: dict) -> bool:
        import numpy as np  # here: the tables load at every command's start, most never check a rule

        a = np.float32(values[self.lhs])
        if self.plus:
            a = np.float32(a + np.float32(values[self.plus]))
        b = np.float32(values[self.rhs])
        return bool(a < b) if self.op == "LT" else bool(a <= b)

    def __str__(self) -> str:
        lhs = f"{self.lhs} + {self.plus}" if self.plus else self.lhs
        return f"{lhs} {'<' if self.op == 'LT' else '<='} {self.rhs}"


@dataclass(frozen=True)
class Message:
    id: int
    name: str
    direction: str  # "H2B" | "B2H"
    payload: str  # its layout in one line (Layout.describe), "(empty)" without one
    description: str


# The FIELD types of protocol_defs.def: size in bytes and the struct format character(s) of each
FIELD_TYPES: dict[str, tuple[int, str]] = {
    "u8": (1, "B"),
    "u16": (2, "H"),
    "u32": (4, "I"),
    "i32": (4, "i"),
    "f32": (4, "f"),
    "raw4": (4, "4s"),
}


@dataclass(frozen=True)
class Field:
    """One FIELD line: a payload field, in wire order."""

    name: str
    type: str  # a key of FIELD_TYPES
    unit: str
    description: str

    @property
    def size(self) -> int:
        return FIELD_TYPES[self.type][0]


@dataclass(frozen=True)
class Layout:
    """A message's payload: its FIELD lines, once (LAYOUT) or as one element repeated (LAYOUT_REPEAT)."""

    message: str
    fields: tuple[Field, ...]
    repeat: tuple[int, int] | None = None  # (min, max) elements of a LAYOUT_REPEAT, None for a fixed payload

    @property
    def size(self) -> int:
        """Bytes of the payload (of one element for a LAYOUT_REPEAT)."""
        return sum(f.size for f in self.fields)

    @property
    def fmt(self) -> str:
        """The struct format of the payload (of one element), little-endian, unpadded."""
        return "<" + "".join(FIELD_TYPES[f.type][1] for f in self.fields)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    @property
    def count_range(self) -> tuple[int, int]:
        """(min, max) elements: the LAYOUT_REPEAT's, (1, 1) for a fixed payload."""
        return self.repeat or (1, 1)

    def offsets(self) -> dict[str, int]:
        out, at = {}, 0
        for f in self.fields:
            out[f.name] = at
            at += f.size
        return out

    def describe(self) -> str:
        """The payload in one line: "id u8, raw raw4"; "1..12 x (...)" repeated."""
        text = ", ".join(f"{f.name} {f.type}" for f in self.fields)
        return f"{self.repeat[0]}..{self.repeat[1]} x ({text})" if self.repeat else text


@dataclass(frozen=True)
class Code:
    code: int
    name: str
    description: str


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?[fF]?"
_STR = r'"((?:[^"\\]|\\.)*)"'


def _c_string(body: str) -> str:
    """A C string literal's text as the firmware's compiler reads it: the escapes \\" and \\\\ undone."""
    return re.sub(r"\\(.)", r"\1", body)


_PARAM_RE = re.compile(
    r"^\s*PARAM\(\s*(\d+)\s*,\s*([A-Za-z_][A-Za-z0-9_]*)\s*,\s*(U8|U16|F32)\s*,\s*"
    rf"({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*,\s*{_STR}\s*,\s*(LIVE\s*\|\s*NEW_OFF|NEW_OFF|LIVE|0)\s*,\s*{_STR}\s*\)"
)
_RULE_RE = re.compile(
    r"^\s*RULE\(\s*([A-Za-z_]\w*)\s*,\s*(LT|LE)\s*,\s*([A-Za-z_]\w*)\s*,\s*([A-Za-z_]\w*)\s*\)"
    r"\s*(?:/\*\s*(.*?)\s*\*/)?\s*$"
)
_RULE_SUM_RE = re.compile(
    r"^\s*RULE_SUM\(\s*([A-Za-z_]\w*)\s*,\s*([A-Za-z_]\w*)\s*,\s*(LT|LE)\s*,\s*([A-Za-z_]\w*)\s*,\s*([A-Za-z_]\w*)\s*\)"
    r"\s*(?:/\*\s*(.*?)\s*\*/)?\s*$"
)
_STOP_RE = re.compile(rf"^\s*STOP_CATEGORY\(\s*([A-Z_][A-Z0-9_]*)\s*,\s*([01])\s*,\s*{_STR}\s*\)")
_MSG_RE = re.compile(
    r"^\s*MSG\(\s*(0x[0-9A-Fa-f]+|\d+)\s*,\s*([A-Z_][A-Z0-9_]*)\s*,\s*(H2B|B2H)\s*,\s*"
    rf"{_STR}\s*\)"
)
_LAYOUT_RE = re.compile(r"^\s*LAYOUT\(\s*([A-Z_][A-Z0-9_]*)\s*\)\s*$")
_LAYOUT_REPEAT_RE = re.compile(r"^\s*LAYOUT_REPEAT\(\s*([A-Z_][A-Z0-9_]*)\s*,\s*(\d+)\s*,\s*(\d+)\s*\)\s*$")
_FIELD_RE = re.compile(
    rf"^\s*FIELD\(\s*([A-Z_][A-Z0-9_]*)\s*,\s*([a-z_][a-z0-9_]*)\s*,\s*({'|'.join(FIELD_TYPES)})\s*,\s*"
    rf"{_STR}\s*,\s*{_STR}\s*\)\s*$"
)
_END_LAYOUT_RE = re.compile(r"^\s*END_LAYOUT\(\s*([A-Z_][A-Z0-9_]*)\s*\)\s*$")
_CODE_RE = re.compile(
    r"^\s*(ERR|STATE|FAULT|FLAG|BOOT)\(\s*(0x[0-9A-Fa-f]+|\d+)\s*,\s*([A-Z_][A-Z0-9_]*)\s*,\s*"
    rf"{_STR}\s*\)"
)


def _num(text: str) -> float:
    return float(text.rstrip("fF"))


def parse_param_table(text: str) -> list[Param]:
    """Parse the text of a param_table.def (one PARAM(...) per line)."""
    params: list[Param] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if not stripped.startswith("PARAM("):
            continue
        m = _PARAM_RE.match(line)
        if not m:
            raise FirmwareDefsError(f"param table line {lineno}: cannot parse {stripped!r}")
        pid, name, typ, d, lo, hi, unit, flags, desc = m.groups()
        params.append(
            Param(
                int(pid),
                name,
                typ,
                _num(d),
                _num(lo),
                _num(hi),
                _c_string(unit),
                "LIVE" in flags,
                _c_string(desc),
                "NEW_OFF" in flags,
            )
        )
    ids = [p.id for p in params]
    names = [p.name for p in params]
    if len(set(ids)) != len(ids) or len(set(names)) != len(names):
        raise FirmwareDefsError("param table has duplicate ids or names")
    return params


def parse_rules(text: str, params: Iterable[Param] | None = None) -> list[Rule]:
    """The RULE(...) lines of a param_table.def; names are checked against the table's."""
    names = {p.name for p in (params if params is not None else parse_param_table(text))}
    rules = []
    for lineno, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if stripped.startswith("RULE_SUM("):
            m = _RULE_SUM_RE.match(line)
            if not m:
                raise FirmwareDefsError(f"param table line {lineno}: cannot parse {stripped!r}")
            lhs, plus, op, rhs, blame, why = m.groups()
            rule = Rule(lhs, op, rhs, blame, why or "", plus)
        elif stripped.startswith("RULE("):
            m = _RULE_RE.match(line)
            if not m:
                raise FirmwareDefsError(f"param table line {lineno}: cannot parse {stripped!r}")
            lhs, op, rhs, blame, why = m.groups()
            rule = Rule(lhs, op, rhs, blame, why or "")
        else:
            continue
        unknown = [n for n in (*rule.names, rule.blame) if n not in names]
        if unknown:
            raise FirmwareDefsError(f"param table line {lineno}: rule names unknown parameter(s) {unknown}")
        rules.append(rule)
    return rules


def parse_protocol_defs(text: str) -> tuple[list[Message], dict[str, list[Code]]]:
    messages: list[Message] = []
    codes: dict[str, list[Code]] = {"ERR": [], "STATE": [], "FAULT": [], "FLAG": [], "BOOT": []}
    for lineno, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if stripped.startswith("MSG("):
            m = _MSG_RE.match(line)
            if not m:
                raise FirmwareDefsError(f"protocol defs line {lineno}: cannot parse {stripped!r}")
            mid, name, direction, desc = m.groups()
            messages.append(Message(int(mid, 0), name, direction, "(empty)", desc))
        elif re.match(r"^(ERR|STATE|FAULT|FLAG|BOOT)\(", stripped):
            m = _CODE_RE.match(line)
            if not m:
                raise FirmwareDefsError(f"protocol defs line {lineno}: cannot parse {stripped!r}")
            kind, code, name, desc = m.groups()
            codes[kind].append(Code(int(code, 0), name, desc))
    layouts = parse_layouts(text, messages)
    messages = [replace(m, payload=layouts[m.name].describe()) if m.name in layouts else m for m in messages]
    return messages, codes


def parse_layouts(text: str, messages: Iterable[Message] | None = None) -> dict[str, Layout]:
    """The LAYOUT/LAYOUT_REPEAT ... FIELD ... END_LAYOUT blocks of a protocol_defs.def, by message name, in file
    order. Messages without a block have an empty payload (not in the dict). Names are checked against the MSG
    lines (of ``messages``, else of ``text``)."""
    known = {m.name for m in (messages if messages is not None else parse_protocol_defs(text)[0])}
    layouts: dict[str, Layout] = {}
    current: tuple[str, tuple[int, int] | None] | None = None
    fields: list[Field] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        where = f"protocol defs line {lineno}"
        if stripped.startswith(("LAYOUT(", "LAYOUT_REPEAT(")):
            m = _LAYOUT_RE.match(line) or _LAYOUT_REPEAT_RE.match(line)
            if not m:
                raise FirmwareDefsError(f"{where}: cannot parse {stripped!r}")
            if current is not None:
                raise FirmwareDefsError(f"{where}: LAYOUT({m.group(1)}) inside {current[0]}'s (no END_LAYOUT)")
            name = m.group(1)
            if name not in known or name in layouts:
                raise FirmwareDefsError(
                    f"{where}: a layout of {'no message' if name not in known else 'a second'} {name}"
                )
            repeat = (int(m.group(2)), int(m.group(3))) if m.re is _LAYOUT_REPEAT_RE else None
            if repeat and not 1 <= repeat[0] <= repeat[1]:
                raise FirmwareDefsError(f"{where}: {name} repeats {repeat[0]}..{repeat[1]} times")
            current, fields = (name, repeat), []
        elif stripped.startswith("FIELD("):
            m = _FIELD_RE.match(line)
            if not m:
                raise FirmwareDefsError(f"{where}: cannot parse {stripped!r}")
            if current is None or m.group(1) != current[0]:
                raise FirmwareDefsError(f"{where}: FIELD of {m.group(1)} outside its LAYOUT")
            if m.group(2) in {f.name for f in fields}:
                raise FirmwareDefsError(f"{where}: {m.group(1)} has two fields {m.group(2)}")
            fields.append(Field(m.group(2), m.group(3), m.group(4), m.group(5)))
        elif stripped.startswith("END_LAYOUT("):
            m = _END_LAYOUT_RE.match(line)
            if not m or current is None or m.group(1) != current[0]:
                raise FirmwareDefsError(f"{where}: {stripped!r} ends no open LAYOUT")
            if not fields:
                raise FirmwareDefsError(f"{where}: {current[0]}'s LAYOUT has no FIELD (leave it out instead)")
            layouts[current[0]] = Layout(current[0], tuple(fields), current[1])
            current = None
    if current is not None:
        raise FirmwareDefsError(f"protocol defs: {current[0]}'s LAYOUT has no END_LAYOUT")
    return layouts


def param_table_bytes(params: Iterable[Param]) -> bytes:
    out = bytearray()
    for p in params:
        out += struct.pack("<BB", p.id, p.type_code)
        out += p.name.encode("ascii") + b"\x00"
        out += struct.pack("<fff", p.default, p.min, p.max)
    return bytes(out)


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout)."""
    return binascii.crc_hqx(data, 0xFFFF)


def param_table_hash(params: Iterable[Param]) -> int:
    return crc16_ccitt_false(param_table_bytes(params))


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="ascii")
    except FileNotFoundError:
        where = (
            ""
            if IS_CHECKOUT
            else (
                " (not a checkout, and the installed package carries no copy of "
                "firmware/src: rebuild the wheel from the repository)"
            )
        )
        raise FirmwareDefsError(f"firmware definition file not found: {path}{where}") from None


@lru_cache(maxsize=None)
def load_params() -> tuple[Param, ...]:
    return tuple(parse_param_table(_read(PARAM_TABLE_PATH)))


@lru_cache(maxsize=None)
def load_rules() -> tuple[Rule, ...]:
    return tuple(parse_rules(_read(PARAM_TABLE_PATH), load_params()))


def related_groups() -> tuple[tuple[str, ...], ...]:
    """Parameters tied by rules, grouped (connected through any rule), each group in table order."""
    order = {p.name: i for i, p in enumerate(load_params())}
    groups: list[set[str]] = []
    for r in load_rules():
        pair = set(r.names)
        touching = [g for g in groups if g & pair]
        merged = set().union(pair, *touching)
        groups = [g for g in groups if not g & pair] + [merged]
    return tuple(
        tuple(sorted(g, key=order.__getitem__)) for g in sorted(groups, key=lambda g: min(order[n] for n in g))
    )


@lru_cache(maxsize=None)
def stop_categories() -> dict[str, tuple[int, str]]:
    """Fault name -> (stop category, why) from the STOP_CATEGORY lines of protocol_defs.def: 1 a controlled
    stop (BRAKING to rest, then drive off), 0 the drive cut at once."""
    out = {}
    for lineno, line in enumerate(_read(PROTOCOL_DEFS_PATH).splitlines(), 1):
        if not line.strip().startswith("STOP_CATEGORY("):
            continue
        m = _STOP_RE.match(line)
        if not m:
            raise FirmwareDefsError(f"protocol defs line {lineno}: cannot parse {line.strip()!r}")
        out[m.group(1)] = (int(m.group(2)), m.group(3))
    return out


@lru_cache(maxsize=None)
def load_protocol() -> tuple[tuple[Message, ...], dict[str, tuple[Code, ...]]]:
    msgs, codes = parse_protocol_defs(_read(PROTOCOL_DEFS_PATH))
    return tuple(msgs), {k: tuple(v) for k, v in codes.items()}


@lru_cache(maxsize=None)
def load_layouts() -> dict[str, Layout]:
    """Message name -> its payload layout (protocol_defs.def's LAYOUT blocks); a message not in it has no payload.
    Do not mutate: cached."""
    return parse_layouts(_read(PROTOCOL_DEFS_PATH), load_protocol()[0])


def layout(name: str) -> Layout:
    """The layout of message ``name``: an empty one (no fields) for a message without a LAYOUT block."""
    if name not in messages_by_name():
        raise FirmwareDefsError(f"no message {name} in {PROTOCOL_DEFS_PATH}")
    return load_layouts().get(name) or Layout(name, ())


def params_by_name() -> dict[str, Param]:
    return {p.name: p for p in load_params()}


def params_by_id() -> dict[int, Param]:
    return {p.id: p for p in load_params()}


def messages_by_name() -> dict[str, Message]:
    return {m.name: m for m in load_protocol()[0]}


def codes(kind: str) -> dict[str, int]:
    """Name -> code for kind in ERR, STATE, FAULT; name -> bit number for FLAG, BOOT."""
    return {c.name: c.code for c in load_protocol()[1][kind]}


@lru_cache(maxsize=None)
def motion_states() -> tuple[str, ...]:
    """The states in which the firmware may move the cart, as supervisor.h's sup_motion_state() lists them
    (ARMED, RUNNING, HOMING, EXCITE, FALL today): parsed from the firmware, so a new one is not forgotten."""
    m = re.search(r"sup_motion_state\s*\([^)]*\)\s*\{(.*?)\}", _read(SUPERVISOR_H_PATH), re.S)
    names = tuple(re.findall(r"\bSTATE_([A-Z][A-Z0-9_]*)\b", m.group(1))) if m else ()
    known = codes("STATE")
    if not names or any(n not in known for n in names):
        raise FirmwareDefsError(f"sup_motion_state() in {SUPERVISOR_H_PATH} not understood: {names}")
    return names


def table_hash() -> int:
    """Hash of the firmware's parameter table, as HELLO_INFO reports it."""
    return param_table_hash(load_params())


# ---- constants of the firmware that the host needs -------------------------------------------------
_DEFINE_RE = re.compile(r"^\s*#define\s+(\w+)\s+(" + _NUM + r")\s*(?://.*)?$", re.M)
_BAUD_RE = re.compile(r"\bSERIAL_BAUD\s*=\s*(\d+)")


@lru_cache(maxsize=None)
def core_defines() -> dict[str, float]:
    """The numeric ``#define``s of core.h (CORE_TICK_S, CORE_TICK_HZ, CORE_PROTOCOL_VERSION, ...)."""
    return {name: _num(value) for name, value in _DEFINE_RE.findall(_read(FIRMWARE_SRC / "core.h"))}


@lru_cache(maxsize=None)
def supervisor_defines() -> dict[str, float]:
    """The numeric ``#define``s of supervisor.h (SUP_REST_SPEED, ...)."""
    return {name: _num(value) for name, value in _DEFINE_RE.findall(_read(FIRMWARE_SRC / "supervisor.h"))}


@lru_cache(maxsize=None)
def dac_max_code() -> int:
    """The DAC's full-scale code (dac_word.h DAC_MAX_CODE, 4095 for the 12-bit MCP4921): u_full_scale's code."""
    m = re.search(r"^\s*#define\s+DAC_MAX_CODE\s+(\d+)u?\b", _read(FIRMWARE_SRC / "dac_word.h"), re.M)
    if not m:
        raise FirmwareDefsError(f"{FIRMWARE_SRC / 'dac_word.h'}: no DAC_MAX_CODE constant")
    return int(m.group(1))


def tick_s() -> float:
    """The control period [s] (core.h CORE_TICK_S): the one home of the 10 ms tick on the host."""
    return core_defines()["CORE_TICK_S"]


@lru_cache(maxsize=None)
def serial_baud() -> int:
    """The firmware's serial baud rate (main.cpp SERIAL_BAUD)."""
    m = _BAUD_RE.search(_read(FIRMWARE_SRC / "main.cpp"))
    if not m:
        raise FirmwareDefsError(f"{FIRMWARE_SRC / 'main.cpp'}: no SERIAL_BAUD constant")
    return int(m.group(1))


TICK_S = tick_s()
DAC_MAX_CODE = dac_max_code()
