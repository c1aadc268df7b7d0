"""``pendulum derive`` and ``pendulum analyze``: equations of motion and stability.

    pendulum derive --model seed000              Lagrange's equations, M, K, C, f(x), equilibria, A, B
    pendulum derive --model seed000 --symbolic-gain   u = -K x with gain symbols (seed 000's Fnc)
    pendulum derive --model my_rig.toml --latex --json
    pendulum analyze --model seed002             open loop, ctrb/Bass-Gura, default design, Lyapunov,
                                                 Krasovskii, region of attraction
    pendulum analyze --model seed000 --poles=-1+1.732j,-1-1.732j,-5,-5
    pendulum analyze --model seed000 --K -10.193,-9.174,-74.697,-16.587

The model is a built-in name (seed000, seed002 = rig, seed001_lagrangian, damped_pendulum)
or a TOML file: a ``cart_pendulum`` model of host/model/plant.py, or a
``kind = "lagrangian"`` file stating T, V and the generalised forces
(schema: docs/modelling.md).
"""
from __future__ import annotations

import argparse
import json
import math

import numpy as np

from host.cli.common import complex_pair, floats, fmt_complex, fmt_matrix
from host.errors import UserError
from host.model.limits import DEFAULT_LIMITS

DESCRIPTION_MODELS = ("built-in (seed000, seed002 = rig: cart_pendulum; seed001_lagrangian, damped_pendulum: "
                      "Lagrangian files) or a TOML path (cart_pendulum or kind = 'lagrangian')")


def register(sub, shared) -> None:
    """Both subcommands (``derive`` and ``analyze``)."""
    register_derive(sub, shared)
    register_analyze(sub, shared)


def register_derive(sub, shared) -> None:
    p = sub.add_parser(
        "derive", parents=[shared], formatter_class=argparse.RawDescriptionHelpFormatter,
        help="equations of motion from the model's Lagrangian (sympy): M, K, C, f(x), A(x), equilibria",
        description="Derive, from the kinetic and potential energy and the generalised forces, "
                    "Lagrange's equations, the mass/stiffness/damping matrices (derivatives of the "
                    "inertial forces), the accelerations, f(x), A(x) = df/dx, the equilibria and the "
                    "linearisation at each (seed 000's procedure). State order: each coordinate "
                    "followed by its velocity, e.g. (x, xdot, theta, thetadot).",
        epilog="examples:\n"
               "  pendulum derive --model seed000\n"
               "  pendulum derive --model seed000 --symbolic-gain     # seed 000 eqs. 7-10 with k's\n"
               "  pendulum derive --model seed001_lagrangian --at theta=pi\n"
               "  pendulum derive --model my_rig.toml --latex\n"
               "  pendulum derive --model seed002 --json -v")
    p.add_argument("--model", default="seed002", help=DESCRIPTION_MODELS)
    p.add_argument("--at", metavar="STATE=VALUE,...",
                   help="linearise at this point (states not named are 0; 'pi' allowed), "
                        "instead of at every equilibrium")
    p.add_argument("--u0", type=float, default=0.0, help="constant input for equilibria and linearisation")
    p.add_argument("--symbolic-gain", action="store_true",
                   help="replace u by -(K_x x + K_xdot xdot + ...) with gain symbols, as seed 000 does: "
                        "M, K, C, the closed-loop equilibria and A(K) in the gains; the controllability "
                        "matrix is the open loop's")
    p.add_argument("--keep-zero", action="store_true",
                   help="keep parameters whose value is 0 as symbols (default: substituted, "
                        "so seed 000 reads like the paper)")
    p.add_argument("--latex", action="store_true", help="print the matrices as LaTeX (in --json: add 'latex')")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a model parameter, e.g. --set b=0 (repeatable)")
    p.set_defaults(handler=cmd_derive)


def register_analyze(sub, shared) -> None:
    a = sub.add_parser(
        "analyze", parents=[shared], formatter_class=argparse.RawDescriptionHelpFormatter,
        help="stability: equilibria, controllability, Bass-Gura, Lyapunov, Krasovskii, region of attraction",
        description="Open loop: equilibria and their stability, controllability matrix and rank, "
                    "characteristic polynomial, Bass-Gura T = ctrb W (seed 000 eqs. 20-25). Closed loop "
                    "u = sat(-K x): Lyapunov's indirect method, Krasovskii's test F = A(x) + A(x)^T < 0 "
                    "over a box (and its generalised form with the Lyapunov P), and a region-of-attraction "
                    "estimate {x' P x <= c}: c from a constrained minimisation of V subject to dV/dt >= 0 "
                    "(SLSQP from many starts) for the nonlinear, saturated dynamics, then checked by dense "
                    "sampling on and inside the set. Sample-based checks, not proofs (docs/modelling.md). "
                    "With a non-smooth force (Coulomb friction, sign(xdot)) the linearisation-based "
                    "verdicts carry a caveat and Krasovskii's test is withheld.",
        epilog="examples:\n"
               "  pendulum analyze                                   # rig, the default design\n"
               "  pendulum analyze --model seed000 --poles=-1+1.732j,-1-1.732j,-5,-5\n"
               "  pendulum analyze --model seed002 --K=-14.9,-19.1,-105.3,-40.2 --json\n"
               "  pendulum analyze --model damped_pendulum --K 0,0\n"
               "  pendulum analyze --model seed002 --design none     # open loop only\n"
               "(values that start with '-' need --K=... / --poles=...)")
    a.add_argument("--model", default="seed002", help=DESCRIPTION_MODELS)
    g = a.add_mutually_exclusive_group()
    g.add_argument("--K", help="state feedback gain, comma-separated in the state order (u = -K x)")
    g.add_argument("--poles", help="design K by Bass-Gura for these closed-loop poles (s plane)")
    g.add_argument("--design", choices=("default", "none"),
                   help="default: the project's recommended design (pendulum gains: discrete LQR at "
                        "10 ms, Bryson's rule) for 4-state models; none: open loop only")
    a.add_argument("--box", help="half-widths of the analysis box around the operating point, in the "
                                 "state order (default: the model's; cart-pendulum: x_max, 1, theta_max, 1, "
                                 f"or the rig's {DEFAULT_LIMITS['x_max']:g} m and {DEFAULT_LIMITS['theta_max']:g} rad "
                                 "when the model has no x_max/theta_max)")
    a.add_argument("--u-max", type=float, help="actuator limit [N] for the saturation (default: the model's)")
    a.add_argument("--ts", type=float, default=0.01,
                   help="also check the region of attraction with the controller sampled at TS s "
                        "(default 0.01, the firmware's period; 0 to skip)")
    a.add_argument("--samples", type=int, default=20000,
                   help="directions of the region-of-attraction ray scan that seeds the minimisation "
                        "(default 20000)")
    a.add_argument("--seed", type=int, default=0, help="random seed of the sampling (default 0)")
    a.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a model parameter, e.g. --set coulomb=0 (repeatable)")
    a.set_defaults(handler=cmd_analyze)


# ---- helpers -----------------------------------------------------------------------------
def _user_error(msg):
    return UserError(msg)


_floats = floats


def _point(text, names):
    """'theta=pi, x=0.1' -> {name: value}."""
    from host.errors import DeriveError
    from host.model.lagrangian import parse_expression
    out = {}
    for item in [t for t in text.replace(";", ",").split(",") if t.strip()]:
        if "=" not in item:
            raise _user_error(f"--at: expected STATE=VALUE, got {item.strip()!r}")
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in names:
            raise _user_error(f"--at: {k!r} is not a state ({', '.join(names)})")
        try:
            out[k] = float(parse_expression(v, {}, f"--at {k}"))
        except (DeriveError, TypeError) as e:
            raise _user_error(str(e)) from None
    return out


def _with_overrides(spec, items):
    """--set NAME=VALUE on a spec's parameters."""
    if not items:
        return spec
    from dataclasses import replace
    params = dict(spec.parameters)
    for it in items:
        if "=" not in it:
            raise _user_error(f"--set: expected NAME=VALUE, got {it!r}")
        k, v = (t.strip() for t in it.split("=", 1))
        if k not in params:
            raise _user_error(f"--set: {k!r} is not a parameter of {spec.name} ({', '.join(params)})")
        try:
            params[k] = float(v)
        except ValueError:
            raise _user_error(f"--set {k}: {v!r} is not a number") from None
        if not math.isfinite(params[k]):
            raise _user_error(f"--set {k}: must be finite")
    return replace(spec, parameters=tuple(params.items()))


_c = complex_pair
_fmt_c = fmt_complex


def _mat(M, digits=7):
    return fmt_matrix(M, digits, clean=True)   # rounding noise shown as 0, and no '-0'


def _sym_rows(M, indent="    "):
    """A sympy Matrix as text, one row per line."""
    rows = []
    for i in range(M.shape[0]):
        rows.append(indent + "[" + ",  ".join(str(M[i, j]) for j in range(M.shape[1])) + "]")
    return "\n".join(rows)


# ---- derive ------------------------------------------------------------------------------------
def _ctrb_charpoly(A0, B0):
    """Controllability matrix, its determinant and det(sI - A), symbolically (seed 000 eqs. 20-21)."""
    import sympy as sp
    n = A0.shape[0]
    cols = [B0]
    for _ in range(n - 1):
        cols.append((A0 * cols[-1]).applyfunc(sp.cancel))
    ctrb = sp.Matrix.hstack(*cols).applyfunc(lambda e: sp.factor(sp.cancel(e)))
    s = sp.Symbol("s")
    return {"ctrb": ctrb, "charpoly": sp.collect(sp.expand(A0.charpoly(s).as_expr()), s, sp.factor),
            "ctrb_det": sp.factor(ctrb.det()) if n <= 4 else None}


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
        cp = sp.Add(*[_tidy(sp.expand(c).evalf(6)) * s ** (len(coeffs) - 1 - i) for i, c in enumerate(coeffs)],
                    evaluate=False)
        lin.append({"point": full, "equilibrium": all(r == 0 for r in resid), "residual": resid,
                    "A": A0, "A_values": Av, "charpoly": cp})
    rep["linearisations"] = lin
    # controllability is a property of the open loop (u the input), at its operating point
    if open_spec is not None:
        do = derive(open_spec, drop_zero=drop_zero)
        op = {k: sp.nsimplify(v, [sp.pi]) for k, v in dict(open_spec.linearise_at).items()}
        Ao, Bo = do.linearise_symbolic(op, 0)
        rep.update(_ctrb_charpoly(Ao, Bo))
        rep["ctrb_point"] = {st: float(dict(open_spec.linearise_at).get(st, 0.0)) for st in open_spec.state_names}
        rep["ctrb_open_loop"] = True
    return rep


def _tidy(e, digits=6):
    """Display: floats with ``digits`` significant digits, integer-valued floats as integers."""
    import sympy as sp
    return e.xreplace({a: (sp.Integer(int(a)) if float(a) == int(a) else sp.Float(a, digits))
                       for a in e.atoms(sp.Float)})


def derive_report(spec, at=None, u0=0.0, drop_zero=True, latex=False, verbose=0, open_spec=None):
    """Everything ``pendulum derive`` shows, as a dict of sympy objects and numbers.

    A spec from :func:`host.model.lagrangian.with_symbolic_feedback` is reported as the closed loop
    with the gains as symbols (``open_spec``, the spec before it, gives the controllability matrix).
    """
    import sympy as sp
    from host.model.lagrangian import classify_equilibrium, derive, gain_symbols, simplify, simplify_light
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
        points = [{"state": {s: float(at.get(s, 0.0)) for s in spec.state_names}, "free": [],
                   "requested": True}]
    else:
        points = d.equilibria(u0)
    lin = []
    for eq in points:
        xs = [eq["state"][s] for s in spec.state_names]
        resid = float(np.max(np.abs(d.f_num(xs, u0)))) if xs else 0.0
        sub_pt = {k: (sp.pi if abs(v - math.pi) < 1e-12 else -sp.pi if abs(v + math.pi) < 1e-12
                      else sp.nsimplify(v, [sp.pi]) if v != 0 else 0) for k, v in eq["state"].items()}
        A0, B0 = d.linearise_symbolic(sub_pt, u0)
        An, Bn = d.linearise(xs, u0)
        cls = classify_equilibrium(d, eq, u0)
        lin.append({"point": eq["state"], "free": eq.get("free", []), "equilibrium": resid < 1e-9,
                    "residual": resid, "A": A0, "B": B0, "A_num": An, "B_num": Bn, "class": cls})
    rep["linearisations"] = lin
    # controllability matrix and characteristic polynomial at the first point (seed 000 eqs. 20-21)
    if lin:
        rep.update(_ctrb_charpoly(lin[0]["A"], lin[0]["B"]))
        rep["ctrb_point"] = lin[0]["point"]
    return rep


def _derive_json(rep, latex):
    import sympy as sp
    d, spec = rep["d"], rep["spec"]

    def m(M):
        out = {"text": [[str(M[i, j]) for j in range(M.shape[1])] for i in range(M.shape[0])]}
        if latex:
            out["latex"] = sp.latex(M)
        return out

    out = {"model": spec.name, "source": spec.source, "description": spec.description,
           "coordinates": list(spec.coordinates), "state_order": spec.state_names,
           "input": spec.input, "parameters": spec.params,
           "zero_parameters_substituted": sorted(d.zero_params),
           "T": str(d.T), "V": str(d.V), "L": str(d.L),
           "generalised_forces": [str(q) for q in d.Q],
           "ddt_dL_dqdot": [str(e) for e in d.ddt_dL_dqd], "minus_dL_dq": [str(e) for e in d.minus_dL_dq],
           "inertial_forces": [str(e) for e in d.finer],
           "lagrange_equations": [f"{e} = 0" for e in d.finer],
           "mass_matrix": m(d.mass), "stiffness_matrix": m(d.stiffness), "damping_matrix": m(d.damping),
           "accelerations": [str(e) for e in rep["accelerations"]],
           "f": [str(e) for e in rep["f"]],
           "A_of_x": m(rep["A"]), "B_of_x": m(d.B),
           "linearisations": []}
    if rep.get("gains") is not None:
        eq = rep["cl_equilibria"]
        out["closed_loop"] = {
            "feedback": f"{spec.input} = -(" + " + ".join(f"{g}*{s}" for g, s in zip(rep["gains"], spec.state_names))
                        + ")", "gains": rep["gains"],
            "equilibrium_equations": [f"{e} = 0" for e in eq["equations"]],
            "equilibria": [{k: str(v) for k, v in p.items()} for p in eq["solutions"]],
            "equilibria_solved": eq["solved"], "valid_if_nonzero": [str(c) for c in eq["conditions"]],
            "note": "angles repeat every 2 pi; numbers need gain values (pendulum analyze --K)"}
        for L in rep["linearisations"]:
            out["linearisations"].append({
                "point": {k: str(v) for k, v in L["point"].items()}, "is_equilibrium": L["equilibrium"],
                "A": m(L["A"]), "A_with_parameter_values": m(L["A_values"]),
                "characteristic_polynomial": str(L["charpoly"])})
        if "ctrb" in rep:
            out["open_loop"] = {"point": rep["ctrb_point"], "controllability_matrix": m(rep["ctrb"]),
                                "controllability_det": str(rep["ctrb_det"]),
                                "characteristic_polynomial": str(rep["charpoly"])}
        return out
    for L in rep["linearisations"]:
        c = L["class"]
        out["linearisations"].append({
            "point": L["point"], "free_coordinates": L["free"], "is_equilibrium": L["equilibrium"],
            "A": m(L["A"]), "B": m(L["B"]), "A_numeric": L["A_num"].tolist(),
            "B_numeric": L["B_num"].ravel().tolist(),
            "eigenvalues": [_c(e) for e in c["eigenvalues"]], "verdict": c["verdict"],
            "potential_minimum": c.get("potential_minimum"), "note": c.get("note", "")})
    if "ctrb" in rep:
        out["controllability_matrix"] = m(rep["ctrb"])
        out["controllability_det"] = str(rep["ctrb_det"])
        out["characteristic_polynomial"] = str(rep["charpoly"])
        if latex:
            out["characteristic_polynomial_latex"] = sp.latex(rep["charpoly"])
    return out


def _print_derive(rep, latex, verbose):
    import sympy as sp
    d, spec = rep["d"], rep["spec"]
    w = print

    def show(title, M):
        w(title)
        w("    " + sp.latex(M) if latex else _sym_rows(M))

    w(f"model   {spec.name}: {spec.description}" + (f"  ({spec.source})" if spec.source else ""))
    w(f"coordinates q = ({', '.join(spec.coordinates)});  state x = ({', '.join(spec.state_names)});  "
      f"input {spec.input}")
    w("parameters  " + ", ".join(f"{k} = {v:g}" for k, v in spec.parameters))
    if d.zero_params:
        w(f"            (zero-valued, substituted: {', '.join(sorted(d.zero_params))}; --keep-zero keeps them)")
    w("")
    w(f"T = {d.T}")
    w(f"V = {d.V}")
    w("L = T - V")
    for q, Q in zip(spec.coordinates, d.Q):
        w(f"Q_{q} = {Q}")
    w("")
    w("Lagrange's equations  d/dt(dL/dqdot) - dL/dq = Q   (seed 000 eqs. 4-6)")
    for q, a, b in zip(spec.coordinates, d.ddt_dL_dqd, d.minus_dL_dq):
        w(f"  {q}:  d/dt(dL/d{q}dot) = {a}")
        w(f"  {q}:  -dL/d{q}        = {b}")
    w("inertial forces Finer = d/dt(dL/dqdot) - dL/dq - Q  (eq. 10; the equations are Finer = 0)")
    for q, e in zip(spec.coordinates, d.finer):
        w(f"  {q}:  {e}")
    w("")
    show("mass matrix M = dFiner/dqddot  (eq. 9)", d.mass)
    show("stiffness matrix K = dFiner/dq  (eq. 7)", d.stiffness)
    show("damping matrix C = dFiner/dqdot  (eq. 8)", d.damping)
    w("")
    w("accelerations qddot = -M^-1 Finer|qddot=0")
    for q, e in zip(spec.coordinates, rep["accelerations"]):
        w(f"  {q}ddot = {sp.latex(e) if latex else e}")
    w("")
    w(f"f(x), x = ({', '.join(spec.state_names)})  (eq. 13)")
    for s, e in zip(spec.state_names, rep["f"]):
        w(f"  d{s}/dt = {sp.latex(e) if latex else e}")
    if verbose:
        show("A(x) = df/dx  (eq. 14)", rep["A"])
        show("B(x) = df/du", d.B)
    else:
        nz = sum(1 for e in rep["A"] if e != 0)
        w(f"A(x) = df/dx: {nz} non-zero entries (shown with -v, and in --json)")
    w("")
    if rep.get("gains") is not None:
        _print_closed_loop(rep, show, latex)
        return
    for L in rep["linearisations"]:
        c = L["class"]
        pt = ", ".join(f"{k} = {v:.6g}" for k, v in L["point"].items())
        tag = "equilibrium" if L["equilibrium"] else f"NOT an equilibrium (|f| = {L['residual']:.3g})"
        w(f"linearisation at {pt}  ({tag}" + (f"; {', '.join(L['free'])} arbitrary" if L["free"] else "") + ")")
        show("  A =", L["A"])
        show("  B =", L["B"])
        w("  numerically:")
        w(_mat(L["A_num"]))
        w("  B = [" + ", ".join(f"{v:.7g}" for v in L["B_num"].ravel()) + "]")
        w(f"  eigenvalues: {', '.join(_fmt_c(e) for e in c['eigenvalues'])}  ->  {c['verdict']}")
        if c.get("note"):
            w(f"  note: {c['note']}")
        w("")
    if "ctrb" in rep:
        p0 = ", ".join(f"{k} = {v:.6g}" for k, v in rep["ctrb_point"].items())
        show(f"controllability matrix [B AB A^2B ...] at {p0}  (seed 000 eq. 20)", rep["ctrb"])
        w(f"  det = {sp.latex(rep['ctrb_det']) if latex else rep['ctrb_det']}")
        w(f"characteristic polynomial det(sI - A)  (eq. 21): "
          f"{sp.latex(rep['charpoly']) if latex else rep['charpoly']}")


def _print_closed_loop(rep, show, latex):
    """The --symbolic-gain part of ``pendulum derive``: the closed loop, gains as symbols."""
    import sympy as sp
    spec = rep["spec"]
    w = print
    tx = (lambda e: sp.latex(e)) if latex else str
    eq = rep["cl_equilibria"]
    fb = " + ".join(f"{g}*{s}" for g, s in zip(rep["gains"], spec.state_names))
    w(f"closed loop {spec.input} = -({fb}); the gains stay symbols, so no eigenvalues are computed here "
      "(pendulum analyze --K gives numbers)")
    w("closed-loop equilibria (qdot = 0): " + ";  ".join(f"{tx(e)} = 0" for e in eq["equations"]))
    if not eq["solved"]:
        w("  not solvable in closed form (the solutions depend on the gains); the origin is linearised"
          if eq["solutions"] else "  not solvable in closed form (the solutions depend on the gains)")
    for p in eq["solutions"]:
        w("  " + ", ".join(f"{k} = {tx(v)}" for k, v in p.items()))
    if eq["conditions"]:
        w(f"  (where {', '.join(f'{tx(c)} != 0' for c in eq['conditions'])}; angles repeat every 2 pi)")
    w("")
    for L in rep["linearisations"]:
        pt = ", ".join(f"{k} = {tx(v)}" for k, v in L["point"].items())
        tag = "closed-loop equilibrium" if L["equilibrium"] else "NOT an equilibrium for every gain"
        w(f"closed-loop linearisation at {pt}  ({tag})")
        show("  A(K) =", L["A"])
        show("  with the parameter values:", L["A_values"])
        w(f"  det(sI - A(K)) = {tx(L['charpoly'])}")
        w("")
    if "ctrb" in rep:
        p0 = ", ".join(f"{k} = {v:.6g}" for k, v in rep["ctrb_point"].items())
        w(f"open loop ({spec.input} the input; controllability is a property of the open loop):")
        show(f"controllability matrix [B AB A^2B ...] at {p0}  (seed 000 eq. 20)", rep["ctrb"])
        w(f"  det = {tx(rep['ctrb_det'])}")
        w(f"open-loop characteristic polynomial det(sI - A)  (eq. 21): {tx(rep['charpoly'])}")


def cmd_derive(args) -> int:
    from host.model.catalog import load_spec
    from host.model.lagrangian import with_symbolic_feedback
    spec = open_spec = _with_overrides(load_spec(args.model), args.set)
    if args.symbolic_gain:
        spec = with_symbolic_feedback(spec)
        if args.u0:
            raise _user_error("--u0 and --symbolic-gain: the input is the feedback -K x, not a constant")
    at = _point(args.at, spec.state_names) if args.at else None
    rep = derive_report(spec, at=at, u0=args.u0, drop_zero=not args.keep_zero, latex=args.latex,
                        verbose=args.verbose or args.json, open_spec=open_spec)
    if args.json:
        print(json.dumps(_derive_json(rep, args.latex)))
    else:
        _print_derive(rep, args.latex, args.verbose)
    return 0


# ---- analyze -------------------------------------------------------------------------------------
def _default_K(spec, A, B, u_max):
    """The project's recommended design (pendulum gains) for a 4-state model."""
    from host.gains import design
    from host.errors import ModelError
    from host.model.catalog import load_model
    from host.model.plant import Model
    try:
        model = load_model(spec.source) if spec.source else None
    except ModelError:
        model = None  # a kind = "lagrangian" file: not a host.model.plant model
    if model is None or model.kind != "cart_pendulum":
        model = Model(name=spec.name, kind="linear", A_native=A, B_native=B,
                      limits={**DEFAULT_LIMITS, "u_max": u_max})
    d = design(model, method="dlqr", observer="none", simulate=False, u_max=u_max)
    return d.K.ravel(), d


def analyze(spec, K=None, poles=None, design="default", box=None, u_max=None, ts=0.01,
            samples=20000, seed=0) -> dict:
    """Everything ``pendulum analyze`` reports (plain numbers)."""
    from host.model.lagrangian import classify_equilibrium, derive
    from host.errors import DesignError
    from host.gains import bass_gura, c2d, parse_poles
    from host.analysis import stability as S
    d = derive(spec)
    n = d.n
    u_max = spec.u_max if u_max is None else float(u_max)
    if not (u_max > 0):
        raise _user_error("--u-max must be positive")
    system = S.system_from_derivation(d, u_max)
    names = spec.state_names
    op = dict(spec.linearise_at)
    x_eq = np.array([op.get(s, 0.0) for s in names])
    resid = float(np.max(np.abs(d.f_num(x_eq, 0.0))))
    if resid > 1e-8:
        raise _user_error(f"the operating point {dict(zip(names, x_eq))} is not an equilibrium for u = 0 "
                          f"(|f| = {resid:.3g}); set [analysis] operating_point in the model file")
    out = {"model": spec.name, "source": spec.source, "state_order": names, "u_max": u_max,
           "operating_point": dict(zip(names, x_eq.tolist()))}
    rough = _nonsmooth_terms(d)
    caveat = None
    if rough:
        caveat = (f"f is not continuously differentiable ({', '.join(rough)}, e.g. Coulomb friction, "
                  "jumps at rest): the linearisation and A(x) leave that term out, so verdicts from them "
                  "are about the model without it")
        out["nonsmooth"] = {"terms": rough, "caveat": caveat}
    # open loop
    eqs = []
    for eq in d.equilibria(0.0):
        c = classify_equilibrium(d, eq)
        eqs.append({"point": eq["state"], "free": eq["free"], "verdict": c["verdict"],
                    "eigenvalues": [_c(e) for e in c["eigenvalues"]],
                    "potential_minimum": c.get("potential_minimum"), "note": c.get("note", "")})
    out["equilibria"] = eqs
    A, B = d.linearise(x_eq, 0.0)
    out["A"], out["B"] = A.tolist(), B.ravel().tolist()
    out["open_loop_poles"] = [_c(p) for p in np.linalg.eigvals(A)]
    # the design
    des = None
    if K is not None:
        K = np.asarray(K, float).reshape(-1)
        if K.size != n:
            raise _user_error(f"--K needs {n} numbers ({', '.join(names)}), got {K.size}")
        source = "given"
    elif poles is not None:
        P_ = parse_poles(poles)
        try:
            K = bass_gura(A, B, P_).ravel()
        except DesignError as e:
            raise _user_error(str(e)) from None
        source = f"Bass-Gura for poles {', '.join(_fmt_c(p) for p in P_)}"
        out["poles_requested"] = [_c(p) for p in P_]
    elif design == "default" and n == 4:
        K, des = _default_K(spec, A, B, u_max)
        source = "default design (pendulum gains: discrete LQR at 10 ms, Bryson's rule)"
    else:
        source = None
    out["bass_gura"] = _bg_json(S.bass_gura_report(A, B, K=K))
    if K is None:
        out["closed_loop"] = None
        if design == "default" and n != 4:
            out["note"] = f"no default design for a {n}-state model: give --K or --poles"
        return out
    out["K"], out["K_source"] = K.tolist(), source
    cl = S.closed_loop(system, K, x_eq=x_eq, u_max=u_max)
    A_cl = cl.linear()
    ind = S.lyapunov_indirect(A_cl)
    res = {"A_cl": A_cl.tolist(), "lyapunov_indirect": {
        "verdict": ind["verdict"], "eigenvalues": [_c(e) for e in ind["eigenvalues"]],
        "max_real_part": ind["max_real_part"]}}
    if caveat:
        res["lyapunov_indirect"]["caveat"] = ("eigenvalues of the linearisation without "
                                              f"{', '.join(rough)}: not a verdict on the loop with it")
    if ts:
        Ad, Bd = c2d(A, B, ts)
        z = np.linalg.eigvals(Ad - Bd @ K.reshape(1, -1))
        res["sampled"] = {"ts": ts, "poles_z": [_c(p) for p in z], "max_abs_z": float(np.max(np.abs(z))),
                          "stable": bool(np.max(np.abs(z)) < 1)}
    bx = np.asarray(box if box is not None else _default_box(spec), float)
    if bx.size != n or np.any(bx <= 0):
        raise _user_error(f"--box needs {n} positive half-widths ({', '.join(names)})")
    res["box"] = bx.tolist()
    res["box_source"] = "--box" if box is not None else _box_source(spec)
    withheld = None
    if caveat:
        withheld = {"withheld": True, "reason": f"Krasovskii's test needs a continuously differentiable f; "
                                                f"{', '.join(rough)} is not (A(x) would drop it)"}
    res["krasovskii"] = withheld or S.krasovskii(cl.jac, bx, seed=seed)
    Qroa = np.diag(1.0 / bx ** 2)
    if ind["verdict"] == "asymptotically stable":
        P = S.lyapunov_matrix(A_cl, Qroa)
        res["krasovskii_generalised"] = withheld or S.krasovskii(cl.jac, bx, P=P, seed=seed)
        res["region_of_attraction"] = S.region_of_attraction(cl, Q=Qroa, n_dirs=samples, seed=seed,
                                                             ts=ts or None)
        res["region_of_attraction"]["Q_note"] = "Q = diag(1/box^2), A_cl^T P + P A_cl = -Q"
        if caveat and not res["region_of_attraction"].get("empty"):
            res["region_of_attraction"]["caveat"] = (
                f"dV/dt evaluated with {', '.join(rough)} as sign(0) = 0 on the discontinuity; "
                "sliding (Filippov) motions along it are not examined")
    else:
        res["krasovskii_generalised"] = None
        res["region_of_attraction"] = {"available": False,
                                       "reason": f"the linearised closed loop is {ind['verdict']}"}
    out["closed_loop"] = res
    return out


def _bg_json(r):
    out = {k: v for k, v in r.items() if k != "poles"}
    if "poles" in r:
        out["poles"] = [_c(p) for p in r["poles"]]
    return out


def _nonsmooth_terms(d):
    """Discontinuous or kinked terms of f (sign, Abs, ...) that survive the parameter values."""
    import sympy as sp
    vals = d.numeric_subs()
    found = set()
    kinds = (sp.sign, sp.Abs, sp.Heaviside, sp.Piecewise, sp.Min, sp.Max)
    for e in d.f:
        if e.has(*kinds):
            found |= {str(a) for a in e.subs(vals).atoms(*kinds)}
    return sorted(found)


def _box_source(spec):
    """Where the default analysis box comes from (said out loud when it is borrowed from the rig)."""
    import tomllib
    if not spec.box:
        return "1 for every state (the model gives no [analysis] box)"
    try:
        with open(spec.source, "rb") as fh:
            data = tomllib.load(fh)
    except (OSError, ValueError):
        data = {}
    model = data.get("model", {}) if isinstance(data.get("model"), dict) else {}
    if model.get("kind") == "cart_pendulum":
        lim = data.get("limits", {}) if isinstance(data.get("limits"), dict) else {}
        missing = [k for k in ("x_max", "theta_max") if k not in lim]
        if missing:
            return (f"the model has no {' or '.join(missing)}: the rig's x_max = {DEFAULT_LIMITS['x_max']:g} m and "
                    f"theta_max = {DEFAULT_LIMITS['theta_max']:g} rad are used, 1 for the velocities "
                    "(give --box for others)")
        return "the model's x_max and theta_max, 1 for the velocities"
    return "the model's [analysis] box (1 for states it leaves out)"


def _default_box(spec):
    if spec.box:
        bx = dict(spec.box)
        return [bx.get(s, 1.0) for s in spec.state_names]
    return [1.0] * len(spec.state_names)


def _print_analyze(r, verbose):
    w = print
    names = r["state_order"]
    w(f"model   {r['model']}" + (f"  ({r['source']})" if r["source"] else ""))
    w(f"state   ({', '.join(names)}), u = -K x, |u| <= {r['u_max']:g}")
    if r.get("nonsmooth"):
        w(f"caveat  {r['nonsmooth']['caveat']}")
    w("")
    w("open loop: equilibria for u = 0 (Lyapunov's indirect method"
      + ("; linearisation without the non-smooth term)" if r.get("nonsmooth") else ")"))
    for e in r["equilibria"]:
        pt = ", ".join(f"{k} = {v:.6g}" for k, v in e["point"].items())
        w(f"  {pt}" + (f"  ({', '.join(e['free'])} arbitrary)" if e["free"] else ""))
        w(f"    eigenvalues {', '.join(_fmt_c(complex(*p)) for p in e['eigenvalues'])}  ->  {e['verdict']}")
        if e["note"]:
            w(f"    {e['note']}")
    bg = r["bass_gura"]
    op = ", ".join(f"{k} = {v:g}" for k, v in r["operating_point"].items())
    w("")
    w(f"linearisation at the operating point ({op}):")
    w("  A =")
    w(_mat(r["A"]))
    w("  B = [" + ", ".join(f"{v:.7g}" for v in r["B"]) + "]")
    w(f"controllability matrix [B AB A^2B ...] (seed 000 eq. 20): rank {bg['rank']}/{bg['n']}, "
      f"condition {bg['condition']:.3g}")
    w(_mat(bg["ctrb"]))
    a = bg["a"]
    w("open-loop characteristic polynomial (eq. 21): s^%d" % len(a) +
      "".join(f" {'+' if v >= 0 else '-'} {abs(v):.6g} s^{len(a) - i - 1}" if len(a) - i - 1 > 0 else
              f" {'+' if v >= 0 else '-'} {abs(v):.6g}" for i, v in enumerate(a)))
    w("W (eq. 25):")
    w(_mat(bg["W"]))
    w("T = ctrb W (eq. 24):")
    w(_mat(bg["T"]))
    if r.get("note"):
        w("")
        w(f"note: {r['note']}")
    cl = r["closed_loop"]
    if cl is None:
        return
    w("")
    w(f"design: {r['K_source']}")
    w(f"  K = [{', '.join(f'{v:.6g}' for v in r['K'])}]")
    if "alpha" in bg:
        w(f"  Bass-Gura (eq. 23): alpha = [{', '.join(f'{v:.6g}' for v in bg['alpha'])}], "
          f"(alpha - a) reversed = [{', '.join(f'{v:.6g}' for v in bg['alpha_minus_a'])}]")
        w(f"  K = (alpha - a) T^-1 = [{', '.join(f'{v:.6g}' for v in bg['K_bass_gura'])}]"
          f"  {'(= K)' if bg.get('K_matches') else '(differs from K!)'}")
    li = cl["lyapunov_indirect"]
    w("")
    w("closed loop, linearised (Lyapunov's indirect method):")
    w(f"  eigenvalues {', '.join(_fmt_c(complex(*p)) for p in li['eigenvalues'])}  ->  {li['verdict']}"
      + (" (of the linearisation only)" if li.get("caveat") else ""))
    if "sampled" in cl:
        s = cl["sampled"]
        w(f"  sampled at {s['ts'] * 1e3:g} ms: max |z| = {s['max_abs_z']:.5f}  ->  "
          f"{'stable' if s['stable'] else 'UNSTABLE'}")
    if li.get("caveat"):
        w(f"  caveat: {li['caveat']}")
    bx = ", ".join(f"|{n}| <= {v:g}" for n, v in zip(names, cl["box"]))
    w("")
    w(f"analysis box {bx}: {cl['box_source']}")
    for key, title in (("krasovskii", "Krasovskii, F = A(x) + A(x)^T (seed 000's test)"),
                       ("krasovskii_generalised", "Krasovskii generalised, F = A(x)^T P + P A(x), "
                                                  "P from the Lyapunov equation")):
        k = cl.get(key)
        if k is None:
            continue
        w("")
        if k.get("withheld"):
            w(f"{title}: withheld: {k['reason']}")
            continue
        w(f"{title}, nonlinear saturated closed loop, box {bx} ({k['samples']} samples):")
        if not k["negative_definite_at_origin"]:
            w(f"  NOT negative definite at the operating point (max eigenvalue of F {k['max_eig_F_at_origin']:.4g}):"
              " no box; the test is inconclusive")
            w(f"  worst point [{', '.join(f'{v:.4g}' for v in k['worst_point'])}], "
              f"max eigenvalue {k['worst_max_eig']:.4g}")
        elif k["largest_box"] is None:
            w(f"  no box passed the re-check ({k['method']})")
        else:
            if k["whole_box"]:
                w("  negative definite at every sample of the whole box and at every re-check point")
            else:
                w(f"  negative definite on the box scaled by r = {k['r']:.4g}: "
                  + ", ".join(f"|{n}| <= {v:.4g}" for n, v in zip(names, k["largest_box"])))
                nf = k.get("nearest_failure")
                if nf:
                    w(f"  F >= 0 at [{', '.join(f'{v:.4g}' for v in nf['point'])}] (scale {nf['scale']:.5g} "
                      f"of the box): r is {k['margin']:g} below it")
                w(f"  worst sample of the whole box [{', '.join(f'{v:.4g}' for v in k['worst_point'])}],"
                  f" max eigenvalue {k['worst_max_eig']:.4g}")
            ck = k["check"]
            w(f"  re-checked on the box: {ck['corners']} corners, {ck['face_points']} face points, "
              f"{ck['interior_points']} interior points, {ck['local_maximisations']} local maximisations: "
              f"max eigenvalue of F {ck['max_eig_F']:.4g} (sample-based, not a proof)")
    roa = cl["region_of_attraction"]
    w("")
    w("region of attraction, V = x' P x from the linearisation (A_cl' P + P A_cl = -Q, Q = diag(1/box^2)):")
    if not roa["available"]:
        w(f"  not available: {roa['reason']}")
        return
    if roa.get("empty"):
        w(f"  none: {roa['reason']}")
        if roa.get("witness_point") is not None:
            w(f"  dV/dt >= 0 at [{', '.join(f'{v:.3g}' for v in roa['witness_point'])}], "
              f"V = {roa['c_min_found']:.3g}")
        return
    w(f"  {{V <= c}} with c = {roa['c']:.5g} (nonlinear dynamics with |u| <= {roa['u_max']:g})"
      + ("  [search limit reached]" if roa["limited_by_search"] else ""))
    w(f"  method: {roa['method']}")
    if roa.get("c_min_found") is not None:
        w(f"  dV/dt = {roa['witness_vdot']:.3g} >= 0 at [{', '.join(f'{v:.4g}' for v in roa['witness_point'])}],"
          f" V = {roa['c_min_found']:.5g}: c is {roa['margin'] * 100:g} % below it")
    vf = roa["verification"]
    w(f"  checked: dV/dt < 0 at {vf['samples']} samples ({vf['on_level_set']} on {{V = c}}, the rest inside), "
      f"max (dV/dt)/V = {vf['max_vdot_over_V']:.3g}" + (f"; c lowered {vf['rounds_that_lowered_c']} time(s) by "
                                                         "the check" if vf["rounds_that_lowered_c"] else "")
      + " (sample-based, not a proof)")
    if roa.get("caveat"):
        w(f"  caveat: {roa['caveat']}")
    w("  extent of the set: " + ", ".join(f"|{n}| <= {v:.4g}" for n, v in zip(names, roa["extent"])))
    w("  one state alone:   " + ", ".join(f"|{n}| <= {v:.4g}" for n, v in zip(names, roa["single_state_extent"])))
    w(f"  peak |u| demanded inside: {roa['u_peak_in_estimate']:.4g} "
      f"({'saturates' if roa['saturates_inside'] else 'within the limit'})")
    for k, v in roa["check"].items():
        w(f"  simulated (informative) from {v['of']} boundary points ({k.replace('_', ' ')}): "
          f"{v['converged']} converged, "
          f"{v['stayed_in_level_set']} stayed inside {{V <= c}}")
        for f in v["failures"]:
            w(f"    did not converge from [{', '.join(f'{x:.4g}' for x in f)}]")


def cmd_analyze(args) -> int:
    from host.model.catalog import load_spec
    spec = _with_overrides(load_spec(args.model), args.set)
    n = len(spec.state_names)
    K = _floats(args.K, n, "--K") if args.K else None
    box = _floats(args.box, n, "--box") if args.box else None
    if args.samples < 10:
        raise _user_error("--samples must be at least 10")
    if args.ts < 0:
        raise _user_error("--ts must not be negative")
    r = analyze(spec, K=K, poles=args.poles, design=args.design or "default", box=box,
                u_max=args.u_max, ts=args.ts, samples=args.samples, seed=args.seed)
    if args.json:
        print(json.dumps(r, default=_json_default))
    else:
        _print_analyze(r, args.verbose)
    return 0


def _json_default(v):
    if isinstance(v, complex):
        return [v.real, v.imag]
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON serialisable: {type(v)}")
