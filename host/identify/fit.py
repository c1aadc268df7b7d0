"""Fitting the experiments: output-error least squares (``scipy.optimize.least_squares``) of the models in
:mod:`host.model.dynamics` to the measured sensors.

* :func:`fit_fall` -- fall tests: the equivalent point pendulum's length ``L = (I + m l^2)/(m l)`` and the
  pivot damping ``zeta = c / (I + m l^2)`` from ``L thdd = g sin(th) - cos(th) xdd - zeta L thd`` with the
  cart's measured acceleration as input (the pendulum's own equation; a point pendulum of length L is the
  same motion).
* :func:`fit_force` -- excitations of a force actuator with the pendulum held (the cart and pendulum move
  as one rigid load of mass M + m): full-scale acceleration ``a = F_fs/(M + m)``, dead band, viscous and
  Coulomb friction per unit mass.
* :func:`fit_vfd` -- excitations of a VFD: full-scale speed, lag tau and the ramp (largest acceleration).

Each simulates the model tick by tick with the logged command (held over the tick, RK4) from the first
sample and fits the parameters (and each experiment's initial velocity) to the measured angle or cart
position.  Uncertainties are one standard deviation from the Jacobian at the optimum (cov = s^2 (J'J)^-1,
residuals taken as white: quantisation is nearly so, so they are optimistic where the model is not exact).
A parameter the data do not pin down (its sigma larger than half its value and than a resolution floor, or a
singular direction) is marked not determined, with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from host.errors import IdentifyError
from host.firmware.defs import TICK_S
from host.identify.experiments import Experiment
from host.identify import kernels
from host.model.dynamics import pendulum_accel_given_cart, rk4_step

SUBSTEPS = 4


@dataclass
class Estimate:
    """One identified quantity: value and one-sigma uncertainty, or not determined (value None) and why."""

    name: str
    value: float | None
    sigma: float | None
    unit: str
    note: str = ""

    @property
    def determined(self) -> bool:
        return self.value is not None

    def text(self, digits: int = 4) -> str:
        if not self.determined:
            return f"not determined ({self.note})"
        s = f"{self.value:.{digits}g}"
        if self.sigma is not None and math.isfinite(self.sigma):
            s += f" ± {self.sigma:.2g}"
        return s + (f" {self.unit}" if self.unit else "") + (f"  ({self.note})" if self.note else "")

    def as_dict(self) -> dict:
        return {
            "value": self.value,
            "sigma": self.sigma,
            "unit": self.unit,
            "determined": self.determined,
            "note": self.note,
        }


@dataclass
class Series:
    """Measured and modelled signal of one experiment, for the report's fit quality and the plot."""

    experiment: Experiment
    signal: str  # 'theta' or 'x'
    t: np.ndarray
    measured: np.ndarray
    model: np.ndarray

    @property
    def fit_percent(self) -> float:
        """100 (1 - |y - y_model| / |y - mean y|): 100 is exact, 0 no better than the mean."""
        y, yh = self.measured, self.model
        den = np.linalg.norm(y - np.mean(y))
        return float(100.0 * (1.0 - np.linalg.norm(y - yh) / den)) if den > 0 else float("nan")

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean((self.measured - self.model) ** 2)))


@dataclass
class FitResult:
    what: str  # 'pendulum', 'force' or 'vfd'
    estimates: dict = field(default_factory=dict)
    series: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    raw: dict = field(default_factory=dict)  # the fitted parameter vector by name (model units)


def _covariance(res) -> np.ndarray:
    """s^2 (J'J)^-1 on the parameters the residuals depend on; a parameter without effect (a zero Jacobian
    column, e.g. a ramp never reached) or in a direction the data do not see gets infinite variance."""
    J = res.jac
    dof = max(1, J.shape[0] - J.shape[1])
    s2 = float(2.0 * res.cost / dof)
    norms = np.linalg.norm(J, axis=0)
    active = norms > 1e-9 * (norms.max() if norms.size else 1.0)
    cov = np.full((J.shape[1], J.shape[1]), np.inf)
    Ja = J[:, active] / norms[active]  # column-scaled: the conditioning is the model's, not the units'
    sv = np.linalg.svd(Ja, compute_uv=False)
    if sv.size and sv[-1] > 1e-10 * sv[0]:
        inv = np.linalg.inv(Ja.T @ Ja) / np.outer(norms[active], norms[active])
        cov[np.ix_(active, active)] = inv * s2
    return cov


def _estimate(name, value, sigma, unit, floor, relative=0.5, why="the data do not pin it down") -> Estimate:
    if not np.isfinite(sigma) or (sigma > relative * abs(value) and sigma > floor):
        return Estimate(name, None, None, unit, why)
    return Estimate(name, float(value), float(sigma), unit)


def _smooth_derivative(y: np.ndarray, deriv: int) -> np.ndarray:
    n = len(y)
    win = min(9, n - (1 - n % 2))
    if win < 5:
        return np.zeros(n)
    return savgol_filter(y, win, 3, deriv=deriv, delta=TICK_S, mode="interp")


# ---- fall tests ---------------------------------------------------------------------------------------
def _second_difference(x: np.ndarray) -> np.ndarray:
    """The cart's acceleration at each sample, (x[k+1] - 2 x[k] + x[k-1]) / T^2, unsmoothed (0 at the ends).
    The pendulum integrates it twice, so a count flip's +-1/T^2 spikes cancel within two ticks, while a
    smoothing filter rounds off every change of acceleration (a VFD's ramp starting and stopping) and the
    fall then reads the rounding as pivot damping (2-5 % of L on the ramp-limited VFD rig)."""
    a = np.zeros(len(x))
    if len(x) >= 3:
        a[1:-1] = (x[2:] - 2.0 * x[1:-1] + x[:-2]) / TICK_S**2
    return a


def _correlation_inflation(r: np.ndarray, lengths: list[int]) -> float:
    """How much a least-squares standard deviation understates the truth when the residuals are correlated:
    sqrt((1 + rho) / (1 - rho)) for an AR(1) sequence with lag-1 correlation rho (pooled over the
    experiments, never below 1).  The angle's quantisation error is a deterministic function of a slowly
    moving angle, far from white over a fall, and white-residual sigmas made a pivot damping look
    significant (2-4 sigma) on rigs that have none."""
    num = den = 0.0
    start = 0
    for n in lengths:
        seg = r[start : start + n] - np.mean(r[start : start + n])
        start += n
        num += float(np.dot(seg[1:], seg[:-1]))
        den += float(np.dot(seg, seg))
    rho = min(max(num / den, 0.0), 0.95) if den > 0 else 0.0
    return math.sqrt((1.0 + rho) / (1.0 - rho))


def _interval_mean(a: np.ndarray) -> np.ndarray:
    """The mean of a sampled signal over each tick [t_k, t_k+1] (trapezoid), the value a simulation that holds
    it over the tick must use: holding the sample at t_k instead delays it by half a tick, which in a fall
    with the cart accelerating (a released excitation) reads as pivot damping."""
    if len(a) < 2:
        return a
    return np.append(0.5 * (a[:-1] + a[1:]), a[-1])


def _simulate_fall_generic(L, zeta, th0, thd0, xdd, g):
    """theta per tick of a point pendulum of length L with pivot damping zeta, cart acceleration xdd: rk4_step
    of pendulum_accel_given_cart, the reference :func:`_simulate_fall` is checked against."""
    c_point = zeta * L * L  # the point pendulum's (m = 1, l = L, I = 0) pivot friction
    h = TICK_S / SUBSTEPS
    s = [th0, thd0]
    out = np.empty(len(xdd))
    for k, a in enumerate(xdd):
        out[k] = s[0]

        def f(z, a=a):
            return [z[1], pendulum_accel_given_cart(1.0, L, 0.0, g, c_point, z[0], z[1], a)]

        for _ in range(SUBSTEPS):
            s = rk4_step(f, s, h)
        if not (abs(s[0]) < 10.0):  # diverged (a bad trial parameter): hold it, the cost says the rest
            s = [math.copysign(10.0, s[0]), 0.0]
    return out


def _simulate_fall(L, zeta, th0, thd0, xdd, g):
    """:func:`_simulate_fall_generic` compiled (the fit calls it thousands of times): host.identify.kernels, the
    same operations in the same order, so bit for bit the same series (tests/test_identify.py checks it)."""
    return kernels.simulate_fall(L, zeta, th0, thd0, xdd, g, TICK_S, SUBSTEPS, _simulate_fall_generic)


def fit_fall(experiments: list[Experiment], g: float, L_guess: float | None = None) -> FitResult:
    """L and the pivot damping from one or more fall tests (shared), each with its own initial angle and rate.

    Parameters
    ----------
    experiments : list of Experiment
        Fall tests (``kind == 'fall'``).
    g : float
        Gravity [m/s^2] (the base model's): L = g / omega^2 is what the fall measures.
    L_guess : float, optional
        A starting value for L [m]; by default from the growth rate of |theta|.

    Returns
    -------
    FitResult
        Estimates ``L`` [m], ``omega`` [rad/s], ``zeta`` [1/s]; series of theta.
    """
    if not experiments:
        raise IdentifyError("no fall test given: the pendulum's length L needs at least one (pendulum excite fall)")
    xdds = [_interval_mean(_second_difference(e.x)) for e in experiments]
    if L_guess is None:
        rates = []
        for e in experiments:
            d = np.abs(e.theta - e.theta[0])
            sel = d > 4 * e.theta_count
            if np.sum(sel) >= 5:
                rates.append(np.polyfit(e.t[sel], np.log(d[sel]), 1)[0])
        lam = float(np.median(rates)) if rates else 1.0
        L_guess = g / max(lam, 0.1) ** 2
    q = experiments[0].theta_count

    def solve(free_zeta: bool):
        p0 = [L_guess] + ([0.0] if free_zeta else [])
        lo, hi = [0.01] + ([-5.0] if free_zeta else []), [1000.0] + ([50.0] if free_zeta else [])
        for e in experiments:
            p0 += [float(e.theta[0]), 0.0]
            lo += [-1.0, -5.0]
            hi += [1.0, 5.0]
        j = 1 + free_zeta

        def unpack(p):
            return p[0], (p[1] if free_zeta else 0.0), p[j:]

        def residuals(p):
            L, zeta, ic = unpack(p)
            return np.concatenate(
                [
                    (_simulate_fall(L, zeta, ic[2 * i], ic[2 * i + 1], xdd, g) - e.theta) / q
                    for i, (e, xdd) in enumerate(zip(experiments, xdds))
                ]
            )

        start = np.clip(p0, np.array(lo) + 1e-9, np.array(hi) - 1e-9)
        res = least_squares(residuals, start, bounds=(lo, hi), x_scale="jac", method="trf")
        sig = np.sqrt(np.abs(np.diag(_covariance(res)))) * _correlation_inflation(
            res.fun, [len(e.t) for e in experiments]
        )
        return res, unpack(res.x), sig

    res, (L, zeta, ic), sig = solve(True)
    r = FitResult("pendulum")
    zeta_est = _estimate(
        "zeta", zeta, sig[1], "1/s", floor=0.02, why="no pivot damping seen above the angle resolution; 0 used"
    )
    if not zeta_est.determined or abs(zeta) < 2 * sig[1]:
        # not distinguishable from none: fit without it, which pins L far better (the two trade off in a fall)
        res, (L, zeta, ic), sig = solve(False)
        if zeta_est.determined:
            zeta_est = Estimate("zeta", 0.0, zeta_est.sigma, "1/s", "not distinguishable from 0; fitted as 0")
    r.raw = {"L": float(L), "zeta": float(zeta)}
    sL = float(sig[0])
    r.estimates["L"] = _estimate("L", float(L), sL, "m", floor=0.0, relative=0.2)
    if r.estimates["L"].determined:
        w = math.sqrt(g / L)
        r.estimates["omega"] = Estimate("omega", w, 0.5 * w * sL / L, "rad/s", "sqrt(g/L)")
    r.estimates["zeta"] = zeta_est
    for i, (e, xdd) in enumerate(zip(experiments, xdds)):
        sim = _simulate_fall(L, zeta, ic[2 * i], ic[2 * i + 1], xdd, g)
        r.series.append(Series(e, "theta", e.t, e.theta, sim))
    return r


# ---- excitations -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class CartLaw:
    """A rigid cart's acceleration law with its parameters: ``law(n, xdot)`` for arrays (numpy).

    ``kind`` "force": ``a dz(n) - (beta xdot + gamma sign(xdot))``, ``p = (a, beta, gamma, delta)``;
    "vfd": ``clip((V n - xdot) / tau, +-amax)`` (no clip when amax <= 0), ``p = (V, tau, amax, 0)``.
    The compiled kernel (csrc/cart_kernel.c) implements the same two laws."""

    kind: str
    p: tuple[float, float, float, float]

    def __call__(self, n, xdot):
        if self.kind == "force":
            a, beta, gamma, delta = self.p
            return a * _drive_force(n, delta) - _cart_friction(beta, gamma, xdot)
        V, tau, amax, _ = self.p
        return _vfd_cart_accel(V * n, xdot, tau, amax)


def _simulate_cart(law: CartLaw, x, v, n, window: int):
    """:func:`_simulate_cart_generic` compiled (the actuator fit calls it twice per cost evaluation):
    host.identify.kernels, the same operations per window in the same order, so bit for bit the same series
    (tests/test_identify.py checks it)."""
    return kernels.simulate_cart(law, x, v, n, window, TICK_S, SUBSTEPS, _simulate_cart_generic)


def _simulate_cart_generic(deriv, x, v, n, window: int):
    """x per tick predicted from the measured state every ``window`` ticks (multiple shooting): a double
    integrator simulated open loop for seconds drifts with any error in speed, which makes one long
    simulation's cost too rough to fit; half-second predictions keep it smooth and still see the dynamics.

    The windows are independent, so they are integrated side by side as arrays (``deriv(u, xdot)`` takes
    arrays): the same RK4 steps as one window at a time, about twenty times faster in Python."""
    h = TICK_S / SUBSTEPS
    count = len(n)
    starts = np.arange(0, count, window)
    out = np.empty(count)
    pos = np.asarray(x, dtype=float)[starts].copy()
    vel = np.asarray(v, dtype=float)[starts].copy()
    cmd = np.asarray(n, dtype=float)
    for j in range(window):
        idx = starts + j
        live = idx < count
        if not live.any():
            break
        out[idx[live]] = pos[live]
        u = cmd[np.minimum(idx, count - 1)]
        for _ in range(SUBSTEPS):
            k1p, k1v = vel, deriv(u, vel)
            k2p, k2v = vel + 0.5 * h * k1v, deriv(u, vel + 0.5 * h * k1v)
            k3p, k3v = vel + 0.5 * h * k2v, deriv(u, vel + 0.5 * h * k2v)
            k4p, k4v = vel + h * k3v, deriv(u, vel + h * k3v)
            pos = pos + h / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
            vel = vel + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        blown = ~((np.abs(pos) < 100.0) & (np.abs(vel) < 100.0))
        if blown.any():
            pos = np.where(blown, np.copysign(100.0, pos), pos)
            vel = np.where(blown, 0.0, vel)
    return out


def _drive_force(n, deadband: float):
    """host.model.dynamics.drive_force for arrays: 0 inside the dead zone, n less it outside."""
    if deadband <= 0.0:
        return n
    return np.where(np.abs(n) <= deadband, 0.0, n - np.copysign(deadband, n))


def _cart_friction(b: float, coulomb: float, xdot):
    """host.model.dynamics.cart_friction for arrays (zero at rest)."""
    return b * xdot + coulomb * np.sign(xdot)


def _vfd_cart_accel(u, xdot, tau: float, accel_max: float):
    """host.model.dynamics.vfd_cart_accel for arrays."""
    a = (u - xdot) / tau
    return np.clip(a, -accel_max, accel_max) if accel_max > 0.0 else a


WINDOW_S = 0.5


def _predict(law: CartLaw, e, v, w):
    """The window predictions of x with each window's starting speed re-estimated (variable projection):
    the measured speed at a window's start (differentiated from quantised x) is off by ~1 mm/s, which over
    half a second is several counts; the prediction is affine in that speed to first order, so the best
    speed of each window follows in closed form from one more simulation with the speeds nudged."""
    eps = 1e-3
    x0 = _simulate_cart(law, e.x, v, e.n, w)
    sens = (_simulate_cart(law, e.x, v + eps, e.n, w) - x0) / eps
    r = x0 - e.x
    out = x0.copy()
    for a in range(0, len(r), w):
        s, rr = sens[a : a + w], r[a : a + w]
        den = float(s @ s)
        if den > 0:
            out[a : a + w] -= (float(s @ rr) / den) * s
    return out


def _fit_cart(experiments, make_law, p0, lo, hi, with_cost=False):
    """Shared actuator parameters fitted to x in counts, predicted WINDOW_S ahead from the measured state."""
    q = experiments[0].x_count
    w = max(2, int(round(WINDOW_S / TICK_S)))
    speeds = [_smooth_derivative(e.x, 1) for e in experiments]
    start = np.clip(np.array(p0, float), np.array(lo) + 1e-12, np.array(hi) - 1e-12)

    def residuals(p):
        law = make_law(p)
        return np.concatenate([(_predict(law, e, v, w) - e.x) / q for e, v in zip(experiments, speeds)])

    res = least_squares(residuals, start, bounds=(lo, hi), x_scale="jac", method="trf")
    cov = _covariance(res)
    law = make_law(res.x)
    series = [Series(e, "x", e.t, e.x, _predict(law, e, v, w)) for e, v in zip(experiments, speeds)]
    if with_cost:
        return res.x, np.sqrt(np.abs(np.diag(cov))), series, float(res.cost)
    return res.x, np.sqrt(np.abs(np.diag(cov))), series


def _regression(experiments, columns):
    """Least-squares start values: the smoothed acceleration regressed on the given columns."""
    rows, rhs = [], []
    for e in experiments:
        v = _smooth_derivative(e.x, 1)
        a = _smooth_derivative(e.x, 2)
        rows.append(np.column_stack([c(e, v) for c in columns]))
        rhs.append(a)
    sol, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return sol


def _check_excitations(experiments):
    if not experiments:
        raise IdentifyError("no excitation given: the actuator needs at least one (pendulum excite chirp|step|prbs)")


def fit_force(experiments: list[Experiment]) -> FitResult:
    """A force actuator from excitations with the pendulum held: the rigid cart's acceleration
    ``xdd = a dz(n) - beta xdot - gamma sign(xdot)`` with n the command (fraction of full scale) and dz its
    dead zone of half-width ``delta`` (fraction of full scale).

    Returns
    -------
    FitResult
        Estimates per unit mass: ``accel_full_scale`` a [m/s^2], ``viscous`` beta [1/s], ``coulomb``
        gamma [m/s^2] and ``deadband`` delta [fraction of full scale]; multiply by M + m for newtons
        (:func:`host.identify.build.identified_model`).
    """
    _check_excitations(experiments)
    a0, b0, c0 = _regression(experiments, [lambda e, v: e.n, lambda e, v: -v, lambda e, v: -np.sign(v)])
    p0 = [max(abs(a0), 0.1), max(b0, 0.0), max(c0, 0.0), 0.0]

    def make(p):
        a, beta, gamma, delta = (float(c) for c in p)
        return CartLaw("force", (a, beta, gamma, delta))

    p, s, series = _fit_cart(experiments, make, p0, [1e-3, 0.0, 0.0, 0.0], [1e3, 100.0, 100.0, 0.9])
    a, beta, gamma, delta = (float(v) for v in p)
    sa, sb, sc, sd = (float(v) for v in s)
    r = FitResult("force", series=series, raw={"a": a, "beta": beta, "gamma": gamma, "delta": delta})
    r.estimates["accel_full_scale"] = _estimate("accel_full_scale", a, sa, "m/s^2", 0.0, 0.2)
    r.estimates["viscous"] = _estimate(
        "viscous", beta, sb, "1/s", 0.01, why="the speeds reached do not separate it from the rest"
    )
    r.estimates["coulomb"] = _estimate(
        "coulomb", gamma, sc, "m/s^2", 0.005 * a, why="no speed reversals to separate it"
    )
    r.estimates["deadband"] = _estimate(
        "deadband", delta, sd, "of full scale", 0.002, why="the command never dwelt near zero"
    )
    return r


def fit_vfd(experiments: list[Experiment]) -> FitResult:
    """A VFD in speed mode: ``xdd = (V n - xdot)/tau``, at most ``accel_max`` (the ramp).

    Returns
    -------
    FitResult
        Estimates ``full_scale`` V [m/s], ``tau`` [s] and ``accel_max`` [m/s^2] (not determined when the
        drive never reached its ramp: then the model gets none).
    """
    _check_excitations(experiments)
    p1, p2 = _regression(experiments, [lambda e, v: e.n, lambda e, v: -v])
    tau0 = float(np.clip(1.0 / p2 if p2 > 0 else 0.1, 0.005, 5.0))
    V0 = float(np.clip(p1 * tau0, 0.01, 50.0))
    # the ramp as its inverse r = 1/accel_max, so 'no ramp' (r = 0) is inside the bounds
    p0 = [V0, tau0, 0.0]

    def make(p):
        V, tau, r = (float(c) for c in p)
        amax = 1.0 / r if r > 1e-9 else 0.0
        return CartLaw("vfd", (V, tau, amax, 0.0))

    # three starts: no ramp, a ramp at the largest acceleration seen and at half of it (from 'no ramp' the
    # cost is flat in the ramp wherever it is not reached, so a ramp that is reached would not be found from there)
    peak_acc = max(float(np.max(np.abs(_smooth_derivative(e.x, 2)))) for e in experiments)
    fits = [
        _fit_cart(experiments, make, start, [1e-3, 1e-3, 0.0], [100.0, 10.0, 10.0], with_cost=True)
        for start in (p0, [V0, tau0, 1.0 / max(peak_acc, 0.1)], [V0, tau0, 2.0 / max(peak_acc, 0.1)])
    ]
    p, s, series, _ = min(fits, key=lambda f: f[3])
    V, tau, r_inv = (float(v) for v in p)
    sV, st, sr = (float(v) for v in s)
    res = FitResult("vfd", series=series, raw={"V": V, "tau": tau, "r": r_inv})
    res.estimates["full_scale"] = _estimate("full_scale", V, sV, "m/s", 0.0, 0.2)
    res.estimates["tau"] = _estimate("tau", tau, st, "s", 0.0, 0.3)
    if r_inv > 1e-9 and np.isfinite(sr) and sr < 0.3 * r_inv:
        amax = 1.0 / r_inv
        res.estimates["accel_max"] = Estimate("accel_max", amax, amax * sr / r_inv, "m/s^2")
    else:
        res.estimates["accel_max"] = Estimate(
            "accel_max",
            None,
            None,
            "m/s^2",
            f"the drive never reached a ramp; accelerations up to {peak_acc:.2g} m/s^2 followed the lag",
        )
    return res
