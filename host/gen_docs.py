"""Regenerate the tables of docs/protocol.md from the firmware's definition files.

The code tables and the parameter table in docs/protocol.md sit between
``<!-- BEGIN GENERATED: NAME -->`` and ``<!-- END GENERATED: NAME -->`` markers and are
written from ``firmware/src/protocol_defs.def`` and ``firmware/src/param_table.def``, their only
home. ``python -m host.gen_docs`` rewrites them; ``--check`` exits 1 when the file is stale
(a test runs that check).
"""
from __future__ import annotations

import argparse
import re
import sys

from host.firmware import REPO_ROOT, defs as fd

DOC = REPO_ROOT / "docs" / "protocol.md"


def _fmt(value: float, integer: bool) -> str:
    return str(int(value)) if integer else f"{value:.7g}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def sections() -> dict[str, str]:
    messages, codes = fd.load_protocol()
    params = fd.load_params()
    out = {
        "messages": _table(["id", "name", "direction", "payload", "meaning"],
                           [[f"0x{m.id:02X}", m.name, m.direction, m.payload, m.description] for m in messages]),
        "errors": _table(["code", "name", "meaning"], [[str(c.code), c.name, c.description] for c in codes["ERR"]]),
        "states": _table(["code", "name", "meaning"], [[str(c.code), c.name, c.description] for c in codes["STATE"]]),
        "faults": _table(["code", "name", "fault_mask bit", "meaning"],
                         [[str(c.code), c.name, "—" if c.code == 0 else str(c.code - 1), c.description]
                          for c in codes["FAULT"]]),
        "stops": _table(["fault", "stop category", "what the drive does", "why"],
                        [[name, str(cat), "brake to rest (BRAKING), then off" if cat else "cut at once", why]
                         for name, (cat, why) in fd.stop_categories().items()]),
        "flags": _table(["bit", "name", "meaning"],
                        [[str(c.code), c.name.lower(), c.description] for c in codes["FLAG"]]),
        "boot": _table(["bit", "name", "meaning"],
                       [[str(c.code), c.name.lower(), c.description] for c in codes["BOOT"]]),
        "rules": _table(["rule", "NACK detail names", "why"],
                        [[f"`{r}`", f"`{r.blame}`", r.why] for r in fd.load_rules()]),
        "params": (f"{len(params)} parameters; table hash **0x{fd.param_table_hash(params):04X}** "
                   "(as HELLO_INFO reports it).\n\n" +
                   _table(["id", "name", "type", "default", "min", "max", "unit", "live", "meaning"],
                          [[str(p.id), f"`{p.name}`", p.type, _fmt(p.default, p.is_integer),
                            _fmt(p.min, p.is_integer), _fmt(p.max, p.is_integer), p.unit,
                            "yes" if p.live else "", p.description] for p in params])),
    }
    return out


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
        return 0
    DOC.write_text(fresh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
