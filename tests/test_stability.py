"""Stability tools (host.analysis.stability) on textbook systems with known answers, and on the papers' models."""

import functools
import json
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from host import bench
from host.analysis import stability as S
from host.model.catalog import load_spec
from host.model.lagrangian import derive
from host.gains import ackermann, place


def _system(f, jac, n):
    return S.System("t", [f"z{i}" for i in range(n)], f, jac, lambda X, U: np.zeros((len(X), n, 1)))


def _tb1():
    # xdot = -x + y^2, ydot = -y
    def f(X, U):
        return np.stack([-X[:, 0] + X[:, 1] ** 2, -X[:, 1]], axis=1)

    def jac(X, U):
        A = np.zeros((len(X), 2, 2))
        A[:, 0, 0], A[:, 0, 1], A[:, 1, 1] = -1.0, 2 * X[:, 1], -1.0
        return A

    return S.closed_loop(_system(f, jac, 2), [0.0, 0.0])


def test_krasovskii_textbook_box():
    # F = [[-2, 2y], [2y, -2]]: negative definite exactly for |y| < 1, whatever x
    cl = _tb1()
    k = S.krasovskii(cl.jac, [3.0, 3.0])
    assert k["negative_definite_at_origin"] and k["max_eig_F_at_origin"] == pytest.approx(-2.0)
    assert k["largest_box"][1] == pytest.approx(1.0, abs=0.01) and k["largest_box"][1] <= 1.0
    assert k["worst_max_eig"] == pytest.approx(4.0)  # at |y| = 3: -2 + 2*3


def test_lyapunov_and_roa_textbook():
    cl = _tb1()
    li = S.lyapunov_indirect(cl.linear())
    assert li["verdict"] == "asymptotically stable" and sorted(e.real for e in li["eigenvalues"]) == [-1, -1]
    # Q = I -> P = I/2, V = (x^2 + y^2)/2, dV/dt = -x^2 + x y^2 - y^2 = 0 first at r = 3 sqrt(3)/2
    r = S.region_of_attraction(cl, n_dirs=3000)
    assert np.allclose(r["P"], np.eye(2) / 2)
    assert r["c"] == pytest.approx(27 / 8, rel=0.01) and r["c"] <= 27 / 8
    assert r["check"]["continuous"]["converged"] == r["check"]["continuous"]["of"]
    assert r["check"]["continuous"]["stayed_in_level_set"] == r["check"]["continuous"]["of"]


def test_krasovskii_globally_negative_definite():
    # Slotine & Li example: x1' = -6 x1 + 2 x2, x2' = 2 x1 - 6 x2 - 2 x2^3: F < 0 everywhere
    def f(X, U):
        return np.stack([-6 * X[:, 0] + 2 * X[:, 1], 2 * X[:, 0] - 6 * X[:, 1] - 2 * X[:, 1] ** 3], axis=1)

    def jac(X, U):
        A = np.zeros((len(X), 2, 2))
        A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1] = -6, 2, 2, -6 - 6 * X[:, 1] ** 2
        return A

    k = S.krasovskii(S.closed_loop(_system(f, jac, 2), [0, 0]).jac, [10.0, 10.0])
    assert k["whole_box"] and k["r"] == 1.0 and k["worst_max_eig_inside"] < 0


def test_damped_pendulum_krasovskii_inconclusive_lyapunov_stable():
    # phi'' = -sin(phi) - phi': A(0) = [[0, 1], [-1, -1]], A + A^T = [[0, 0], [0, -2]] is only
    # semi-definite, so Krasovskii's F = A + A^T test fails at the origin although it is stable
    d = derive(load_spec("damped_pendulum"))
    cl = S.closed_loop(S.system_from_derivation(d, 1.0), [0.0, 0.0])
    assert np.allclose(cl.linear(), [[0, 1], [-1, -1]])
    li = S.lyapunov_indirect(cl.linear())
    assert li["verdict"] == "asymptotically stable" and li["max_real_part"] == pytest.approx(-0.5)
    k = S.krasovskii(cl.jac, [1.0, 1.0])
    assert not k["negative_definite_at_origin"] and k["r"] == 0.0 and k["largest_box"] is None
    assert k["max_eig_F_at_origin"] == pytest.approx(0.0, abs=1e-12)
    P = S.lyapunov_matrix(cl.linear(), np.eye(2))
    kg = S.krasovskii(cl.jac, [1.0, 1.0], P=P)
    assert kg["negative_definite_at_origin"] and kg["r"] > 0.1


@pytest.fixture(scope="module")
def seed000_loop():
    d = derive(load_spec("seed000"))
    sysm = S.system_from_derivation(d, 30.0)
    A, B = d.linearise()
    K = ackermann(A, B, [-1 + 3**0.5 * 1j, -1 - 3**0.5 * 1j, -5, -5]).ravel()
    return d, S.closed_loop(sysm, K)


def test_cart_pendulum_plain_krasovskii_fails_at_origin(seed000_loop):
    # dx/dt = xdot: df1/dx = 0, so F = A + A^T has a zero diagonal entry and is never negative definite
    _, cl = seed000_loop
    k = S.krasovskii(cl.jac, [0.46, 1.0, 0.354, 1.0])
    assert not k["negative_definite_at_origin"] and k["r"] == 0.0 and k["worst_point"] is not None
    F0 = cl.jac(np.zeros((1, 4)))[0]
    F0 = F0 + F0.T
    assert F0[0, 0] == 0.0 and np.max(np.linalg.eigvalsh(F0)) == pytest.approx(k["max_eig_F_at_origin"])


@pytest.mark.slow
def test_seed000_region_of_attraction_checked_independently(seed000_loop):
    d, cl = seed000_loop
    box = np.array([0.46, 1.0, 0.354, 1.0])
    r = S.region_of_attraction(cl, Q=np.diag(1 / box**2), ts=0.01, n_dirs=1500)
    assert r["available"] and r["c"] > 0 and not r["limited_by_search"]
    for v in r["check"].values():
        assert v["converged"] == v["of"]
    # independent check: points inside {V <= c} converge under the nonlinear, saturated loop (scipy)
    P, c = np.array(r["P"]), r["c"]
    rng = np.random.default_rng(5)
    L = np.linalg.cholesky(P)
    for _ in range(6):
        z = rng.standard_normal(4)
        x0 = np.linalg.solve(L.T, z / np.linalg.norm(z)) * math.sqrt(c) * 0.95

        def rhs(t, x):
            u = float(np.clip(-cl.K @ x, -30, 30))
            return d.f_num(x, u)

        sol = solve_ivp(rhs, (0, 20), x0, rtol=1e-8, atol=1e-10)
        assert np.linalg.norm(sol.y[:, -1]) < 1e-3
    # dV/dt < 0 at random points strictly inside
    Z = rng.standard_normal((500, 4))
    Z = np.linalg.solve(L.T, (Z / np.linalg.norm(Z, axis=1, keepdims=True)).T).T
    Z *= math.sqrt(c) * rng.uniform(0.05, 1.0, (500, 1))
    Vdot = 2 * np.einsum("ni,ij,nj->n", Z, P, cl.g(Z))
    assert np.all(Vdot < 0)


def test_unstable_loop_has_no_region(seed000_loop):
    d, cl = seed000_loop
    bad = S.closed_loop(cl.system, -cl.K)
    assert S.lyapunov_indirect(bad.linear())["verdict"] == "unstable"
    assert not S.region_of_attraction(bad)["available"]


def test_bass_gura_report_seed000(seed000_loop):
    d, cl = seed000_loop
    A, B = d.linearise()
    poles = [-1 + 2j, -1 - 2j, -3, -4]
    r = S.bass_gura_report(A, B, poles=poles)
    a = r["a"]
    assert a == pytest.approx([0, -20.601, 0, 0], abs=1e-9)
    W = np.array(r["W"])
    assert np.allclose(W, [[a[2], a[1], a[0], 1], [a[1], a[0], 1, 0], [a[0], 1, 0, 0], [1, 0, 0, 0]])
    assert np.allclose(r["T"], np.array(r["ctrb"]) @ W)
    assert r["rank"] == 4
    assert np.allclose(r["K_bass_gura"], place(A, B, poles).ravel(), rtol=1e-8)
    r2 = S.bass_gura_report(A, B, K=cl.K)
    assert r2["K_matches"]


def test_linear_system_adapter():
    A = np.array([[0.0, 1.0], [2.0, 0.0]])
    B = np.array([0.0, 1.0])
    sysl = S.system_from_linear("lin", A, B, ["p", "v"], u_max=1.0)
    cl = S.closed_loop(sysl, [6.0, 3.0])
    assert S.lyapunov_indirect(cl.linear())["verdict"] == "asymptotically stable"
    r = S.region_of_attraction(cl)
    # saturation makes the region bounded: beyond |p| = 0.5 even u = -1 cannot hold 2 p
    assert r["available"] and r["single_state_extent"][0] < 0.5


# ---- regression: reported sets that hold (issue #14) -------------------------------------------
def _fd_closed_loop_jacobian(d, K, u_max, z, eps=1e-6):
    """Central differences of f(z, sat(-K z)), independent of the code's A(x)."""

    def g(v):
        return d.f_num(v, float(np.clip(-K @ v, -u_max, u_max)))

    return np.column_stack([(g(z + e) - g(z - e)) / (2 * eps) for e in np.eye(len(z)) * eps])


def _loop(name, sets=(), poles=None):
    from host.analysis.overrides import with_overrides
    from host.analysis.stability_report import default_K

    spec = with_overrides(load_spec(name), list(sets))
    d = derive(spec)
    A0, B0 = d.linearise()
    K = ackermann(A0, B0, poles).ravel() if poles else default_K(spec, A0, B0, spec.u_max)[0]
    box = np.array([dict(spec.box)[s] for s in spec.state_names])
    # independent P: finite-difference linearisation, scipy's Lyapunov solver
    A_cl = _fd_closed_loop_jacobian(d, K, spec.u_max, np.zeros(4))
    P = scipy.linalg.solve_continuous_lyapunov(A_cl.T, -np.diag(1 / box**2))
    cl = S.closed_loop(S.system_from_derivation(d, spec.u_max), K, u_max=spec.u_max)
    return d, K, box, P, cl


PAPER_POLES = [-1 + 1.732j, -1 - 1.732j, -5, -5]
# the true levels, from an independent reviewer's minimisation of V subject to dV/dt >= 0
ROA_CASES = [
    ("seed000", (), PAPER_POLES, 0.5629),
    ("seed000", (), None, 0.07741),
    ("seed002", (), None, 0.08663),
    ("seed001_lagrangian", ("coulomb=0",), None, 0.08807),
]


@functools.lru_cache(maxsize=None)
def _roa(name, sets, poles):
    d, K, box, P, cl = _loop(name, sets, list(poles) if poles else None)
    return d, K, P, S.region_of_attraction(cl, Q=np.diag(1 / box**2), n_dirs=500, n_verify=20000, n_check=0)


@pytest.mark.parametrize(
    "name, sets, poles, c_true",
    ROA_CASES,
    ids=["seed000-paper-poles", "seed000-default", "seed002-default", "seed001-no-coulomb"],
)
def test_region_of_attraction_level_holds(name, sets, poles, c_true):
    d, K, P, r = _roa(name, sets, tuple(poles) if poles else None)
    assert np.allclose(r["P"], P, rtol=1e-6)
    c = r["c"]
    assert 0.99 * c_true <= c <= c_true  # at or below the truth, and within 1 % of it
    # the witness is a real point with dV/dt >= 0 at the level found
    w = np.array(r["witness_point"])
    assert w @ P @ w == pytest.approx(r["c_min_found"], rel=1e-9) and r["c_min_found"] > c
    assert 2 * w @ P @ d.f_num(w, float(np.clip(-K @ w, -30, 30))) >= -1e-9
    # independent dense check inside {V <= c}: dV/dt < 0 with the derivation's f and our own saturation
    rng = np.random.default_rng(11)
    Lc = np.linalg.cholesky(P)
    Wd = rng.standard_normal((20000, 4))
    Wd /= np.linalg.norm(Wd, axis=1, keepdims=True)
    Wd *= np.sqrt(c) * np.concatenate([np.ones(5000), rng.uniform(0.02, 1, 15000) ** 0.25])[:, None]
    Z = np.linalg.solve(Lc.T, Wd.T).T
    U = np.clip(-Z @ K, -30, 30)
    Vdot = 2 * np.einsum("ni,ij,nj->n", Z, P, d.f_batch(Z, U))
    assert np.all(Vdot < 0)


def test_seed000_counterexample_outside_the_reported_set():
    # x = (-0.0108, -0.083, 0.168, 0.0495) has dV/dt > 0 and was inside the old set (c = 0.5915)
    d, K, P, r = _roa("seed000", (), tuple(PAPER_POLES))
    x = np.array([-0.0108, -0.083, 0.168, 0.0495])
    assert 2 * x @ P @ d.f_num(x, float(-K @ x)) > 0.005
    assert x @ P @ x > r["c"] and x @ P @ x < 0.5915


@pytest.mark.parametrize(
    "name, bad_corner, r_true",
    [
        ("seed000", [-0.0770, -0.167, -0.0592, -0.167], 0.1556),
        ("seed002", [-0.01398 * 0.46, -0.01398, -0.01398 * 0.354, -0.01398], 0.0135),
    ],
)
def test_generalised_krasovskii_box_holds(name, bad_corner, r_true):
    d, K, box, P, cl = _loop(name, (), PAPER_POLES if name == "seed000" else None)

    def lam(z):
        A = _fd_closed_loop_jacobian(d, K, 30.0, np.asarray(z, float))
        return np.max(np.linalg.eigvalsh(A.T @ P + P @ A))

    assert lam(bad_corner) > 0  # the old box's corner fails (independent Jacobian)
    k = S.krasovskii(cl.jac, box, P=P)
    assert k["negative_definite_at_origin"] and 0.97 * r_true <= k["r"] <= r_true
    half = np.array(k["largest_box"])
    assert np.any(np.abs(bad_corner) > half)  # the counterexample corner is outside
    for s in np.array(np.meshgrid(*[[-1, 1]] * 4)).reshape(4, -1).T:
        assert lam(s * half) < 0  # every corner of the reported box passes
    assert k["check"]["max_eig_F"] < 0 and k["nearest_failure"]["scale"] > k["r"]


def test_krasovskii_bisects_a_failure_only_a_corner_ray_sees():
    # F = diag(-1 + |z1 z2|) < 0 exactly where |z1 z2| < 1: along the axes it never fails, on the
    # diagonal at |z| = 1; in the box |zi| <= 3 the largest passing box is |zi| < 1
    def jac(Z):
        A = np.zeros((len(Z), 2, 2))
        A[:, 0, 0] = A[:, 1, 1] = (-1 + np.abs(Z[:, 0] * Z[:, 1])) / 2
        return A

    k = S.krasovskii(jac, [3.0, 3.0], n_grid=3, n_random=50)
    assert k["largest_box"][0] == pytest.approx(1.0, rel=2e-3) and k["largest_box"][0] < 1.0


# ---- the command -------------------------------------------------------------------------------
def _run(capsys, *argv):
    rc = bench.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_analyze_seed000_poles_json(capsys):
    rc, out, _ = _run(
        capsys, "analyze", "--model", "seed000", "--poles=-1+1.732j,-1-1.732j,-5,-5", "--json", "--samples", "500"
    )
    assert rc == 0
    r = json.loads(out)
    assert r["K"] == pytest.approx([-10.193, -9.174, -74.697, -16.587], abs=2e-3)
    assert r["bass_gura"]["K_matches"] and r["bass_gura"]["rank"] == 4
    cl = r["closed_loop"]
    assert cl["lyapunov_indirect"]["verdict"] == "asymptotically stable"
    assert cl["krasovskii"]["negative_definite_at_origin"] is False
    assert cl["krasovskii_generalised"]["negative_definite_at_origin"] is True
    assert cl["region_of_attraction"]["available"] and cl["sampled"]["stable"]
    # seed 000 gives no x_max / theta_max: the box borrowed from the rig is said so
    assert cl["box"] == [0.46, 1.0, 0.354, 1.0] and "has no x_max or theta_max" in cl["box_source"]
    verdicts = sorted(e["verdict"] for e in r["equilibria"])
    assert verdicts == ["marginal", "unstable"]


def test_cli_analyze_text_default_design(capsys):
    rc, out, _ = _run(capsys, "analyze", "--samples", "300", "--ts", "0")
    assert rc == 0
    for s in (
        "controllability matrix",
        "T = ctrb W",
        "default design",
        "Krasovskii",
        "region of attraction",
        "re-checked on the box",
        "method: min V subject to dV/dt >= 0",
        "not a proof",
        "the model's x_max and theta_max",
    ):
        assert s in out


def test_cli_analyze_user_model_and_errors(capsys):
    rc, out, _ = _run(
        capsys, "analyze", "--model", "damped_pendulum", "--K", "0,0", "--json", "--ts", "0", "--samples", "300"
    )
    assert rc == 0
    r = json.loads(out)
    assert r["closed_loop"]["lyapunov_indirect"]["verdict"] == "asymptotically stable"
    rc, out, err = _run(capsys, "analyze", "--model", "damped_pendulum")
    assert rc == 0 and "give --K or --poles" in out
    rc, out, err = _run(capsys, "analyze", "--model", "seed000", "--K", "1,2,3")
    assert rc == 2 and "expected 4 numbers" in err
    rc, out, err = _run(capsys, "analyze", "--model", "seed000", "--box", "1,1,1,-1", "--K=-10,-9,-75,-16")
    assert rc == 2 and "positive half-widths" in err


def test_coulomb_friction_leaves_no_quadratic_region(capsys):
    # seed 001's rig has 2.53 N of Coulomb friction: dV/dt >= 0 arbitrarily near the origin
    rc, out, _ = _run(capsys, "analyze", "--model", "seed001_lagrangian", "--json", "--samples", "200", "--ts", "0")
    full = json.loads(out)
    r = full["closed_loop"]["region_of_attraction"]
    assert rc == 0 and r["available"] and r["empty"] and r["c"] == 0.0
    # f is not C^1 there: the linear verdict carries the caveat, Krasovskii's test is withheld
    assert full["nonsmooth"]["terms"] == ["sign(xdot)"]
    assert "sign(xdot)" in full["closed_loop"]["lyapunov_indirect"]["caveat"]
    for key in ("krasovskii", "krasovskii_generalised"):
        assert full["closed_loop"][key]["withheld"]
        assert "continuously differentiable" in full["closed_loop"][key]["reason"]
    rc, out, _ = _run(
        capsys,
        "analyze",
        "--model",
        "seed001_lagrangian",
        "--json",
        "--samples",
        "200",
        "--ts",
        "0",
        "--set",
        "coulomb=0",
    )
    full = json.loads(out)
    r = full["closed_loop"]["region_of_attraction"]
    assert rc == 0 and not r["empty"] and r["c"] > 0
    assert "nonsmooth" not in full and "caveat" not in full["closed_loop"]["lyapunov_indirect"]
    assert full["closed_loop"]["krasovskii_generalised"]["r"] > 0
    rc, out, err = _run(capsys, "analyze", "--model", "seed001_lagrangian", "--set", "nope=1")
    assert rc == 2 and "not a parameter" in err


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, extra",
    [
        ("seed000", {"poles": "-1+1.732j,-1-1.732j,-5,-5"}),
        ("seed000", {}),
        ("seed002", {}),
        ("seed001_lagrangian", {}),
        ("seed001_lagrangian", {"sets": ["coulomb=0"]}),
        ("damped_pendulum", {"K": [0.0, 0.0]}),
    ],
)
def test_every_builtin_region_passes_an_independent_dense_check(name, extra):
    """`analyze` on each built-in: its Krasovskii box and level set pass a dense check of our own."""
    from host.analysis.overrides import with_overrides
    from host.analysis.stability_report import analyze

    spec = with_overrides(load_spec(name), extra.get("sets", []))
    r = analyze(spec, K=extra.get("K"), poles=extra.get("poles"), ts=0, samples=4000, seed=3)
    d, cl = derive(spec), r["closed_loop"]
    K, n, u_max = np.array(r["K"]), len(r["K"]), r["u_max"]
    rng = np.random.default_rng(21)

    def g(Z):
        return d.f_batch(Z, np.clip(-Z @ K, -u_max, u_max))

    roa = cl["region_of_attraction"]
    if not roa["empty"]:
        P, c = np.array(roa["P"]), roa["c"]
        Lc = np.linalg.cholesky(P)
        W = rng.standard_normal((200000, n))
        W /= np.linalg.norm(W, axis=1, keepdims=True)
        W *= np.sqrt(c) * rng.uniform(0, 1, (200000, 1)) ** (1 / n)
        Z = np.linalg.solve(Lc.T, W.T).T
        assert np.all(2 * np.einsum("ni,ij,nj->n", Z, P, g(Z)) < 0)
    else:
        assert r.get("nonsmooth")
    kg = cl["krasovskii_generalised"]
    if kg.get("withheld"):
        assert r.get("nonsmooth")
        return
    half = np.array(kg["largest_box"])
    P = np.array(roa["P"])
    Z = rng.uniform(-1, 1, (3000, n)) * half
    Z[:1000, :] = np.sign(Z[:1000, :]) * half  # corners
    face = rng.integers(0, n, 1000)  # points on the faces
    Z[1000 + np.arange(1000), face] = np.sign(Z[1000 + np.arange(1000), face]) * half[face]
    for z in Z[::3]:
        eps = 1e-6
        A = np.column_stack([(g((z + e)[None])[0] - g((z - e)[None])[0]) / (2 * eps) for e in np.eye(n) * eps])
        assert np.max(np.linalg.eigvalsh(A.T @ P + P @ A)) < 0
