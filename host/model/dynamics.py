"""The cart-pendulum's equations of motion, numerically: the one copy the simulator, the gain design's
recovery check and :meth:`host.model.plant.Model.f` all use, and one fixed-step RK4.

Convention: state (x, xdot, theta, thetadot); theta = 0 upright, positive leaning towards +x; the net
horizontal force F on the cart (actuator minus friction) positive towards +x::

    (M + m) xdd + m l cos(theta) thdd = F + m l sin(theta) thd^2
    m l cos(theta) xdd + (I + m l^2) thdd = m g l sin(theta) - c thd

with I the pendulum's inertia about its centre of mass and c the pivot's viscous friction.  These are
the Euler-Lagrange equations of the Lagrangian in :func:`host.model.lagrangian.cart_pendulum_spec`; the
tests check this module against that symbolic derivation, term by term at random states.

Two actuator kinds (the model file's ``[actuator] kind``, :data:`ACTUATOR_KINDS`):

``force``
    u is a force [N] on the cart (after the drive's dead zone :func:`drive_force`); the two equations above.
``vfd``
    u is a commanded cart speed [m/s] (a variable-frequency drive in speed mode): the drive imposes the
    cart's motion, ``xdd = (u - xdot) / tau`` clipped to the drive's ramp ``accel_max``
    (:func:`vfd_cart_accel`), and only the second equation is left, for thdd given xdd
    (:func:`pendulum_accel_given_cart`).  The cart's mass and friction do not enter.

:func:`plant_derivative` dispatches on the kind; it is what the simulator, the gain design's recovery check,
:meth:`host.model.plant.Model.f` and the identification's model replay call.

Plain floats and lists throughout: with four states, Python arithmetic is several times faster than
NumPy's per-call overhead, and the simulated board runs this 400 times per simulated second.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np


def cart_friction(b: float, coulomb: float, xdot: float) -> float:
    """Viscous plus Coulomb friction on the cart [N], opposing xdot (zero at rest)."""
    if xdot == 0.0:
        return 0.0
    return b * xdot + (coulomb if xdot > 0.0 else -coulomb)


def cart_pendulum_accel(
    M: float, m: float, l: float, I: float, g: float, c: float, theta: float, thetadot: float, cart_force: float
) -> tuple[float, float]:
    """(xdd, thdd) for a net horizontal force ``cart_force`` on the cart (friction already subtracted)."""
    s, co = math.sin(theta), math.cos(theta)
    a11, a12, a22 = M + m, m * l * co, I + m * l * l
    r1 = cart_force + m * l * s * thetadot * thetadot
    r2 = m * g * l * s - c * thetadot
    det = a11 * a22 - a12 * a12
    return (r1 * a22 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det


def pendulum_accel_given_cart(
    m: float, l: float, I: float, g: float, c: float, theta: float, thetadot: float, xdd: float
) -> float:
    """thdd when the cart's acceleration is imposed (a speed-controlled drive): the second equation alone."""
    return (m * g * l * math.sin(theta) - c * thetadot - m * l * math.cos(theta) * xdd) / (I + m * l * l)


ACTUATOR_KINDS = ("force", "vfd")


def drive_force(u: float, deadband: float = 0.0) -> float:
    """The force a drive with a dead zone delivers for the command u [N]: 0 for |u| <= deadband, else
    u less the dead band (sign(u) (|u| - deadband))."""
    if deadband <= 0.0:
        return u
    if abs(u) <= deadband:
        return 0.0
    return u - deadband if u > 0.0 else u + deadband


def vfd_cart_accel(u: float, xdot: float, tau: float, accel_max: float = 0.0) -> float:
    """Cart acceleration [m/s^2] a speed-mode drive imposes: (u - xdot)/tau, at most accel_max (0 = no ramp)."""
    a = (u - xdot) / tau
    if accel_max > 0.0 and abs(a) > accel_max:
        return accel_max if a > 0.0 else -accel_max
    return a


def rk4_step(f: Callable, x, h: float):
    """One classical Runge-Kutta step of dx/dt = f(x) with step h.

    ``x`` is a sequence of floats (the fast path: ``f`` returns a list) or a NumPy array of any shape
    (``f`` returns an array of the same shape, e.g. a batch of states); the result has the same kind.
    """
    if isinstance(x, np.ndarray):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    n = len(x)
    k1 = f(x)
    k2 = f([x[i] + 0.5 * h * k1[i] for i in range(n)])
    k3 = f([x[i] + 0.5 * h * k2[i] for i in range(n)])
    k4 = f([x[i] + h * k3[i] for i in range(n)])
    return [x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(n)]


def cart_pendulum_derivative(params: dict, state: Sequence[float], u: float) -> list[float]:
    """d/dt (x, xdot, theta, thetadot) for actuator force u [N] and a parameter dict (M, m, l, I, b, g, c, coulomb)."""
    p = params
    _, xd, th, thd = state
    force = u - cart_friction(p["b"], p.get("coulomb", 0.0), xd)
    xdd, thdd = cart_pendulum_accel(p["M"], p["m"], p["l"], p["I"], p["g"], p.get("c", 0.0), th, thd, force)
    return [xd, xdd, thd, thdd]


def vfd_derivative(params: dict, actuator: dict, state: Sequence[float], u: float) -> list[float]:
    """d/dt (x, xdot, theta, thetadot) for a speed command u [m/s] to a VFD (``actuator``: tau, accel_max)."""
    p = params
    _, xd, th, thd = state
    xdd = vfd_cart_accel(u, xd, actuator["tau"], actuator.get("accel_max", 0.0))
    return [xd, xdd, thd, pendulum_accel_given_cart(p["m"], p["l"], p["I"], p["g"], p.get("c", 0.0), th, thd, xdd)]


def plant_derivative(params: dict, actuator: dict | None, state: Sequence[float], u: float) -> list[float]:
    """d/dt state for the command u of either actuator kind (``actuator`` None or kind 'force': a force)."""
    if actuator is not None and actuator.get("kind") == "vfd":
        return vfd_derivative(params, actuator, state, u)
    deadband = actuator.get("deadband", 0.0) if actuator else 0.0
    return cart_pendulum_derivative(params, state, drive_force(u, deadband))
