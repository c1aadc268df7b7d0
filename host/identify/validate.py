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
        return {"log": self.experiment.path, "horizon_s": self.horizon, "seconds": self.experiment.duration,
                "theta_rms_error": self.theta.rms, "theta_fit_percent": self.theta.fit_percent,
                "x_rms_error": self.x.rms, "x_fit_percent": self.x.fit_percent}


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
        raise IdentifyError(f"{e.path}: {e.duration:.1f} s of closed loop is too short to validate "
                            f"{horizon:g}-s predictions (need {2 * horizon:g} s)")
    w = max(1, int(round(horizon / TICK_S)))
    drive = e.n * float(model.actuator["full_scale"])
    h = TICK_S / SUBSTEPS
    pred = np.empty((len(drive), 4))
    s = [0.0] * 4
    for k, u in enumerate(drive):
        if k % w == 0:
            s = [float(v) for v in e.estimate[k]]
        pred[k] = s

        def f(z, u=u):
            return plant_derivative(model.params, model.actuator, z, u)
        for _ in range(SUBSTEPS):
            s = rk4_step(f, s, h)
        if not all(abs(v) < 1e3 for v in s):
            s = [float("nan")] * 4
    pred = np.nan_to_num(pred, nan=1e3)
    return Validation(e, horizon, Series(e, "theta", e.t, e.theta, pred[:, 2]), Series(e, "x", e.t, e.x, pred[:, 0]))
