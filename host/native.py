"""Small C kernels for the host's hot loops, compiled on first use with the machine's C compiler.

Three loops run too often for Python: the simulated board's plant step (host/model/csrc/plant_kernel.c, 4 RK4
steps per 10 ms tick), the fall fit's simulation (host/identify/csrc/fall_kernel.c, a thousand series or
more per identification) and the actuator fit's windowed prediction (host/identify/csrc/cart_kernel.c). Each
is a Python reference's operations in the same order, so its results are the reference's to the last bit (tests
check each); the Python code stays the reference and the fallback.

:func:`load` compiles a kernel once into the user's cache, ``$XDG_CACHE_HOME/pendulum/native-<hash>/``, keyed by
a hash of the source and the flags, and loads it through ctypes. Where there is no C compiler (or it fails),
it says so once on stderr and returns None: the caller runs its Python reference, slower, with the same results.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

from host.cache import cache_dir

# -ffp-contract=off: no fused multiply-adds (aarch64's default), which round differently from Python's floats
CFLAGS = ["-std=c99", "-O2", "-fPIC", "-shared", "-fno-fast-math", "-ffp-contract=off"]


def library_path(source: Path) -> Path:
    h = hashlib.sha256(repr(CFLAGS).encode() + source.read_bytes()).hexdigest()[:16]
    return cache_dir() / f"native-{h}" / f"lib{source.stem}.so"


def _compiler() -> str | None:
    want = os.environ.get("CC")
    return shutil.which(want) if want else (shutil.which("cc") or shutil.which("gcc"))


def _build(source: Path, library: Path) -> str | None:
    """Compiles ``source`` into ``library``; None when done, else why not (one line)."""
    cc = _compiler()
    if cc is None:
        return "no C compiler (cc, gcc or $CC) -- install gcc"
    try:
        library.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=library.parent, suffix=".so")
        os.close(fd)
    except OSError as e:
        return f"cannot write {library.parent} ({e.strerror}); set XDG_CACHE_HOME to a writable directory"
    tmp = Path(name)
    res = subprocess.run([cc, *CFLAGS, str(source), "-o", str(tmp), "-lm"], capture_output=True, text=True)
    if res.returncode != 0:
        tmp.unlink(missing_ok=True)
        last = res.stderr.strip().splitlines()[-1] if res.stderr.strip() else f"exit {res.returncode}"
        return f"{cc} failed on {source.name}: {last}"
    tmp.replace(library)  # atomic: a concurrent process never loads half a library
    return None


@lru_cache(maxsize=None)
def load(source: Path, what: str) -> ctypes.CDLL | None:
    """The compiled ``source`` (built into the cache if missing), or None with the reason said once on stderr;
    ``what`` names the loop for that line ("the simulated board's plant")."""
    library = library_path(source)
    why = None if library.exists() else _build(source, library)
    if why is None:
        try:
            return ctypes.CDLL(str(library))
        except OSError as e:
            why = f"cannot load {library} ({e})"
    print(f"pendulum: {what} runs in pure Python, slower: {why}", file=sys.stderr, flush=True)
    return None


def function(source: Path, what: str, name: str, argtypes: list, restype=None):
    """The C function ``name`` of the compiled ``source`` with its ctypes signature set, or None where the kernel
    cannot be built (:func:`load` says why, once). Each kernel module keeps the result (``functools.lru_cache``)."""
    lib = load(source, what)
    if lib is None:
        return None
    fn = getattr(lib, name)
    fn.argtypes = argtypes
    fn.restype = restype
    return fn
