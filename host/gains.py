"""Gain and observer design for the pendulum firmware: ``pendulum gains``' entry, :func:`design`.

Everything here is in the firmware's state order (x, xdot, theta, thetadot), SI units, u = -K x.  The firmware
runs at TICK_S = 10 ms (core.h CORE_TICK_S), samples y = [x, theta] and applies u in the same tick, with the
observer in current-estimator form (:mod:`host.design.observer`).

:func:`design` puts the concepts of :mod:`host.design` together, one module each: the linear models and the
gain (:mod:`host.design.state_feedback`: pole placement, LQR, Bryson's rule), the observer
(:mod:`host.design.observer`), the catch (:mod:`host.design.catch`), the nonlinear recovery check
(:mod:`host.design.recovery`) and the firmware's parameter values (:mod:`host.design.firmware_params`).  Their
public names are importable from here as well.

Actuator kinds (the model's ``[actuator]``): for ``force`` u is a force [N]; for ``vfd`` u is the commanded
cart speed [m/s] and the model's (A, B) are the drive's (:func:`host.model.plant.vfd_linearisation`), so K is
in m/s per unit of state (k_x in (m/s)/m, ...), R = 1/u_max^2 with u_max in m/s, and
:func:`firmware_params` sets the firmware's ``u_full_scale`` (and ``u_max``) to the drive's full-scale speed,
which makes the firmware's u that speed.

``delay=True`` designs for one sample of computation delay (u computed at k is
applied at k+1) on the augmented state (x, u_prev); the gain then has five
entries and cannot be written to the firmware, which applies u in the same tick.
"""

from __future__ import annotations

import math

import numpy as np

from host.design.catch import CATCH, CATCH_OFF, CATCH_SCALE, WIDE_CATCH_FACTORS, WIDE_CATCH_THETA, catch_gains
from host.design.firmware_params import BRAKE_FRACTION, design_id, firmware_params, stopping_params
from host.design.observer import (
    DEFAULT_ANGLE_STATE_NOISE,
    DEFAULT_BIAS_NOISE,
    DEFAULT_FORCE_NOISE,
    DEFAULT_SPEED_NOISE,
    DEFAULT_STATE_NOISE,
    KALMAN_START_TICKS,
    NOISY_FORCE_NOISE,
    OFFSET_FREE_BIAS_NOISE,
    Observer,
    augment_bias,
    default_process_noise,
    design_observer,
    kalman_filter_gain,
    noisy_start,
    observer_place,
    observer_poles,
    quantisation_noise,
)
from host.design.poles import parse_poles, pole_info, sort_poles, uncontrollable_modes
from host.design.record import Design
from host.design.recovery import simulate_recovery
from host.design.state_feedback import (
    BRYSON_MAX,
    CONTINUOUS,
    METHODS,
    LinearModels,
    ackermann,
    augment_delay,
    bass_gura,
    bryson,
    c2d,
    closed_loop_poles,
    dlqr,
    feedback_gain,
    lqr,
    lqr_weights,
    place,
)
from host.errors import DesignError
from host.firmware.defs import TICK_S, params_by_name
from host.model.plant import MEAS_C, Model, ctrb, obsv, rank_report

__all__ = [
    "design",
    "Design",
    "Observer",
    "LinearModels",
    "METHODS",
    "CONTINUOUS",
    # state feedback
    "c2d",
    "augment_delay",
    "bass_gura",
    "ackermann",
    "place",
    "lqr",
    "dlqr",
    "lqr_weights",
    "bryson",
    "BRYSON_MAX",
    "parse_poles",
    "pole_info",
    "sort_poles",
    "uncontrollable_modes",
    # observer
    "kalman_filter_gain",
    "quantisation_noise",
    "default_process_noise",
    "augment_bias",
    "observer_place",
    "observer_poles",
    "DEFAULT_FORCE_NOISE",
    "DEFAULT_SPEED_NOISE",
    "DEFAULT_STATE_NOISE",
    "DEFAULT_ANGLE_STATE_NOISE",
    "DEFAULT_BIAS_NOISE",
    "OFFSET_FREE_BIAS_NOISE",
    # catch, recovery, firmware parameters
    "CATCH",
    "CATCH_OFF",
    "CATCH_SCALE",
    "WIDE_CATCH_FACTORS",
    "WIDE_CATCH_THETA",
    "simulate_recovery",
    "BRAKE_FRACTION",
    "firmware_params",
    "stopping_params",
    "design_id",
]


def design(
    model: Model,
    method: str = "dlqr",
    poles=None,
    Q=None,
    R=None,
    ts: float = TICK_S,
    delay: bool = False,
    poles_in_z: bool = False,
    observer: str = "kalman",
    observer_poles_z=None,
    force_std: float | None = None,
    theta0: float = 0.04,
    u_max: float | None = None,
    simulate: bool = True,
    angle_noise: float | None = None,
    bias_std: float | None = None,
    catch_scale: float | None = None,
    angle_state_std=None,
) -> Design:
    """Design the state feedback and the observer the firmware runs, for a plant model.

    Parameters
    ----------
    model : Model
        The plant (:func:`host.model.catalog.load_model`); linearised at the upright equilibrium.
    method : str
        One of :data:`METHODS`: ``dlqr`` (default), ``lqr``, ``place``, ``ackermann``, ``bass-gura``, ``dplace``.
    poles : str or sequence of complex, optional
        Desired closed-loop poles for the pole-placement methods (s plane; z plane for ``dplace`` with
        ``poles_in_z``).
    Q, R : array_like and float, optional
        LQR weights in (x, xdot, theta, thetadot) order; both or neither (then Bryson's rule on the
        model's rail, :func:`bryson`).
    ts : float
        Sample period [s]; the firmware's tick by default.
    delay : bool
        Design for one sample of computation delay (five gains; not flashable).
    poles_in_z : bool
        ``dplace``: the poles are z-plane poles.
    observer : {'kalman', 'poles', 'none'}
        The firmware's estimator: the steady-state Kalman filter from the sensors' quantisation noise and
        ``force_std``, placed z-plane poles ``observer_poles_z``, or none (finite differences).
    observer_poles_z : str or sequence of complex, optional
        The observer's z-plane poles for ``observer='poles'``.
    force_std : float, optional
        Kalman process noise: standard deviation of a disturbance on u, in u's unit (default
        :data:`DEFAULT_FORCE_NOISE` N for a force actuator, :data:`NOISY_FORCE_NOISE` N with an angle noise,
        either at least the model's Coulomb friction; :data:`DEFAULT_SPEED_NOISE` m/s for a VFD). With an angle
        noise > 0 the design is the noise design: ``Design.start`` holds the firmware's held start and
        time-varying start (:func:`host.design.observer.noisy_start`), and the catch is off by default.
    angle_noise : float, optional
        Standard deviation [rad] of the angle sensor's noise beyond quantisation (+-a uniform is
        a / sqrt(3)), added to the Kalman measurement variance; default the model's
        ``sensors.theta_noise_std`` (0: quantisation only).
    bias_std : float, optional
        Kalman: random walk [rad per tick] of the angle-zero error d, which the observer then estimates
        as a fifth state (measured theta = theta + d, :func:`augment_bias`), so that a zero off by a
        count does not move the cart; 0 = no such state (default :data:`DEFAULT_BIAS_NOISE`; offset-free within
        10 s: :data:`OFFSET_FREE_BIAS_NOISE`).
    angle_state_std : (float, float), optional
        Kalman process noise added on the angle states: the standard deviations per tick of a white
        disturbance on theta [rad] and thetadot [rad/s], so that the filter trusts the measured angle over
        its model's pendulum (a design that holds pendulums shorter or longer than its model's); default
        :data:`DEFAULT_ANGLE_STATE_NOISE` for a force actuator, (0, 0) for a VFD.
    catch_scale : float, optional
        The catch gain K_c = catch_scale (0, k_xdot, k_theta, k_thetadot) the firmware runs from release
        until the pendulum stands over the cart, and the wide catch's K_w = catch_scale
        :data:`WIDE_CATCH_FACTORS` K for releases at ``catch_wide_theta`` and beyond, until the cart turns
        back (``Design.catch``, :data:`CATCH`); 0 = no catch. Default
        :data:`CATCH_SCALE` for a force actuator, 0 for a VFD or with an angle noise.
    theta0 : float
        Initial angle [rad] of the nonlinear recovery check.
    u_max : float, optional
        Actuator limit in u's unit (N, or m/s for a VFD); the model's by default.
    simulate : bool
        Run the nonlinear recovery check (``Design.saturation``).

    Returns
    -------
    Design
        ``K`` is (1, n) with u = -K x (n = 4, or 5 with ``delay``); the record also holds the models, the
        closed-loop poles, the observer matrices and the recovery check.

    Raises
    ------
    DesignError
        An impossible or ill-posed request (uncontrollable model, wrong pole count, bad weights).
    """
    if method not in METHODS:
        raise DesignError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    if not (ts > 0 and math.isfinite(ts)):
        raise DesignError("the sample period must be positive")
    A, B = model.linearise()
    lin = LinearModels.of(A, B, ts, delay=delay)
    u_max = model.u_max if u_max is None else float(u_max)
    full_scale = float(model.actuator["full_scale"]) if getattr(model, "actuator", None) else math.inf
    if u_max > full_scale:
        raise DesignError(
            f"u_max {u_max:g} exceeds the actuator's full scale {full_scale:g} (its output at the "
            "largest DAC code): the drive cannot deliver it; give at most that"
        )
    coulomb, friction_scale = _coulomb_friction(model)
    if angle_noise is None:
        angle_noise = float(model.sensors.get("theta_noise_std", 0.0))
    # a noisy angle sensor gets the noise design (docs/control.md "Under the paper's sensor noise")
    noisy = observer == "kalman" and angle_noise > 0
    if force_std is None:
        if model.actuator_kind == "vfd":
            force_std = DEFAULT_SPEED_NOISE
        else:
            force_std = max(NOISY_FORCE_NOISE if noisy else DEFAULT_FORCE_NOISE, coulomb)
    d = Design(
        model=model.name,
        method=method,
        K=np.zeros((1, 4)),
        discrete=method not in CONTINUOUS,
        ts=ts,
        delay=delay,
        A=A,
        B=B,
        Ad=lin.Ad,
        Bd=lin.Bd,
        u_max=u_max,
        actuator=dict(model.actuator),
        coulomb=coulomb,
    )
    if model.actuator_kind == "vfd":
        d.notes.append(
            f"actuator vfd: u is the commanded cart speed [m/s] (full scale "
            f"{model.actuator['full_scale']:g} m/s, lag {model.actuator['tau']:g} s)"
        )
    d.controllability = rank_report(ctrb(A, B))
    d.observability = rank_report(obsv(A, MEAS_C))
    d.open_loop = [complex(p) for p in np.linalg.eigvals(A)]
    if delay and not d.discrete:
        raise DesignError("a design for one sample of delay needs a discrete method (dlqr or dplace)")

    Rm = None
    if method in ("lqr", "dlqr"):
        d.Q, Rm = _weights(model, u_max, Q, R, coulomb, friction_scale, force_std, d.notes)
        d.R = float(Rm[0, 0])
    elif poles is None:
        raise DesignError(f"method {method} needs the desired closed-loop poles")
    else:
        d.poles_requested = parse_poles(poles)
    d.K = feedback_gain(method, lin, Q=d.Q, R=Rm, poles=d.poles_requested, poles_in_z=poles_in_z)
    d.closed_loop, d.closed_loop_z = closed_loop_poles(lin, d.K, d.discrete)
    if not d.discrete and max(abs(z) for z in d.closed_loop_z) >= 1:
        d.notes.append(f"WARNING: this continuous design is unstable when sampled at {ts * 1e3:g} ms")

    d.observer = design_observer(
        observer,
        model,
        lin.Ad,
        lin.Bd,
        force_std,
        angle_noise=angle_noise,
        bias_std=bias_std,
        angle_state_std=angle_state_std,
        poles_z=observer_poles_z,
        state_std=0.0 if noisy else DEFAULT_STATE_NOISE,
    )
    if catch_scale is None:
        # the catch decides on RUNNING's first estimate, which a noisy angle makes a guess: off (issue 23, item 3)
        catch_scale = 0.0 if model.actuator_kind == "vfd" or noisy else CATCH_SCALE
    d.catch = catch_gains(d.K, catch_scale)
    if noisy:
        d.start = noisy_start(angle_noise, force_std)
        d.notes.append(
            f"angle noise {angle_noise:g} rad: the noise design (Kalman force noise {force_std:g} {model.u_unit}, "
            f"held start over {d.start['capture_ticks']} ticks, the time-varying start for {KALMAN_START_TICKS} "
            "ticks, no catch: docs/control.md)"
        )
        # the lean's effect on the cart as a force: the linear model's cart acceleration per rad over its per N
        b_cart = float(np.asarray(B, dtype=float).reshape(-1)[1])
        reaction = (
            f" (here {abs(float(A[1, 2]) / b_cart):.3g} N of cart force per rad of lean)"
            if model.kind == "cart_pendulum" and b_cart != 0.0 and np.shape(A)[0] >= 3
            else ""
        )
        if force_std <= NOISY_FORCE_NOISE:
            d.notes.append(
                f"WARNING: the noise design reads theta from the cart's reaction to the modelled force{reaction}, so "
                "it holds only on a model whose cart mass, friction and drive gain are exact: on seed002 any one of "
                "them 0.1 % off makes it fall about 1-9 s after the release, without noise (docs/control.md, "
                '"Under the paper\'s noise"); on a real rig use the default design (theta_noise_std 0). The model '
                "tolerance after the reach sweep measures it on this model"
            )
        else:
            d.notes.append(
                f"the noise design with more force noise than its {NOISY_FORCE_NOISE:g} {model.u_unit}: more robust to "
                "a model error, less to the angle noise (docs/control.md, the trade-off table); the model tolerance "
                "after the reach sweep measures the first on this model"
            )
    if simulate:
        # a cart-pendulum runs the firmware's observer on quantised measurements; other models full state
        cart = model.kind == "cart_pendulum"
        d.saturation = simulate_recovery(
            model,
            d.K,
            theta0=theta0,
            ts=ts,
            u_max=u_max,
            observer=d.observer if cart else None,
            quantise=cart,
            delay=delay,
            soft_limit=params_by_name()["cart_soft_limit"].default if cart else None,
            brake_decel=stopping_params(d).get("brake_decel") if cart else None,
        )
    return d


def _coulomb_friction(model: Model) -> tuple[float, float]:
    """The cart's Coulomb friction [N] (a cart-pendulum's, else 0) and the factor on Bryson's R for it.

    The cart sticks while |u| < coulomb, so the loop limit-cycles with a state error of about coulomb/|K|.  Told
    of it, the design treats it as the force disturbance it is (the Kalman filter's input noise) and makes u
    cheaper by (1 N / coulomb)^2 in Bryson's R, which keeps that limit cycle the size a 1-N-friction rig would
    have (force actuators only; factor 1 otherwise).
    """
    coulomb = float(model.params.get("coulomb", 0.0) or 0.0) if model.kind == "cart_pendulum" else 0.0
    scale = (
        (DEFAULT_FORCE_NOISE / coulomb) ** 2
        if model.actuator_kind == "force" and coulomb > DEFAULT_FORCE_NOISE
        else 1.0
    )
    return coulomb, scale


def _weights(model: Model, u_max: float, Q, R, coulomb: float, friction_scale: float, force_std: float, notes: list):
    """The LQR weights: the given Q and R, or Bryson's rule on the model's rail (R scaled for Coulomb
    friction), noted in ``notes``; as checked (4, 4) and (1, 1) arrays (:func:`lqr_weights`)."""
    if Q is None and R is None:
        x_max = model.limits["x_max"]
        Q, R = bryson(x_max, u_max)
        notes.append(
            f"Q, R from Bryson's rule: x {x_max:g} m, xdot {BRYSON_MAX['xdot']:g} m/s, "
            f"theta {BRYSON_MAX['theta']:g} rad, thetadot {BRYSON_MAX['thetadot']:g} rad/s, "
            f"u {u_max:g} {model.u_unit}"
        )
        if friction_scale != 1.0:
            R = R * friction_scale
            notes.append(
                f"Coulomb friction {coulomb:g} N: R x (1 N / {coulomb:g} N)^2 = x {friction_scale:.3g} "
                f"and Kalman force noise {force_std:g} N, against its stick-slip limit cycle"
            )
    elif Q is None or R is None:
        raise DesignError("give both Q and R (or neither, for Bryson's rule)")
    return lqr_weights(Q, R, 4)
