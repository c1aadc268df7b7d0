"""Control-quality benchmark on the simulated board (issue 6).

    python -m benchmarks.control_benchmark --out docs/control.png --write-doc docs/control.md
    python -m benchmarks.control_benchmark --check docs/control.md      # CI: the doc's deterministic rows

Runs, on :class:`host.sim_plant.SimBoard` in lockstep (the firmware's own core: Gray and
quadrature encoders, finite differences or the observer, saturation, DAC codes, supervisor),
side by side:

1. ``paper``    the rig paper's poles {-2.857, -0.1777 +- j4.3068, -0.5347} placed on the
                Table I model (continuous ``place``), finite differences (estimator 0);
2. ``lqr-fd``   the default's discrete LQR gains, but finite differences (estimator 0);
3. ``default``  the firmware's shipped defaults (param_table.def): discrete LQR at 10 ms plus
                the steady-state Kalman observer fed the saturated u;
   (``candidate``: a proposed replacement, shown when ``--candidate`` names one)

each with and without the paper's +-0.06 rad uniform angle noise, for u_max = 10 N and 30 N
(u_full_scale stays the plant's 30 N so the DAC scaling is right).  Per row:

* stays up: with noise, how many of 10 seeds survive the whole 45 s steady-state-and-push run
  (without noise the run is deterministic: 1/1 or 0/1); the other figures are from the first seed;
* steady state (one run): hold at theta0 = 0.01 rad, release at RUNNING, let it settle for
  10 s, then RMS and peak |theta| and |x| of the plant's true state and RMS u over 20 s;
* push: in the same run at t = 30 s a 20 N push on the cart for 0.2 s (4 N s, about 0.64 m/s
  of cart speed; 5 N x 0.1 s barely moves the default out of the settle band); settle time =
  time from the push to the last sample outside |theta| < 0.01 rad, |x| < 0.05 m, which must
  then hold for at least 1 s (watched for 15 s; "no" = never settled or fell);
* recovery: the reach, the largest theta0 such that every release below it on a 0.0005 rad grid (the
  last cell then at 0.0001 rad) recovers -- the pendulum, held at theta0 and released when the
  controller starts, stays inside +-20.3 deg (0.354 rad) and +-0.46 m and the supervisor raises no
  fault (the predictive soft limit at the largest cart_soft_limit the rules accept, 0.43 m, brakes
  the cart where its stopping point passes it; the rail-end switches close at 0.45 m) for 10 s
  (host.analysis.reach: a sweep, not a bisection, since reach is not monotone near the soft limit)
  (the catch is over well within that; later falls under noise are what the "stays up"
  column counts), next to the bounds of :mod:`bench.bounds` (x_max / L and the force-limited LP bound).

Robustness: the default on a 3^5 grid of plants with M, m, I, b and the actuator gain
(actuator_full_scale) each at 0.8, 1.0, 1.2 of nominal (243 plants), 30 N, no added noise:
held at 0.02 rad, released, a standard push at 10 s, 20 s in all; "stays up" = no fall.

Issue 13 adds the controllers ``before`` (the default without the catch), ``offset-free`` (the default with
the angle-zero error state, ``--bias-noise 1e-4``) and ``noise-aware`` (Kalman told of the paper's noise);
the column "±1-count zero" (steady state with ``theta_zero_code`` off by one count either way: the worse mean
and peak |x|); 20 seeds x 300 s with the paper's noise; the LQG bound under that noise; the VFD rig; the
LP bound with the 0.45 m switch; and the targets table of issue 13.

Fixed seeds throughout: the noise generator of a run is seeded by u_max and the run's index, the same for
every controller, so the rows compare on the same noise.  Progress on
stderr, the table (Markdown) on stdout, the plot to --out.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time

import numpy as np

from host.firmware import defs as fd
from host.gains import CATCH_OFF, OFFSET_FREE_BIAS_NOISE, design, firmware_params
from host.model.catalog import load_model
from host.model.plant import model_from_dict
from host.sim_plant import PlantConfig

from host.analysis import reach

from . import bounds, rig

MODEL = "seed002"
PAPER_POLES = [-2.857, complex(-0.1777, 4.3068), complex(-0.1777, -4.3068), -0.5347]
NOISE = 0.06
U_MAXES = (10.0, 30.0)
PUSH = (20.0, 0.2)  # N, s: an impulse of 4 N s, about 0.64 m/s on the cart
PUSH_AT = 30.0
SETTLE_THETA, SETTLE_X, SETTLE_HOLD = 0.01, 0.05, 1.0
THETA0_STEADY = 0.01
SS_START, SS_END = 10.0, 30.0
RECOVERY_S = 10.0
NOISE_SEEDS = 10
RECOVERY_SEEDS = 5
ROBUST_LEVELS = (0.8, 1.0, 1.2)
ROBUST_FACTORS = reach.TOLERANCE_FACTORS  # M, m, I, b, the drive's gain: one home, host.analysis.reach

CONTROLLER_PARAMS = (
    ["k_x", "k_xdot", "k_theta", "k_thetadot", "estimator"]
    + [f"obs_a{i}{j}" for i in range(4) for j in range(4)]
    + [f"obs_b{i}" for i in range(4)]
    + [f"obs_l{i}{j}" for i in range(5) for j in range(2)]
    + [
        "kc_xdot",
        "kc_theta",
        "kc_thetadot",
        "catch_theta_min",
        "catch_exit_theta",
        "catch_exit_thetadot",
        "catch_exit_xdot",
        "catch_max_ticks",
        "return_rate",
        "catch_wide_theta",
        "kw_x",
        "kw_xdot",
        "kw_theta",
        "kw_thetadot",
    ]
)
# Issue 13's extra figures.
ZERO_ERROR_COUNTS = (1.0, -1.0)  # theta_zero_code off by one count either way (the plant's zero stays)
LONG_NOISE_S, LONG_NOISE_SEEDS = 300.0, 20
NOISY_WINDOW = 0.1  # [rad] capture_window for a held start under NOISE: 0.01 rad held + 0.06 rad noise inside
NOISE_STD = NOISE / math.sqrt(3.0)  # the paper's +-0.06 rad uniform noise as a standard deviation
VFD = {"kind": "vfd", "full_scale": 0.8, "tau": 0.1}  # the VFD rig of issue 13 (speed mode, 0.8 m/s at 4095)

# Proposed replacements for the default, by name: keyword arguments of host.gains.design().
CANDIDATES: dict[str, dict] = {
    "bryson": {},  # what `pendulum gains` designs today
}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---- the controllers ---------------------------------------------------------------------------
def shipped_default() -> dict:
    """The controller parameters the firmware boots with (param_table.def)."""
    by = fd.params_by_name()
    return {n: (int(by[n].default) if by[n].is_integer else float(by[n].default)) for n in CONTROLLER_PARAMS}


def controllers(model, candidate: str | None = None) -> dict[str, dict]:
    """The benched controllers: ``paper`` and ``lqr-fd`` (finite differences, no catch), ``before`` (the
    default before issue 13: no catch), ``default`` (the shipped parameters), ``offset-free`` (the default
    with the angle-zero error state) and ``noise-aware`` (the Kalman filter told of the paper's noise)."""
    paper = design(model, method="place", poles=PAPER_POLES, observer="none", simulate=False, catch_scale=0.0)
    lqr_fd = design(model, method="dlqr", observer="none", simulate=False, catch_scale=0.0)
    out = {
        "paper": firmware_params(paper),
        "lqr-fd": firmware_params(lqr_fd),
        # the shipped digits without the catch (the table's 7 digits, not the design's doubles: the
        # quantisation limit cycle follows the last digit)
        "before": {**shipped_default(), "catch_theta_min": CATCH_OFF, "catch_wide_theta": CATCH_OFF},
        "default": shipped_default(),
        "offset-free": firmware_params(design(model, simulate=False, bias_std=OFFSET_FREE_BIAS_NOISE)),
        "noise-aware": firmware_params(design(model, simulate=False, angle_noise=NOISE_STD)),
    }
    if candidate:
        out["candidate"] = firmware_params(design(model, simulate=False, **CANDIDATES[candidate]))
    return out


def capture_window(params: dict, noise: float, base: float = 0.05) -> float:
    """The bench's capture window: ``base``, or NOISY_WINDOW for a held start under noise (the noise design holds
    the pendulum 200 ticks, and the capture tests the raw angle: docs/control.md "Under the paper's noise")."""
    return max(base, NOISY_WINDOW) if noise and params.get("held_start") else base


# ---- one row --------------------------------------------------------------------------------------
def steady_and_push(params: dict, u_max: float, noise: float, seed: int) -> dict:
    cfg = rig.plant_config(MODEL, angle_noise=noise, seed=seed)
    board, _ = rig.start(
        cfg,
        {**params, "u_max": u_max, "u_full_scale": cfg.actuator_full_scale},
        THETA0_STEADY,
        capture_window=capture_window(params, noise),
    )
    t0 = board.time_s
    board.push(PUSH[0], PUSH[1], at_s=t0 + PUSH_AT)
    tr = rig.run(board, PUSH_AT + 15.0, t0=t0)
    t, x, th, u = (np.array(v) for v in (tr.t, tr.x, tr.theta, tr.u))
    out = {"trace": {"t": t, "x": x, "theta": th, "u": u}, "fell_at": tr.fell_at, "fault": tr.fault}
    ss = (t >= SS_START) & (t < SS_END)
    if tr.fell_at is not None and tr.fell_at < SS_END:
        out.update(
            rms_theta=math.nan, peak_theta=math.nan, rms_x=math.nan, peak_x=math.nan, rms_u=math.nan, settle=math.nan
        )
        return out
    out.update(
        rms_theta=float(np.sqrt(np.mean(th[ss] ** 2))),
        peak_theta=float(np.max(np.abs(th[ss]))),
        rms_x=float(np.sqrt(np.mean(x[ss] ** 2))),
        peak_x=float(np.max(np.abs(x[ss]))),
        rms_u=float(np.sqrt(np.mean(u[ss] ** 2))),
    )
    out["settle"] = settle_time(t, x, th, PUSH_AT, tr.fell_at)
    return out


def settle_time(t, x, th, t_push, fell_at) -> float:
    """Time from the push to the last sample outside |theta| < 0.01 rad and |x| < 0.05 m, provided
    the trace then stays inside for at least SETTLE_HOLD s; inf if it fell or never settled."""
    if fell_at is not None:
        return math.inf
    after = t >= t_push
    bad = after & ((np.abs(th) >= SETTLE_THETA) | (np.abs(x) >= SETTLE_X))
    if not bad.any():
        return 0.0
    last = t[np.nonzero(bad)[0][-1]]
    if t[-1] - last < SETTLE_HOLD:
        return math.inf
    return float(last + rig.TICK_S - t_push)


def zero_error(params: dict, u_max: float, counts: float, cfg=None) -> dict:
    """Steady state (as steady_and_push, without the push) with the firmware's angle zero off by `counts`
    encoder counts: mean and peak |x| of the true cart position over the steady-state window."""
    cfg = cfg or rig.plant_config(MODEL)
    by = fd.params_by_name()
    board, _ = rig.start(
        cfg,
        {
            **params,
            "u_max": u_max,
            "u_full_scale": params.get("u_full_scale", cfg.actuator_full_scale),
            "theta_zero_code": by["theta_zero_code"].default + counts,
        },
        THETA0_STEADY,
    )
    t0 = board.time_s
    tr = rig.run(board, SS_END, t0=t0)
    t, x, th = (np.array(v) for v in (tr.t, tr.x, tr.theta))
    if tr.fell_at is not None:
        return {"fell_at": tr.fell_at, "mean_x": math.nan, "peak_x": math.nan, "peak_theta": math.nan}
    ss = (t >= SS_START) & (t < SS_END)
    return {
        "fell_at": None,
        "mean_x": float(np.mean(np.abs(x[ss]))),
        "peak_x": float(np.max(np.abs(x[ss]))),
        "peak_theta": float(np.max(np.abs(th[ss]))),
    }


def zero_error_worst(params: dict, u_max: float, cfg=None) -> dict:
    runs = [zero_error(params, u_max, c, cfg) for c in ZERO_ERROR_COUNTS]
    if any(r["fell_at"] is not None for r in runs):
        return {"mean_x": math.inf, "peak_x": math.inf}
    return {"mean_x": max(r["mean_x"] for r in runs), "peak_x": max(r["peak_x"] for r in runs)}


def long_noise(params: dict, u_max: float = 30.0, seeds: int = LONG_NOISE_SEEDS, seconds: float = LONG_NOISE_S) -> dict:
    """Seeds (of the paper's +-0.06 rad noise) that stay up `seconds` after release at THETA0_STEADY."""
    falls = []
    for k in range(seeds):
        cfg = rig.plant_config(MODEL, angle_noise=NOISE, seed=7000 + k)
        board, _ = rig.start(
            cfg,
            {**params, "u_max": u_max, "u_full_scale": cfg.actuator_full_scale},
            THETA0_STEADY,
            capture_window=capture_window(params, NOISE),
        )
        tr = rig.run(board, seconds)
        if tr.fell_at is not None:
            falls.append(tr.fell_at)
    return {
        "seeds": seeds,
        "up": seeds - len(falls),
        "median_fall": float(np.median(falls)) if falls else math.nan,
        "seconds": seconds,
    }


def vfd_model(model):
    """Seed 002 with issue 13's VFD actuator (speed mode, tau 0.1 s, 0.8 m/s full scale)."""
    import tomllib
    from pathlib import Path

    data = tomllib.loads(Path(model.source).read_text())
    data["model"]["name"] = "seed002-vfd"
    data["actuator"] = dict(VFD)
    data["limits"].pop("u_max", None)
    return model_from_dict(data, "seed002 + vfd")


def vfd_figures(model) -> dict:
    """The design for the VFD (pendulum gains on the VFD model) on the simulated VFD rig: steady state
    and the +-1-count zero error (its own and with the angle-zero state)."""
    vm = vfd_model(model)
    out = {}
    for name, kw in (("vfd", {}), ("vfd offset-free", {"bias_std": OFFSET_FREE_BIAS_NOISE})):
        fp = firmware_params(design(vm, simulate=False, **kw))
        cfg = PlantConfig.from_model(vm)
        clean = zero_error(fp, fp["u_max"], 0.0, cfg)
        worst = zero_error_worst(fp, fp["u_max"], cfg)
        out[name] = {
            "peak_theta": clean["peak_theta"],
            "peak_x": clean["peak_x"],
            "fell_at": clean["fell_at"],
            "zero_mean_x": worst["mean_x"],
            "zero_peak_x": worst["peak_x"],
        }
    return out


def lqg_noise_bound(model, x_limit: float = 0.45, seconds: float = LONG_NOISE_S) -> list[dict]:
    """Linear-controller limit under the paper's angle noise: the LQG designs that minimise E[x^2] + rho E[u^2]
    on the sampled linear model with only sensor noise (std NOISE_STD on theta, quantisation on x), their
    stationary std of x, xdot and u, and Rice's estimate of the chance to stay inside |x| < x_limit for
    `seconds` (Gaussian x: crossing rate (sigma_xdot / (pi sigma_x)) exp(-a^2 / 2 sigma_x^2))."""
    import scipy.linalg as sl
    from host.gains import c2d, dlqr, kalman_filter_gain, quantisation_noise
    from host.model.plant import MEAS_C as C

    A, B = model.linearise()
    Ad, Bd = c2d(A, B, rig.TICK_S)
    Rv = quantisation_noise(model) + np.diag([0.0, NOISE_STD**2])
    W = 1e-12 * np.eye(4)
    L, _ = kalman_filter_gain(Ad, Bd, C, W + 1e-8 * Bd @ Bd.T, Rv)
    I4 = np.eye(4)
    out = []
    for rho in (1e-8, 1e-6, 1e-5, 1e-4):
        K = dlqr(Ad, Bd, np.diag([1.0, 0.0, 1e-6, 0.0]), np.array([[rho]]))
        F = np.block([[Ad - Bd @ K, Bd @ K @ (I4 - L @ C)], [np.zeros((4, 4)), Ad @ (I4 - L @ C)]])
        G = np.block([[I4, -Bd @ K @ L], [I4, -Ad @ L]])
        P = sl.solve_discrete_lyapunov(F, G @ sl.block_diag(W, Rv) @ G.T)
        H = np.hstack([I4, -(I4 - L @ C)])
        su = math.sqrt(float((K @ (H @ P @ H.T + L @ Rv @ L.T) @ K.T)[0, 0]))
        sx, sv = math.sqrt(P[0, 0]), math.sqrt(P[1, 1])
        rate = (sv / (math.pi * sx)) * math.exp(-(x_limit**2) / (2 * sx**2))
        out.append({"rho": rho, "sigma_x": sx, "sigma_xdot": sv, "sigma_u": su, "p_up": math.exp(-rate * seconds)})
    return out


def stays_up(params: dict, theta0: float, cfg, seconds: float, push_at: float | None = None) -> bool:
    board, _ = rig.start(cfg, params, theta0, capture_window=max(0.05, theta0 + 0.01))
    if push_at is not None:
        board.push(PUSH[0], PUSH[1], at_s=board.time_s + push_at)
    return rig.run(board, seconds).fell_at is None


def recovery(params: dict, u_max: float, noise: float, seed: int, model: str = MODEL) -> float:
    """The reach on ``model``'s rig at the bench limits: the largest theta0 such that every release on the
    0.0005 rad grid below it (then 0.0001 in the last cell) recovers (:func:`host.analysis.reach.sweep`;
    not a bisection: reach is not monotone near the soft limit)."""
    cfg = rig.plant_config(model, angle_noise=noise, seed=seed)
    values = {**rig.BENCH_SUPERVISOR, **params, "u_max": u_max, "u_full_scale": cfg.actuator_full_scale}
    return reach.design_reach(cfg, values, seconds=RECOVERY_S).reach


def bench_row(params: dict, u_max: float, noise: float, seed: int) -> dict:
    """One table row.  Without noise the simulation is deterministic: one run.  With noise,
    NOISE_SEEDS runs: "stays up" counts them, the steady-state figures pool the runs still up at
    the end of the steady-state window (peaks = the largest), the settle time is the median over
    the runs that survived the push, the recovery is the median of RECOVERY_SEEDS sweeps."""
    seeds = [seed + 10000 * k for k in range(NOISE_SEEDS if noise else 1)]
    runs = [steady_and_push(params, u_max, noise, s) for s in seeds]
    shown = next((x for x in runs if x["fell_at"] is None), runs[0])  # plot a run that stayed up, if any
    r = {
        "trace": shown["trace"],
        "trace_fell_at": shown["fell_at"],
        "runs": len(runs),
        "up": sum(x["fell_at"] is None for x in runs),
    }
    falls = [x for x in runs if x["fell_at"] is not None]
    r["falls"] = [(x["fell_at"], x["fault"]) for x in falls]
    r["fell_at"] = runs[0]["fell_at"]
    r["fault"] = runs[0]["fault"]
    ok = [x for x in runs if not math.isnan(x["rms_theta"])]
    if ok:
        ss = [(t >= SS_START) & (t < SS_END) for t in (x["trace"]["t"] for x in ok)]

        def pool(key):
            return np.concatenate([x["trace"][key][m] for x, m in zip(ok, ss)])

        th, xx, u = pool("theta"), pool("x"), pool("u")
        r.update(
            rms_theta=float(np.sqrt(np.mean(th**2))),
            peak_theta=float(np.max(np.abs(th))),
            rms_x=float(np.sqrt(np.mean(xx**2))),
            peak_x=float(np.max(np.abs(xx))),
            rms_u=float(np.sqrt(np.mean(u**2))),
            n_steady=len(ok),
        )
        st = [x["settle"] for x in ok if math.isfinite(x["settle"])]
        r["settle"] = float(np.median(st)) if st else math.inf
        r["n_settled"] = len(st)
    else:
        r.update(
            rms_theta=math.nan,
            peak_theta=math.nan,
            rms_x=math.nan,
            peak_x=math.nan,
            rms_u=math.nan,
            settle=math.nan,
            n_steady=0,
            n_settled=0,
        )
    recs = [recovery(params, u_max, noise, s) for s in seeds[: RECOVERY_SEEDS if noise else 1]]
    r["recovered"] = float(np.median(recs))
    r["recovered_all"] = recs
    if not noise and params.get("estimator", 1) == 1:
        z = zero_error_worst(params, u_max)
        r["zero_mean_x"], r["zero_peak_x"] = z["mean_x"], z["peak_x"]
    else:
        r["zero_mean_x"] = r["zero_peak_x"] = math.nan
    return r


# the robustness grids: each controller on the 243 plants, released at 0.02 rad, 20 s with the push at 10 s; the
# noise design also without the push, which it cannot take on its own model either (the grid's cost apart)
ROBUST_GRIDS = {
    "before": ("before", True),
    "default": ("default", True),
    "offset-free": ("offset-free", True),
    "noise-aware": ("noise-aware", True),
    "noise-aware, no push": ("noise-aware", False),
    "candidate": ("candidate", True),
}
FELL_LISTED = 40  # more plants down than this: the line lists the ones that stayed up instead


def robustness(params: dict, u_max: float = 30.0, push: bool = True) -> dict:
    nominal = rig.plant_config(MODEL)
    cases = []
    for levels in itertools.product(ROBUST_LEVELS, repeat=len(ROBUST_FACTORS)):
        f = dict(zip(ROBUST_FACTORS, levels))
        cfg = rig.off_model(MODEL, f)
        # the firmware still believes in the nominal 30 N full scale: a gain error
        up = stays_up(
            {**params, "u_max": u_max, "u_full_scale": nominal.actuator_full_scale},
            0.02,
            cfg,
            20.0,
            push_at=10.0 if push else None,
        )
        cases.append({**f, "up": up})
    n_up = sum(c["up"] for c in cases)
    return {"cases": cases, "n": len(cases), "up": n_up, "fraction": n_up / len(cases)}


# ---- table -----------------------------------------------------------------------------------------
def _f(v, fmt):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, float) and math.isinf(v):
        return "no"
    return format(v, fmt)


def _zero(r) -> str:
    m, p = r.get("zero_mean_x", math.nan), r.get("zero_peak_x", math.nan)
    if isinstance(m, float) and math.isnan(m):
        return "—"
    if math.isinf(m):
        return "falls"
    return f"{m:.3f} / {p:.3f}"


def _rec(r) -> str:
    recs = r["recovered_all"]
    if len(recs) == 1:
        return f"{recs[0]:.4f}"
    return f"{r['recovered']:.4f} ({min(recs):.3f}–{max(recs):.3f})"


def markdown(rows, bnd, robust, model) -> str:
    L = bounds.effective_length(model)
    lines = [
        "| controller | u_max [N] | noise [rad] | stays up | falls: when (why) | RMS θ [rad] | peak θ [rad] | "
        "RMS x [m] | peak x [m] | "
        "RMS u [N] | push settle [s] | θ0 recovered [rad] | LP bound [rad] | ±1-count zero: mean / peak \\|x\\| [m] |",
        "| --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        if not r["falls"]:
            fell = "—"
        else:
            faults = sorted({f for _, f in r["falls"]})
            fell = (
                f"median {np.median([t for t, _ in r['falls']]):.1f} s"
                if len(r["falls"]) > 1
                else f"{r['falls'][0][0]:.2f} s"
            ) + f" ({', '.join(faults)})"
        lines.append(
            f"| {r['controller']} | {r['u_max']:g} | {r['noise']:g} | {r['up']}/{r['runs']} | {fell} | "
            f"{_f(r['rms_theta'], '.4f')} | "
            f"{_f(r['peak_theta'], '.4f')} | {_f(r['rms_x'], '.3f')} | {_f(r['peak_x'], '.3f')} | "
            f"{_f(r['rms_u'], '.2f')} | {_f(r['settle'], '.2f')} | {_rec(r)} | "
            f"{bnd[r['u_max']]:.4f} | {_zero(r)} |"
        )
    lines.append("")
    lines.append(
        f"Linear bound with unlimited force: x_max / L = {model.limits['x_max']:g} / {L:.3f} = "
        f"{bounds.xi_bound(model):.4f} rad "
        f"(L = (I + m l²)/(m l), the equivalent point pendulum). LP bound: the same with |u| ≤ u_max "
        "on the sampled linear model."
    )
    if robust:

        def plants(cases):
            return "; ".join(
                ", ".join(f"{k} ×{c[k]:g}" for k in ROBUST_FACTORS if c[k] != 1.0) or "nominal" for c in cases
            )

        for name, rb in robust.items():
            lines.append(
                f"Robustness ({name}, 30 N, M, m, I, b, actuator gain each ×0.8/1.0/1.2, {rb['n']} plants): "
                f"{rb['up']}/{rb['n']} = {100 * rb['fraction']:.1f} % stay up."
            )
            down = [c for c in rb["cases"] if not c["up"]]
            if len(down) > FELL_LISTED:
                lines.append(f"Plants that stayed up: {plants([c for c in rb['cases'] if c['up']]) or 'none'}.")
            elif down:
                lines.append(f"Plants that fell: {plants(down)}.")
    return "\n".join(lines)


# ---- the generated part of docs/control.md ------------------------------------------------------------
DOC_BEGIN = "<!-- generated by: python -m benchmarks.control_benchmark --write-doc docs/control.md (begin) -->"
DOC_END = "<!-- generated (end) -->"
# The deterministic rows (no added noise): what `--check` recomputes and compares with the doc in CI.
CHECK_NOISES = (0.0,)


def _row(rows, name, u_max=30.0, noise=0.0):
    return next((r for r in rows if r["controller"] == name and r["u_max"] == u_max and r["noise"] == noise), None)


def targets_table(rows, robust, extras=None) -> str:
    """Issue 13's targets against the measured figures (30 N and no added noise unless stated)."""
    extras = extras or {}

    def met(ok):
        return "met" if ok else "NOT met"

    d30, d10, off = _row(rows, "default"), _row(rows, "default", 10.0), _row(rows, "offset-free")
    b30, b10 = _row(rows, "before"), _row(rows, "before", 10.0)
    if d30 is None:
        return ""
    sw = extras.get("switch_bound", {})
    lines = [
        "| target | controller | measured | before (issue 13) | |",
        "| --- | --- | --- | --- | --- |",
        f"| steady-state peak \\|θ\\| ≤ 0.005 rad | default | {_f(d30['peak_theta'], '.4f')} rad | "
        f"{_f(b30['peak_theta'], '.4f') if b30 else '—'} rad | {met(d30['peak_theta'] <= 0.005)} |",
        f"| steady-state peak \\|x\\| ≤ 0.07 m | default | {_f(d30['peak_x'], '.3f')} m | "
        f"{_f(b30['peak_x'], '.3f') if b30 else '—'} m | {met(d30['peak_x'] <= 0.07)} |",
    ]
    for r, name in ((d30, "default"), (off, "offset-free")):
        if r is not None:
            ok = r["zero_mean_x"] <= 0.01 and r["zero_peak_x"] <= 0.07
            lines.append(
                f"| ±1-count angle-zero error: mean \\|x\\| ≤ 0.01 m, peak ≤ 0.07 m | {name} | {_zero(r)} m | "
                f"{_zero(b30) if b30 else '—'} m | {met(ok)} |"
            )
    for u, r, b, target in ((30.0, d30, b30, 0.053), (10.0, d10, b10, 0.040)):
        if r is not None:
            lines.append(
                f"| θ0 recovered ≥ {target} rad at {u:g} N | default | {r['recovered']:.4f} rad "
                f"(LP bound {r['bound']:.4f}; {sw.get(u, math.nan):.4f} with the 0.45 m switch) | "
                f"{b['recovered']:.4f} rad | {met(r['recovered'] >= target)} |"
            )
    ln = extras.get("long_noise", {})
    if ln:
        best = max(ln.values(), key=lambda v: v["up"])
        lqg = extras.get("lqg", [])
        pmax = max((v["p_up"] for v in lqg), default=math.nan)
        lines.append(
            f"| ±0.06 rad noise: ≥ 19/20 seeds up for {LONG_NOISE_S:g} s | "
            + ", ".join(f"{k} {v['up']}/{v['seeds']}" for k, v in ln.items())
            + f" | best {best['up']}/{best['seeds']} | — | "
            + (
                "met by noise-aware, the noise design"
                if best["up"] >= 19 and ln.get("noise-aware") is best
                else "NOT met"
            )
            + f" (the LQG figure P = {pmax:.2f} below assumed "
            "1e-12 state noise in the filter; without it P ≈ 1: not a bound, see "
            "benchmarks/noise_campaign.py) |"
        )
    vf = extras.get("vfd", {}).get("vfd")
    if vf:
        lines.append(
            f"| VFD rig (τ 0.1 s, 0.8 m/s): peak \\|θ\\| ≤ 0.005 rad, peak \\|x\\| ≤ 0.07 m | vfd design | "
            f"{_f(vf['peak_theta'], '.4f')} rad, {_f(vf['peak_x'], '.3f')} m | — | "
            f"{met(vf['peak_theta'] <= 0.005 and vf['peak_x'] <= 0.07)} |"
        )
    for name in ("default", "offset-free", "noise-aware"):
        rb = robust.get(name)
        if rb:
            rbb = robust.get("before")
            before = f"{100 * rbb['fraction']:.1f} %" if rbb else "—"
            quiet = robust.get(f"{name}, no push")
            lines.append(
                f"| ≥ 99 % of the ±20 % plants stay up | {name} | {rb['up']}/{rb['n']} = "
                f"{100 * rb['fraction']:.1f} %"
                + (f" ({quiet['up']}/{quiet['n']} without the push)" if quiet else "")
                + f" | {before} | {met(rb['fraction'] >= 0.99)}"
                + (" (the noise design's cost: it needs its model's force path exact, see below)" if quiet else "")
                + " |"
            )
    return "\n".join(lines)


def extras_block(extras) -> list[str]:
    """Issue 13's figures outside the table: the long noise runs, the LQG bound, the VFD rig."""
    out = []
    ln = extras.get("long_noise")
    if ln:
        out.append(
            f"±0.06 rad uniform angle noise, 30 N, released at {THETA0_STEADY} rad, {LONG_NOISE_SEEDS} seeds of "
            f"{LONG_NOISE_S:g} s: "
            + "; ".join(
                f"{k} {v['up']}/{v['seeds']} stay up"
                + (f" (median fall {v['median_fall']:.0f} s)" if v["up"] < v["seeds"] else "")
                for k, v in ln.items()
            )
            + "."
        )
    lqg = extras.get("lqg")
    if lqg:
        out.append(
            "LQG under that noise, with 1e-12 white state noise per tick in the Kalman filter (not a bound: "
            "with the sensor noise alone σx is 0.05-0.08 m, benchmarks/noise_campaign.py; sampled linear model, "
            "cost E[x²] + ρ E[u²]; Rice's rate for \\|x\\| to reach the 0.45 m switch): "
            + "; ".join(
                f"ρ {v['rho']:g}: σx {v['sigma_x']:.3f} m, σu {v['sigma_u']:.0f} N, "
                f"P(up {LONG_NOISE_S:g} s) {v['p_up']:.2f}"
                for v in lqg
            )
            + "."
        )
    vf = extras.get("vfd")
    if vf:
        out.append(
            "VFD rig (seed 002 with a speed-mode drive, τ 0.1 s, 0.8 m/s at code 4095; "
            "`pendulum gains` on that model): "
            + "; ".join(
                f"{k}: peak \\|θ\\| {_f(v['peak_theta'], '.4f')} rad, "
                f"peak \\|x\\| {_f(v['peak_x'], '.3f')} m, "
                f"±1-count zero mean / peak \\|x\\| {_f(v['zero_mean_x'], '.3f')} / "
                f"{_f(v['zero_peak_x'], '.3f')} m"
                for k, v in vf.items()
            )
            + "."
        )
    return out


def doc_block(rows, bnd, robust, model, extras=None) -> str:
    extras = extras or {}
    parts = [DOC_BEGIN, "", "### The table", "", markdown(rows, bnd, robust, model), ""]
    parts += extras_block(extras)
    parts += ["", *("- " + c for c in claims(model))]
    parts += [
        "",
        "### The targets (issue 13)",
        "",
        "Seed 002, quantisation, no added noise unless stated:",
        "",
        targets_table(rows, robust, extras),
        "",
        DOC_END,
    ]
    return "\n".join(parts)


def write_doc(path, block: str) -> None:
    from .doc_block import replace

    replace(path, DOC_BEGIN, DOC_END, block)


def _row_key(line: str):
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    return tuple(cells[:3]) if len(cells) > 3 else None


def check_doc(path, rows, bnd, model) -> list[str]:
    """The doc's table rows for the recomputed (deterministic) rows, compared cell by cell; the differences."""
    from pathlib import Path

    text = Path(path).read_text()
    if DOC_BEGIN not in text:
        return [f"{path}: no generated block"]
    block = text.split(DOC_BEGIN, 1)[1].split(DOC_END, 1)[0]
    doc_rows = {_row_key(l): l.strip() for l in block.splitlines() if l.startswith("| ") and _row_key(l)}
    new_rows = [l for l in markdown(rows, bnd, {}, model).splitlines() if l.startswith("| ") and _row_key(l)][2:]
    problems = []
    for line in new_rows:
        key = _row_key(line)
        if key not in doc_rows:
            problems.append(f"row {' / '.join(key)} missing from {path}")
        elif doc_rows[key] != line.strip():
            problems.append(f"row {' / '.join(key)} is stale:\n  doc: {doc_rows[key]}\n  now: {line.strip()}")
    return problems


# ---- plot -----------------------------------------------------------------------------------------
def plot(rows, robust, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(13, 11))
    colors = {
        "paper": "tab:red",
        "lqr-fd": "tab:orange",
        "before": "tab:gray",
        "default": "tab:blue",
        "offset-free": "tab:purple",
        "noise-aware": "tab:brown",
        "candidate": "tab:green",
    }
    for col, noise in enumerate((0.0, NOISE)):
        for r in rows:
            if r["u_max"] != 30.0 or r["noise"] != noise:
                continue
            tr = r["trace"]
            lab = r["controller"] + ("" if r["trace_fell_at"] is None else f" (fell {r['trace_fell_at']:.1f} s)")
            if noise:
                lab += f"; {r['up']}/{r['runs']} seeds stay up"
            axes[0, col].plot(tr["t"], tr["theta"], color=colors[r["controller"]], lw=0.8, label=lab)
            axes[1, col].plot(tr["t"], tr["x"], color=colors[r["controller"]], lw=0.8, label=lab)
        for ax, what in ((axes[0, col], "θ [rad]"), (axes[1, col], "x [m]")):
            ax.axvline(PUSH_AT, color="k", ls=":", lw=0.8)
            ax.axvspan(SS_START, SS_END, color="0.9", zorder=-1)
            ax.set_ylabel(what)
            ax.set_xlabel("t [s] (grey: steady-state window; dotted: 20 N × 0.2 s push)")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8, loc="upper right")
            ax.grid(alpha=0.3)
        axes[0, col].set_title(f"30 N, {'no added noise' if noise == 0 else f'±{noise} rad angle noise'}")
        axes[0, col].set_ylim(-0.08, 0.08)
        axes[1, col].set_ylim(-0.5, 0.5)
    ax = axes[2, 0]
    labels = [f"{r['controller']}\n{r['u_max']:g} N{' n' if r['noise'] else ''}" for r in rows]
    bars = ax.bar(range(len(rows)), [r["recovered"] for r in rows], color=[colors[r["controller"]] for r in rows])
    for b, r in zip(bars, rows):
        if r["noise"]:
            b.set_hatch("//")
            b.set_alpha(0.6)
    for i, r in enumerate(rows):
        ax.plot([i - 0.4, i + 0.4], [r["bound"]] * 2, color="k", lw=1.5)
    ax.axhline(rows[0]["xi_bound"], color="k", ls="--", lw=0.8, label="x_max / L (any force)")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels(labels, fontsize=7)
    ax.set_ylabel("largest θ0 recovered [rad]")
    ax.set_title("recovery (bars) vs force-limited linear bound (black ticks); 'n' = with noise")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    ax = axes[2, 1]
    if robust:
        names = list(robust)
        width = 0.8 / len(names)
        for k, name in enumerate(names):
            cases = robust[name]["cases"]
            xs, ys = [], []
            for i, fac in enumerate(ROBUST_FACTORS):
                for j, lev in enumerate(ROBUST_LEVELS):
                    sel = [c["up"] for c in cases if c[fac] == lev]
                    xs.append(i * 4 + j + k * width)
                    ys.append(100 * sum(sel) / len(sel))
            ax.bar(xs, ys, width=width, label=f"{name}: {100 * robust[name]['fraction']:.1f} % overall")
        ax.set_xticks([i * 4 + j for i in range(len(ROBUST_FACTORS)) for j in range(3)])
        ax.set_xticklabels([f"{f}\n×{l:g}" for f in ROBUST_FACTORS for l in ROBUST_LEVELS], fontsize=7)
        ax.set_ylabel("% of grid plants that stay up")
        ax.set_ylim(0, 105)
        ax.set_title("robustness: ±20 % grid, by factor level")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


# ---- main ---------------------------------------------------------------------------------------
def claims(model) -> list[str]:
    by = fd.params_by_name()
    qt = by["theta_rad_per_count"].default
    qx = by["x_m_per_count"].default
    L = bounds.effective_length(model)
    return [
        f"one angle count {qt:.7g} rad -> finite-difference rate step {qt / rig.TICK_S:.3f} rad/s",
        f"one cart count {qx:.3g} m -> finite-difference speed step {qx / rig.TICK_S:.4f} m/s "
        f"({qx * 3600:.3f} m per 3600-count revolution)",
        f"equivalent pendulum length L = (I + m l^2)/(m l) = {L:.4f} m; "
        f"sqrt(g/L) = {math.sqrt(model.params['g'] / L):.4f} rad/s; "
        f"x_max / L = {bounds.xi_bound(model):.4f} rad",
        _default_matches_design(model),
    ]


def _default_matches_design(model) -> str:
    shipped = shipped_default()
    designed = firmware_params(design(model, simulate=False))
    rel = max(
        abs(designed[k] - shipped[k]) / max(abs(designed[k]), 1e-30)
        for k in shipped
        if designed[k] != 0 or shipped[k] != 0
    )
    return (
        f"firmware defaults (param_table.def) vs `pendulum gains` (design(seed002)): largest relative "
        f"difference {rel:.1e} ({'the same design' if rel < 1e-5 else 'DIFFERENT'})"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", default="docs/control.png", help="plot file (PNG)")
    ap.add_argument("--json", help="also write the figures (without traces) to this JSON file")
    ap.add_argument("--candidate", choices=sorted(CANDIDATES), help="also bench a proposed default design")
    ap.add_argument("--no-robustness", action="store_true", help="skip the 243-plant grid")
    ap.add_argument(
        "--no-long", action="store_true", help=f"skip the {LONG_NOISE_SEEDS} x {LONG_NOISE_S:g} s noise runs"
    )
    ap.add_argument("--controllers", help="comma-separated subset of the controllers (default: all)")
    ap.add_argument("--quick", action="store_true", help="30 N, no noise, default only (smoke test)")
    ap.add_argument(
        "--write-doc",
        metavar="MD",
        help="also replace the generated block of this Markdown file "
        "(docs/control.md) with the table, claims and targets",
    )
    ap.add_argument(
        "--check",
        metavar="MD",
        help="recompute only the deterministic rows (no added noise) and compare "
        "them with the table in MD; exit 1 if any differs (CI)",
    )
    args = ap.parse_args(argv)
    t_start = time.time()
    model = load_model(MODEL)
    ctl = controllers(model, args.candidate)
    for c in claims(model):
        log("claim: " + c)
    log("bounds: force-limited LP ...")
    u_maxes = (30.0,) if args.quick else U_MAXES
    noises = (0.0,) if args.quick else CHECK_NOISES if args.check else (0.0, NOISE)
    bnd = {u: bounds.lp_bound(model, u) for u in u_maxes}
    rows = []
    names = ["default"] if args.quick else args.controllers.split(",") if args.controllers else list(ctl)
    for name in names:
        for u_max in u_maxes:
            for noise in noises:
                # the same noise seeds for every controller (common random numbers: rows compare)
                seed = 1000 + 10 * int(u_max) + (1 if noise else 0)
                log(f"[{time.time() - t_start:6.1f} s] {name:9} u_max {u_max:g} N noise {noise:g}: steady/push ...")
                r = bench_row(ctl[name], u_max, noise, seed)
                r.update(
                    controller=name,
                    u_max=u_max,
                    noise=noise,
                    seed=seed,
                    bound=bnd[u_max],
                    xi_bound=bounds.xi_bound(model),
                )
                rows.append(r)
    if args.check:
        problems = check_doc(args.check, rows, bnd, model)
        for p in problems:
            print(p)
        print(
            f"{args.check}: {len(rows) - len(problems)}/{len(rows)} deterministic rows as documented"
            + ("" if not problems else "; rerun: python -m benchmarks.control_benchmark --write-doc " + args.check)
        )
        return 1 if problems else 0
    robust = {}
    if not args.no_robustness and not args.quick:
        for label, (name, push) in ROBUST_GRIDS.items():
            if name in ctl:
                log(f"[{time.time() - t_start:6.1f} s] robustness grid for {label} ...")
                robust[label] = robustness(ctl[name], push=push)
    extras = {}
    if not args.quick:
        extras["switch_bound"] = {
            u: bounds.lp_bound(model, u, x_max=rig.plant_config(MODEL).limit_switch_at) for u in u_maxes
        }
        if not args.no_long:
            for name in ("before", "default", "noise-aware"):
                log(
                    f"[{time.time() - t_start:6.1f} s] {name}: {LONG_NOISE_SEEDS} seeds x {LONG_NOISE_S:g} s "
                    "with noise ..."
                )
                extras.setdefault("long_noise", {})[name] = long_noise(ctl[name])
        extras["lqg"] = lqg_noise_bound(model)
        log(f"[{time.time() - t_start:6.1f} s] VFD rig ...")
        extras["vfd"] = vfd_figures(model)
    print(markdown(rows, bnd, robust, model))
    print()
    for line in extras_block(extras):
        print(line)
    print()
    for c in claims(model):
        print("- " + c)
    if args.out:
        plot(rows, robust, args.out)
        log(f"wrote {args.out}")
    if args.write_doc:
        write_doc(args.write_doc, doc_block(rows, bnd, robust, model, extras))
        log(f"wrote the generated block of {args.write_doc}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "rows": [{k: v for k, v in r.items() if k != "trace"} for r in rows],
                    "extras": extras,
                    "robustness": {k: {kk: vv for kk, vv in v.items()} for k, v in robust.items()},
                    "bounds": bnd,
                    "controllers": ctl,
                },
                f,
                indent=1,
                default=float,
            )
    log(f"done in {time.time() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
