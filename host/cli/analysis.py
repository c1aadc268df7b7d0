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

from host.cli.common import complex_pair, floats, fmt_complex, fmt_matrix
from host.errors import UserError
from host.firmware.defs import TICK_S
from host.model.limits import DEFAULT_LIMITS

DESCRIPTION_MODELS = (
    "built-in (seed000, seed002 = rig: cart_pendulum; seed001_lagrangian, damped_pendulum: "
    "Lagrangian files) or a TOML path (cart_pendulum or kind = 'lagrangian')"
)


def register(sub, shared) -> None:
    """Both subcommands (``derive`` and ``analyze``)."""
    register_derive(sub, shared)
    register_analyze(sub, shared)


def register_derive(sub, shared) -> None:
    p = sub.add_parser(
        "derive",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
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
        "  pendulum derive --model seed002 --json -v",
    )
    p.add_argument("--model", default="seed002", help=DESCRIPTION_MODELS)
    p.add_argument(
        "--at",
        metavar="STATE=VALUE,...",
        help="linearise at this point (states not named are 0; 'pi' allowed), instead of at every equilibrium",
    )
    p.add_argument("--u0", type=float, default=0.0, help="constant input for equilibria and linearisation")
    p.add_argument(
        "--symbolic-gain",
        action="store_true",
        help="replace u by -(K_x x + K_xdot xdot + ...) with gain symbols, as seed 000 does: "
        "M, K, C, the closed-loop equilibria and A(K) in the gains; the controllability "
        "matrix is the open loop's",
    )
    p.add_argument(
        "--keep-zero",
        action="store_true",
        help="keep parameters whose value is 0 as symbols (default: substituted, so seed 000 reads like the paper)",
    )
    p.add_argument("--latex", action="store_true", help="print the matrices as LaTeX (in --json: add 'latex')")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a model parameter, e.g. --set b=0 (repeatable)",
    )
    p.set_defaults(handler=cmd_derive)


def register_analyze(sub, shared) -> None:
    a = sub.add_parser(
        "analyze",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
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
        "(values that start with '-' need --K=... / --poles=...)",
    )
    a.add_argument("--model", default="seed002", help=DESCRIPTION_MODELS)
    g = a.add_mutually_exclusive_group()
    g.add_argument("--K", help="state feedback gain, comma-separated in the state order (u = -K x)")
    g.add_argument("--poles", help="design K by Bass-Gura for these closed-loop poles (s plane)")
    g.add_argument(
        "--design",
        choices=("default", "none"),
        help="default: the project's recommended design (pendulum gains: discrete LQR at "
        f"{TICK_S * 1e3:g} ms, Bryson's rule) for 4-state models; none: open loop only",
    )
    a.add_argument(
        "--box",
        help="half-widths of the analysis box around the operating point, in the "
        "state order (default: the model's; cart-pendulum: x_max, 1, theta_max, 1, "
        f"or the rig's {DEFAULT_LIMITS['x_max']:g} m and {DEFAULT_LIMITS['theta_max']:g} rad "
        "when the model has no x_max/theta_max)",
    )
    a.add_argument("--u-max", type=float, help="actuator limit [N] for the saturation (default: the model's)")
    a.add_argument(
        "--ts",
        type=float,
        default=TICK_S,
        help="also check the region of attraction with the controller sampled at TS s "
        f"(default {TICK_S:g}, the firmware's period; 0 to skip)",
    )
    a.add_argument(
        "--samples",
        type=int,
        default=20000,
        help="directions of the region-of-attraction ray scan that seeds the minimisation (default 20000)",
    )
    a.add_argument("--seed", type=int, default=0, help="random seed of the sampling (default 0)")
    a.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a model parameter, e.g. --set coulomb=0 (repeatable)",
    )
    a.set_defaults(handler=cmd_analyze)


# ---- helpers -----------------------------------------------------------------------------
def _point(text, names):
    """'theta=pi, x=0.1' -> {name: value}."""
    from host.errors import DeriveError
    from host.model.lagrangian import parse_expression

    out = {}
    for item in [t for t in text.replace(";", ",").split(",") if t.strip()]:
        if "=" not in item:
            raise UserError(f"--at: expected STATE=VALUE, got {item.strip()!r}")
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in names:
            raise UserError(f"--at: {k!r} is not a state ({', '.join(names)})")
        try:
            out[k] = float(parse_expression(v, {}, f"--at {k}"))
        except (DeriveError, TypeError) as e:
            raise UserError(str(e)) from None
    return out


def _mat(M, digits=7):
    return fmt_matrix(M, digits, clean=True)  # rounding noise shown as 0, and no '-0'


def _sym_rows(M, indent="    "):
    """A sympy Matrix as text, one row per line."""
    rows = []
    for i in range(M.shape[0]):
        rows.append(indent + "[" + ",  ".join(str(M[i, j]) for j in range(M.shape[1])) + "]")
    return "\n".join(rows)


# ---- derive ------------------------------------------------------------------------------------
def _derive_json(rep, latex):
    import sympy as sp

    d, spec = rep["d"], rep["spec"]

    def m(M):
        out = {"text": [[str(M[i, j]) for j in range(M.shape[1])] for i in range(M.shape[0])]}
        if latex:
            out["latex"] = sp.latex(M)
        return out

    out = {
        "model": spec.name,
        "source": spec.source,
        "description": spec.description,
        "coordinates": list(spec.coordinates),
        "state_order": spec.state_names,
        "input": spec.input,
        "parameters": spec.params,
        "zero_parameters_substituted": sorted(d.zero_params),
        "T": str(d.T),
        "V": str(d.V),
        "L": str(d.L),
        "generalised_forces": [str(q) for q in d.Q],
        "ddt_dL_dqdot": [str(e) for e in d.ddt_dL_dqd],
        "minus_dL_dq": [str(e) for e in d.minus_dL_dq],
        "inertial_forces": [str(e) for e in d.finer],
        "lagrange_equations": [f"{e} = 0" for e in d.finer],
        "mass_matrix": m(d.mass),
        "stiffness_matrix": m(d.stiffness),
        "damping_matrix": m(d.damping),
        "accelerations": [str(e) for e in rep["accelerations"]],
        "f": [str(e) for e in rep["f"]],
        "A_of_x": m(rep["A"]),
        "B_of_x": m(d.B),
        "linearisations": [],
    }
    if rep.get("gains") is not None:
        eq = rep["cl_equilibria"]
        out["closed_loop"] = {
            "feedback": f"{spec.input} = -("
            + " + ".join(f"{g}*{s}" for g, s in zip(rep["gains"], spec.state_names))
            + ")",
            "gains": rep["gains"],
            "equilibrium_equations": [f"{e} = 0" for e in eq["equations"]],
            "equilibria": [{k: str(v) for k, v in p.items()} for p in eq["solutions"]],
            "equilibria_solved": eq["solved"],
            "valid_if_nonzero": [str(c) for c in eq["conditions"]],
            "note": "angles repeat every 2 pi; numbers need gain values (pendulum analyze --K)",
        }
        for L in rep["linearisations"]:
            out["linearisations"].append(
                {
                    "point": {k: str(v) for k, v in L["point"].items()},
                    "is_equilibrium": L["equilibrium"],
                    "A": m(L["A"]),
                    "A_with_parameter_values": m(L["A_values"]),
                    "characteristic_polynomial": str(L["charpoly"]),
                }
            )
        if "ctrb" in rep:
            out["open_loop"] = {
                "point": rep["ctrb_point"],
                "controllability_matrix": m(rep["ctrb"]),
                "controllability_det": str(rep["ctrb_det"]),
                "characteristic_polynomial": str(rep["charpoly"]),
            }
        return out
    for L in rep["linearisations"]:
        c = L["class"]
        out["linearisations"].append(
            {
                "point": L["point"],
                "free_coordinates": L["free"],
                "is_equilibrium": L["equilibrium"],
                "A": m(L["A"]),
                "B": m(L["B"]),
                "A_numeric": L["A_num"].tolist(),
                "B_numeric": L["B_num"].ravel().tolist(),
                "eigenvalues": [complex_pair(e) for e in c["eigenvalues"]],
                "verdict": c["verdict"],
                "potential_minimum": c.get("potential_minimum"),
                "note": c.get("note", ""),
            }
        )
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
    w(
        f"coordinates q = ({', '.join(spec.coordinates)});  state x = ({', '.join(spec.state_names)});  "
        f"input {spec.input}"
    )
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
        w(f"  eigenvalues: {', '.join(fmt_complex(e) for e in c['eigenvalues'])}  ->  {c['verdict']}")
        if c.get("note"):
            w(f"  note: {c['note']}")
        w("")
    if "ctrb" in rep:
        p0 = ", ".join(f"{k} = {v:.6g}" for k, v in rep["ctrb_point"].items())
        show(f"controllability matrix [B AB A^2B ...] at {p0}  (seed 000 eq. 20)", rep["ctrb"])
        w(f"  det = {sp.latex(rep['ctrb_det']) if latex else rep['ctrb_det']}")
        w(f"characteristic polynomial det(sI - A)  (eq. 21): {sp.latex(rep['charpoly']) if latex else rep['charpoly']}")


def _print_closed_loop(rep, show, latex):
    """The --symbolic-gain part of ``pendulum derive``: the closed loop, gains as symbols."""
    import sympy as sp

    spec = rep["spec"]
    w = print
    tx = (lambda e: sp.latex(e)) if latex else str
    eq = rep["cl_equilibria"]
    fb = " + ".join(f"{g}*{s}" for g, s in zip(rep["gains"], spec.state_names))
    w(
        f"closed loop {spec.input} = -({fb}); the gains stay symbols, so no eigenvalues are computed here "
        "(pendulum analyze --K gives numbers)"
    )
    w("closed-loop equilibria (qdot = 0): " + ";  ".join(f"{tx(e)} = 0" for e in eq["equations"]))
    if not eq["solved"]:
        w(
            "  not solvable in closed form (the solutions depend on the gains); the origin is linearised"
            if eq["solutions"]
            else "  not solvable in closed form (the solutions depend on the gains)"
        )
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
    # the library here, not at the top: every command's start builds the parser, and this pulls in numpy
    from host.analysis.derive_report import derive_report
    from host.analysis.overrides import with_overrides
    from host.model.catalog import load_spec
    from host.model.lagrangian import with_symbolic_feedback

    spec = open_spec = with_overrides(load_spec(args.model), args.set)
    if args.symbolic_gain:
        spec = with_symbolic_feedback(spec)
        if args.u0:
            raise UserError("--u0 and --symbolic-gain: the input is the feedback -K x, not a constant")
    at = _point(args.at, spec.state_names) if args.at else None
    rep = derive_report(
        spec,
        at=at,
        u0=args.u0,
        drop_zero=not args.keep_zero,
        latex=args.latex,
        verbose=args.verbose or args.json,
        open_spec=open_spec,
    )
    if args.json:
        print(json.dumps(_derive_json(rep, args.latex)))
    else:
        _print_derive(rep, args.latex, args.verbose)
    return 0


# ---- analyze -------------------------------------------------------------------------------------
def _print_analyze(r, verbose):
    w = print
    names = r["state_order"]
    w(f"model   {r['model']}" + (f"  ({r['source']})" if r["source"] else ""))
    w(f"state   ({', '.join(names)}), u = -K x, |u| <= {r['u_max']:g}")
    if r.get("nonsmooth"):
        w(f"caveat  {r['nonsmooth']['caveat']}")
    w("")
    w(
        "open loop: equilibria for u = 0 (Lyapunov's indirect method"
        + ("; linearisation without the non-smooth term)" if r.get("nonsmooth") else ")")
    )
    for e in r["equilibria"]:
        pt = ", ".join(f"{k} = {v:.6g}" for k, v in e["point"].items())
        w(f"  {pt}" + (f"  ({', '.join(e['free'])} arbitrary)" if e["free"] else ""))
        w(f"    eigenvalues {', '.join(fmt_complex(complex(*p)) for p in e['eigenvalues'])}  ->  {e['verdict']}")
        if e["note"]:
            w(f"    {e['note']}")
    bg = r["bass_gura"]
    op = ", ".join(f"{k} = {v:g}" for k, v in r["operating_point"].items())
    w("")
    w(f"linearisation at the operating point ({op}):")
    w("  A =")
    w(_mat(r["A"]))
    w("  B = [" + ", ".join(f"{v:.7g}" for v in r["B"]) + "]")
    w(
        f"controllability matrix [B AB A^2B ...] (seed 000 eq. 20): rank {bg['rank']}/{bg['n']}, "
        f"condition {bg['condition']:.3g}"
    )
    w(_mat(bg["ctrb"]))
    a = bg["a"]
    w(
        "open-loop characteristic polynomial (eq. 21): s^%d" % len(a)
        + "".join(
            f" {'+' if v >= 0 else '-'} {abs(v):.6g} s^{len(a) - i - 1}"
            if len(a) - i - 1 > 0
            else f" {'+' if v >= 0 else '-'} {abs(v):.6g}"
            for i, v in enumerate(a)
        )
    )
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
        w(
            f"  Bass-Gura (eq. 23): alpha = [{', '.join(f'{v:.6g}' for v in bg['alpha'])}], "
            f"(alpha - a) reversed = [{', '.join(f'{v:.6g}' for v in bg['alpha_minus_a'])}]"
        )
        w(
            f"  K = (alpha - a) T^-1 = [{', '.join(f'{v:.6g}' for v in bg['K_bass_gura'])}]"
            f"  {'(= K)' if bg.get('K_matches') else '(differs from K!)'}"
        )
    li = cl["lyapunov_indirect"]
    w("")
    w("closed loop, linearised (Lyapunov's indirect method):")
    w(
        f"  eigenvalues {', '.join(fmt_complex(complex(*p)) for p in li['eigenvalues'])}  ->  {li['verdict']}"
        + (" (of the linearisation only)" if li.get("caveat") else "")
    )
    if "sampled" in cl:
        s = cl["sampled"]
        w(
            f"  sampled at {s['ts'] * 1e3:g} ms: max |z| = {s['max_abs_z']:.5f}  ->  "
            f"{'stable' if s['stable'] else 'UNSTABLE'}"
        )
    if li.get("caveat"):
        w(f"  caveat: {li['caveat']}")
    bx = ", ".join(f"|{n}| <= {v:g}" for n, v in zip(names, cl["box"]))
    w("")
    w(f"analysis box {bx}: {cl['box_source']}")
    for key, title in (
        ("krasovskii", "Krasovskii, F = A(x) + A(x)^T (seed 000's test)"),
        ("krasovskii_generalised", "Krasovskii generalised, F = A(x)^T P + P A(x), P from the Lyapunov equation"),
    ):
        k = cl.get(key)
        if k is None:
            continue
        w("")
        if k.get("withheld"):
            w(f"{title}: withheld: {k['reason']}")
            continue
        w(f"{title}, nonlinear saturated closed loop, box {bx} ({k['samples']} samples):")
        if not k["negative_definite_at_origin"]:
            w(
                f"  NOT negative definite at the operating point (max eigenvalue of F {k['max_eig_F_at_origin']:.4g}):"
                " no box; the test is inconclusive"
            )
            w(
                f"  worst point [{', '.join(f'{v:.4g}' for v in k['worst_point'])}], "
                f"max eigenvalue {k['worst_max_eig']:.4g}"
            )
        elif k["largest_box"] is None:
            w(f"  no box passed the re-check ({k['method']})")
        else:
            if k["whole_box"]:
                w("  negative definite at every sample of the whole box and at every re-check point")
            else:
                w(
                    f"  negative definite on the box scaled by r = {k['r']:.4g}: "
                    + ", ".join(f"|{n}| <= {v:.4g}" for n, v in zip(names, k["largest_box"]))
                )
                nf = k.get("nearest_failure")
                if nf:
                    w(
                        f"  F >= 0 at [{', '.join(f'{v:.4g}' for v in nf['point'])}] (scale {nf['scale']:.5g} "
                        f"of the box): r is {k['margin']:g} below it"
                    )
                w(
                    f"  worst sample of the whole box [{', '.join(f'{v:.4g}' for v in k['worst_point'])}],"
                    f" max eigenvalue {k['worst_max_eig']:.4g}"
                )
            ck = k["check"]
            w(
                f"  re-checked on the box: {ck['corners']} corners, {ck['face_points']} face points, "
                f"{ck['interior_points']} interior points, {ck['local_maximisations']} local maximisations: "
                f"max eigenvalue of F {ck['max_eig_F']:.4g} (sample-based, not a proof)"
            )
    roa = cl["region_of_attraction"]
    w("")
    w("region of attraction, V = x' P x from the linearisation (A_cl' P + P A_cl = -Q, Q = diag(1/box^2)):")
    if not roa["available"]:
        w(f"  not available: {roa['reason']}")
        return
    if roa.get("empty"):
        w(f"  none: {roa['reason']}")
        if roa.get("witness_point") is not None:
            w(f"  dV/dt >= 0 at [{', '.join(f'{v:.3g}' for v in roa['witness_point'])}], V = {roa['c_min_found']:.3g}")
        return
    w(
        f"  {{V <= c}} with c = {roa['c']:.5g} (nonlinear dynamics with |u| <= {roa['u_max']:g})"
        + ("  [search limit reached]" if roa["limited_by_search"] else "")
    )
    w(f"  method: {roa['method']}")
    if roa.get("c_min_found") is not None:
        w(
            f"  dV/dt = {roa['witness_vdot']:.3g} >= 0 at [{', '.join(f'{v:.4g}' for v in roa['witness_point'])}],"
            f" V = {roa['c_min_found']:.5g}: c is {roa['margin'] * 100:g} % below it"
        )
    vf = roa["verification"]
    w(
        f"  checked: dV/dt < 0 at {vf['samples']} samples ({vf['on_level_set']} on {{V = c}}, the rest inside), "
        f"max (dV/dt)/V = {vf['max_vdot_over_V']:.3g}"
        + (f"; c lowered {vf['rounds_that_lowered_c']} time(s) by the check" if vf["rounds_that_lowered_c"] else "")
        + " (sample-based, not a proof)"
    )
    if roa.get("caveat"):
        w(f"  caveat: {roa['caveat']}")
    w("  extent of the set: " + ", ".join(f"|{n}| <= {v:.4g}" for n, v in zip(names, roa["extent"])))
    w("  one state alone:   " + ", ".join(f"|{n}| <= {v:.4g}" for n, v in zip(names, roa["single_state_extent"])))
    w(
        f"  peak |u| demanded inside: {roa['u_peak_in_estimate']:.4g} "
        f"({'saturates' if roa['saturates_inside'] else 'within the limit'})"
    )
    for k, v in roa["check"].items():
        w(
            f"  simulated (informative) from {v['of']} boundary points ({k.replace('_', ' ')}): "
            f"{v['converged']} converged, "
            f"{v['stayed_in_level_set']} stayed inside {{V <= c}}"
        )
        for f in v["failures"]:
            w(f"    did not converge from [{', '.join(f'{x:.4g}' for x in f)}]")


def cmd_analyze(args) -> int:
    from host.analysis.overrides import with_overrides
    from host.analysis.stability_report import analyze
    from host.model.catalog import load_spec

    spec = with_overrides(load_spec(args.model), args.set)
    n = len(spec.state_names)
    K = floats(args.K, n, "--K") if args.K else None
    box = floats(args.box, n, "--box") if args.box else None
    if args.samples < 10:
        raise UserError("--samples must be at least 10")
    if args.ts < 0:
        raise UserError("--ts must not be negative")
    r = analyze(
        spec,
        K=K,
        poles=args.poles,
        design=args.design or "default",
        box=box,
        u_max=args.u_max,
        ts=args.ts,
        samples=args.samples,
        seed=args.seed,
    )
    if args.json:
        print(json.dumps(r, default=_json_default))
    else:
        _print_analyze(r, args.verbose)
    return 0


def _json_default(v):
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy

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
