"""The generated blocks benchmarks write into docs/*.md: a begin and an end marker line, the benchmark's text
between them (the text includes both markers). One home for reading, replacing and comparing a block."""

from __future__ import annotations

from pathlib import Path


def current(path: str | Path, begin: str, end: str) -> str | None:
    """The block in the file at ``path``, markers included; None when it has no such block."""
    doc = Path(path).read_text()
    if begin not in doc or end not in doc.split(begin, 1)[1]:
        return None
    return begin + doc.split(begin, 1)[1].split(end, 1)[0] + end


def replace(path: str | Path, begin: str, end: str, text: str) -> None:
    """Writes ``text`` (markers included) where the block stands; SystemExit, saying which lines to add, when
    the file has none."""
    doc = Path(path).read_text()
    if current(path, begin, end) is None:
        raise SystemExit(f"{path}: no generated block (add the lines {begin!r} and {end!r} where it goes)")
    head, rest = doc.split(begin, 1)
    Path(path).write_text(head + text + rest.split(end, 1)[1])


def check(path: str | Path, begin: str, end: str, text: str, what: str) -> int:
    """0 when the file's block is ``text``; else 1, with the difference's cause printed (the new text)."""
    old = current(path, begin, end)
    if old is None:
        print(f"{path}: no {what} block")
        return 1
    if old.strip() != text.strip():
        print(f"{path}: the {what} block differs; now:\n{text}")
        return 1
    print(f"{path}: the {what} block is as documented")
    return 0
