"""Gain and observer design for the pendulum firmware.

Everything here is in the firmware's state order (x, xdot, theta, thetadot),
SI units, u = -K x.  The firmware runs at TICK_S = 10 ms (core.h CORE_TICK_S), samples y = [x, theta]
and applies u in the same tick, with the observer in current-estimator form::

    e     = y - C x_bar - [0, d_bar]    # innovation; d = the angle-zero error (measured theta = theta + d)
    x_hat = x_bar + L e                 # L is 4x2 (params obs_l{row}{col})
    d_hat = d_bar + L_d e               # L_d = params obs_l40, obs_l41 (0: d not estimated)
    u     = sat(-K x_hat)
    x_bar = A x_hat + B u               # params obs_a{row}{col}, obs_b{row}; d_bar = d_hat

so the Kalman gain designed here is the *filter* gain L = P C' (C P C' + R)^-1
with P the steady-state a-priori covariance of the DARE (python-control's dlqe
returns the predictor gain A L and the same P).

Methods (``METHODS``):

* ``ackermann`` / ``bass-gura``  continuous pole placement, our own code
  (seed 000's K = (alpha - a) T^-1 with T = ctrb W), checked against place;
* ``place``  python-control's place (continuous);
* ``lqr``    continuous LQR;
* ``dlqr``   discrete LQR on the ZOH model at TICK_S (the default);
* ``dplace`` discrete pole placement on the ZOH model (poles given in s are
  mapped by z = exp(s Ts), or given in z with ``poles_in_z``).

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

import cmath
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from host import STATE_ORDER
from host.firmware.defs import TICK_S, core_defines
from host.model.dynamics import plant_derivative, rk4_step
from host.model.plant import MEAS_C, Model, ctrb, obsv, rank_report
from host.errors import DesignError




def _control():
    """python-control, imported on first use: it takes ~1 s, which every `pendulum` command
    (most of which design nothing) would otherwise pay at start-up."""
    import control
    return control


METHODS = ("dlqr", "lqr", "place", "ackermann", "bass-gura", "dplace")
CONTINUOUS = ("lqr", "place", "ackermann", "bass-gura")

# Recommended design for the rig (documented in docs/reproduction.md):
# Bryson's rule: Q_ii = 1/max_i^2, R = 1/u_max^2.
# x is the model's rail half-travel (limits.x_max); the others are the design's own choices.
BRYSON_MAX = {"xdot": 1.0, "theta": 0.35, "thetadot": 1.0}
DEFAULT_FORCE_NOISE = 1.0   # [N] std of the force disturbance the Kalman filter assumes
DEFAULT_SPEED_NOISE = 0.03  # [m/s] the same for a VFD: std of a disturbance on the speed command
DEFAULT_STATE_NOISE = 1e-4  # small white noise on every state (keeps the DARE well posed)
DEFAULT_BIAS_NOISE = 0.0    # [rad per tick] random walk of the angle-zero error d the observer estimates (0: no d)
# what `--bias-noise` needs for a +-1 count zero error (docs/control.md; costs robustness)
OFFSET_FREE_BIAS_NOISE = 1e-4
# The catch (firmware ctl_law): K_c = CATCH_SCALE (0, k_xdot, k_theta, k_thetadot) from RUNNING entry at
# |theta| >= CATCH["catch_theta_min"] until the pendulum stands over the cart, then the LQR towards a cart target
# that returns to x = 0 at return_rate.  Tuned on the simulated board for seed002 (docs/control.md, "The catch"):
# the LQR's own gains with the x term off (scale 1) recover most; 0.8, 1.25, 1.5, 2 a little less.  Force
# actuators only: a VFD design leaves the catch off.
CATCH_SCALE = 1.0
# The wide catch, for releases beyond the plain LQR's reach (|theta| >= catch_wide_theta at RUNNING entry):
# K_w = CATCH_SCALE * WIDE_CATCH_FACTORS * K elementwise (x, xdot, theta, thetadot), a stiff law that saturates
# from the first tick, brakes the cart before the rail end (the x factor is negative: a centring spring) and
# hands over to the LQR as the cart turns back.  The factors are tuned on the simulated board for seed002 by
# benchmarks/catch_tune.py (Nelder-Mead on the peak |x| of releases at 0.0536 rad with 30 N and 0.0405 rad
# with 10 N); docs/control.md, "The catch", has what they recover.  Rerun the tuner for another rig.
WIDE_CATCH_FACTORS = (-0.67, 0.568, 4.89, 0.893)
# catch_wide_theta: the factors' threshold is 0.035 rad, but a design writes the wide catch off (CATCH_OFF)
# until a sweep of every release below it passes on the design's own model (issue 19 item 3, not yet in
# `pendulum gains`); set it by hand (pendulum set ... catch_wide_theta 0.035) after such a check.
WIDE_CATCH_THETA = 0.035
CATCH = {"catch_theta_min": 0.02, "catch_wide_theta": 1.0, "catch_exit_theta": 0.005,
         "catch_exit_thetadot": 0.007, "catch_exit_xdot": 0.05, "catch_max_ticks": 300, "return_rate": 1.0 / 12.0}
CATCH_OFF = 1.0             # catch_theta_min, catch_wide_theta above any capture window: never catch



# ---- basic linear algebra helpers -----------------------------------------
def c2d(A, B, ts=TICK_S):
    """Zero-order-hold discretisation.

    Parameters
    ----------
    A : (n, n) array_like
        Continuous state matrix.
    B : (n, m) array_like
        Continuous input matrix (a vector is one column).
    ts : float
        Sample period [s] (default: the firmware's tick).

    Returns
    -------
    Ad : (n, n) ndarray
    Bd : (n, m) ndarray
        x[k+1] = Ad x[k] + Bd u[k] with u held over each period (the block matrix exponential).
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    n, m = A.shape[0], B.shape[1]
    blk = np.zeros((n + m, n + m))
    blk[:n, :n], blk[:n, n:] = A, B
    E = scipy.linalg.expm(blk * ts)
    return E[:n, :n], E[:n, n:]


def augment_delay(Ad, Bd):
    """One sample of input delay: z = (x, u_prev), u_prev' = u."""
    n = Ad.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = Ad
    Aa[:n, n:] = Bd
    Ba = np.zeros((n + 1, 1))
    Ba[n, 0] = 1.0
    return Aa, Ba


def parse_poles(text_or_list) -> list[complex]:
    """'-1+1.732j, -1-1.732j, -5, -5' -> list of complex."""
    if isinstance(text_or_list, str):
        items = [t for t in text_or_list.replace(";", ",").split(",") if t.strip()]
        try:
            return [complex(t.strip().replace(" ", "").replace("i", "j")) for t in items]
        except ValueError:
            raise DesignError(f"cannot read poles {text_or_list!r}: use e.g. '-1+1.732j,-1-1.732j,-5,-5'") from None
    return [complex(p) for p in text_or_list]


def _check_poles(poles, n, discrete=False):
    poles = [complex(p) for p in poles]
    if len(poles) != n:
        raise DesignError(f"need {n} poles, got {len(poles)}")
    for p in poles:
        if not (math.isfinite(p.real) and math.isfinite(p.imag)):
            raise DesignError(f"pole {p} is not finite")
    # complex poles must come in conjugate pairs
    rest = list(poles)
    while rest:
        p = rest.pop()
        if abs(p.imag) > 1e-12 * max(1.0, abs(p)):
            match = [q for q in rest if abs(q - p.conjugate()) <= 1e-9 * max(1.0, abs(p))]
            if not match:
                raise DesignError(f"complex pole {p} has no conjugate partner")
            rest.remove(match[0])
    return poles


def uncontrollable_modes(A, B, tol=1e-10) -> list[complex]:
    """Eigenvalues lambda of A with rank [A - lambda I, B] < n (PBH test).

    Better conditioned than the rank of the controllability matrix, which for
    a 10 ms ZOH model spans many orders of magnitude.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    n = A.shape[0]
    scale = max(1.0, np.linalg.norm(np.hstack([A, B]), 2))
    bad = []
    for lam in np.linalg.eigvals(A):
        M = np.hstack([A - lam * np.eye(n), B])
        if np.linalg.svd(M, compute_uv=False)[-1] < tol * scale:
            bad.append(complex(lam))
    return bad


def _require_controllable(A, B, what="(A, B)"):
    bad = uncontrollable_modes(A, B)
    if bad:
        modes = ", ".join(f"{complex(p):.4g}" for p in bad)
        raise DesignError(f"{what} is not controllable (uncontrollable mode(s) {modes}): "
                          "no gain can place all poles")


def _charpoly_real(poles):
    return np.real_if_close(np.poly(poles), tol=1e6).real


# ---- pole placement ---------------------------------------------------------
def bass_gura(A, B, poles):
    """Pole placement by the Bass-Gura formula (seed 000's form).

    Parameters
    ----------
    A : (n, n) array_like
        State matrix.
    B : (n,) or (n, 1) array_like
        Input matrix (single input).
    poles : sequence of complex
        The n desired closed-loop poles (complex ones in conjugate pairs).

    Returns
    -------
    K : (1, n) ndarray
        eig(A - B K) = poles.

    Raises
    ------
    DesignError
        Wrong number of poles, poles not in conjugate pairs, or (A, B) not controllable.

    Notes
    -----
    K = (alpha - a) T^-1 with T = ctrb(A, B) W, a the open-loop characteristic coefficients
    (a1..an of s^n + a1 s^(n-1) + ...), alpha the desired ones and W the upper-left Hankel matrix of
    (a_{n-1}, ..., a1, 1).
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1, 1)
    n = A.shape[0]
    poles = _check_poles(poles, n)
    _require_controllable(A, B)
    a = np.poly(A)[1:]                    # a1..an
    alpha = _charpoly_real(poles)[1:]     # alpha1..alphan
    W = np.zeros((n, n))
    coeffs = list(a[::-1][1:]) + [1.0]    # a_{n-1}, ..., a1, 1
    for i in range(n):
        for j in range(n - i):
            W[i, j] = coeffs[i + j]
    T = ctrb(A, B) @ W
    # (alpha - a) in the order (alpha_n - a_n, ..., alpha_1 - a_1)
    diff = (alpha - a)[::-1]
    return (diff @ np.linalg.inv(T)).reshape(1, n)


def ackermann(A, B, poles):
    """Pole placement by Ackermann's formula, K = [0 ... 0 1] ctrb(A, B)^-1 phi(A).

    Parameters
    ----------
    A : (n, n) array_like
        State matrix.
    B : (n,) or (n, 1) array_like
        Input matrix (single input).
    poles : sequence of complex
        The n desired closed-loop poles; repeated poles are allowed.

    Returns
    -------
    K : (1, n) ndarray
        eig(A - B K) = poles.

    Raises
    ------
    DesignError
        Wrong number of poles, poles not in conjugate pairs, or (A, B) not controllable.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1, 1)
    n = A.shape[0]
    poles = _check_poles(poles, n)
    _require_controllable(A, B)
    alpha = _charpoly_real(poles)
    phi = np.zeros_like(A)
    for c in alpha:
        phi = phi @ A + c * np.eye(n)
    en = np.zeros((1, n))
    en[0, -1] = 1.0
    return en @ np.linalg.solve(ctrb(A, B), phi)


def place(A, B, poles):
    """Pole placement by python-control's ``place`` (robust, Tits-Yang), failures as DesignError.

    Parameters
    ----------
    A : (n, n) array_like
        State matrix.
    B : (n, m) array_like
        Input matrix.
    poles : sequence of complex
        The n desired closed-loop poles; with one input none may repeat (use :func:`ackermann`).

    Returns
    -------
    K : (m, n) ndarray
        eig(A - B K) = poles.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    poles = _check_poles(poles, A.shape[0])
    _require_controllable(A, B)
    rounded = [complex(round(p.real, 9), round(p.imag, 9)) for p in poles]
    if B.shape[1] == 1 and len(set(rounded)) < len(rounded):
        raise DesignError("control.place cannot place a repeated pole with one input "
                          "(multiplicity exceeds rank(B) = 1); use the ackermann or bass-gura method")
    try:
        return np.atleast_2d(_control().place(A, B, poles))
    except Exception as e:  # scipy raises ValueError/LinAlgError with varied wording
        raise DesignError(f"control.place failed: {e}") from None


# ---- LQR ------------------------------------------------------------------------
def _qr(Q, R, n):
    Q = np.diag(np.asarray(Q, float)) if np.ndim(Q) == 1 else np.asarray(Q, float)
    R = np.atleast_2d(np.asarray(R, float))
    if Q.shape != (n, n):
        raise DesignError(f"Q must have {n} diagonal entries (or be {n}x{n})")
    if np.any(np.linalg.eigvalsh((Q + Q.T) / 2) < -1e-12):
        raise DesignError("Q must be positive semi-definite")
    if R.shape != (1, 1) or R[0, 0] <= 0:
        raise DesignError("R must be a positive number")
    return Q, R


def lqr(A, B, Q, R):
    """Continuous-time linear-quadratic regulator.

    Parameters
    ----------
    A : (n, n) array_like
        State matrix.
    B : (n, 1) array_like
        Input matrix.
    Q : (n,) or (n, n) array_like
        State weights (a vector is the diagonal); positive semi-definite.
    R : float
        Input weight, positive.

    Returns
    -------
    K : (1, n) ndarray
        The gain minimising the integral of x'Qx + u'Ru under u = -K x.

    Raises
    ------
    DesignError
        (A, B) not controllable, bad weights, or no stabilising solution of the Riccati equation.

    Notes
    -----
    K = R^-1 B' P with P the stabilising solution of A'P + PA - PBR^-1B'P + Q = 0
    (``scipy.linalg.solve_continuous_are``); tests check it against python-control's ``lqr``.
    """
    A, B = np.asarray(A, float), np.atleast_2d(np.asarray(B, float)).reshape(len(A), -1)
    Q, R = _qr(Q, R, A.shape[0])
    _require_controllable(A, B)
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise DesignError(f"LQR failed: {e}") from None
    return np.atleast_2d(np.linalg.solve(R, B.T @ P))


def dlqr(Ad, Bd, Q, R):
    """Discrete-time linear-quadratic regulator.

    Parameters
    ----------
    Ad : (n, n) array_like
        Discrete state matrix (e.g. from :func:`c2d`).
    Bd : (n, 1) array_like
        Discrete input matrix.
    Q : (n,) or (n, n) array_like
        State weights (a vector is the diagonal); positive semi-definite.
    R : float
        Input weight, positive.

    Returns
    -------
    K : (1, n) ndarray
        The gain minimising the sum of x'Qx + u'Ru under u[k] = -K x[k].

    Raises
    ------
    DesignError
        (Ad, Bd) not controllable, bad weights, or no stabilising solution of the Riccati equation.

    Notes
    -----
    K = (R + Bd'P Bd)^-1 Bd'P Ad with P the stabilising solution of the discrete algebraic Riccati
    equation (``scipy.linalg.solve_discrete_are``); tests check it against python-control's ``dlqr``.
    """
    Ad, Bd = np.asarray(Ad, float), np.atleast_2d(np.asarray(Bd, float)).reshape(len(Ad), -1)
    Q, R = _qr(Q, R, Ad.shape[0])
    _require_controllable(Ad, Bd, "(Ad, Bd)")
    try:
        P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise DesignError(f"discrete LQR failed: {e}") from None
    return np.atleast_2d(np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad))


def bryson(x_max: float, u_max: float, limits: dict | None = None):
    """Bryson's rule: Q_ii = 1 / (largest acceptable state_i)^2, R = 1 / u_max^2.

    Parameters
    ----------
    x_max : float
        Largest acceptable cart excursion [m] (the rail's half-travel).
    u_max : float
        Actuator limit [N].
    limits : dict, optional
        Overrides of :data:`BRYSON_MAX` by state name (xdot, theta, thetadot).

    Returns
    -------
    Q : (4,) ndarray
        Diagonal state weights in (x, xdot, theta, thetadot) order.
    R : float
        Input weight.
    """
    lim = {"x": float(x_max), **BRYSON_MAX, **(limits or {})}
    Q = np.array([1.0 / lim[s] ** 2 for s in STATE_ORDER])
    return Q, 1.0 / u_max ** 2


# ---- observers ----------------------------------------------------------------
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
    qx = model.sensors["x_m_per_count"]
    qt = model.sensors["theta_rad_per_count"]
    return np.diag([qx ** 2 / 12.0, qt ** 2 / 12.0])


def default_process_noise(Bd, force_std=DEFAULT_FORCE_NOISE, state_std=DEFAULT_STATE_NOISE):
    b = Bd.reshape(-1, 1)
    return force_std ** 2 * (b @ b.T) + state_std ** 2 * np.eye(b.shape[0])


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
    poles = _check_poles(poles, n)
    r = rank_report(obsv(Ad, C))
    if r["rank"] < n:
        raise DesignError(f"(A, C) is not observable (rank {r['rank']} < {n})")
    CA = C @ Ad
    try:
        Lt = _control().place(Ad.T, CA.T, poles)
    except Exception as e:
        raise DesignError(f"observer pole placement failed: {e}") from None
    return np.asarray(Lt).T


def observer_poles(Ad, C, L):
    """Poles of the estimation error of the current-estimator form."""
    n = Ad.shape[0]
    return np.linalg.eigvals(Ad @ (np.eye(n) - L @ C))


# ---- pole reports ----------------------------------------------------------------
def pole_info(p: complex, discrete: bool, ts=TICK_S) -> dict:
    p = complex(p)
    if discrete:
        z = p
        s = cmath.log(z) / ts if abs(z) > 0 else complex(-math.inf, 0)
    else:
        s = p
        z = cmath.exp(s * ts)
    wn = abs(s)
    zeta = (-s.real / wn) if wn > 0 and math.isfinite(wn) else 1.0
    return {"s": [s.real, s.imag], "z": [z.real, z.imag], "wn": wn, "zeta": zeta,
            "abs_z": abs(z)}


def sort_poles(p):
    return sorted((complex(x) for x in p), key=lambda c: (round(c.real, 9), round(c.imag, 9)))


# ---- simulation for the saturation check -------------------------------------
def simulate_recovery(model: Model, K, theta0=0.05, t_end=10.0, ts=TICK_S, substeps=10,
                      u_max=None, observer=None, quantise=True, delay=False):
    """Nonlinear recovery from theta(0) = theta0 under the sampled controller.

    With ``observer`` (dict with Ad, Bd, L) the controller runs the firmware's
    estimator on quantised y = [x, theta]; otherwise full state feedback.
    Returns peak |u| demanded (before saturation), peak |x|, peak |theta|,
    final |theta| and whether it stayed inside the model's limits.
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
        Ad, Bd, L = observer["A"], observer["B"].reshape(-1), observer["L"]
        L_bias = np.asarray(observer.get("L_bias", np.zeros(2)), float)
        # the firmware starts its estimate from the first measurement, the angle-zero error d from 0
        xbar = np.array([0.0, 0.0, 0.0, 0.0])
        dbar = 0.0
    peak_u = peak_x = peak_th = 0.0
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
        if abs(x[0]) > model.limits["x_max"] or abs(x[2]) > model.limits["theta_max"] \
                or not np.all(np.isfinite(x)):
            ok = False
            break
    return {"theta0": float(theta0), "peak_u_demand": peak_u, "u_max": u_max,
            "saturates": peak_u > u_max, "peak_x": peak_x, "peak_theta": peak_th,
            "final_theta": float(abs(x[2])), "final_x": float(abs(x[0])),
            "stayed_inside": ok and abs(x[2]) < 0.02 and abs(x[0]) < model.limits["x_max"],
            "t_end": t_end, "with_observer": observer is not None, "quantised": quantise}


# ---- the design record ---------------------------------------------------------
@dataclass
class Design:
    """A designed controller: state feedback u = -K x and the observer, with what the design checked.

    ``K`` is always a (1, n) array (n = 4 in (x, xdot, theta, thetadot) order, 5 with ``delay``);
    ``observer`` holds ``A``, ``B``, ``L`` in the firmware's current-estimator form.
    """
    model: str
    method: str
    K: np.ndarray                     # 1 x n (n = 4, or 5 with delay)
    discrete: bool
    ts: float = TICK_S
    delay: bool = False
    poles_requested: list | None = None
    Q: np.ndarray | None = None
    R: float | None = None
    A: np.ndarray | None = None       # continuous linearisation
    B: np.ndarray | None = None
    Ad: np.ndarray | None = None
    Bd: np.ndarray | None = None
    closed_loop: list = field(default_factory=list)       # the design's own poles (s or z)
    closed_loop_z: list = field(default_factory=list)     # sampled loop at ts, z plane
    observer: dict | None = None
    u_max: float | None = None        # the actuator limit the design used, in u's unit
    catch: dict | None = None         # the catch law's gains and hand-over settings (None: no catch)
    actuator: dict | None = None      # the model's [actuator] (kind, full_scale, ...)
    coulomb: float = 0.0              # the model's cart Coulomb friction [N] (force drives)
    saturation: dict | None = None
    controllability: dict | None = None
    observability: dict | None = None
    open_loop: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def state_order(self):
        return list(STATE_ORDER) + (["u_prev"] if self.delay else [])


def design(model: Model, method: str = "dlqr", poles=None, Q=None, R=None, ts: float = TICK_S,
           delay: bool = False, poles_in_z: bool = False, observer: str = "kalman",
           observer_poles_z=None, force_std: float | None = None, theta0: float = 0.04,
           u_max: float | None = None, simulate: bool = True, angle_noise: float | None = None,
           bias_std: float | None = None, catch_scale: float | None = None) -> Design:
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
        :data:`DEFAULT_FORCE_NOISE` N for a force actuator, :data:`DEFAULT_SPEED_NOISE` m/s for a VFD).
    angle_noise : float, optional
        Standard deviation [rad] of the angle sensor's noise beyond quantisation (+-a uniform is
        a / sqrt(3)), added to the Kalman measurement variance; default the model's
        ``sensors.theta_noise_std`` (0: quantisation only).
    bias_std : float, optional
        Kalman: random walk [rad per tick] of the angle-zero error d, which the observer then estimates
        as a fifth state (measured theta = theta + d, :func:`augment_bias`), so that a zero off by a
        count does not move the cart; 0 = no such state (default :data:`DEFAULT_BIAS_NOISE`; offset-free within
        10 s: :data:`OFFSET_FREE_BIAS_NOISE`).
    catch_scale : float, optional
        The catch gain K_c = catch_scale (0, k_xdot, k_theta, k_thetadot) the firmware runs from release
        until the pendulum stands over the cart, and the wide catch's K_w = catch_scale
        :data:`WIDE_CATCH_FACTORS` K for releases at ``catch_wide_theta`` and beyond, until the cart turns
        back (``Design.catch``, :data:`CATCH`); 0 = no catch. Default
        :data:`CATCH_SCALE` for a force actuator, 0 for a VFD.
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
    Ad, Bd = c2d(A, B, ts)
    u_max = model.u_max if u_max is None else float(u_max)
    full_scale = float(model.actuator["full_scale"]) if getattr(model, "actuator", None) else math.inf
    if u_max > full_scale:
        raise DesignError(f"u_max {u_max:g} exceeds the actuator's full scale {full_scale:g} (its output at the "
                          "largest DAC code): the drive cannot deliver it; give at most that")
    unit = model.u_unit
    # Coulomb friction on a force actuator (an identified rig's): the cart sticks while |u| < coulomb, so the
    # loop limit-cycles with a state error of about coulomb/|K|.  Told of it, the design treats it as the force
    # disturbance it is (the Kalman filter's input noise) and makes u cheaper by (1 N / coulomb)^2 in Bryson's R,
    # which keeps that limit cycle the size a 1-N-friction rig would have.
    coulomb = float(model.params.get("coulomb", 0.0) or 0.0) if model.kind == "cart_pendulum" else 0.0
    friction_scale = (DEFAULT_FORCE_NOISE / coulomb) ** 2 \
        if model.actuator_kind == "force" and coulomb > DEFAULT_FORCE_NOISE else 1.0
    if force_std is None:
        force_std = DEFAULT_SPEED_NOISE if model.actuator_kind == "vfd" else max(DEFAULT_FORCE_NOISE, coulomb)
    d = Design(model=model.name, method=method, K=np.zeros((1, 4)), discrete=method not in CONTINUOUS,
               ts=ts, delay=delay, A=A, B=B, Ad=Ad, Bd=Bd, u_max=u_max, actuator=dict(model.actuator),
               coulomb=coulomb)
    if model.actuator_kind == "vfd":
        d.notes.append(f"actuator vfd: u is the commanded cart speed [m/s] (full scale "
                       f"{model.actuator['full_scale']:g} m/s, lag {model.actuator['tau']:g} s)")
    d.controllability = rank_report(ctrb(A, B))
    d.observability = rank_report(obsv(A, MEAS_C))
    d.open_loop = [complex(p) for p in np.linalg.eigvals(A)]
    if delay and not d.discrete:
        raise DesignError("a design for one sample of delay needs a discrete method (dlqr or dplace)")

    if method in ("lqr", "dlqr"):
        if Q is None and R is None:
            x_max = model.limits["x_max"]
            Q, R = bryson(x_max, u_max)
            d.notes.append(f"Q, R from Bryson's rule: x {x_max:g} m, xdot {BRYSON_MAX['xdot']:g} m/s, "
                           f"theta {BRYSON_MAX['theta']:g} rad, thetadot {BRYSON_MAX['thetadot']:g} rad/s, "
                           f"u {u_max:g} {unit}")
            if friction_scale != 1.0:
                R = R * friction_scale
                d.notes.append(f"Coulomb friction {coulomb:g} N: R x (1 N / {coulomb:g} N)^2 = x {friction_scale:.3g} "
                               f"and Kalman force noise {force_std:g} N, against its stick-slip limit cycle")
        elif Q is None or R is None:
            raise DesignError("give both Q and R (or neither, for Bryson's rule)")
        Qm, Rm = _qr(Q, R, 4)
        d.Q, d.R = Qm, float(Rm[0, 0])
        if method == "lqr":
            d.K = lqr(A, B, Qm, Rm)
        elif delay:
            Aa, Ba = augment_delay(Ad, Bd)
            Qa = np.zeros((5, 5))
            Qa[:4, :4] = Qm
            d.K = dlqr(Aa, Ba, Qa, Rm)
        else:
            d.K = dlqr(Ad, Bd, Qm, Rm)
    else:
        if poles is None:
            raise DesignError(f"method {method} needs the desired closed-loop poles")
        poles = parse_poles(poles)
        d.poles_requested = poles
        if method == "dplace":
            zp = poles if poles_in_z else [cmath.exp(p * ts) for p in poles]
            if delay:
                zp = list(zp) + [0.0] if len(zp) == 4 else zp
                Aa, Ba = augment_delay(Ad, Bd)
                d.K = place(Aa, Ba, zp) if len(set(np.round(zp, 9))) == len(zp) else ackermann(Aa, Ba, zp)
            else:
                d.K = place(Ad, Bd, zp) if len(set(np.round(zp, 9))) == len(zp) else ackermann(Ad, Bd, zp)
        elif method == "place":
            d.K = place(A, B, poles)
        elif method == "ackermann":
            d.K = ackermann(A, B, poles)
        else:
            d.K = bass_gura(A, B, poles)

    # closed-loop poles: the design's own, and the sampled loop at ts
    if d.discrete:
        if delay:
            Aa, Ba = augment_delay(Ad, Bd)
            d.closed_loop = sort_poles(np.linalg.eigvals(Aa - Ba @ d.K))
        else:
            d.closed_loop = sort_poles(np.linalg.eigvals(Ad - Bd @ d.K))
        d.closed_loop_z = d.closed_loop
    else:
        d.closed_loop = sort_poles(np.linalg.eigvals(A - B @ d.K))
        d.closed_loop_z = sort_poles(np.linalg.eigvals(Ad - Bd @ d.K))
        if max(abs(z) for z in d.closed_loop_z) >= 1:
            d.notes.append(f"WARNING: this continuous design is unstable when sampled at {ts * 1e3:g} ms")

    # observer in the firmware's form
    if angle_noise is None:
        angle_noise = float(model.sensors.get("theta_noise_std", 0.0))
    if bias_std is None:
        bias_std = DEFAULT_BIAS_NOISE
    if not (angle_noise >= 0 and math.isfinite(angle_noise)):
        raise DesignError("the angle noise must be a finite standard deviation >= 0 [rad]")
    if not (bias_std >= 0 and math.isfinite(bias_std)):
        raise DesignError("the angle-zero error's random walk must be finite and >= 0 [rad per tick]")
    if observer == "kalman":
        Rv = quantisation_noise(model) + np.diag([0.0, angle_noise ** 2])
        Qw = default_process_noise(Bd, force_std)
        if bias_std > 0:
            Aa, Ba, Ca = augment_bias(Ad, Bd)
            Qa = np.zeros((5, 5))
            Qa[:4, :4] = Qw
            Qa[4, 4] = bias_std ** 2
            La, P = kalman_filter_gain(Aa, Ba, Ca, Qa, Rv)
            L, L_bias = La[:4], La[4]
        else:
            L, P = kalman_filter_gain(Ad, Bd, MEAS_C, Qw, Rv)
            L_bias = np.zeros(2)
        d.observer = {"kind": "kalman", "A": Ad, "B": Bd.reshape(-1), "L": L, "L_bias": L_bias,
                      "Rv": np.diag(Rv), "force_std": force_std, "state_std": DEFAULT_STATE_NOISE,
                      "angle_noise": angle_noise, "bias_std": bias_std}
    elif observer == "poles":
        if observer_poles_z is None:
            raise DesignError("a pole-placed observer needs its (z-plane) observer poles")
        zp = parse_poles(observer_poles_z)
        L = observer_place(Ad, MEAS_C, zp)
        d.observer = {"kind": "poles", "A": Ad, "B": Bd.reshape(-1), "L": L, "L_bias": np.zeros(2)}
    elif observer in (None, "none"):
        d.observer = None
    else:
        raise DesignError(f"unknown observer {observer!r} (kalman, poles, none)")
    if d.observer is not None:
        if np.any(d.observer["L_bias"] != 0):   # the error poles of the augmented (5-state) observer
            Aa, _, Ca = augment_bias(Ad, Bd)
            La = np.vstack([d.observer["L"], d.observer["L_bias"].reshape(1, 2)])
            d.observer["poles_z"] = sort_poles(observer_poles(Aa, Ca, La))
        else:
            d.observer["poles_z"] = sort_poles(observer_poles(Ad, MEAS_C, d.observer["L"]))

    if catch_scale is None:
        catch_scale = 0.0 if model.actuator_kind == "vfd" else CATCH_SCALE
    if not (catch_scale >= 0 and math.isfinite(catch_scale)):
        raise DesignError("the catch scale must be finite and >= 0")
    if catch_scale > 0 and d.K.shape[1] == 4:
        d.catch = {**CATCH, "scale": float(catch_scale), "kc_xdot": catch_scale * float(d.K[0, 1]),
                   "kc_theta": catch_scale * float(d.K[0, 2]), "kc_thetadot": catch_scale * float(d.K[0, 3])}
        d.catch.update({f"kw_{s}": catch_scale * f * float(k)
                        for s, f, k in zip(STATE_ORDER, WIDE_CATCH_FACTORS, d.K[0])})

    if simulate and model.kind == "cart_pendulum":
        d.saturation = simulate_recovery(model, d.K, theta0=theta0, ts=ts, u_max=u_max,
                                         observer=d.observer, delay=delay)
        if not d.discrete and max(abs(z) for z in d.closed_loop_z) >= 1:
            pass
    elif simulate:
        d.saturation = simulate_recovery(model, d.K, theta0=theta0, ts=ts, u_max=u_max,
                                         observer=None, quantise=False, delay=delay)
    return d


# A braking stop decelerates at this fraction of what u_max gives the model's cart (the rest is margin for
# the pendulum's reaction and a drive weaker than its model): the firmware's own (core.h).
BRAKE_FRACTION = core_defines()["CORE_BRAKE_FORCE_FRACTION"]


def stopping_params(d: "Design") -> dict:
    """The controlled stop's parameters from a design's model (docs/protocol.md "Stopping").

    ``drive_kind`` 1 for a VFD (u is a speed; braking commands 0 and the drive's own ramp stops the cart:
    ``brake_decel`` is the ramp, ``accel_max``, or full scale / (2 tau) without one), else 0 with
    ``cart_mass`` = 1 / b and ``brake_decel`` = BRAKE_FRACTION u_max b, b the model's cart acceleration per
    newton (B[1]); the firmware caps the deceleration at BRAKE_FRACTION u_max / cart_mass whatever u_max
    becomes, and sets its braking loop's gain from cart_mass. Empty when the design has no linear model.
    """
    if d.B is None or not d.u_max:
        return {}
    act = d.actuator or {}
    if act.get("kind") == "vfd":
        accel = float(act.get("accel_max", 0.0) or 0.0)
        decel = accel if accel > 0 else float(act["full_scale"]) / (2.0 * float(act["tau"]))
        return {"drive_kind": 1, "brake_decel": decel}
    b = abs(float(np.asarray(d.B, dtype=float).reshape(-1)[1]))
    if b == 0.0:
        return {}
    return {"drive_kind": 0, "brake_decel": BRAKE_FRACTION * float(d.u_max) * b, "cart_mass": 1.0 / b}


def firmware_params(d: Design) -> dict:
    """The design as firmware parameters (names of param_table.def -> values).

    Parameters
    ----------
    d : Design
        A design without delay (four gains).

    Returns
    -------
    dict
        ``k_x .. k_thetadot``, ``estimator``, ``u_max`` and ``u_full_scale`` (the actuator's output at DAC
        code 4095: newtons, or the full-scale speed in m/s for a VFD, so the firmware's u is in the model's
        unit) and, with an observer, ``obs_a*``, ``obs_b*``, ``obs_l*`` (``obs_l40``, ``obs_l41``: the
        angle-zero error's row, 0 without that state) and the catches' ``kc_*``, ``kw_*``, ``catch_*``,
        ``return_rate`` (without a catch only ``catch_theta_min`` = ``catch_wide_theta`` = :data:`CATCH_OFF`).

    Raises
    ------
    DesignError
        For a one-sample-delay design (five gains), which the firmware cannot run.
    """
    if d.delay or d.K.shape[1] != 4:
        raise DesignError("a one-sample-delay design has 5 gains; the firmware applies u in the "
                          "same tick and takes 4 (design without the delay to write a parameter file)")
    out = {"k_x": d.K[0, 0], "k_xdot": d.K[0, 1], "k_theta": d.K[0, 2], "k_thetadot": d.K[0, 3]}
    if d.catch is None:
        out["catch_theta_min"] = out["catch_wide_theta"] = CATCH_OFF
    else:
        out.update({k: v for k, v in d.catch.items() if k != "scale"})
    if d.actuator is not None:
        out["u_max"] = min(float(d.u_max), float(d.actuator["full_scale"]))
        out["u_full_scale"] = float(d.actuator["full_scale"])
        if d.actuator.get("kind", "force") == "force":
            # the firmware adds this to |u| while RUNNING: the drive's dead band and the cart's Coulomb friction
            out["u_comp"] = float(d.actuator.get("deadband", 0.0) or 0.0) + float(d.coulomb)
    out.update(stopping_params(d))
    if d.observer is None:
        out["estimator"] = 0
        return out
    out["estimator"] = 1
    A, B, L = d.observer["A"], d.observer["B"], d.observer["L"]
    for i in range(4):
        for j in range(4):
            out[f"obs_a{i}{j}"] = A[i, j]
    for i in range(4):
        out[f"obs_b{i}"] = B[i]
    for i in range(4):
        for j in range(2):
            out[f"obs_l{i}{j}"] = L[i, j]
    L_bias = d.observer.get("L_bias", np.zeros(2))
    for j in range(2):
        out[f"obs_l4{j}"] = L_bias[j]
    return {k: (float(v) if not isinstance(v, int) else v) for k, v in out.items()}
