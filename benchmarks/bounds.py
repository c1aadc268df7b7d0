"""How far a linear controller could ever recover: the rail bounds the initial angle.

Linearised about upright, the pendulum's equation does not involve the cart mass::

    (I + m l^2) thdd = m g l th - m l xdd      =>   L thdd = g th - xdd,   L = (I + m l^2) / (m l)

so it is a point pendulum of length L driven by the cart's acceleration.  With p = x + L th
(the equivalent bob's position), p'' = (g / L) (p - x) = w^2 (p - x), w = sqrt(g / L): the cart
position x plays the role of the "zero-moment point" of a linear inverted pendulum, and the
divergent component xi = p + p'/w obeys xi' = w (xi - x).  xi can only be brought back while the
cart is beyond it, so a recoverable state needs |xi| < x_max for all time; from rest,
xi(0) = L th0, hence

    |th0| < x_max / L                                        (any force, any controller)

For seed 002 (Table I) L = (0.0322 + 0.0158 * 0.4^2) / (0.0158 * 0.4) = 5.495 m and the bound is
0.46 / 5.495 = 0.0837 rad.  With a force limit the cart cannot get under xi instantly and the bound
is lower; :func:`lp_bound` computes it exactly for the sampled linear model (a linear programme:
largest th0 for which some |u| <= u_max sequence keeps |x| <= x_max, |th| <= th_max and ends at
rest upright anywhere on the rail).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize

from host.gains import c2d
from host.model.plant import Model


def effective_length(model: Model) -> float:
    p = model.params
    return (p["I"] + p["m"] * p["l"] ** 2) / (p["m"] * p["l"])


def xi_bound(model: Model, x_max: float | None = None) -> float:
    """x_max / L: the largest recoverable initial angle with unlimited force."""
    x_max = model.limits["x_max"] if x_max is None else x_max
    return x_max / effective_length(model)


def lp_bound(
    model: Model,
    u_max: float,
    x_max: float | None = None,
    theta_max: float | None = None,
    horizon_s: float = 8.0,
    ts: float = 0.02,
) -> float:
    """Largest th0 (from rest, x = 0) that an input |u| <= u_max can bring to rest upright
    (xdot = th = thdot = 0 at the horizon) on the linear ZOH model without leaving the limits."""
    x_max = model.limits["x_max"] if x_max is None else x_max
    theta_max = model.limits["theta_max"] if theta_max is None else theta_max
    A, B = model.linearise()
    Ad, Bd = c2d(A, B, ts)
    N = int(round(horizon_s / ts))
    # state_k = Ad^k e3 th0 + sum_j Ad^(k-1-j) Bd u_j ; variables z = (u_0..u_{N-1}, th0)
    e = np.array([0.0, 0.0, 1.0, 0.0])
    powers = [np.eye(4)]
    for _ in range(N):
        powers.append(Ad @ powers[-1])
    AdB = [P @ Bd[:, 0] for P in powers]
    rows_x, rows_th, terminal = [], [], None
    for k in range(1, N + 1):
        M = np.zeros((4, N + 1))
        for j in range(k):
            M[:, j] = AdB[k - 1 - j]
        M[:, N] = powers[k] @ e
        rows_x.append(M[0])
        rows_th.append(M[2])
        if k == N:
            terminal = M[1:]  # xdot, th, thdot at the horizon
    G = np.vstack([np.array(rows_x), -np.array(rows_x), np.array(rows_th), -np.array(rows_th)])
    h = np.concatenate([np.full(N, x_max)] * 2 + [np.full(N, theta_max)] * 2)
    c = np.zeros(N + 1)
    c[N] = -1.0
    bounds = [(-u_max, u_max)] * N + [(0.0, None)]
    res = scipy.optimize.linprog(c, A_ub=G, b_ub=h, A_eq=terminal, b_eq=np.zeros(3), bounds=bounds, method="highs")
    if res.status != 0:
        return math.nan
    return float(res.x[N])
