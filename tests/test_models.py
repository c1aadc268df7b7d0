"""Models: linearisation from the nonlinear equations, conversions, validation."""

import numpy as np
import pytest
from hypothesis import given, strategies as st

from host.errors import ModelError
from host.model.catalog import load_model
from host.model.plant import (
    MEAS_C,
    ctrb,
    gain_from_native,
    gain_to_native,
    model_from_dict,
    obsv,
    order_transform,
    rank_report,
)


def test_seed000_jacobian_equals_papers_linear_model():
    # seed 000: xdd = (u - m g theta)/M, thdd = ((M+m) g theta - u)/(M l)
    M, m, l, g = 2.0, 0.1, 0.5, 9.81
    A_paper = np.array([[0, 1, 0, 0], [0, 0, -m * g / M, 0], [0, 0, 0, 1], [0, 0, (M + m) * g / (M * l), 0]])
    B_paper = np.array([[0], [1 / M], [0], [-1 / (M * l)]])
    A, B = load_model("seed000").linearise()
    assert np.allclose(A, A_paper, atol=1e-7) and np.allclose(B, B_paper, atol=1e-7)
    assert sorted(np.abs(np.linalg.eigvals(A).real))[-1] == pytest.approx(4.539, abs=1e-3)


def test_seed002_jacobian_equals_closed_form():
    M, m, l, b, I, g = 6.23, 0.0158, 0.4, 0.3, 0.0322, 9.8
    J = I + m * l * l
    Z = I * (M + m) + M * m * l * l
    A_cf = np.array(
        [
            [0, 1, 0, 0],
            [0, -J * b / Z, -m * m * l * l * g / Z, 0],
            [0, 0, 0, 1],
            [0, m * l * b / Z, m * g * l * (M + m) / Z, 0],
        ]
    )
    B_cf = np.array([[0], [J / Z], [0], [-m * l / Z]])
    A, B = load_model("seed002").linearise()
    assert np.allclose(A, A_cf, atol=1e-7) and np.allclose(B, B_cf, atol=1e-8)


def test_seed002_open_loop_poles_from_table_I():
    A, _ = load_model("rig").linearise()
    ev = sorted(np.linalg.eigvals(A).real)
    assert ev == pytest.approx([-1.3356, -0.0480, 0.0, 1.3356], abs=2e-4)
    assert load_model("seed002").effective_length() == pytest.approx(5.495, abs=1e-3)


def test_seed001_conversion_at_the_edge():
    m = load_model("seed001")
    A, B = m.linearise()
    # (x, phi, xdot, phidot) with phi = -theta -> (x, xdot, theta, thetadot)
    assert A[1, 2] == pytest.approx(-0.27681527) and A[3, 2] == pytest.approx(16.48661866)
    assert A[1, 3] == pytest.approx(1.3291e-4) and A[3, 3] == pytest.approx(-0.0079156)
    assert B.ravel() == pytest.approx([0, 0.7560635, 0, -1.23699119])
    # same sign structure as the physical models in our convention
    A0, B0 = load_model("seed000").linearise()
    assert np.sign(A[1, 2]) == np.sign(A0[1, 2]) and np.sign(B[3, 0]) == np.sign(B0[3, 0])


@given(
    st.lists(st.floats(-10, 10), min_size=4, max_size=4),
    st.lists(st.floats(-10, 10), min_size=4, max_size=4),
    st.permutations(["x", "xdot", "phi", "phidot"]),
    st.sampled_from([1.0, -1.0]),
)
def test_gain_conversion_preserves_u(K, x_native, order, sign):
    T = order_transform(order, sign)
    x_ours = T @ np.array(x_native)
    Kn = gain_to_native(K, order, sign)
    assert (Kn @ np.array(x_native)).item() == pytest.approx(float(np.array(K) @ x_ours), abs=1e-9)
    assert np.allclose(gain_from_native(Kn, order, sign), np.array(K).reshape(1, 4))


def test_conversion_preserves_eigenvalues():
    m = load_model("seed001")
    A, _ = m.linearise()
    assert np.allclose(sorted(np.linalg.eigvals(A).real), sorted(np.linalg.eigvals(m.A_native).real))


def test_controllability_observability():
    for n in ("seed000", "seed001", "seed002"):
        A, B = load_model(n).linearise()
        assert rank_report(ctrb(A, B))["rank"] == 4
        assert rank_report(obsv(A, MEAS_C))["rank"] == 4
    A, _ = load_model("seed002").linearise()
    # theta alone does not see the cart position
    assert rank_report(obsv(A, np.array([[0, 0, 1.0, 0]])))["rank"] < 4


def _phys(**over):
    p = {"M": 1.0, "m": 0.1, "l": 0.5, "I": 0.0, "b": 0.0, "g": 9.81}
    p.update(over)
    return {"model": {"name": "t", "kind": "cart_pendulum"}, "parameters": p}


@pytest.mark.parametrize(
    "data, msg",
    [
        (_phys(M=-1.0), "parameter M must be positive"),
        (_phys(m=0.0), "parameter m must be positive"),
        (_phys(I=-0.1), "parameter I must not be negative"),
        (_phys(b=float("nan")), "finite number"),
        (_phys(mass=3.0), "unknown parameter 'mass'"),
        ({"model": {"name": "t", "kind": "cart_pendulum"}, "parameters": {"M": 1.0}}, "missing parameter"),
        ({"model": {"kind": "rocket"}}, "kind must be"),
        ({"model": {"kind": "linear"}, "linear": {"A": [[1, 0], [0, 1]], "B": [0, 1]}}, "4x4"),
        (
            {
                "model": {"kind": "linear", "state_order": ["x", "x", "phi", "phidot"]},
                "linear": {"A": np.eye(4).tolist(), "B": [0, 1, 0, 1]},
            },
            "permutation",
        ),
        (
            {"model": {"kind": "cart_pendulum"}, "parameters": _phys()["parameters"], "limits": {"u_max": -3}},
            "must be positive",
        ),
    ],
)
def test_invalid_models_rejected(data, msg):
    with pytest.raises(ModelError, match=msg):
        model_from_dict(data, "test.toml")


def test_user_model_file_by_path(tmp_path):
    f = tmp_path / "my_rig.toml"
    f.write_text(
        '[model]\nname = "mine"\nkind = "cart_pendulum"\n'
        "[parameters]\nM = 1.0\nm = 0.2\nl = 0.3\nI = 0.001\nb = 0.1\ng = 9.81\nc = 0.002\n"
        "[limits]\nu_max = 10.0\n"
    )
    m = load_model(str(f))
    assert m.name == "mine" and m.u_max == 10.0 and m.params["c"] == 0.002
    A, B = m.linearise()
    assert A[3, 3] < 0  # pendulum friction shows up in the linearisation


def test_missing_and_bad_files(tmp_path):
    with pytest.raises(ModelError, match="no model"):
        load_model("does-not-exist")
    bad = tmp_path / "bad.toml"
    bad.write_text("[model\n")
    with pytest.raises(ModelError, match="not valid TOML"):
        load_model(str(bad))


def test_nonlinear_energy_conserved_without_friction():
    from host.model.dynamics import rk4_step

    m = load_model("seed000")
    p = m.params

    def energy(s):
        x, xd, th, thd = s
        T = 0.5 * p["M"] * xd**2 + 0.5 * p["m"] * (
            (xd + p["l"] * np.cos(th) * thd) ** 2 + (p["l"] * np.sin(th) * thd) ** 2
        )
        return T + p["m"] * p["g"] * p["l"] * np.cos(th)

    s = np.array([0.0, 0.3, 0.4, 0.0])
    e0 = energy(s)
    for _ in range(2000):
        s = rk4_step(lambda z: m.f(z, 0.0), s, 1e-3)
    assert energy(s) == pytest.approx(e0, rel=1e-6)


def test_linearisation_cache_round_trip(tmp_path, monkeypatch):
    # the cached lambdified A(x), B(x) (~/.cache/pendulum) give the same matrices as a fresh derivation
    from host.model import cache
    from host.model.derivation import cart_pendulum_derivation

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cache._cart_pendulum_jacobian_functions.cache_clear()
    params = load_model("seed002").params
    x0 = [0.1, -0.2, 0.3, 0.4]
    A1, B1 = cache.cart_pendulum_linearisation(params, x0, 1.5)  # derives, writes the cache
    assert list((tmp_path / "pendulum").glob("cart_pendulum_AB_*.json"))
    cache._cart_pendulum_jacobian_functions.cache_clear()
    A2, B2 = cache.cart_pendulum_linearisation(params, x0, 1.5)  # loads it
    cache._cart_pendulum_jacobian_functions.cache_clear()
    assert np.array_equal(A1, A2) and np.array_equal(B1, B2)
    d = cart_pendulum_derivation()
    vals = {**params, "coulomb": 0.0}
    assert np.allclose(A1, d.A_num(np.array(x0), 1.5, vals))
    assert np.allclose(B1.ravel(), d.B_num(np.array(x0), 1.5, vals).ravel())
    Anum, _ = load_model("seed002").numeric_jacobian(np.array(x0), 1.5)
    assert np.allclose(A1, Anum, rtol=1e-5, atol=1e-6)


def test_default_limits_are_the_rigs():
    # a model file that states no [limits] gets the rig's: one home, seed002.toml, mirrored in DEFAULT_LIMITS
    from host.model.plant import DEFAULT_LIMITS

    assert load_model("seed002").limits == DEFAULT_LIMITS
