"""The one numeric copy of the equations of motion (host/model/dynamics.py), which the simulated board, the
gain design's recovery check and Model.f all run, against the symbolic Euler-Lagrange derivation of the
cart-pendulum Lagrangian (host/model/lagrangian.py) -- an independent route to the same equations."""

import math

import numpy as np
import pytest

from host.model.dynamics import cart_pendulum_derivative, pendulum_accel_given_cart, rk4_step
from host.model.lagrangian import cart_pendulum_spec, derive
from host.sim_plant import Plant, PlantConfig

RIGS = [
    dict(M=6.23, m=0.0158, l=0.4, I=0.0322, b=0.3, g=9.8, c=0.0, coulomb=0.0),  # seed 002, Table I
    dict(M=2.0, m=0.1, l=0.5, I=0.0, b=0.0, g=9.81, c=0.0, coulomb=0.0),  # seed 000's point mass
    dict(M=1.1, m=0.35, l=0.3, I=0.004, b=0.8, g=9.81, c=0.02, coulomb=0.0),  # viscous pivot and cart
]


@pytest.mark.parametrize("params", RIGS)
def test_numeric_equations_match_the_symbolic_derivation(params):
    d = derive(cart_pendulum_spec(params))
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = [rng.uniform(-0.4, 0.4), rng.uniform(-1, 1), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)]
        u = rng.uniform(-30, 30)
        want = d.f_num(np.array(x), u)
        assert cart_pendulum_derivative(params, x, u) == pytest.approx(list(want), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("params", RIGS)
def test_simulator_plant_runs_the_same_equations(params):
    cfg = PlantConfig(**{k: params[k] for k in ("M", "m", "l", "I", "b", "g", "c", "coulomb")})
    d = derive(cart_pendulum_spec(params))
    plant = Plant(cfg)
    rng = np.random.default_rng(2)
    for _ in range(50):
        s = [0.0, rng.uniform(-1, 1), rng.uniform(-0.3, 0.3), rng.uniform(-2, 2)]
        u = rng.uniform(-30, 30)
        _, xdd, _, thdd = d.f_num(np.array(s), u)
        got = plant._deriv(s, u)
        assert got[1] == pytest.approx(xdd, rel=1e-9, abs=1e-12)
        assert got[3] == pytest.approx(thdd, rel=1e-9, abs=1e-12)


def test_imposed_cart_acceleration_is_the_pendulum_equation_alone():
    # second Euler-Lagrange equation solved for thdd with xdd given (a speed-controlled drive)
    p = RIGS[0]
    th, thd, xdd = 0.2, -0.5, 1.3
    want = (p["m"] * p["g"] * p["l"] * math.sin(th) - p["m"] * p["l"] * math.cos(th) * xdd) / (
        p["I"] + p["m"] * p["l"] ** 2
    )
    assert pendulum_accel_given_cart(p["m"], p["l"], p["I"], p["g"], 0.0, th, thd, xdd) == pytest.approx(want)


def test_rk4_is_fourth_order_on_lists_and_arrays():
    # dx/dt = -x: the one-step error of RK4 is h^5/120 to leading order
    for x0 in ([1.0], np.array([1.0, 2.0])):
        h = 0.1
        got = rk4_step(lambda z: [-v for v in z] if isinstance(z, list) else -z, x0, h)
        exact = np.asarray(x0) * math.exp(-h)
        assert np.allclose(got, exact, rtol=0, atol=1.5 * h**5 / 120 * 2)
        assert isinstance(got, type(x0))
