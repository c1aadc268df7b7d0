"""How well a model predicts a closed-loop run: the logged command replayed through the model.

The upright pendulum is unstable, so a replay from the first sample alone diverges within seconds for any
model short of perfect; what a controller needs is the short-term prediction.  So the replay restarts from the
firmware's estimate (x_hat, the state its control law used) every ``horizon`` seconds and predicts the
measured x and theta over that horizon with the command the board actually sent (the DAC code's fraction of
full scale times the model's full scale, held over each tick).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.errors import IdentifyError
from host.firmware.defs import TICK_S
from host.identify.experiments import Experiment
from host.identify.fit import Series
from host.model.dynamics import plant_derivative, rk4_step
from host.model.plant import Model

SUBSTEPS = 4


@dataclass
class Validation:
    experiment: Experiment
    horizon: float
    theta: Series
    x: Series

    def as_dict(self) -> dict:
        return {
            "log": self.experiment.path,
            "horizon_s": self.horizon,
            "seconds": self.experiment.duration,
            "theta_rms_error": self.theta.rms,
            "theta_fit_percent": self.theta.fit_percent,
            "x_rms_error": self.x.rms,
            "x_fit_percent": self.x.fit_percent,
        }


def replay(model: Model, e: Experiment, horizon: float = 1.0) -> Validation:
    """Predict the closed-loop log ``e`` (``kind == 'closed_loop'``) ``horizon`` seconds at a time.

    Parameters
    ----------
    model : Model
        A ``cart_pendulum`` model of either actuator kind.
    e : Experiment
        RUNNING rows of a log (:func:`host.identify.experiments.load` with ``want='closed_loop'``).
    horizon : float
        Seconds predicted from each restart.

    Returns
    -------
    Validation
        The measured and predicted theta and x (fit percentages and RMS errors).
    """
    if model.kind != "cart_pendulum":
        raise IdentifyError(f"model {model.name!r} is {model.kind}: validate needs a physical model")
    if e.duration < 2 * horizon:
        raise IdentifyError(
            f"{e.path}: {e.duration:.1f} s of closed loop is too short to validate "
            f"{horizon:g}-s predictions (need {2 * horizon:g} s)"
        )
    w = max(1, int(round(horizon / TICK_S)))
    drive = e.n * float(model.actuator["full_scale"])
    h = TICK_S / SUBSTEPS
    pred = np.empty((len(drive), 4))
    s = [0.0] * 4
    estimate = e.estimate
    assert estimate is not None  # a closed_loop load carries the firmware's estimates
    for k, u in enumerate(drive):
        if k % w == 0:
            s = [float(v) for v in estimate[k]]
        pred[k] = s

        def f(z, u=u):
            return plant_derivative(model.params, model.actuator, z, u)

        for _ in range(SUBSTEPS):
            s = rk4_step(f, s, h)
        if not all(abs(v) < 1e3 for v in s):
            s = [float("nan")] * 4
    pred = np.nan_to_num(pred, nan=1e3)
    return Validation(e, horizon, Series(e, "theta", e.t, e.theta, pred[:, 2]), Series(e, "x", e.t, e.x, pred[:, 0]))


def default_horizon(model: Model) -> float:
    """The prediction horizon [s] for ``model``: 1.5 / omega, omega = sqrt(g / L) its unstable mode's rate
    (over that the mode grows e^1.5 = 4.5 times: long enough to tell a wrong L, short enough that the
    restart's state error does not swamp it), within [0.2, 1.0] s. 1 s fits seed 002 (L 5.5 m); on a 0.3 m
    pendulum 1 s is 5.7 e-foldings and any prediction diverges."""
    return horizon_for_omega((model.params["g"] / model.effective_length()) ** 0.5)


def horizon_for_omega(omega: float) -> float:
    """:func:`default_horizon` for a measured omega [rad/s]: 1.5 / omega within [0.2, 1.0] s."""
    return min(max(1.5 / omega, 0.2), 1.0)


# The verdict's thresholds: a prediction is good where its error is that of the sensors, or it explains most
# of the signal. theta in a good loop stays within a few counts, where fit % is noise; so theta is judged by
# its RMS error against the sensor's own: one count, or three times the sample-to-sample noise the log shows
# (std(diff theta) / sqrt 2: a slow signal's differences are its noise), whichever is larger - the restarts
# begin from an estimate that carries that noise, and over the horizon it grows.
THETA_ERROR_COUNTS = 1.0  # theta's RMS error at most one count ...
THETA_ERROR_NOISE = 3.0  # ... or three times the log's noise
X_FIT_PERCENT = 50.0  # x's prediction explains at least half of the motion ...
X_ERROR_COUNTS = 20.0  # ... or its RMS error is within 20 cart counts (1 mm at 5e-5 m per count): a quiet
# loop's x moves little, and 5 mm let a 5.5 m force model pass a 1 m VFD's run


def verdict(v: Validation) -> tuple[bool, list[str]]:
    """Whether the model predicts the run well enough to trust a design made from it, and why not."""
    why = []
    q = v.experiment.theta_count
    noise = float(np.std(np.diff(v.experiment.theta)) / np.sqrt(2.0)) if len(v.experiment.theta) > 2 else 0.0
    bound = max(THETA_ERROR_COUNTS * q, THETA_ERROR_NOISE * noise)
    if not v.theta.rms <= bound:
        why.append(
            f"theta's prediction error {v.theta.rms:.3g} rad RMS exceeds the sensor's {bound:.3g} rad (one "
            f"count {q:.3g}, or 3 x the log's noise {noise:.3g})"
        )
    x_bound = X_ERROR_COUNTS * v.experiment.x_count
    if not (v.x.fit_percent >= X_FIT_PERCENT or v.x.rms <= x_bound):
        why.append(
            f"x's prediction explains {v.x.fit_percent:.0f} % (< {X_FIT_PERCENT:g} %) with "
            f"{v.x.rms * 1000:.2f} mm RMS error (> {x_bound * 1000:.2g} mm, {X_ERROR_COUNTS:g} counts)"
        )
    return not why, why
