"""Tune the wide catch's factors on the simulated board (issue 13): how host/gains.py WIDE_CATCH_FACTORS came about.

From the repository root, with the venv active:

    python -m benchmarks.catch_tune                      # seed002, from the shipped factors (a few minutes)
    python -m benchmarks.catch_tune --model my_rig.toml --start 0 1 1 1 --evals 300

The wide catch runs K_w = factors * K (elementwise, x, xdot, theta, thetadot; K the model's LQR from
``pendulum gains``) from a release at |theta| >= catch_wide_theta until the cart turns back
(docs/protocol.md, "Catch").  The tuner releases the pendulum from rest at ``--theta30`` with
u_max = 30 N and at ``--theta10`` with 10 N (the same design, as docs/control.md's 10 N rows), on the
simulated board with the rail-end switches moved out of the way, and minimises the larger of the two peak
|x| over 10 s (plus 5 for a pendulum that falls past 0.3 rad) with Nelder-Mead over
(f_x, log f_xdot, log f_theta, log f_thetadot).  A result under the rail-end switch (0.45 m) means both
releases are recovered; the figures printed at the end are the benchmark's own bisections
(:func:`benchmarks.control_benchmark.recovery`) with the switches back.  Progress on stderr.

The objective is the peak of a simulation with quantised sensors, so it is rough: restart from the
result, or from another start, and keep the best.  Check a new set against the whole benchmark
(robustness and noise rows) before shipping it: the factors tuned here only look at two releases.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
import scipy.optimize

from host.errors import PendulumError
from host.gains import CATCH, WIDE_CATCH_FACTORS, design, firmware_params
from host.model.catalog import load_model

from . import control_benchmark as cb, rig

FALL_PENALTY = 5.0
SWITCHES_AWAY = {"x_max": 20.0, "limit_switch_at": 19.0}


def wide_gains(params: dict, factors) -> dict:
    """The kw_* parameters for ``factors`` on the LQR gains in ``params``."""
    return {f"kw_{s}": f * params[f"k_{s}"] for s, f in zip(("x", "xdot", "theta", "thetadot"), factors)}


def peak_x(params: dict, model: str, theta0: float, u_max: float, seconds: float = 10.0) -> float:
    """Peak |x| of a release from rest at theta0 with the switches out of the way (+ a fall penalty)."""
    cfg = rig.plant_config(model, **SWITCHES_AWAY)
    board, _ = rig.start(
        cfg, {**params, "u_max": u_max, "u_full_scale": cfg.actuator_full_scale}, theta0, capture_window=theta0 + 0.01
    )
    tr = rig.run(board, seconds, stop_on_fall=False)
    fell = max(abs(t) for t in tr.theta) >= 0.3 or not all(math.isfinite(v) for v in tr.x)
    return float(np.max(np.abs(tr.x))) + (FALL_PENALTY if fell else 0.0)


def _factors(z):
    return (float(z[0]), math.exp(z[1]), math.exp(z[2]), math.exp(z[3]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.catch_tune",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--model", default=cb.MODEL, help="model name or .toml file (default %(default)s)")
    ap.add_argument("--theta30", type=float, default=0.0536, help="release angle at 30 N [rad] (default %(default)s)")
    ap.add_argument("--theta10", type=float, default=0.0405, help="release angle at 10 N [rad] (default %(default)s)")
    ap.add_argument(
        "--start",
        type=float,
        nargs=4,
        metavar=("FX", "FXDOT", "FTHETA", "FTHETADOT"),
        default=list(WIDE_CATCH_FACTORS),
        help="starting factors (default: the shipped ones)",
    )
    ap.add_argument("--evals", type=int, default=300, help="Nelder-Mead evaluations (default %(default)s)")
    args = ap.parse_args(argv)
    if min(args.start[1:]) <= 0:
        ap.error("the xdot, theta and thetadot factors must be > 0 (they scale the LQR's gains)")
    try:
        model = load_model(args.model)
        base = {**cb.shipped_default(), **firmware_params(design(model, simulate=False))}
        rig.plant_config(args.model)
    except PendulumError as e:
        ap.error(str(e))
    base.update({k: v for k, v in CATCH.items()})
    count = [0]

    def objective(z):
        p = {**base, **wide_gains(base, _factors(z))}
        v = max(peak_x(p, args.model, args.theta30, 30.0), peak_x(p, args.model, args.theta10, 10.0))
        count[0] += 1
        if count[0] % 20 == 0:
            cb.log(f"  {count[0]} evaluations, last {v:.4f} m")
        return v

    z0 = np.array([args.start[0]] + [math.log(f) for f in args.start[1:]])
    cb.log(f"start {tuple(round(f, 4) for f in args.start)}: peak |x| {objective(z0):.4f} m")
    if args.evals > 0:
        res = scipy.optimize.minimize(
            objective,
            z0,
            method="Nelder-Mead",
            options={"maxfev": args.evals, "initial_simplex": z0 + np.vstack([np.zeros(4), 0.3 * np.eye(4)])},
        )
        z, best = res.x, float(res.fun)
    else:
        z, best = z0, objective(z0)
    f = _factors(z)
    p = {**base, **wide_gains(base, f)}
    print(f"factors (x, xdot, theta, thetadot): ({f[0]:.4g}, {f[1]:.4g}, {f[2]:.4g}, {f[3]:.4g})")
    print(f"worse peak |x| of the two releases: {best:.4f} m (rail-end switch at 0.45 m)")
    for u_max in (30.0, 10.0):
        print(f"theta0 recovered at {u_max:g} N: {cb.recovery(p, u_max, 0.0, 0, model=args.model):.4f} rad")
    return 0


if __name__ == "__main__":
    sys.exit(main())
