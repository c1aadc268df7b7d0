"""The catch laws the firmware runs after a release (firmware ctl_law), their gains from a design's K.

The catch: K_c = CATCH_SCALE (0, k_xdot, k_theta, k_thetadot) from RUNNING entry at |theta| >=
CATCH["catch_theta_min"] until the pendulum stands over the cart, then the LQR towards a cart target that
returns to x = 0 at return_rate.  The wide catch, for releases beyond the plain LQR's reach (|theta| >=
catch_wide_theta at RUNNING entry): K_w = CATCH_SCALE * WIDE_CATCH_FACTORS * K elementwise.
"""

from __future__ import annotations

import math

import numpy as np

from host import STATE_ORDER
from host.errors import DesignError

# Tuned on the simulated board for seed002 (docs/control.md, "The catch"): the LQR's own gains with the x term
# off (scale 1) recover most; 0.8, 1.25, 1.5, 2 a little less.  Force actuators only: a VFD design leaves the
# catch off.
CATCH_SCALE = 1.0
# The wide catch's K_w = CATCH_SCALE * WIDE_CATCH_FACTORS * K elementwise (x, xdot, theta, thetadot), a stiff law
# that saturates from the first tick, brakes the cart before the rail end (the x factor is negative: a centring
# spring) and hands over to the LQR as the cart turns back.  The factors are tuned on the simulated board for
# seed002 by benchmarks/catch_tune.py (Nelder-Mead on the peak |x| of releases at 0.0536 rad with 30 N and
# 0.0405 rad with 10 N); docs/control.md, "The catch", has what they recover.  Rerun the tuner for another rig.
WIDE_CATCH_FACTORS = (-0.67, 0.568, 4.89, 0.893)
# catch_wide_theta: the factors' threshold is 0.035 rad, but a design writes the wide catch off (CATCH_OFF)
# until a sweep of every release below it passes on the design's own model (issue 19 item 3, not yet in
# `pendulum gains`); set it by hand (pendulum set ... catch_wide_theta 0.035) after such a check.
WIDE_CATCH_THETA = 0.035
CATCH = {
    "catch_theta_min": 0.02,
    "catch_wide_theta": 1.0,
    "catch_exit_theta": 0.005,
    "catch_exit_thetadot": 0.007,
    "catch_exit_xdot": 0.05,
    "catch_max_ticks": 300,
    "return_rate": 1.0 / 12.0,
}
CATCH_OFF = 1.0  # catch_theta_min, catch_wide_theta above any capture window: never catch


def catch_gains(K, scale: float) -> dict | None:
    """The catch laws' settings for the gain K.

    Parameters
    ----------
    K : (1, n) array_like
        The design's gain, u = -K x; only a four-state gain gets a catch.
    scale : float
        The catch scale, finite and >= 0 (0: no catch).

    Returns
    -------
    dict or None
        :data:`CATCH`'s hand-over settings, ``scale``, ``kc_xdot``, ``kc_theta``, ``kc_thetadot`` and
        ``kw_<state>`` for every state; None without a catch (scale 0, or a five-state gain).

    Raises
    ------
    DesignError
        A scale that is negative or not finite.
    """
    if not (scale >= 0 and math.isfinite(scale)):
        raise DesignError("the catch scale must be finite and >= 0")
    K = np.atleast_2d(np.asarray(K, float))
    if not (scale > 0 and K.shape[1] == 4):
        return None
    out = {
        **CATCH,
        "scale": float(scale),
        "kc_xdot": scale * float(K[0, 1]),
        "kc_theta": scale * float(K[0, 2]),
        "kc_thetadot": scale * float(K[0, 3]),
    }
    out.update({f"kw_{s}": scale * f * float(k) for s, f, k in zip(STATE_ORDER, WIDE_CATCH_FACTORS, K[0])})
    return out
