"""Numbers as the bench prints them: complex poles in words and as JSON pairs (the CLI and the analysis reports)."""

from __future__ import annotations


def complex_pair(p) -> list[float]:
    """A complex number as [re, im] for JSON."""
    p = complex(p)
    return [float(p.real), float(p.imag)]


def fmt_complex(p, digits: int = 5) -> str:
    """'-1.5+j2' style; real numbers without the imaginary part; never '-0'."""
    p = complex(p)
    p = complex(p.real + 0.0, p.imag + 0.0)
    if abs(p.imag) < 1e-12:
        return f"{p.real:.{digits}g}"
    return f"{p.real:.{digits}g}{'+' if p.imag >= 0 else '-'}j{abs(p.imag):.{digits}g}"
