"""Equilibria of a derivation and their classification: the points at rest for a constant input (or, with
gain symbols, under u = -K x), Lyapunov's indirect method and Lagrange-Dirichlet at each."""

from __future__ import annotations

import math

import numpy as np

from host.model.derivation import Derivation, gain_symbols
from host.model.model_file import lazy_sympy


def closed_loop_equilibria(d: Derivation) -> dict:
    """Equilibria of u = -K x with the gains kept symbolic (a spec from :func:`with_symbolic_feedback`).

    Solves Lagrange's equations at rest (qdot = qddot = 0) with the other
    parameters at their values.  Returns a dict with ``equations`` (the
    conditions, sympy expressions = 0), ``solutions`` (list of {coordinate:
    expression}; angles in [0, pi], repeating every 2 pi), ``conditions``
    (denominators that must not vanish, e.g. K_x) and ``solved`` (False when
    sympy cannot solve them in closed form; then only the origin is listed, if
    it is a solution).
    """
    sp = lazy_sympy()
    gains = set(gain_symbols(d.spec))
    vals = {s: v for s, v in d.numeric_subs().items() if str(s) not in gains}
    sub = {a: 0 for a in d.qd + d.qdd}
    eqs = [sp.nsimplify(sp.simplify(e.subs(sub).subs(vals)), rational=False) for e in d.finer]
    eqs = [e for e in eqs if e != 0]
    unknown = [c for c in d.q if any(e.has(c) for e in eqs)]
    solved = True
    try:
        sols = sp.solve(eqs, unknown, dict=True) if eqs else [{}]
    except (NotImplementedError, ValueError, TypeError):
        solved, sols = False, []
    if not solved:
        zero = {c: 0 for c in d.q}
        sols = [zero] if all(sp.simplify(e.subs(zero)) == 0 for e in eqs) else []
    out, conds = [], set()
    for s in sols:
        pt = {str(c): sp.simplify(s.get(c, 0)) for c in d.q}
        if any(v.has(sp.I) for v in pt.values()):
            continue
        for v in pt.values():
            den = sp.denom(sp.together(v))
            if den.free_symbols & {d.symbols[g] for g in gains}:
                conds.add(den)
        out.append(pt)
    free = [str(c) for c in d.q if c not in unknown]
    return {"equations": eqs, "solutions": out, "solved": solved, "free": free, "conditions": sorted(conds, key=str)}


def _trig_coordinates(d: Derivation) -> set:
    sp = lazy_sympy()
    out = set()
    for e in list(d.f):
        for fn in e.atoms(sp.sin, sp.cos, sp.tan):
            out |= fn.free_symbols & set(d.q)
    return out


def find_equilibria(d: Derivation, u0=0.0) -> list[dict]:
    """Points with qdot = 0 and qddot = 0 for the constant input u0.

    Solved by sympy with the parameter values substituted; coordinates that do
    not appear are free (a line of equilibria; reported as 0).  Angles in
    trigonometric functions are reported in (-pi, pi]; the equilibria repeat
    every 2 pi.  Falls back to a numeric root search if sympy cannot solve.
    """
    sp = lazy_sympy()
    vals = d.numeric_subs()
    sub = {a: 0 for a in d.qd + d.qdd}
    sub[d.u] = u0
    eqs = [sp.nsimplify(sp.simplify(e.subs(sub).subs(vals)), rational=False) for e in d.finer]
    eqs = [e for e in eqs if e != 0]
    unknown = [c for c in d.q if any(e.has(c) for e in eqs)]
    free = [str(c) for c in d.q if c not in unknown]
    sols: list[dict] = []
    if not eqs:
        sols = [{}]
    else:
        try:
            res = sp.solve(eqs, unknown, dict=True)
            for r in res:
                pt = {}
                ok = True
                for c in unknown:
                    v = r.get(c, None)
                    if v is None or v.free_symbols:
                        v = 0  # a one-parameter family: representative
                    v = complex(sp.N(v))
                    if abs(v.imag) > 1e-9:
                        ok = False
                        break
                    pt[str(c)] = v.real
                if ok:
                    sols.append(pt)
        except (NotImplementedError, ValueError, TypeError):
            sols = []
        if not sols:
            sols = _numeric_equilibria(d, eqs, unknown)
    trig = {str(c) for c in _trig_coordinates(d)}
    out: list[dict] = []
    seen = set()
    for pt in sols:
        for k in list(pt):
            if k in trig:
                v = math.remainder(pt[k], 2 * math.pi)
                pt[k] = math.pi if abs(v + math.pi) < 1e-9 else v
        key = tuple(round(pt.get(str(c), 0.0), 7) for c in d.q)
        if key in seen:
            continue
        seen.add(key)
        state = {}
        for c in d.q:
            state[str(c)] = float(pt.get(str(c), 0.0))
            state[str(c) + "dot"] = 0.0
        out.append({"state": state, "free": free})
    out.sort(key=lambda e: [abs(e["state"][str(c)]) for c in d.q])
    return out


def _numeric_equilibria(d, eqs, unknown):
    from scipy.optimize import fsolve

    sp = lazy_sympy()
    fn = sp.lambdify(unknown, eqs, modules="numpy")
    grid = np.linspace(-math.pi, math.pi, 9)
    found = []
    for start in np.array(np.meshgrid(*[grid] * len(unknown))).reshape(len(unknown), -1).T:
        sol, info, ier, _ = fsolve(lambda v: np.array(fn(*v), float), start, full_output=True)
        if ier == 1 and np.max(np.abs(fn(*sol))) < 1e-9:
            found.append({str(c): float(v) for c, v in zip(unknown, sol)})
    return found


def classify(eigenvalues, tol=1e-9) -> dict:
    """Lyapunov's indirect method on a set of eigenvalues."""
    ev = [complex(e) for e in eigenvalues]
    scale = max([1.0] + [abs(e) for e in ev])
    rhp = [e for e in ev if e.real > tol * scale]
    axis = [e for e in ev if abs(e.real) <= tol * scale]
    if rhp:
        verdict = "unstable"
    elif not axis:
        verdict = "asymptotically stable"
    else:
        verdict = "marginal"
    return {
        "verdict": verdict,
        "eigenvalues": ev,
        "n_right_half_plane": len(rhp),
        "n_imaginary_axis": len(axis),
        "max_real_part": max(e.real for e in ev) if ev else float("nan"),
    }


def classify_equilibrium(d: Derivation, eq: dict, u0=0.0) -> dict:
    """Eigenvalues of the linearisation at ``eq`` and the potential's Hessian there."""
    sp = lazy_sympy()
    x0 = [eq["state"][str(s)] for s in d.state]
    A, B = d.linearise(x0, u0)
    out = classify(np.linalg.eigvals(A))
    # Lagrange-Dirichlet: a strict minimum of V (in the coordinates V depends on) -> stable in them
    vals = d.numeric_subs()
    inV = [c for c in d.q if d.V.has(c)]
    if inV:
        H = sp.hessian(d.V, inV).subs(vals).subs({c: eq["state"][str(c)] for c in d.q})
        Hn = np.array(H.evalf(), dtype=float)
        ev = np.linalg.eigvalsh(Hn)
        out["potential_minimum"] = bool(np.all(ev > 1e-12))
        out["potential_hessian_eigenvalues"] = [float(v) for v in ev]
    else:
        out["potential_minimum"] = False
    out["cyclic_coordinates"] = [str(c) for c in d.q if not d.V.has(c)]
    cyclic = [c for c in d.q if not d.L.has(c)]  # L independent of c: its momentum is conserved
    others = [c for c in d.q if c not in inV and c not in cyclic]
    if out["verdict"] == "marginal" and out["potential_minimum"] and not others:
        vel = ", ".join([str(c) for c in inV] + [str(v) for v in d.qd])
        if cyclic:
            cyc = ", ".join(str(c) for c in cyclic)
            out["note"] = (
                f"no eigenvalue in the right half-plane; V has a strict minimum in "
                f"{', '.join(str(c) for c in inV)} and {cyc} is cyclic: after Routh reduction of "
                f"{cyc}, Lagrange-Dirichlet gives stability in ({vel}) (E = T + V is positive "
                "definite in them and does not grow while the forces do no positive work, u = 0); "
                f"not in {cyc}, which drifts with its momentum. The linearisation alone is "
                "inconclusive"
            )
        else:
            out["note"] = (
                "no eigenvalue in the right half-plane and V has a strict minimum: stable "
                "(Lagrange-Dirichlet, while the forces do no positive work, u = 0); the "
                "linearisation alone is inconclusive"
            )
    elif out["verdict"] == "marginal" and out["potential_minimum"]:
        out["note"] = (
            f"V has a strict minimum in {', '.join(str(c) for c in inV)} only and "
            f"{', '.join(str(c) for c in others)} is not cyclic: Lagrange-Dirichlet does not "
            "apply; the linearisation alone is inconclusive"
        )
    elif out["verdict"] == "marginal":
        out["note"] = "eigenvalues on the imaginary axis: the linearisation is inconclusive"
    return out
