"""The identification fits' compiled inner loops (csrc/*.c through host.native).

The least squares simulates the released pendulum (the fall fit) or the cart's windows (the actuator fit) a
thousand times or more per fit; :func:`simulate_fall` and :func:`simulate_cart` run the compiled kernels, the
series bit for bit those of the Python references (:func:`host.identify.fit._simulate_fall_generic`,
:func:`host.identify.fit._simulate_cart_generic`; tests/test_identify.py checks both), tens of times faster
than Python, which stays the fallback where there is no C compiler.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np

from host import native

SOURCE = Path(__file__).resolve().parent / "csrc" / "fall_kernel.c"
CART_SOURCE = Path(__file__).resolve().parent / "csrc" / "cart_kernel.c"
CART_LAWS = {"force": 0, "vfd": 1}  # csrc/cart_kernel.c's law numbers


_ARRAY = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


@lru_cache(maxsize=None)
def _kernel():
    dbl, ptr = ctypes.c_double, _ARRAY
    signature = [dbl, dbl, dbl, dbl, ptr, ctypes.c_size_t, dbl, dbl, ctypes.c_int, ptr]
    return native.function(SOURCE, "identification's fall fit", "simulate_fall", signature)


@lru_cache(maxsize=None)
def _cart_kernel():
    ptr, size = _ARRAY, ctypes.c_size_t
    signature = [ctypes.c_int, ptr, ptr, ptr, ptr, size, size, ctypes.c_double, ctypes.c_int, ptr]
    return native.function(CART_SOURCE, "identification's actuator fit", "simulate_cart", signature)


def compiled() -> bool:
    """True when :func:`simulate_fall` and :func:`simulate_cart` run the compiled kernels (the test environment
    must have them)."""
    return _kernel() is not None and _cart_kernel() is not None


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


def simulate_cart(law, x, v, n, window: int, tick_s: float, substeps: int, reference) -> np.ndarray:
    """x per tick of the windowed cart prediction (:func:`host.identify.fit._simulate_cart_generic`) for
    ``law``, a :class:`host.identify.fit.CartLaw` (its ``kind``, "force" or "vfd", and parameters ``p``);
    ``reference`` is that function, run where the kernel cannot be built."""
    fn = _cart_kernel()
    if fn is None:
        return reference(law, x, v, n, window)
    xs = np.ascontiguousarray(x, dtype=np.float64)
    vs = np.ascontiguousarray(v, dtype=np.float64)
    ns = np.ascontiguousarray(n, dtype=np.float64)
    out = np.empty(len(ns))
    params = np.ascontiguousarray(law.p, dtype=np.float64)
    fn(CART_LAWS[law.kind], params, xs, vs, ns, len(ns), int(window), float(tick_s), int(substeps), out)
    return out
