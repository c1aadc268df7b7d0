"""Regenerate the tables of docs/protocol.md from the firmware's definition files.

The code tables, the payload layouts (protocol_defs.def's LAYOUT/FIELD lines: every message's fields,
offsets, types and units) and the parameter table in docs/protocol.md sit between
``<!-- BEGIN GENERATED: NAME -->`` and ``<!-- END GENERATED: NAME -->`` markers and are
written from ``firmware/src/protocol_defs.def`` and ``firmware/src/param_table.def``, their only
home. ``python -m host.gen_docs`` rewrites them; ``--check`` exits 1 when the file is stale
(a test runs that check).

:func:`check_layouts` holds the four places that carry the payload layouts to protocol_defs.def's
FIELD lines, each file replaceable by a copy (tests/test_frame_layouts.py plants disagreements): the
firmware's packers (protocol.cpp), the host codec (host/link/protocol.py), the fuzz model
(firmware/fuzz/fuzz_core.cpp) and the generated tables of docs/protocol.md. ``--check`` runs it too.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import re
import struct
import sys
from pathlib import Path
from typing import Sequence

from host.errors import FirmwareDefsError
from host.firmware import FIRMWARE_SRC, REPO_ROOT, defs as fd

DOC = REPO_ROOT / "docs" / "protocol.md"
FIRMWARE_LAYOUT_USERS = (FIRMWARE_SRC / "protocol.cpp", FIRMWARE_SRC / "excite.cpp")
CODEC = REPO_ROOT / "host" / "link" / "protocol.py"
FUZZ_MODEL = REPO_ROOT / "firmware" / "fuzz" / "fuzz_core.cpp"


def _fmt(value: float, integer: bool) -> str:
    return str(int(value)) if integer else f"{value:.7g}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    return "\n".join(lines)


# a layout with more fields than this gets its own table (offsets, units); a shorter one is written in one line
INLINE_FIELDS = 5


def _payload_cell(m: fd.Message, layouts: dict[str, fd.Layout]) -> str:
    lay = layouts.get(m.name)
    if lay is None:
        return "(empty)"
    if len(lay.fields) > INLINE_FIELDS:
        return f"see the {m.name} table ({lay.size} bytes)"
    if lay.repeat:
        return f"`{lay.describe()}` ({lay.count_range[0] * lay.size}..{lay.count_range[1] * lay.size} bytes)"
    return f"`{lay.describe()}` ({lay.size} {'byte' if lay.size == 1 else 'bytes'})"


def layout_sections(messages: Sequence[fd.Message], layouts: dict[str, fd.Layout]) -> dict[str, str]:
    """The generated blocks that come from the payload layouts: the payload column of the message tables, the
    commands' and the replies' payload tables, and a table (offset, field, type, unit, meaning) for each layout
    of more than INLINE_FIELDS fields (layout_NAME)."""

    def payload_table(direction: str) -> str:
        return _table(
            ["message", "payload"],
            [[m.name, _payload_cell(m, layouts)] for m in messages if m.direction == direction and m.name in layouts],
        )

    out = {
        "messages": _table(
            ["id", "name", "direction", "payload", "meaning"],
            [
                [f"0x{m.id:02X}", m.name, m.direction, _payload_cell(m, layouts).replace("`", ""), m.description]
                for m in messages
            ],
        ),
        "payloads_h2b": payload_table("H2B"),
        "payloads_b2h": payload_table("B2H"),
    }
    for name, lay in layouts.items():
        if len(lay.fields) > INLINE_FIELDS:
            offsets = lay.offsets()
            out[f"layout_{name}"] = _table(
                ["offset", "field", "type", "unit", "meaning"],
                [[str(offsets[f.name]), f.name, f.type, f.unit, f.description] for f in lay.fields],
            )
    return out


def sections() -> dict[str, str]:
    messages, codes = fd.load_protocol()
    params = fd.load_params()
    out = {
        **layout_sections(messages, fd.load_layouts()),
        "errors": _table(["code", "name", "meaning"], [[str(c.code), c.name, c.description] for c in codes["ERR"]]),
        "states": _table(["code", "name", "meaning"], [[str(c.code), c.name, c.description] for c in codes["STATE"]]),
        "faults": _table(
            ["code", "name", "fault_mask bit", "meaning"],
            [[str(c.code), c.name, "—" if c.code == 0 else str(c.code - 1), c.description] for c in codes["FAULT"]],
        ),
        "stops": _table(
            ["fault", "stop category", "what the drive does", "why"],
            [
                [name, str(cat), "brake to rest (BRAKING), then off" if cat else "cut at once", why]
                for name, (cat, why) in fd.stop_categories().items()
            ],
        ),
        "flags": _table(
            ["bit", "name", "meaning"], [[str(c.code), c.name.lower(), c.description] for c in codes["FLAG"]]
        ),
        "boot": _table(
            ["bit", "name", "meaning"], [[str(c.code), c.name.lower(), c.description] for c in codes["BOOT"]]
        ),
        "rules": _table(
            ["rule", "NACK detail names", "why"], [[f"`{r}`", f"`{r.blame}`", r.why] for r in fd.load_rules()]
        ),
        "params": (
            f"{len(params)} parameters; table hash **0x{fd.param_table_hash(params):04X}** "
            "(as HELLO_INFO reports it).\n\n"
            + _table(
                ["id", "name", "type", "default", "min", "max", "unit", "live", "meaning"],
                [
                    [
                        str(p.id),
                        f"`{p.name}`",
                        p.type,
                        _fmt(p.default, p.is_integer),
                        _fmt(p.min, p.is_integer),
                        _fmt(p.max, p.is_integer),
                        p.unit,
                        "yes" if p.live else "",
                        p.description,
                    ]
                    for p in params
                ],
            )
        ),
    }
    return out


def _blocks(text: str) -> dict[str, str]:
    return {
        m.group(1): m.group(2)
        for m in re.finditer(r"<!-- BEGIN GENERATED: (\w+) -->\n(.*?)\n?<!-- END GENERATED: \1 -->", text, re.S)
    }


def _check_firmware(paths: Sequence[Path], messages: Sequence[fd.Message], layouts: dict[str, fd.Layout]) -> list[str]:
    """The firmware packs and reads payloads only through protocol_layout.h (generated from the FIELD lines): no
    put_/get_ chain, no numeric payload length; each reply's struct is filled with exactly its fields."""
    out = []
    text = "\n".join(Path(p).read_text() for p in paths)
    where = ", ".join(Path(p).name for p in paths)
    for m in re.finditer(r"\b(put_(?:u8|u16|u32|f32)|get_(?:u16|u32|f32))\s*\(", text):
        out.append(f"firmware ({where}): hand-written packing {m.group(1)}(...): use the LAYOUT's pack_/unpack_")
    for m in re.finditer(r"\buint8_t\s+\w+\s*\[\s*\d+u?\s*\]", text):
        out.append(f"firmware ({where}): a payload buffer of a literal length ({m.group(0)}): use PAYLOAD_NAME")
    for m in re.finditer(r"expect_length\([^;]*?,\s*(\d+)u?\s*\)", text):
        out.append(f"firmware ({where}): expect_length with a literal length {m.group(1)}: use PAYLOAD_NAME")
    for name, lay in layouts.items():
        direction = next(m.direction for m in messages if m.name == name)
        if direction == "H2B":
            if not re.search(rf"\b(unpack_{name}|PAYLOAD_{name})\b", text):
                out.append(f"firmware ({where}): {name}'s payload is not read through its layout")
            continue
        fill = re.search(rf"payload_{name}_t\s+(\w+)\s*;(.*?)\bpack_{name}\s*\(", text, re.S)
        if not fill:
            out.append(f"firmware ({where}): {name} is not sent as a payload_{name}_t through pack_{name}")
            continue
        filled = re.findall(rf"\b{fill.group(1)}\.(\w+)\s*=(?!=)", fill.group(2))
        missing = [f for f in lay.names if f not in filled]
        unknown = [f for f in filled if f not in lay.names]
        if missing or unknown:
            out.append(
                f"firmware ({where}): {name} fills {filled}; its FIELD lines are {list(lay.names)}"
                f" (not filled: {missing}, not fields: {unknown})"
            )
    return out


def _check_codec(path: Path, messages: Sequence[fd.Message], layouts: dict[str, fd.Layout]) -> list[str]:
    """The host codec's classes carry each message's fields in order, with the layout's struct format."""
    text = Path(path).read_text()
    out = [
        f"codec ({path.name}): a hand-written struct format {m.group(0)!r}: the formats come from the layouts"
        for m in re.finditer(r'@_msg\(\s*"\w+"\s*,[^)]*\)|\b_FMT\s*=\s*["\']', text)
    ]
    spec = importlib.util.spec_from_file_location(f"_layout_check_codec_{abs(hash(str(path)))}", path)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is made
    try:
        spec.loader.exec_module(module)
    except FirmwareDefsError as e:
        return out + [f"codec ({path.name}): {e}"]
    except Exception as e:  # noqa: BLE001 - any failure to load is a disagreement to report, not a crash
        return out + [f"codec ({path.name}): does not load: {type(e).__name__}: {e}"]
    finally:
        del sys.modules[spec.name]
    registry = getattr(module, "_REGISTRY", {})
    for m in messages:
        cls = registry.get(m.id)
        lay = layouts.get(m.name, fd.Layout(m.name, ()))
        if cls is None:
            out.append(f"codec ({path.name}): no class for {m.name}")
            continue
        got: fd.Layout = cls.LAYOUT
        if (got.fields, got.repeat) != (lay.fields, lay.repeat):
            out.append(
                f"codec ({path.name}): {cls.__name__} codes {m.name} as `{got.describe() or '(empty)'}`, "
                f"the FIELD lines say `{lay.describe() or '(empty)'}`"
            )
        if lay.repeat is None:
            names = tuple(f.name for f in dataclasses.fields(cls))
            fmt = cls._FMT or "<"
            if names != lay.names or struct.calcsize(fmt) != lay.size or fmt != lay.fmt:
                out.append(
                    f"codec ({path.name}): {cls.__name__} has fields {names}, format {fmt!r}; {m.name}'s "
                    f"FIELD lines: {lay.names}, {lay.fmt!r}"
                )
    return out


def _check_fuzz(path: Path, layouts: dict[str, fd.Layout]) -> list[str]:
    """The fuzz model builds its payload specs from the .def's FIELD lines (no length of its own) and reads the
    replies at offsets of fields that exist."""
    text = Path(path).read_text()
    out = []
    for macro in ("FIELD", "LAYOUT_REPEAT"):
        if not re.search(rf"#define {macro}\(.*\n(?:.*\n)?#include \"protocol_defs\.def\"", text):
            out.append(f"fuzz model ({path.name}): does not take the {macro} lines of protocol_defs.def")
    if "documented_length" in text:
        out.append(f"fuzz model ({path.name}): documented_length: a payload length of its own")
    for m in re.finditer(r"\blen\s*(?:==|>=)\s*\d+", text):
        out.append(f"fuzz model ({path.name}): a literal payload length ({m.group(0)})")
    refs = re.findall(r"\bOFF\(\s*\w+\s*,\s*([A-Z_][A-Z0-9_]*)\s*,\s*(\w+)\s*\)", text)
    refs += re.findall(r'\bfield_offset\(\s*"(\w+)"\s*,\s*"(\w+)"\s*\)', text)
    if not refs:
        out.append(f"fuzz model ({path.name}): reads no reply field by name")
    for msg, field in refs:
        if field not in layouts.get(msg, fd.Layout(msg, ())).names:
            out.append(f"fuzz model ({path.name}): reads {msg}.{field}, which its FIELD lines do not have")
    for msg in re.findall(r'\blayout_spec\(\s*"(\w+)"\s*\)', text):
        if msg not in layouts:
            out.append(f"fuzz model ({path.name}): the layout of {msg}, which has none")
    return out


def _check_docs(path: Path, messages: Sequence[fd.Message], layouts: dict[str, fd.Layout]) -> list[str]:
    blocks = _blocks(Path(path).read_text())
    out = []
    for name, body in layout_sections(messages, layouts).items():
        if name not in blocks:
            out.append(f"docs ({path.name}): no GENERATED block {name}")
        elif blocks[name] != body:
            out.append(
                f"docs ({path.name}): GENERATED block {name} differs from the FIELD lines (python -m host.gen_docs)"
            )
    return out


def check_layouts(
    defs: Path = fd.PROTOCOL_DEFS_PATH,
    firmware: Sequence[Path] = FIRMWARE_LAYOUT_USERS,
    codec: Path = CODEC,
    fuzz: Path = FUZZ_MODEL,
    docs: Path = DOC,
) -> list[str]:
    """Every place that carries a payload layout, held to the FIELD lines of ``defs``: one line per disagreement
    (empty: they all agree). Each argument may be a copy (the tests plant a disagreement in one)."""
    text = Path(defs).read_text(encoding="ascii")
    try:
        messages, _ = fd.parse_protocol_defs(text)
        layouts = fd.parse_layouts(text, messages)
    except FirmwareDefsError as e:
        return [f"definitions ({Path(defs).name}): {e}"]
    out = _check_firmware(firmware, messages, layouts)
    if Path(fuzz).exists():  # the fuzz harness is not in an installed package
        out += _check_fuzz(fuzz, layouts)
    return out + _check_codec(codec, messages, layouts) + _check_docs(docs, messages, layouts)


def render(text: str) -> str:
    for name, body in sections().items():
        pattern = re.compile(rf"(<!-- BEGIN GENERATED: {name} -->\n).*?(<!-- END GENERATED: {name} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"{DOC}: no GENERATED markers for {name!r}")
        text = pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(2), text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.gen_docs", description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/protocol.md is out of date")
    args = ap.parse_args(argv)
    current = DOC.read_text()
    fresh = render(current)
    if args.check:
        if fresh != current:
            print(f"{DOC} is out of date: run python -m host.gen_docs", file=sys.stderr)
            return 1
        problems = check_layouts()
        for line in problems:
            print(line, file=sys.stderr)
        return 1 if problems else 0
    DOC.write_text(fresh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
