"""State feedback u = -K x: the linear models a design works on and the gain by pole placement or LQR.

Methods (:data:`METHODS`):

* ``ackermann`` / ``bass-gura``  continuous pole placement, our own code
  (seed 000's K = (alpha - a) T^-1 with T = ctrb W), checked against place;
* ``place``  python-control's place (continuous);
* ``lqr``    continuous LQR;
* ``dlqr``   discrete LQR on the ZOH model at the sample period (the default);
* ``dplace`` discrete pole placement on the ZOH model (poles given in s are
  mapped by z = exp(s Ts), or given in z).

A design for one sample of computation delay (u computed at k is applied at k+1) works on the augmented
state (x, u_prev) (:func:`augment_delay`, in :class:`LinearModels`); its gain has five entries.
"""

from __future__ import annotations

import cmath
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from host import STATE_ORDER
from host.design.methods import CONTINUOUS, METHODS  # noqa: F401  (re-exported)
from host.design.poles import charpoly_real, check_poles, parse_poles, require_controllable, sort_poles
from host.errors import DesignError
from host.firmware.defs import TICK_S
from host.model.plant import ctrb


# Recommended design for the rig (documented in docs/reproduction.md):
# Bryson's rule: Q_ii = 1/max_i^2, R = 1/u_max^2.
# x is the model's rail half-travel (limits.x_max); the others are the design's own choices.
BRYSON_MAX = {"xdot": 1.0, "theta": 0.35, "thetadot": 1.0}


# ---- the linear models ---------------------------------------------------------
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
    """One sample of input delay: z = (x, u_prev), u_prev' = u.

    Parameters
    ----------
    Ad : (n, n) array_like
    Bd : (n, 1) array_like
        The discrete model.

    Returns
    -------
    Aa : (n + 1, n + 1) ndarray
    Ba : (n + 1, 1) ndarray
        z[k+1] = Aa z[k] + Ba u[k] with z = (x, u_prev).
    """
    Ad = np.asarray(Ad, float)
    n = Ad.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = Ad
    Aa[:n, n:] = np.asarray(Bd, float).reshape(n, -1)
    Ba = np.zeros((n + 1, 1))
    Ba[n, 0] = 1.0
    return Aa, Ba


@dataclass(frozen=True, eq=False)
class LinearModels:
    """The linear models one design works on, each computed once (:meth:`of`).

    Attributes
    ----------
    A, B : ndarray
        The continuous linearisation, (n, n) and (n, 1).
    Ad, Bd : ndarray
        Its ZOH discretisation at ``ts``.
    ts : float
        Sample period [s].
    Aa, Ba : ndarray or None
        With one sample of delay, :func:`augment_delay` of (Ad, Bd); else None.
    """

    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    ts: float
    Aa: np.ndarray | None = None
    Ba: np.ndarray | None = None

    @classmethod
    def of(cls, A, B, ts=TICK_S, delay=False) -> "LinearModels":
        """The models of the continuous (A, B) at sample period ``ts``, with the delay's if ``delay``."""
        A = np.asarray(A, float)
        B = np.asarray(B, float).reshape(A.shape[0], -1)
        Ad, Bd = c2d(A, B, ts)
        Aa, Ba = augment_delay(Ad, Bd) if delay else (None, None)
        return cls(A=A, B=B, Ad=Ad, Bd=Bd, ts=float(ts), Aa=Aa, Ba=Ba)

    @property
    def delay(self) -> bool:
        return self.Aa is not None

    @property
    def sampled(self):
        """(A, B) of the sampled loop a discrete gain closes: the delay's augmented model, or (Ad, Bd)."""
        return (self.Aa, self.Ba) if self.Aa is not None else (self.Ad, self.Bd)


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
    poles = check_poles(poles, n)
    require_controllable(A, B)
    a = np.poly(A)[1:]  # a1..an
    alpha = charpoly_real(poles)[1:]  # alpha1..alphan
    W = np.zeros((n, n))
    coeffs = list(a[::-1][1:]) + [1.0]  # a_{n-1}, ..., a1, 1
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
    poles = check_poles(poles, n)
    require_controllable(A, B)
    alpha = charpoly_real(poles)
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
    poles = check_poles(poles, A.shape[0])
    require_controllable(A, B)
    rounded = [complex(round(p.real, 9), round(p.imag, 9)) for p in poles]
    if B.shape[1] == 1 and len(set(rounded)) < len(rounded):
        raise DesignError(
            "control.place cannot place a repeated pole with one input "
            "(multiplicity exceeds rank(B) = 1); use the ackermann or bass-gura method"
        )
    import control  # python-control on first use: importing it takes ~1 s, which most commands need not pay

    try:
        return np.atleast_2d(control.place(A, B, poles))
    except Exception as e:  # scipy raises ValueError/LinAlgError with varied wording
        raise DesignError(f"control.place failed: {e}") from None


# ---- LQR ------------------------------------------------------------------------
def lqr_weights(Q, R, n):
    """The LQR weights as arrays, checked.

    Parameters
    ----------
    Q : (n,) or (n, n) array_like
        State weights (a vector is the diagonal).
    R : float or (1, 1) array_like
        Input weight.
    n : int
        Number of states.

    Returns
    -------
    Q : (n, n) ndarray
    R : (1, 1) ndarray

    Raises
    ------
    DesignError
        Q of the wrong size or not positive semi-definite, R not a positive number.
    """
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
    Q, R = lqr_weights(Q, R, A.shape[0])
    require_controllable(A, B)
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
    Q, R = lqr_weights(Q, R, Ad.shape[0])
    require_controllable(Ad, Bd, "(Ad, Bd)")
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
    return Q, 1.0 / u_max**2


# ---- the gain of a method ------------------------------------------------------------
def feedback_gain(method: str, lin: LinearModels, Q=None, R=None, poles=None, poles_in_z: bool = False):
    """K for one of :data:`METHODS` on the models ``lin`` (on the delay's augmented model if it has one).

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    lin : LinearModels
        The models; a continuous method uses (A, B), a discrete one :attr:`LinearModels.sampled`.
    Q : (n,) or (n, n) array_like, optional
        LQR state weights on the plant's n states (zero on a delay's u_prev).
    R : float, optional
        LQR input weight.
    poles : str or sequence of complex, optional
        The pole-placement methods' poles (s plane; for ``dplace`` mapped by z = exp(s ts) unless
        ``poles_in_z``; with a delay a fifth pole at z = 0 is added to four).
    poles_in_z : bool

    Returns
    -------
    K : (1, n) ndarray, or (1, n + 1) with a delay
    """
    if method == "lqr":
        return lqr(lin.A, lin.B, Q, R)
    if method == "dlqr":
        A, B = lin.sampled
        if lin.delay:
            Q, R = lqr_weights(Q, R, lin.A.shape[0])
            Qa = np.zeros((A.shape[0], A.shape[0]))
            Qa[: Q.shape[0], : Q.shape[0]] = Q
            Q = Qa
        return dlqr(A, B, Q, R)
    poles = parse_poles(poles)
    if method == "dplace":
        zp = poles if poles_in_z else [cmath.exp(p * lin.ts) for p in poles]
        if lin.delay and len(zp) == lin.A.shape[0]:
            zp = list(zp) + [0.0]
        A, B = lin.sampled
        return place(A, B, zp) if len(set(np.round(zp, 9))) == len(zp) else ackermann(A, B, zp)
    if method == "place":
        return place(lin.A, lin.B, poles)
    if method == "ackermann":
        return ackermann(lin.A, lin.B, poles)
    if method == "bass-gura":
        return bass_gura(lin.A, lin.B, poles)
    raise DesignError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")


def closed_loop_poles(lin: LinearModels, K, discrete: bool):
    """The loop's poles under u = -K x: the design's own (s plane, or z for a discrete gain) and the
    sampled loop's at ``lin.ts`` (z plane), each sorted (:func:`host.design.poles.sort_poles`)."""
    K = np.atleast_2d(np.asarray(K, float))
    if discrete:
        A, B = lin.sampled
        z = sort_poles(np.linalg.eigvals(A - B @ K))
        return z, z
    return (sort_poles(np.linalg.eigvals(lin.A - lin.B @ K)), sort_poles(np.linalg.eigvals(lin.Ad - lin.Bd @ K)))
