"""The user's cache for pendulum: ``$XDG_CACHE_HOME/pendulum``, else ``~/.cache/pendulum``.

What is kept there is derived and keyed by a hash of what it was derived from (the core library per source
hash, the cart-pendulum's linearisation, reach sweeps), so deleting the directory is always safe: the next
command derives it again.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/pendulum``, or ``~/.cache/pendulum``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pendulum"


def write_atomically(path: Path, text: str) -> bool:
    """Writes ``text`` to ``path`` through a temporary file and a rename, so that a concurrent reader (another
    process, a test worker) sees the old file or the whole new one, never half of it. False when the cache is
    not writable: the caller derives again next time."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
        return True
    except OSError:
        return False
