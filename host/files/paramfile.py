"""Parameter files: TOML mapping firmware parameter names to values.

Written by ``pendulum gains --out FILE``, read by ``pendulum flash``.  Every
name must be in the firmware's parameter table (host.firmware.defs) and every
value inside that row's [min, max] (and an integer for U8/U16 rows); anything
else is rejected with a message naming the parameter.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from host.firmware.defs import Param, params_by_name
from host.errors import ParamFileError


def fmt_value(p: Param, v) -> str:
    if p.is_integer:
        return str(int(round(v)))
    s = f"{float(v):.7g}"
    return s if ("." in s or "e" in s) else s + ".0"


def check_value(p: Param, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParamFileError(f"parameter {p.name}: expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ParamFileError(f"parameter {p.name}: {v} is not a finite number")
    if p.is_integer and v != int(v):
        raise ParamFileError(f"parameter {p.name}: {p.type} needs an integer, got {v}")
    if not (p.min <= v <= p.max):
        raise ParamFileError(f"parameter {p.name} = {v:g} is outside its range [{p.min:g}, {p.max:g}] {p.unit}")
    return v


def validate(values: dict) -> dict:
    """Check names and ranges against the firmware table; returns name -> float."""
    table = params_by_name()
    out = {}
    for name, v in values.items():
        p = table.get(name)
        if p is None:
            raise ParamFileError(f"unknown parameter {name!r} (not in firmware/src/param_table.def)")
        out[name] = check_value(p, v)
    return out


def dumps(values: dict, header: list[str] | None = None) -> str:
    """TOML text, in firmware table order, with a comment header."""
    validate(values)
    table = params_by_name()
    lines = [f"# {h}" if h else "#" for h in (header or [])]
    width = max((len(n) for n in values), default=0)
    order = sorted(values, key=lambda n: table[n].id)
    for name in order:
        lines.append(f"{name:<{width}} = {fmt_value(table[name], values[name])}")
    return "\n".join(lines) + "\n"


def write(path: str | Path, values: dict, header: list[str] | None = None) -> None:
    text = dumps(values, header)
    try:
        Path(path).write_text(text)
    except OSError as e:
        raise ParamFileError(f"{path}: cannot write: {e.strerror}") from None


def loads(text: str, source: str = "parameter file") -> dict:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ParamFileError(f"{source}: not valid TOML: {e}") from None
    for k, v in data.items():
        if isinstance(v, dict):
            raise ParamFileError(f"{source}: tables are not allowed ([{k}]); write name = value lines only")
    return validate(data)


def read(path: str | Path) -> dict:
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise ParamFileError(
            f"{path}: cannot read: {e.strerror}; give a parameter file (pendulum gains --out FILE writes one)"
        ) from None
    return loads(text, str(path))


def broken_rules(values: dict, base: dict | None = None, base_name: str = "default") -> list[str]:
    """The firmware's cross-parameter rules (RULE lines of param_table.def) that ``values`` break, each as
    a sentence naming the parameter the board would blame. A parameter not in ``values`` takes its value
    from ``base`` (the board's, say) or else the table default, and is marked so."""
    from host.firmware.defs import load_rules

    table = params_by_name()
    merged = {n: p.default for n, p in table.items()}
    merged.update(base or {})
    merged.update(values)

    def show(n):
        source = "" if n in values else f" ({base_name if base and n in base else 'default'})"
        return f"{n} = {float(merged[n]):g}" + source

    out = []
    for r in load_rules():
        if not r.holds(merged):
            out.append(
                f"{r.blame}: the rule {r} is broken ({show(r.lhs)}, {show(r.rhs)})" + (f": {r.why}" if r.why else "")
            )
    return out
