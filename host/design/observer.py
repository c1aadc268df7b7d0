"""The observer the firmware runs, in current-estimator form::

    e     = y - C x_bar - [0, d_bar]    # innovation; d = the angle-zero error (measured theta = theta + d)
    x_hat = x_bar + L e                 # L is 4x2 (params obs_l{row}{col})
    d_hat = d_bar + L_d e               # L_d = params obs_l40, obs_l41 (0: d not estimated)
    u     = sat(-K x_hat)
    x_bar = A x_hat + B u               # params obs_a{row}{col}, obs_b{row}; d_bar = d_hat

with y = [x, theta] sampled in the tick that applies u.  The Kalman gain designed here is the *filter* gain
L = P C' (C P C' + R)^-1 with P the steady-state a-priori covariance of the DARE (python-control's dlqe
returns the predictor gain A L and the same P).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from host.design.poles import check_poles, parse_poles, sort_poles
from host.errors import DesignError
from host.model.plant import MEAS_C, Model, obsv, rank_report

DEFAULT_FORCE_NOISE = 1.0  # [N] std of the force disturbance the Kalman filter assumes
DEFAULT_SPEED_NOISE = 0.03  # [m/s] the same for a VFD: std of a disturbance on the speed command
DEFAULT_STATE_NOISE = 1e-4  # small white noise on every state (keeps the DARE well posed)
# Kalman process noise added on the angle states of a force drive's design, (theta [rad], thetadot [rad/s]) std per
# tick: the filter then trusts the measured angle over its model's pendulum, and the design holds pendulums far from
# its model's length. With 1e-4 (the state noise alone) Table I's design falls at L <= 1.5 m, where the real rig
# probably is (L about 1.2 m); 3e-3, 2e-3 holds L 1.0-6 m at 30 N with the drive +-20 % but its steady cart limit cycle
# (peak |x| 0.119 m on the benchmark) misses Table I's 0.07 m target, so the default adds none yet (issue 20 item 4;
# benchmarks/default_frontier.py). A VFD design adds none.
DEFAULT_ANGLE_STATE_NOISE = (0.0, 0.0)
DEFAULT_BIAS_NOISE = 0.0  # [rad per tick] random walk of the angle-zero error d the observer estimates (0: no d)
# what `--bias-noise` needs for a +-1 count zero error (docs/control.md; costs robustness)
OFFSET_FREE_BIAS_NOISE = 1e-4
# The noise design (a model with an angle noise, docs/control.md "Under the paper's sensor noise"): the Kalman filter
# near the sensor-only optimum, which infers theta from the cart's precise encoder through the model (a force noise
# of NOISY_FORCE_NOISE N; 1e-4 N and above let the angle's noise through), started from a held pendulum and run
# with its own time-varying gains for KALMAN_START_TICKS ticks (the firmware's kf_start_ticks), the hand holding
# the pendulum HELD_START_TICKS ticks in ARMED (capture_ticks: the held mean's samples).
NOISY_FORCE_NOISE = 1e-5
KALMAN_START_TICKS = 1000
HELD_START_TICKS = 200


def noisy_start(angle_noise: float, force_std: float) -> dict:
    """The firmware parameters of the noise design's start (param_table.def 7, 73, 100-102): the held start, the
    hold's length, and the time-varying start's recursion told the same noises as the steady filter."""
    return {
        "held_start": 1,
        "capture_ticks": HELD_START_TICKS,
        "kf_start_ticks": KALMAN_START_TICKS,
        "kf_theta_noise_std": float(angle_noise),
        "kf_force_std": float(force_std),
    }


@dataclass(frozen=True, eq=False)
class Observer:
    """The firmware's estimator: its model, its gains and (for a Kalman filter) the noise it was designed for.

    Attributes
    ----------
    kind : {'kalman', 'poles'}
        A steady-state Kalman filter, or placed error poles.
    A : (4, 4) ndarray
        The estimator's model (the ZOH model at the sample period): x_bar = A x_hat + B u.
    B : (4,) ndarray
    L : (4, 2) ndarray
        The filter gain on the innovation of y = [x, theta].
    L_bias : (2,) ndarray
        The angle-zero error's row of the gain (zero when d is not estimated).
    poles_z : list of complex
        The estimation error's poles (z plane; those of the 5-state observer when d is estimated), sorted.
    Rv : (2,) ndarray or None
        Kalman: the measurement variances (quantisation q^2/12 plus the angle noise's square).
    force_std, state_std, angle_noise, bias_std : float or None
        Kalman: the process noise on u (u's unit) and on every state, the angle sensor's noise [rad], the
        random walk of d [rad per tick].
    angle_state_std : (float, float) or None
        Kalman: the process noise added on theta [rad] and thetadot [rad/s] per tick.
    """

    kind: str
    A: np.ndarray
    B: np.ndarray
    L: np.ndarray
    L_bias: np.ndarray
    poles_z: list
    Rv: np.ndarray | None = None
    force_std: float | None = None
    state_std: float | None = None
    angle_noise: float | None = None
    bias_std: float | None = None
    angle_state_std: tuple | None = None

    def __post_init__(self):
        A = np.asarray(self.A, float)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", np.asarray(self.B, float).reshape(-1))
        object.__setattr__(self, "L", np.asarray(self.L, float).reshape(A.shape[0], -1))
        object.__setattr__(self, "L_bias", np.asarray(self.L_bias, float).reshape(-1))


def kalman_filter_gain(Ad, Bd, C, Qw, Rv):
    """Steady-state Kalman gain in current-estimator (filter) form, as the firmware runs it.

    Parameters
    ----------
    Ad, Bd : ndarray
        Discrete model x[k+1] = Ad x[k] + Bd u[k] + w[k] (Bd is not used by the gain).
    C : (p, n) ndarray
        Measurement matrix (the firmware's y = [x, theta]: :data:`host.model.plant.MEAS_C`).
    Qw : (n, n) ndarray
        Process noise covariance of w.
    Rv : (p, p) ndarray
        Measurement noise covariance.

    Returns
    -------
    L : (n, p) ndarray
        The filter gain L = P C' (C P C' + Rv)^-1 (x_hat = x_bar + L (y - C x_bar)).
    P : (n, n) ndarray
        The a-priori error covariance, the stabilising solution of the DARE.
    """
    try:
        P = scipy.linalg.solve_discrete_are(Ad.T, C.T, Qw, Rv)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise DesignError(f"Kalman DARE failed: {e}") from None
    L = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rv)
    return L, P


def quantisation_noise(model: Model):
    """(2, 2) covariance of the sensors' quantisation, q^2 / 12 for x and theta."""
    qx = model.sensors["x_m_per_count"]
    qt = model.sensors["theta_rad_per_count"]
    return np.diag([qx**2 / 12.0, qt**2 / 12.0])


def default_process_noise(Bd, force_std=DEFAULT_FORCE_NOISE, state_std=DEFAULT_STATE_NOISE):
    """Process noise covariance: ``force_std`` on the input (through Bd) plus ``state_std`` on every state."""
    b = Bd.reshape(-1, 1)
    return force_std**2 * (b @ b.T) + state_std**2 * np.eye(b.shape[0])


def augment_bias(Ad, Bd, C=MEAS_C):
    """The model with a constant angle-zero error d as a fifth state: measured theta = theta + d, d' = d.

    Parameters
    ----------
    Ad, Bd : ndarray
        The discrete (4-state) model.
    C : (2, 4) ndarray
        Measurement matrix, y = [x, theta].

    Returns
    -------
    Aa : (5, 5) ndarray
    Ba : (5, 1) ndarray
    Ca : (2, 5) ndarray
        The augmented model; the state is (x, xdot, theta, thetadot, d).
    """
    n = Ad.shape[0]
    Aa = np.eye(n + 1)
    Aa[:n, :n] = Ad
    Ba = np.zeros((n + 1, 1))
    Ba[:n, 0] = np.asarray(Bd).reshape(-1)
    Ca = np.zeros((C.shape[0], n + 1))
    Ca[:, :n] = C
    Ca[1, n] = 1.0
    return Aa, Ba, Ca


def observer_place(Ad, C, poles):
    """Current-estimator gain L with eig(Ad - L C Ad) = poles (z plane)."""
    n = Ad.shape[0]
    poles = check_poles(poles, n)
    r = rank_report(obsv(Ad, C))
    if r["rank"] < n:
        raise DesignError(f"(A, C) is not observable (rank {r['rank']} < {n})")
    CA = C @ Ad
    import control  # python-control on first use: importing it takes ~1 s, which most commands need not pay

    try:
        Lt = control.place(Ad.T, CA.T, poles)
    except Exception as e:
        raise DesignError(f"observer pole placement failed: {e}") from None
    return np.asarray(Lt).T


def observer_poles(Ad, C, L):
    """Poles of the estimation error of the current-estimator form."""
    n = Ad.shape[0]
    return np.linalg.eigvals(Ad @ (np.eye(n) - L @ C))


def _error_poles(Ad, Bd, L, L_bias) -> list[complex]:
    """The estimation error's poles, of the augmented (5-state) observer when d is estimated."""
    if np.any(L_bias != 0):
        Aa, _, Ca = augment_bias(Ad, Bd)
        return sort_poles(observer_poles(Aa, Ca, np.vstack([L, L_bias.reshape(1, 2)])))
    return sort_poles(observer_poles(Ad, MEAS_C, L))


def design_observer(
    kind: str | None,
    model: Model,
    Ad,
    Bd,
    force_std: float,
    angle_noise: float | None = None,
    bias_std: float | None = None,
    angle_state_std=None,
    poles_z=None,
    state_std: float = DEFAULT_STATE_NOISE,
) -> Observer | None:
    """The firmware's estimator for ``model`` on its discrete model (Ad, Bd).

    Parameters
    ----------
    kind : {'kalman', 'poles', 'none', None}
        The steady-state Kalman filter, placed z-plane poles ``poles_z``, or no observer (None).
    model : Model
        The plant (its sensors' quantisation and angle noise, its actuator's kind).
    Ad : (4, 4) ndarray
    Bd : (4, 1) ndarray
        The ZOH model at the sample period.
    force_std : float
        Kalman: std of a disturbance on u, in u's unit.
    angle_noise : float, optional
        Kalman: std [rad] of the angle sensor's noise beyond quantisation; the model's
        ``sensors.theta_noise_std`` by default.
    bias_std : float, optional
        Kalman: random walk [rad per tick] of the angle-zero error d, then estimated as a fifth state
        (:func:`augment_bias`); 0 = no such state (default :data:`DEFAULT_BIAS_NOISE`).
    angle_state_std : (float, float), optional
        Kalman: process noise on theta [rad] and thetadot [rad/s] per tick; default
        :data:`DEFAULT_ANGLE_STATE_NOISE` for a force actuator, (0, 0) for a VFD.
    poles_z : str or sequence of complex, optional
        The observer's z-plane poles for ``kind='poles'``.
    state_std : float
        Kalman: std of a small white noise on every state per tick (:data:`DEFAULT_STATE_NOISE`; the noise design
        0, as the firmware's time-varying start, whose recursion has none, so that its limit is this filter).

    Returns
    -------
    Observer or None

    Raises
    ------
    DesignError
        Noise that is not a finite std >= 0, an unknown kind, a pole-placed observer without poles.
    """
    if angle_noise is None:
        angle_noise = float(model.sensors.get("theta_noise_std", 0.0))
    if bias_std is None:
        bias_std = DEFAULT_BIAS_NOISE
    if angle_state_std is None:
        angle_state_std = (0.0, 0.0) if model.actuator_kind == "vfd" else DEFAULT_ANGLE_STATE_NOISE
    angle_state_std = tuple(float(v) for v in angle_state_std)
    if len(angle_state_std) != 2 or not all(v >= 0 and math.isfinite(v) for v in angle_state_std):
        raise DesignError(
            "the angle states' noise must be two finite standard deviations >= 0 "
            "(theta [rad], thetadot [rad/s] per tick)"
        )
    if not (angle_noise >= 0 and math.isfinite(angle_noise)):
        raise DesignError("the angle noise must be a finite standard deviation >= 0 [rad]")
    if force_std is not None and not (force_std >= 0 and math.isfinite(force_std)):
        raise DesignError(
            f"the Kalman force noise (--force-noise) must be a finite standard deviation >= 0, not {force_std:g}"
        )
    if not (bias_std >= 0 and math.isfinite(bias_std)):
        raise DesignError("the angle-zero error's random walk must be finite and >= 0 [rad per tick]")
    if kind in (None, "none"):
        return None
    if kind == "kalman":
        Rv = quantisation_noise(model) + np.diag([0.0, angle_noise**2])
        Qw = default_process_noise(Bd, force_std, state_std)
        Qw = Qw + np.diag([0.0, 0.0, angle_state_std[0] ** 2, angle_state_std[1] ** 2])
        if bias_std > 0:
            Aa, Ba, Ca = augment_bias(Ad, Bd)
            Qa = np.zeros((5, 5))
            Qa[:4, :4] = Qw
            Qa[4, 4] = bias_std**2
            La, _ = kalman_filter_gain(Aa, Ba, Ca, Qa, Rv)
            L, L_bias = La[:4], La[4]
        else:
            L, _ = kalman_filter_gain(Ad, Bd, MEAS_C, Qw, Rv)
            L_bias = np.zeros(2)
        return Observer(
            kind="kalman",
            A=Ad,
            B=Bd,
            L=L,
            L_bias=L_bias,
            poles_z=_error_poles(Ad, Bd, L, L_bias),
            Rv=np.diag(Rv),
            force_std=force_std,
            state_std=state_std,
            angle_noise=angle_noise,
            bias_std=bias_std,
            angle_state_std=angle_state_std,
        )
    if kind == "poles":
        if poles_z is None:
            raise DesignError("a pole-placed observer needs its (z-plane) observer poles")
        L = observer_place(Ad, MEAS_C, parse_poles(poles_z))
        L_bias = np.zeros(2)
        return Observer(kind="poles", A=Ad, B=Bd, L=L, L_bias=L_bias, poles_z=_error_poles(Ad, Bd, L, L_bias))
    raise DesignError(f"unknown observer {kind!r} (kalman, poles, none)")
