"""Poles: reading them from text, checking a requested set, sorting and reporting them; the PBH test of
which modes a gain cannot move."""

from __future__ import annotations

import cmath
import math

import numpy as np

from host.errors import DesignError
from host.firmware.defs import TICK_S


def parse_poles(text_or_list) -> list[complex]:
    """Poles from text or a sequence.

    Parameters
    ----------
    text_or_list : str or sequence of complex
        E.g. ``'-1+1.732j, -1-1.732j, -5, -5'`` (``,`` or ``;`` between poles, ``i`` for ``j`` allowed).

    Returns
    -------
    list of complex

    Raises
    ------
    DesignError
        Text that is not a list of numbers.
    """
    if isinstance(text_or_list, str):
        items = [t for t in text_or_list.replace(";", ",").split(",") if t.strip()]
        try:
            return [complex(t.strip().replace(" ", "").replace("i", "j")) for t in items]
        except ValueError:
            raise DesignError(f"cannot read poles {text_or_list!r}: use e.g. '-1+1.732j,-1-1.732j,-5,-5'") from None
    return [complex(p) for p in text_or_list]


def check_poles(poles, n) -> list[complex]:
    """The poles as complex numbers, refused (DesignError) unless there are ``n`` finite ones in conjugate pairs."""
    poles = [complex(p) for p in poles]
    if len(poles) != n:
        raise DesignError(f"need {n} poles, got {len(poles)}")
    for p in poles:
        if not (math.isfinite(p.real) and math.isfinite(p.imag)):
            raise DesignError(f"pole {p} is not finite")
    # complex poles must come in conjugate pairs
    rest = list(poles)
    while rest:
        p = rest.pop()
        if abs(p.imag) > 1e-12 * max(1.0, abs(p)):
            match = [q for q in rest if abs(q - p.conjugate()) <= 1e-9 * max(1.0, abs(p))]
            if not match:
                raise DesignError(f"complex pole {p} has no conjugate partner")
            rest.remove(match[0])
    return poles


def uncontrollable_modes(A, B, tol=1e-10) -> list[complex]:
    """Eigenvalues lambda of A with rank [A - lambda I, B] < n (PBH test).

    Better conditioned than the rank of the controllability matrix, which for
    a 10 ms ZOH model spans many orders of magnitude.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    n = A.shape[0]
    scale = max(1.0, np.linalg.norm(np.hstack([A, B]), 2))
    bad = []
    for lam in np.linalg.eigvals(A):
        M = np.hstack([A - lam * np.eye(n), B])
        if np.linalg.svd(M, compute_uv=False)[-1] < tol * scale:
            bad.append(complex(lam))
    return bad


def require_controllable(A, B, what="(A, B)"):
    """DesignError naming the uncontrollable modes of (A, B), if any."""
    bad = uncontrollable_modes(A, B)
    if bad:
        modes = ", ".join(f"{complex(p):.4g}" for p in bad)
        raise DesignError(f"{what} is not controllable (uncontrollable mode(s) {modes}): no gain can place all poles")


def charpoly_real(poles) -> np.ndarray:
    """The real coefficients (highest power first) of the monic polynomial with these roots."""
    return np.real_if_close(np.poly(poles), tol=1e6).real


def sort_poles(p) -> list:
    """Poles as complex numbers, sorted by real then imaginary part (rounded to 1e-9)."""
    return sorted((complex(x) for x in p), key=lambda c: (round(c.real, 9), round(c.imag, 9)))


def pole_info(p: complex, discrete: bool, ts=TICK_S) -> dict:
    """A pole in both planes: ``s``, ``z`` as [re, im], natural frequency ``wn``, damping ``zeta``, ``abs_z``.

    Parameters
    ----------
    p : complex
        The pole (z plane if ``discrete``, else s plane); z = exp(s ts).
    discrete : bool
    ts : float
        Sample period [s].
    """
    p = complex(p)
    if discrete:
        z = p
        s = cmath.log(z) / ts if abs(z) > 0 else complex(-math.inf, 0)
    else:
        s = p
        z = cmath.exp(s * ts)
    wn = abs(s)
    zeta = (-s.real / wn) if wn > 0 and math.isfinite(wn) else 1.0
    return {"s": [s.real, s.imag], "z": [z.real, z.imag], "wn": wn, "zeta": zeta, "abs_z": abs(z)}
