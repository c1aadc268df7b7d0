"""Symbolic derivation from the Lagrangian (host.model.lagrangian) against independent truth:
the papers' printed (corrected) matrices, the hand-written equations of host.model.plant and
their numeric Jacobian, energy conservation, the known equilibria."""

import json
import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from host import bench
from host.errors import DeriveError
from host.model.lagrangian import (
    cart_pendulum_spec,
    classify_equilibrium,
    derive,
    find_equilibria,
    parse_expression,
    spec_from_dict,
    with_symbolic_feedback,
)
from host.model.catalog import load_model, load_spec
from host.model.plant import model_from_dict, order_transform


@pytest.fixture(scope="module")
def seed000():
    return derive(load_spec("seed000"), drop_zero=True)


def _s(d, name):
    return d.symbols[name]


def test_seed000_mass_matrix(seed000):
    d = seed000
    M, m, l, th = (_s(d, k) for k in ("M", "m", "l", "theta"))
    expected = sp.Matrix([[M + m, m * l * sp.cos(th)], [m * l * sp.cos(th), m * l**2]])
    assert sp.simplify(d.mass - expected) == sp.zeros(2, 2)


def test_seed000_lagrange_terms_eqs_5_6(seed000):
    d = seed000
    M, m, l, g = (_s(d, k) for k in ("M", "m", "l", "g"))
    th, thd, thdd, xd, xdd = (_s(d, k) for k in ("theta", "thetadot", "thetaddot", "xdot", "xddot"))
    eq5 = sp.Matrix(
        [
            m * l * sp.cos(th) * thdd - m * l * sp.sin(th) * thd**2 + (M + m) * xdd,
            m * l * xdd * sp.cos(th) - m * l * sp.sin(th) * thd * xd + m * l**2 * thdd,
        ]
    )
    eq6 = sp.Matrix([0, m * l * sp.sin(th) * xd * thd - m * g * l * sp.sin(th)])
    assert sp.simplify(d.ddt_dL_dqd - eq5) == sp.zeros(2, 1)
    assert sp.simplify(d.minus_dL_dq - eq6) == sp.zeros(2, 1)


def test_seed000_stiffness_damping_with_feedback_eqs_7_8():
    # seed 000: Fnc = k1 q2 + k2 q2dot + k3 q1 + k4 q1dot; ours u = -(K_x x + ...): k3 = -K_x, ...
    d = derive(with_symbolic_feedback(load_spec("seed000")), drop_zero=True)
    m, l, g = (_s(d, k) for k in ("m", "l", "g"))
    th, thd, thdd, xdd = (_s(d, k) for k in ("theta", "thetadot", "thetaddot", "xddot"))
    k1, k2, k3, k4 = (-_s(d, k) for k in ("K_theta", "K_thetadot", "K_x", "K_xdot"))
    K7 = sp.Matrix(
        [
            [-k3, -m * l * sp.cos(th) * thd**2 - m * l * sp.sin(th) * thdd - k1],
            [0, -m * l * sp.sin(th) * xdd - m * g * l * sp.cos(th)],
        ]
    )
    C8 = sp.Matrix([[-k4, -2 * m * l * sp.sin(th) * thd - k2], [0, 0]])
    assert sp.simplify(d.stiffness - K7) == sp.zeros(2, 2)
    assert sp.simplify(d.damping - C8) == sp.zeros(2, 2)


def test_seed000_linearisation_equals_papers_state_space(seed000):
    d = seed000
    M, m, l, g = (_s(d, k) for k in ("M", "m", "l", "g"))
    A, B = d.linearise_symbolic()
    # seed 000 eq. 19 with the gravity terms in the theta column (printed in the x column)
    A19 = sp.Matrix([[0, 1, 0, 0], [0, 0, -m * g / M, 0], [0, 0, 0, 1], [0, 0, (M + m) * g / (M * l), 0]])
    B19 = sp.Matrix([0, 1 / M, 0, -1 / (M * l)])
    assert sp.simplify(A - A19) == sp.zeros(4, 4)
    assert sp.simplify(B - B19) == sp.zeros(4, 1)
    # the paper's own numbers: a2 = -20.601, open-loop poles +-4.539
    s = sp.Symbol("s")
    cp = sp.Poly(A.charpoly(s).as_expr().subs(d.numeric_subs()), s)
    assert [float(c) for c in cp.all_coeffs()] == pytest.approx([1, 0, -20.601, 0, 0], abs=1e-9)


def test_seed000_f_eq_13_recomputed(seed000):
    # eq. 13's denominator -m - M + m cos^2 is -(M + m sin^2); the numerators, recomputed by hand:
    d = seed000
    M, m, th = (_s(d, k) for k in ("M", "m", "theta"))
    l, g, u, thd = (_s(d, k) for k in ("l", "g", "u", "thetadot"))
    D = M + m * sp.sin(th) ** 2
    xdd = (u + m * l * sp.sin(th) * thd**2 - m * g * sp.sin(th) * sp.cos(th)) / D
    thdd = ((M + m) * g * sp.sin(th) - sp.cos(th) * (u + m * l * sp.sin(th) * thd**2)) / (l * D)
    assert sp.simplify(d.f[1] - xdd) == 0
    assert sp.simplify(d.f[3] - thdd) == 0


def test_seed001_eq_44_structure():
    d = derive(load_spec("seed001_lagrangian"))
    mu, l, J, fp, g = (_s(d, k) for k in ("mu", "l", "J", "f_p", "g"))
    A, B = d.linearise_symbolic()
    Mtot = mu / l
    a = l**2 + J / Mtot
    A44 = sp.Matrix([[0, 0, 1, 0], [0, 0, 0, 1], [0, mu * l * g / J, 0, -l * fp / J], [0, mu * g / J, 0, -fp / J]])
    B44 = sp.Matrix([0, 0, a / J, l / J])
    # ours (x, xdot, theta, thetadot), theta = -phi  ->  the paper's (x, phi, xdot, phidot)
    T = sp.Matrix(order_transform(["x", "phi", "xdot", "phidot"], -1.0).astype(int))
    A_paper = T.inv() * A * T
    B_paper = T.inv() * B
    assert sp.simplify(A_paper - A44) == sp.zeros(4, 4)
    assert sp.simplify(B_paper - B44) == sp.zeros(4, 1)


def test_seed001_eq_45_needs_a_smaller_J():
    """Eq. 45 follows from eq. 44 with J = mu g / 16.4866 = 0.013571, not the table's 0.0139231."""
    d = derive(load_spec("seed001_lagrangian"))
    A45 = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0.27681527, 0, -1.3291e-4], [0, 16.48661866, 0, -0.0079156]])
    B45 = np.array([0, 0, 0.7560635, 1.23699119])
    T = order_transform(["x", "phi", "xdot", "phidot"], -1.0)
    p = d.spec.params

    def paper_form(J):
        A, B = d.linearise(params={"J": J, "coulomb": 0.0})
        return np.linalg.inv(T) @ A @ T, (np.linalg.inv(T) @ B).ravel()

    A_tab, B_tab = paper_form(p["J"])
    assert A_tab[2, 1] == pytest.approx(0.2698, abs=1e-4) and A_tab[3, 1] == pytest.approx(16.069, abs=1e-3)
    J_star = p["mu"] * p["g"] / A45[3, 1]
    assert J_star == pytest.approx(0.013571, abs=1e-6)
    A_s, B_s = paper_form(J_star)
    assert np.allclose(A_s, A45, rtol=1e-3, atol=1e-12) and np.allclose(B_s, B45, rtol=1e-3)
    # and the table's a = 0.01026 is consistent with J_star, not with the table's J
    a_star = p["l"] ** 2 + J_star * p["l"] / p["mu"]
    a_tab = p["l"] ** 2 + p["J"] * p["l"] / p["mu"]
    assert a_star == pytest.approx(0.01026, rel=1e-3) and abs(a_tab - 0.01026) / 0.01026 > 0.02


@pytest.mark.parametrize("name", ["seed000", "seed002"])
def test_linearisation_equals_numeric_jacobian(name):
    m = load_model(name)
    rng = np.random.default_rng(1)
    for x0 in [np.zeros(4), np.array([0.0, 0, math.pi, 0])] + list(rng.uniform(-1, 1, (3, 4))):
        u0 = float(rng.uniform(-5, 5))
        A, B = m.linearise(x0, u0)
        An, Bn = m.numeric_jacobian(x0, u0)
        assert np.allclose(A, An, atol=1e-6, rtol=1e-6) and np.allclose(B, Bn, atol=1e-8)


def test_derived_f_equals_hand_written_equations():
    data = {
        "model": {"name": "t", "kind": "cart_pendulum"},
        "parameters": {"M": 1.3, "m": 0.2, "l": 0.3, "I": 0.004, "b": 0.4, "g": 9.81, "c": 0.01, "coulomb": 0.7},
    }
    m = model_from_dict(data)
    d = derive(cart_pendulum_spec(m.params))
    rng = np.random.default_rng(2)
    for x in rng.uniform(-2, 2, (10, 4)):
        u = float(rng.uniform(-10, 10))
        assert np.allclose(d.f_num(x, u), m.f(x, u), atol=1e-10)
    x0, u0 = np.array([0.1, 0.2, 0.3, -0.4]), 1.0
    A, B = m.linearise(x0, u0)  # Coulomb friction left out, as before
    An, Bn = m.numeric_jacobian(x0, u0)
    assert np.allclose(A, An, atol=1e-6) and np.allclose(B, Bn, atol=1e-8)
    # the derivation's own A(x) keeps the Coulomb force (away from xdot = 0 it is smooth)
    eps = 1e-6
    Af = np.column_stack([(m.f(x0 + e, u0) - m.f(x0 - e, u0)) / (2 * eps) for e in np.eye(4) * eps])
    assert np.allclose(d.A_num(x0, u0), Af, atol=1e-6)


@pytest.mark.parametrize("name", ["seed000", "seed002", "seed001_lagrangian", "damped_pendulum"])
def test_energy_conserved_without_force_and_friction(name):
    spec = load_spec(name)
    d = derive(spec)
    frictionless = {k: 0.0 for k in ("b", "c", "coulomb", "f_p") if k in spec.params}
    x0 = np.zeros(d.n)
    x0[1::2] = 0.3  # every velocity
    x0[len(x0) - 2] = 1.0  # the last coordinate (the angle) at 1 rad
    sol = solve_ivp(
        lambda t, x: d.f_num(x, 0.0, frictionless),
        (0, 5.0),
        x0,
        rtol=1e-11,
        atol=1e-12,
        dense_output=False,
        t_eval=np.linspace(0, 5, 51),
    )
    assert sol.success
    E = [d.energy(x, frictionless) for x in sol.y.T]
    assert max(E) - min(E) < 1e-7 * max(1.0, abs(E[0]))
    if name == "seed002":  # with the cart friction the energy goes down
        sol = solve_ivp(lambda t, x: d.f_num(x, 0.0, {"b": 0.3}), (0, 5.0), x0, rtol=1e-10, atol=1e-12)
        assert d.energy(sol.y[:, -1], {"b": 0.3}) < E[0] - 1e-3


def test_equilibria_upright_and_hanging(seed000):
    d = seed000
    eqs = find_equilibria(d)
    thetas = sorted(e["state"]["theta"] for e in eqs)
    assert thetas == pytest.approx([0.0, math.pi])
    assert all(e["free"] == ["x"] for e in eqs)
    up = classify_equilibrium(d, eqs[0])
    assert up["verdict"] == "unstable" and up["max_real_part"] == pytest.approx(math.sqrt(2.1 * 9.81 / 1.0), abs=1e-9)
    down = classify_equilibrium(d, eqs[1])
    assert down["verdict"] == "marginal" and down["n_right_half_plane"] == 0
    # x is cyclic: stability in theta and the velocities only (Routh reduction), not in x
    assert "Routh reduction" in down["note"] and "not in x" in down["note"]
    assert down["potential_minimum"] and not up["potential_minimum"]
    assert max(abs(e.imag) for e in down["eigenvalues"]) == pytest.approx(math.sqrt(2.1 * 9.81), abs=1e-9)


def test_equilibria_damped_pendulum():
    d = derive(load_spec("damped_pendulum"))
    eqs = find_equilibria(d)
    assert [e["state"]["phi"] for e in eqs] == pytest.approx([0.0, math.pi])
    assert classify_equilibrium(d, eqs[0])["verdict"] == "asymptotically stable"
    assert classify_equilibrium(d, eqs[1])["verdict"] == "unstable"


# ---- user model files --------------------------------------------------------------------
RIG_TOML = """
[model]
name = "my_rig"
kind = "lagrangian"
[lagrangian]
coordinates = ["x", "theta"]
T = "(M + m)*xdot^2/2 + m*l*cos(theta)*xdot*thetadot + (I + m*l^2)*thetadot^2/2"
V = "m*g*l*cos(theta)"
[lagrangian.forces]
x = "u - b*xdot"
[parameters]
M = 6.23
m = 0.0158
l = 0.4
b = 0.3
I = 0.0322
g = 9.8
"""


def test_user_file_reproduces_builtin(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text(RIG_TOML)
    d = derive(load_spec(str(p)))
    A, B = d.linearise()
    A0, B0 = load_model("seed002").linearise()
    assert np.allclose(A, A0, atol=1e-12) and np.allclose(B, B0, atol=1e-12)


def _user(**lag):
    base = {"coordinates": ["x", "theta"], "T": "m*xdot^2/2 + m*thetadot^2/2", "V": "m*g*cos(theta)"}
    base.update(lag)
    return {"model": {"name": "u", "kind": "lagrangian"}, "lagrangian": base, "parameters": {"m": 1.0, "g": 9.8}}


@pytest.mark.parametrize(
    "lag, msg",
    [
        ({"V": "m*g*h*cos(theta)"}, "unknown symbol 'h'"),
        ({"V": "__import__('os').system('true')"}, "not allowed"),
        ({"V": "m.__class__"}, "unknown symbol '__class__'"),
        ({"V": "(lambda: 1)()"}, "not allowed"),
        ({"V": "lambda*m"}, "unknown symbol 'lambda'"),
        ({"V": "m*g*(cos(theta)"}, "cannot"),
        ({"V": "m*thetadot^2"}, "depends on the velocity"),
        ({"T": ""}, "empty expression"),
        ({"T": "m*xddot"}, "unknown symbol 'xddot'"),
        ({"forces": {"y": "u"}}, "not a coordinate"),
        ({"coordinates": ["x", "sin"]}, "not a usable symbol name"),
        ({"weight": 1}, "unknown key lagrangian.weight"),
    ],
)
def test_user_file_errors(lag, msg):
    with pytest.raises(DeriveError, match=msg):
        spec_from_dict(_user(**lag), "u.toml")


def test_parameter_clashing_with_a_velocity():
    data = _user()
    data["parameters"]["xdot"] = 1.0
    with pytest.raises(DeriveError, match="declared twice"):
        spec_from_dict(data, "u.toml")


def test_parse_expression_restricted():
    x = sp.Symbol("x", real=True)
    assert parse_expression("2*sin(x)^2 + pi", {"x": x}, "t") == 2 * sp.sin(x) ** 2 + sp.pi
    for bad in ("x.real", "eval('1')", "Symbol('y')", "x; 1", "'a'", "x if x else 1"):
        with pytest.raises(DeriveError):
            parse_expression(bad, {"x": x}, "t")


def test_singular_mass_matrix_reported():
    with pytest.raises(DeriveError, match="singular"):
        derive(spec_from_dict(_user(T="m*xdot^2/2"), "u.toml"))


def test_linear_model_has_nothing_to_derive(tmp_path):
    p = tmp_path / "lin.toml"
    p.write_text('[model]\nkind = "linear"\n[linear]\nA = [[0,1,0,0],[0,0,0,0],[0,0,0,1],[0,0,1,0]]\nB = [0,1,0,-1]\n')
    with pytest.raises(DeriveError, match="no Lagrangian"):
        load_spec(str(p))


# ---- the command -----------------------------------------------------------------------------
def _run(capsys, *argv):
    rc = bench.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.slow  # a sympy derivation with LaTeX output: several seconds
def test_cli_derive_json(capsys):
    rc, out, _ = _run(capsys, "derive", "--model", "seed000", "--json", "--latex")
    assert rc == 0
    r = json.loads(out)
    assert r["state_order"] == ["x", "xdot", "theta", "thetadot"]
    assert r["mass_matrix"]["text"] == [["M + m", "l*m*cos(theta)"], ["l*m*cos(theta)", "l**2*m"]]
    assert "\\cos" in r["mass_matrix"]["latex"]
    verdicts = {round(L["point"]["theta"], 6): L["verdict"] for L in r["linearisations"]}
    assert verdicts == {0.0: "unstable", round(math.pi, 6): "marginal"}
    assert np.allclose(r["linearisations"][0]["A_numeric"], load_model("seed000").linearise()[0])


@pytest.mark.slow  # sympy derivations at several points: over 10 s
def test_cli_derive_text_and_at(capsys, tmp_path):
    rc, out, _ = _run(capsys, "derive", "--model", "seed000", "--at", "theta=pi")
    assert rc == 0 and "mass matrix" in out and "linearisation at x = 0, xdot = 0, theta = 3.14159" in out
    rc, out, _ = _run(capsys, "derive", "--model", "seed000", "--symbolic-gain")
    assert rc == 0 and "K_theta" in out
    # the closed loop: its equilibria, no open-loop eigenvalues, controllability labelled as the open loop's
    assert "x = -pi*K_theta/K_x, theta = pi" in out and "arbitrary" not in out
    assert "eigenvalues:" not in out and "open loop (u the input" in out
    p = tmp_path / "rig.toml"
    p.write_text(RIG_TOML)
    rc, out, _ = _run(capsys, "derive", "--model", str(p))
    assert rc == 0 and "my_rig" in out


def test_cli_derive_errors(capsys, tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(RIG_TOML.replace('V = "m*g*l*cos(theta)"', 'V = "m*g*L*cos(theta)"'))
    rc, out, err = _run(capsys, "derive", "--model", str(p))
    assert rc == 2 and "unknown symbol 'L'" in err and len(err.strip().splitlines()) == 1
    rc, out, err = _run(capsys, "derive", "--model", "seed000", "--at", "phi=1")
    assert rc == 2 and "not a state" in err


def test_seed001_eq_23_is_a_row_operation_on_the_mass_matrix():
    # eq. 19 = phi equation + l cos(phi) * x equation; in theta = -phi: theta equation - l cos(theta) * x eq.
    d = derive(load_spec("seed001_lagrangian"))
    mu, l, J, th = (_s(d, k) for k in ("mu", "l", "J", "theta"))
    Mt = mu / l
    E = sp.Matrix([[1, 0], [-l * sp.cos(th), 1]])
    Mprime = (E * d.mass).applyfunc(sp.simplify)
    assert Mprime[1, 0] == 0
    assert sp.simplify(Mprime[1, 1] - (J + Mt * l**2 * sp.sin(th) ** 2)) == 0


def test_seed000_printed_eq_13_does_not_conserve_energy(seed000):
    """Evidence for the sign typo in eq. 13's theta-dot^2 term (invisible in the linearisation)."""
    d = seed000
    M, m, l, g = 2.0, 0.1, 0.5, 9.81

    def printed(t, x):
        _, xd, th, thd = x
        s, c = math.sin(th), math.cos(th)
        D = -m - M + m * c * c
        return [
            xd,
            -(m * l * s * thd**2 - c * m * g * s) / D,
            thd,
            (-c * m * l * s * thd**2 - g * s * (m + M)) / (D * l),
        ]

    x0 = [0.0, 0.0, 0.5, 3.0]
    drift = {}
    for name, f in (("derived", lambda t, x: d.f_num(x, 0.0)), ("printed", printed)):
        sol = solve_ivp(f, (0, 5), x0, rtol=1e-11, atol=1e-12, t_eval=np.linspace(0, 5, 101))
        E = [d.energy(x) for x in sol.y.T]
        drift[name] = max(E) - min(E)
    assert drift["derived"] < 1e-8 and drift["printed"] > 0.05


def test_cli_derive_symbolic_gain_is_the_closed_loop(capsys):
    """--symbolic-gain: closed-loop equilibria and A(K), in the gains; controllability of the open loop."""
    rc, out, _ = _run(capsys, "derive", "--model", "seed000", "--symbolic-gain", "--json")
    assert rc == 0
    r = json.loads(out)
    syms = {k: sp.Symbol(k, real=True) for k in ("K_x", "K_xdot", "K_theta", "K_thetadot", "M", "m", "l", "g")}
    cl = r["closed_loop"]
    # at rest the x equation is u = 0, i.e. K_x x + K_theta theta = 0; the theta equation sin(theta) = 0
    eqs = {
        (sp.sympify(p["theta"], locals=syms), sp.simplify(sp.sympify(p["x"], locals=syms))) for p in cl["equilibria"]
    }
    assert eqs == {(0, 0), (sp.pi, -sp.pi * syms["K_theta"] / syms["K_x"])}
    assert cl["valid_if_nonzero"] == ["K_x"]
    # the closed-loop characteristic polynomial at the origin, with seed 000's gains for -1 +- j sqrt(3), -5, -5
    L0 = next(L for L in r["linearisations"] if sp.sympify(L["point"]["theta"]) == 0)
    K = dict(zip(("K_x", "K_xdot", "K_theta", "K_thetadot"), (-10.19368, -9.174312, -74.69784, -16.58716)))
    s = sp.Symbol("s")
    cp = sp.sympify(L0["characteristic_polynomial"], locals={**syms, "s": s}).subs({syms[k]: v for k, v in K.items()})
    assert [float(c) for c in sp.Poly(cp, s).all_coeffs()] == pytest.approx([1, 12, 49, 90, 100], rel=1e-5)
    # controllability: the open loop's (seed 000 eq. 20 corrected), never a zero matrix
    M, m, l, g = (syms[k] for k in ("M", "m", "l", "g"))
    ctrb = sp.Matrix(
        [[sp.sympify(e, locals=syms) for e in row] for row in r["open_loop"]["controllability_matrix"]["text"]]
    )
    eq20 = sp.Matrix(
        [
            [0, 1 / M, 0, m * g / (M**2 * l)],
            [1 / M, 0, m * g / (M**2 * l), 0],
            [0, -1 / (M * l), 0, -(M + m) * g / (M**2 * l**2)],
            [-1 / (M * l), 0, -(M + m) * g / (M**2 * l**2), 0],
        ]
    )
    assert sp.simplify(ctrb - eq20) == sp.zeros(4, 4)
    assert sp.simplify(sp.sympify(r["open_loop"]["controllability_det"], locals=syms) - g**2 / (M**4 * l**4)) == 0
