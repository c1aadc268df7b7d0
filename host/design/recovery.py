"""The nonlinear recovery check: a design's sampled loop on its model's equations of motion, from a
released angle, with the actuator's saturation (what ``Design.saturation`` reports)."""

from __future__ import annotations

import numpy as np

from host.design.observer import Observer
from host.firmware.defs import TICK_S, supervisor_defines
from host.model.dynamics import plant_derivative, rk4_step
from host.model.plant import MEAS_C, Model

# |xdot| at or below this is at rest: the firmware's predictive limit looks only at a moving cart
SUP_REST_SPEED = supervisor_defines()["SUP_REST_SPEED"]


def simulate_recovery(
    model: Model,
    K,
    theta0=0.05,
    t_end=10.0,
    ts=TICK_S,
    substeps=10,
    u_max=None,
    observer: Observer | None = None,
    quantise=True,
    delay=False,
    soft_limit: float | None = None,
    brake_decel: float | None = None,
) -> dict:
    """Nonlinear recovery from theta(0) = theta0 under the sampled controller.

    Parameters
    ----------
    model : Model
        The plant; a cart_pendulum runs its equations of motion, others their ``f``.
    K : (1, n) array_like
        The gain, u = -K x (n = 5 with ``delay``: the state ends with the previous u).
    theta0 : float
        Initial angle [rad]; the rest of the state starts at 0.
    t_end : float
        Length of the run [s].
    ts : float
        Sample period [s].
    substeps : int
        RK4 steps per sample.
    u_max : float, optional
        The saturation, in u's unit (the model's by default).
    observer : Observer, optional
        Run the firmware's estimator on y = [x, theta]; without one, full state feedback.
    quantise : bool
        Quantise y to the sensors' counts.
    delay : bool
        Apply u one sample late.
    soft_limit, brake_decel : float, optional
        The board's ``cart_soft_limit`` [m] and braking deceleration [m/s^2]: with both, the run also tracks
        where the cart would stop braking, the firmware's prediction x + v|v| / (2 brake_decel) + v Ts
        (docs/protocol.md "Stopping"), and reports whether it passed the soft limit while the cart moved.
        The check runs the linear design alone (no catch, no start logic): the reach sweep on the simulated
        board runs the firmware and is the verdict where it ran.

    Returns
    -------
    dict
        ``peak_u_demand`` (before saturation), ``saturates``, ``peak_x``, ``peak_theta``, ``final_theta``,
        ``final_x``, ``stayed_inside`` (inside the model's limits throughout and settled within 0.02 rad), and
        the run's settings; with ``soft_limit`` and ``brake_decel`` also ``peak_x_stop`` (the largest |predicted
        stopping point| while |v| > the firmware's rest speed), ``soft_limit_passed`` and ``soft_limit_at_s``
        (the first time it passed, or None).
    """
    K = np.asarray(K, float).reshape(-1)
    u_max = model.u_max if u_max is None else u_max
    if model.kind == "cart_pendulum":

        def deriv(z, u):
            return plant_derivative(model.params, model.actuator, z, u)
    else:

        def deriv(z, u):
            return model.f(z, u)

    x = np.array([0.0, 0.0, float(theta0), 0.0])
    qx, qt = model.sensors["x_m_per_count"], model.sensors["theta_rad_per_count"]
    if observer is not None:
        Ad, Bd, L, L_bias = observer.A, observer.B, observer.L, observer.L_bias
        # the firmware starts its estimate from the first measurement, the angle-zero error d from 0
        xbar = np.array([0.0, 0.0, 0.0, 0.0])
        dbar = 0.0
    peak_u = peak_x = peak_th = peak_stop = 0.0
    passed_at = None
    # the firmware's stopping-point prediction, where both limits are given: (soft limit, 1 / (2 decel))
    predict = (float(soft_limit), 0.5 / brake_decel) if soft_limit is not None and brake_decel else None
    u_prev = 0.0
    h = ts / substeps
    n = int(round(t_end / ts))
    ok = True
    for k in range(n):
        y = np.array([x[0], x[2]])
        if quantise:
            y = np.array([np.round(y[0] / qx) * qx, np.round(y[1] / qt) * qt])
        if observer is not None:
            if k == 0:
                xbar = np.array([y[0], 0.0, y[1], 0.0])
            innovation = y - MEAS_C @ xbar - np.array([0.0, dbar])
            xhat = xbar + L @ innovation
            dbar = dbar + float(L_bias @ innovation)
        else:
            xhat = x.copy()
        z = np.append(xhat, u_prev) if delay else xhat
        u_dem = -float(K @ z)
        peak_u = max(peak_u, abs(u_dem))
        u = max(-u_max, min(u_max, u_dem))
        if observer is not None:
            xbar = Ad @ xhat + Bd * u
        u_apply = u_prev if delay else u
        xs = [float(v) for v in x]
        for _ in range(substeps):
            xs = rk4_step(lambda z: deriv(z, u_apply), xs, h)
        x = np.array(xs)
        u_prev = u
        peak_x = max(peak_x, abs(x[0]))
        peak_th = max(peak_th, abs(x[2]))
        if predict is not None and abs(x[1]) > SUP_REST_SPEED:
            stop = abs(x[0] + x[1] * abs(x[1]) * predict[1] + x[1] * ts)
            peak_stop = max(peak_stop, stop)
            if passed_at is None and stop > predict[0]:
                passed_at = (k + 1) * ts
        if abs(x[0]) > model.limits["x_max"] or abs(x[2]) > model.limits["theta_max"] or not np.all(np.isfinite(x)):
            ok = False
            break
    out = {
        "theta0": float(theta0),
        "peak_u_demand": peak_u,
        "u_max": u_max,
        "saturates": peak_u > u_max,
        "peak_x": peak_x,
        "peak_theta": peak_th,
        "final_theta": float(abs(x[2])),
        "final_x": float(abs(x[0])),
        "stayed_inside": ok and abs(x[2]) < 0.02 and abs(x[0]) < model.limits["x_max"],
        "t_end": t_end,
        "with_observer": observer is not None,
        "quantised": quantise,
    }
    if predict is not None:
        out.update(
            soft_limit=predict[0],
            brake_decel=0.5 / predict[1],
            peak_x_stop=peak_stop,
            soft_limit_passed=passed_at is not None,
            soft_limit_at_s=passed_at,
        )
    return out
