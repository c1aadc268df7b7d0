"""The fall fit's compiled inner loop (csrc/fall_kernel.c through host.native).

The identification's least squares simulates the released pendulum a thousand times or more per fit;
:func:`simulate_fall` runs the compiled kernel, the series bit for bit that of the Python reference
(:func:`host.identify.fit._simulate_fall_generic`; tests/test_identify.py checks it), about fifty times faster
than the Python loop, which stays the fallback where there is no C compiler.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np

from host import native

SOURCE = Path(__file__).resolve().parent / "csrc" / "fall_kernel.c"


@lru_cache(maxsize=None)
def _kernel():
    lib = native.load(SOURCE, "identification's fall fit")
    if lib is None:
        return None
    fn = lib.simulate_fall
    dbl = ctypes.c_double
    ptr = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    fn.argtypes = [dbl, dbl, dbl, dbl, ptr, ctypes.c_size_t, dbl, dbl, ctypes.c_int, ptr]
    fn.restype = None
    return fn


def compiled() -> bool:
    """True when :func:`simulate_fall` runs the compiled kernel (the test environment must have it)."""
    return _kernel() is not None


def simulate_fall(L, zeta, th0, thd0, xdd, g, tick_s: float, substeps: int, reference) -> np.ndarray:
    """theta per tick of a point pendulum of length L with pivot damping zeta under cart acceleration xdd
    (:func:`host.identify.fit._simulate_fall_generic`'s arguments); ``reference`` is that function, run where
    the kernel cannot be built."""
    fn = _kernel()
    if fn is None:
        return reference(L, zeta, th0, thd0, xdd, g)
    a = np.ascontiguousarray(xdd, dtype=np.float64)
    out = np.empty(len(a))
    fn(float(L), float(zeta), float(th0), float(thd0), a, len(a), float(g), float(tick_s), int(substeps), out)
    return out
