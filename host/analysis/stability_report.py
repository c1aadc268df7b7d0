"""The stability report of ``pendulum analyze``: open loop, controllability, a design, and its closed loop.

:func:`analyze` puts together, for one model, what :mod:`host.analysis.stability` computes (Lyapunov's
indirect method, Krasovskii's test, the region of attraction, Bass-Gura) with the model's equilibria and a
gain (given, from poles, or the project's default design :func:`default_K`), as plain, JSON-ready numbers;
host.cli.analysis prints them.
"""

from __future__ import annotations

import numpy as np

from host.errors import UserError
from host.formatting import complex_pair, fmt_complex
from host.firmware.defs import TICK_S
from host.model.limits import DEFAULT_LIMITS


def default_K(spec, A, B, u_max):
    """The project's recommended design (``pendulum gains``: discrete LQR, Bryson's rule) for a 4-state model.

    Parameters
    ----------
    spec : LagrangianSpec
        The model; a ``cart_pendulum`` model file (``spec.source``) is designed as such, any other model
        as the linear model (A, B).
    A, B : numpy.ndarray
        The linearisation at the operating point (4 x 4, 4 x 1).
    u_max : float
        Actuator limit [N].

    Returns
    -------
    K : numpy.ndarray
        The gain, shape (4,), u = -K x.
    design : host.gains.Design
        Everything :func:`host.gains.design` returned.
    """
    from host.gains import design
    from host.errors import ModelError
    from host.model.catalog import load_model
    from host.model.plant import Model

    try:
        model = load_model(spec.source) if spec.source else None
    except ModelError:
        model = None  # a kind = "lagrangian" file: not a host.model.plant model
    if model is None or model.kind != "cart_pendulum":
        model = Model(name=spec.name, kind="linear", A_native=A, B_native=B, limits={**DEFAULT_LIMITS, "u_max": u_max})
    d = design(model, method="dlqr", observer="none", simulate=False, u_max=u_max)
    return d.K.ravel(), d


def analyze(spec, K=None, poles=None, design="default", box=None, u_max=None, ts=TICK_S, samples=20000, seed=0) -> dict:
    """Everything ``pendulum analyze`` reports (plain numbers).

    Open loop: equilibria and their classification, the linearisation at the operating point, the
    controllability matrix and Bass-Gura's W and T (seed 000 eqs. 20-25). With a gain (given, from
    ``poles``, or the default design): Lyapunov's indirect method, the loop sampled at ``ts``,
    Krasovskii's test over ``box`` (plain and generalised) and a region-of-attraction estimate
    (:mod:`host.analysis.stability`).

    Parameters
    ----------
    spec : LagrangianSpec
        The model; its operating point (``linearise_at``) must be an equilibrium for u = 0.
    K : array_like, optional
        State feedback gain in the state order, u = -K x.
    poles : str, optional
        Closed-loop poles (s plane) for Bass-Gura, as ``pendulum analyze --poles`` takes them.
    design : {"default", "none"}
        Without ``K`` and ``poles``: "default" designs K with :func:`default_K` (4-state models only),
        "none" analyses the open loop only.
    box : array_like, optional
        Half-widths of the analysis box in the state order (default: :func:`default_box`).
    u_max : float, optional
        Actuator limit [N] for the saturation (default: the model's).
    ts : float, default host.firmware.defs.TICK_S
        Also check the loop sampled at this period [s] (the firmware's tick); 0 to skip.
    samples : int, default 20000
        Directions of the region-of-attraction ray scan.
    seed : int, default 0
        Random seed of the sampling.

    Returns
    -------
    dict
        JSON-ready: ``model``, ``state_order``, ``u_max``, ``operating_point``, ``equilibria``, ``A``, ``B``,
        ``open_loop_poles``, ``bass_gura`` and ``closed_loop`` (None without a gain), ``K``, ``K_source``;
        complex numbers as [re, im].

    Raises
    ------
    UserError
        A bad ``u_max``, ``K``, ``poles`` or ``box``, or an operating point that is no equilibrium
        (the messages name the command line's options).
    """
    from host.model.lagrangian import classify_equilibrium, derive, find_equilibria
    from host.errors import DesignError
    from host.gains import bass_gura, c2d, parse_poles
    from host.analysis import stability as S

    d = derive(spec)
    n = d.n
    u_max = spec.u_max if u_max is None else float(u_max)
    if not (u_max > 0):
        raise UserError("--u-max must be positive")
    system = S.system_from_derivation(d, u_max)
    names = spec.state_names
    op = dict(spec.linearise_at)
    x_eq = np.array([op.get(s, 0.0) for s in names])
    resid = float(np.max(np.abs(d.f_num(x_eq, 0.0))))
    if resid > 1e-8:
        raise UserError(
            f"the operating point {dict(zip(names, x_eq))} is not an equilibrium for u = 0 "
            f"(|f| = {resid:.3g}); set [analysis] operating_point in the model file"
        )
    out = {
        "model": spec.name,
        "source": spec.source,
        "state_order": names,
        "u_max": u_max,
        "operating_point": dict(zip(names, x_eq.tolist())),
    }
    rough = _nonsmooth_terms(d)
    caveat = None
    if rough:
        caveat = (
            f"f is not continuously differentiable ({', '.join(rough)}, e.g. Coulomb friction, "
            "jumps at rest): the linearisation and A(x) leave that term out, so verdicts from them "
            "are about the model without it"
        )
        out["nonsmooth"] = {"terms": rough, "caveat": caveat}
    # open loop
    eqs = []
    for eq in find_equilibria(d, 0.0):
        c = classify_equilibrium(d, eq)
        eqs.append(
            {
                "point": eq["state"],
                "free": eq["free"],
                "verdict": c["verdict"],
                "eigenvalues": [complex_pair(e) for e in c["eigenvalues"]],
                "potential_minimum": c.get("potential_minimum"),
                "note": c.get("note", ""),
            }
        )
    out["equilibria"] = eqs
    A, B = d.linearise(x_eq, 0.0)
    out["A"], out["B"] = A.tolist(), B.ravel().tolist()
    out["open_loop_poles"] = [complex_pair(p) for p in np.linalg.eigvals(A)]
    # the design
    des = None
    if K is not None:
        K = np.asarray(K, float).reshape(-1)
        if K.size != n:
            raise UserError(f"--K needs {n} numbers ({', '.join(names)}), got {K.size}")
        source = "given"
    elif poles is not None:
        P_ = parse_poles(poles)
        try:
            K = bass_gura(A, B, P_).ravel()
        except DesignError as e:
            raise UserError(str(e)) from None
        source = f"Bass-Gura for poles {', '.join(fmt_complex(p) for p in P_)}"
        out["poles_requested"] = [complex_pair(p) for p in P_]
    elif design == "default" and n == 4:
        K, des = default_K(spec, A, B, u_max)
        source = f"default design (pendulum gains: discrete LQR at {TICK_S * 1e3:g} ms, Bryson's rule)"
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
    res = {
        "A_cl": A_cl.tolist(),
        "lyapunov_indirect": {
            "verdict": ind["verdict"],
            "eigenvalues": [complex_pair(e) for e in ind["eigenvalues"]],
            "max_real_part": ind["max_real_part"],
        },
    }
    if caveat:
        res["lyapunov_indirect"]["caveat"] = (
            f"eigenvalues of the linearisation without {', '.join(rough)}: not a verdict on the loop with it"
        )
    if ts:
        Ad, Bd = c2d(A, B, ts)
        z = np.linalg.eigvals(Ad - Bd @ K.reshape(1, -1))
        res["sampled"] = {
            "ts": ts,
            "poles_z": [complex_pair(p) for p in z],
            "max_abs_z": float(np.max(np.abs(z))),
            "stable": bool(np.max(np.abs(z)) < 1),
        }
    bx = np.asarray(box if box is not None else default_box(spec), float)
    if bx.size != n or np.any(bx <= 0):
        raise UserError(f"--box needs {n} positive half-widths ({', '.join(names)})")
    res["box"] = bx.tolist()
    res["box_source"] = "--box" if box is not None else _box_source(spec)
    withheld = None
    if caveat:
        withheld = {
            "withheld": True,
            "reason": f"Krasovskii's test needs a continuously differentiable f; "
            f"{', '.join(rough)} is not (A(x) would drop it)",
        }
    res["krasovskii"] = withheld or S.krasovskii(cl.jac, bx, seed=seed)
    Qroa = np.diag(1.0 / bx**2)
    if ind["verdict"] == "asymptotically stable":
        P = S.lyapunov_matrix(A_cl, Qroa)
        res["krasovskii_generalised"] = withheld or S.krasovskii(cl.jac, bx, P=P, seed=seed)
        res["region_of_attraction"] = S.region_of_attraction(cl, Q=Qroa, n_dirs=samples, seed=seed, ts=ts or None)
        res["region_of_attraction"]["Q_note"] = "Q = diag(1/box^2), A_cl^T P + P A_cl = -Q"
        if caveat and not res["region_of_attraction"].get("empty"):
            res["region_of_attraction"]["caveat"] = (
                f"dV/dt evaluated with {', '.join(rough)} as sign(0) = 0 on the discontinuity; "
                "sliding (Filippov) motions along it are not examined"
            )
    else:
        res["krasovskii_generalised"] = None
        res["region_of_attraction"] = {"available": False, "reason": f"the linearised closed loop is {ind['verdict']}"}
    out["closed_loop"] = res
    return out


def _bg_json(r):
    out = {k: v for k, v in r.items() if k != "poles"}
    if "poles" in r:
        out["poles"] = [complex_pair(p) for p in r["poles"]]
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
            return (
                f"the model has no {' or '.join(missing)}: the rig's x_max = {DEFAULT_LIMITS['x_max']:g} m and "
                f"theta_max = {DEFAULT_LIMITS['theta_max']:g} rad are used, 1 for the velocities "
                "(give --box for others)"
            )
        return "the model's x_max and theta_max, 1 for the velocities"
    return "the model's [analysis] box (1 for states it leaves out)"


def default_box(spec) -> list[float]:
    """Half-widths of the default analysis box, in the state order.

    Parameters
    ----------
    spec : LagrangianSpec
        The model; its ``box`` (``[analysis] box``, or a cart-pendulum's x_max and theta_max) gives the
        widths, 1 for every state it leaves out.

    Returns
    -------
    list of float
    """
    if spec.box:
        bx = dict(spec.box)
        return [bx.get(s, 1.0) for s in spec.state_names]
    return [1.0] * len(spec.state_names)
