"""The symbolic derivation report of ``pendulum derive``: Lagrange's equations, f(x), A(x), equilibria.

:func:`derive_report` derives a model's equations of motion (host.model.lagrangian) and linearises them at
every equilibrium (or a given point), with the controllability matrix and the characteristic polynomial
(seed 000 eqs. 4-21); with gain symbols (``--symbolic-gain``) it reports the closed loop u = -K x instead.
The values are sympy objects; host.cli.analysis prints them or writes them as JSON.
"""

from __future__ import annotations

import math

import numpy as np


def ctrb_charpoly(A0, B0) -> dict:
    """Controllability matrix, its determinant and det(sI - A), symbolically (seed 000 eqs. 20-21).

    Parameters
    ----------
    A0 : sympy.Matrix
        n x n system matrix of a linearisation.
    B0 : sympy.Matrix
        n x 1 input matrix.

    Returns
    -------
    dict
        ``ctrb`` ([B AB ... A^(n-1)B], factored entries), ``charpoly`` (det(sI - A) collected in s)
        and ``ctrb_det`` (its factored determinant; None for n > 4).
    """
    import sympy as sp

    n = A0.shape[0]
    cols = [B0]
    for _ in range(n - 1):
        cols.append((A0 * cols[-1]).applyfunc(sp.cancel))
    ctrb = sp.Matrix.hstack(*cols).applyfunc(lambda e: sp.factor(sp.cancel(e)))
    s = sp.Symbol("s")
    return {
        "ctrb": ctrb,
        "charpoly": sp.collect(sp.expand(A0.charpoly(s).as_expr()), s, sp.factor),
        "ctrb_det": sp.factor(ctrb.det()) if n <= 4 else None,
    }


def _closed_loop_report(rep, d, spec, at, open_spec, drop_zero):
    """--symbolic-gain: equilibria and linearisations of u = -K x with the gains as symbols.

    No numbers that would need gain values: the linearisation A(K) and its characteristic polynomial
    are shown with the parameter values substituted; controllability (eqs. 20-21) is the open loop's.
    """
    import sympy as sp
    from host.model.lagrangian import closed_loop_equilibria, derive, gain_symbols, simplify

    gains = gain_symbols(spec)
    gset = {d.symbols[g] for g in gains}
    # exact (rational) parameter values, so that the polynomial's coefficients have no rounding residue
    vals = {s: sp.Rational(repr(float(v))) for s, v in d.numeric_subs().items() if s not in gset}
    s = sp.Symbol("s")
    rep["gains"] = gains
    eq = closed_loop_equilibria(d)
    rep["cl_equilibria"] = eq
    if at is not None:
        pts = [{k: sp.nsimplify(v, [sp.pi]) for k, v in at.items()}]
    else:
        pts = eq["solutions"]
    lin = []
    for pt in pts:
        full = {st: pt.get(st, 0) for st in spec.state_names}
        sub = {d.symbols[k]: v for k, v in full.items()}
        resid = [simplify(e.subs(sub)) for e in d.f]
        A0 = d.A.subs(sub).applyfunc(simplify)
        Ax = A0.subs(vals).applyfunc(lambda e: sp.expand(simplify(e)))
        Av = Ax.applyfunc(lambda e: _tidy(e.evalf(6)))
        coeffs = sp.Poly(sp.expand(Ax.charpoly(s).as_expr()), s).all_coeffs()
        cp = sp.Add(
            *[_tidy(sp.expand(c).evalf(6)) * s ** (len(coeffs) - 1 - i) for i, c in enumerate(coeffs)], evaluate=False
        )
        lin.append(
            {
                "point": full,
                "equilibrium": all(r == 0 for r in resid),
                "residual": resid,
                "A": A0,
                "A_values": Av,
                "charpoly": cp,
            }
        )
    rep["linearisations"] = lin
    # controllability is a property of the open loop (u the input), at its operating point
    if open_spec is not None:
        do = derive(open_spec, drop_zero=drop_zero)
        op = {k: sp.nsimplify(v, [sp.pi]) for k, v in dict(open_spec.linearise_at).items()}
        Ao, Bo = do.linearise_symbolic(op, 0)
        rep.update(ctrb_charpoly(Ao, Bo))
        rep["ctrb_point"] = {st: float(dict(open_spec.linearise_at).get(st, 0.0)) for st in open_spec.state_names}
        rep["ctrb_open_loop"] = True
    return rep


def _tidy(e, digits=6):
    """Display: floats with ``digits`` significant digits, integer-valued floats as integers."""
    import sympy as sp

    return e.xreplace(
        {a: (sp.Integer(int(a)) if float(a) == int(a) else sp.Float(a, digits)) for a in e.atoms(sp.Float)}
    )


def derive_report(spec, at=None, u0=0.0, drop_zero=True, latex=False, verbose=0, open_spec=None):
    """Everything ``pendulum derive`` shows, as a dict of sympy objects and numbers.

    A spec from :func:`host.model.lagrangian.with_symbolic_feedback` is reported as the closed loop
    with the gains as symbols (``open_spec``, the spec before it, gives the controllability matrix).

    Parameters
    ----------
    spec : LagrangianSpec
        The model (T, V, generalised forces, parameters).
    at : dict of str to float, optional
        Linearise at this point only (states not named are 0) instead of at every equilibrium.
    u0 : float, default 0.0
        Constant input for the equilibria and the linearisations.
    drop_zero : bool, default True
        Substitute parameters whose value is 0 (seed 000 then reads like the paper).
    latex : bool, default False
        Passing None also simplifies A(x) (as ``verbose`` does); True or False do not change the report.
    verbose : int, default 0
        Non-zero: A(x) = df/dx simplified (it is shown); otherwise as derived.
    open_spec : LagrangianSpec, optional
        With gain symbols in ``spec``: the open loop, for the controllability matrix.

    Returns
    -------
    dict
        ``d`` (the :class:`host.model.lagrangian.Derivation`), ``spec``, ``accelerations``, ``f``, ``A``,
        ``linearisations`` (one dict per point: ``point``, ``equilibrium``, ``residual``, ``A``, ... ) and, when
        there is a point, the keys of :func:`ctrb_charpoly` with ``ctrb_point``. With gain symbols also
        ``gains`` and ``cl_equilibria``.
    """
    import sympy as sp
    from host.model.lagrangian import (
        classify_equilibrium,
        derive,
        find_equilibria,
        gain_symbols,
        simplify,
        simplify_light,
    )

    d = derive(spec, drop_zero=drop_zero)
    rep = {"d": d, "spec": spec}
    rep["accelerations"] = d.accelerations.applyfunc(simplify)
    # f = (q1dot, q1ddot, q2dot, ...): the accelerations simplified once
    rep["f"] = sp.Matrix([e for k, qd in enumerate(d.qd) for e in (qd, rep["accelerations"][k])])
    # A(x) with gain symbols is large: full simplification would take tens of seconds
    tidy_A = simplify_light if gain_symbols(spec) else simplify
    rep["A"] = d.A.applyfunc(tidy_A) if (verbose or latex is None) else d.A
    if gain_symbols(spec):
        return _closed_loop_report(rep, d, spec, at, open_spec, drop_zero)
    if at is not None:
        points = [{"state": {s: float(at.get(s, 0.0)) for s in spec.state_names}, "free": [], "requested": True}]
    else:
        points = find_equilibria(d, u0)
    lin = []
    for eq in points:
        xs = [eq["state"][s] for s in spec.state_names]
        resid = float(np.max(np.abs(d.f_num(xs, u0)))) if xs else 0.0
        sub_pt = {
            k: (
                sp.pi
                if abs(v - math.pi) < 1e-12
                else -sp.pi
                if abs(v + math.pi) < 1e-12
                else sp.nsimplify(v, [sp.pi])
                if v != 0
                else 0
            )
            for k, v in eq["state"].items()
        }
        A0, B0 = d.linearise_symbolic(sub_pt, u0)
        An, Bn = d.linearise(xs, u0)
        cls = classify_equilibrium(d, eq, u0)
        lin.append(
            {
                "point": eq["state"],
                "free": eq.get("free", []),
                "equilibrium": resid < 1e-9,
                "residual": resid,
                "A": A0,
                "B": B0,
                "A_num": An,
                "B_num": Bn,
                "class": cls,
            }
        )
    rep["linearisations"] = lin
    # controllability matrix and characteristic polynomial at the first point (seed 000 eqs. 20-21)
    if lin:
        rep.update(ctrb_charpoly(lin[0]["A"], lin[0]["B"]))
        rep["ctrb_point"] = lin[0]["point"]
    return rep
