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
* recovery: the largest theta0 (bisection, 10 steps on [0, 0.2] rad) from which the pendulum,
  held at theta0 and released when the controller starts, stays inside +-20.3 deg (0.354 rad) and
  +-0.46 m (and the supervisor raises no fault: note the rail-end switches close at 0.45 m) for
  10 s (the catch is over well within that; later falls under noise are what the "stays up"
  column counts), next to the bounds of :mod:`bench.bounds` (x_max / L and the force-limited LP bound).

Robustness: the default on a 3^5 grid of plants with M, m, I, b and the actuator gain
(actuator_full_scale) each at 0.8, 1.0, 1.2 of nominal (243 plants), 30 N, no added noise:
held at 0.02 rad, released, a standard push at 10 s, 20 s in all; "stays up" = no fall.

Fixed seeds throughout (the noise generator of every run is seeded by the row).  Progress on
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
from host.gains import design, firmware_params
from host.model.catalog import load_model

from . import bounds, rig

MODEL = "seed002"
PAPER_POLES = [-2.857, complex(-0.1777, 4.3068), complex(-0.1777, -4.3068), -0.5347]
NOISE = 0.06
U_MAXES = (10.0, 30.0)
PUSH = (20.0, 0.2)         # N, s: an impulse of 4 N s, about 0.64 m/s on the cart
PUSH_AT = 30.0
SETTLE_THETA, SETTLE_X, SETTLE_HOLD = 0.01, 0.05, 1.0
THETA0_STEADY = 0.01
SS_START, SS_END = 10.0, 30.0
RECOVERY_S = 10.0
NOISE_SEEDS = 10
RECOVERY_SEEDS = 5
RECOVERY_HI = 0.2
RECOVERY_STEPS = 10
ROBUST_LEVELS = (0.8, 1.0, 1.2)
ROBUST_FACTORS = ("M", "m", "I", "b", "gain")

CONTROLLER_PARAMS = (["k_x", "k_xdot", "k_theta", "k_thetadot", "estimator"]
                     + [f"obs_a{i}{j}" for i in range(4) for j in range(4)]
                     + [f"obs_b{i}" for i in range(4)]
                     + [f"obs_l{i}{j}" for i in range(4) for j in range(2)])

# Proposed replacements for the default, by name: keyword arguments of host.gains.design().
CANDIDATES: dict[str, dict] = {
    "bryson": {},   # what `pendulum gains` designs today
}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---- the controllers ---------------------------------------------------------------------------
def shipped_default() -> dict:
    """The controller parameters the firmware boots with (param_table.def)."""
    by = fd.params_by_name()
    return {n: (int(by[n].default) if by[n].is_integer else float(by[n].default)) for n in CONTROLLER_PARAMS}


def controllers(model, candidate: str | None = None) -> dict[str, dict]:
    paper = design(model, method="place", poles=PAPER_POLES, observer="none", simulate=False)
    lqr_fd = design(model, method="dlqr", observer="none", simulate=False)
    out = {"paper": firmware_params(paper), "lqr-fd": firmware_params(lqr_fd), "default": shipped_default()}
    if candidate:
        out["candidate"] = firmware_params(design(model, simulate=False, **CANDIDATES[candidate]))
    return out


# ---- one row --------------------------------------------------------------------------------------
def steady_and_push(params: dict, u_max: float, noise: float, seed: int) -> dict:
    cfg = rig.plant_config(MODEL, angle_noise=noise, seed=seed)
    board, _ = rig.start(cfg, {**params, "u_max": u_max, "u_full_scale": cfg.actuator_full_scale},
                         THETA0_STEADY)
    t0 = board.time_s
    board.push(PUSH[0], PUSH[1], at_s=t0 + PUSH_AT)
    tr = rig.run(board, PUSH_AT + 15.0, t0=t0)
    t, x, th, u = (np.array(v) for v in (tr.t, tr.x, tr.theta, tr.u))
    out = {"trace": {"t": t, "x": x, "theta": th, "u": u}, "fell_at": tr.fell_at, "fault": tr.fault}
    ss = (t >= SS_START) & (t < SS_END)
    if tr.fell_at is not None and tr.fell_at < SS_END:
        out.update(rms_theta=math.nan, peak_theta=math.nan, rms_x=math.nan, peak_x=math.nan, rms_u=math.nan,
                   settle=math.nan)
        return out
    out.update(rms_theta=float(np.sqrt(np.mean(th[ss] ** 2))), peak_theta=float(np.max(np.abs(th[ss]))),
               rms_x=float(np.sqrt(np.mean(x[ss] ** 2))), peak_x=float(np.max(np.abs(x[ss]))),
               rms_u=float(np.sqrt(np.mean(u[ss] ** 2))))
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


def stays_up(params: dict, theta0: float, cfg, seconds: float, push_at: float | None = None) -> bool:
    board, _ = rig.start(cfg, params, theta0, capture_window=max(0.05, theta0 + 0.01))
    if push_at is not None:
        board.push(PUSH[0], PUSH[1], at_s=board.time_s + push_at)
    return rig.run(board, seconds).fell_at is None


def recovery(params: dict, u_max: float, noise: float, seed: int) -> float:
    """Largest theta0 recovered (bisection; assumes failure is monotonic in theta0)."""
    def ok(th0):
        cfg = rig.plant_config(MODEL, angle_noise=noise, seed=seed)
        return stays_up({**params, "u_max": u_max, "u_full_scale": cfg.actuator_full_scale}, th0, cfg, RECOVERY_S)
    lo, hi = 0.0, RECOVERY_HI
    if not ok(0.002):
        return 0.0
    lo = 0.002
    for _ in range(RECOVERY_STEPS):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def bench_row(params: dict, u_max: float, noise: float, seed: int) -> dict:
    """One table row.  Without noise the simulation is deterministic: one run.  With noise,
    NOISE_SEEDS runs: "stays up" counts them, the steady-state figures pool the runs still up at
    the end of the steady-state window (peaks = the largest), the settle time is the median over
    the runs that survived the push, the recovery is the median of RECOVERY_SEEDS bisections."""
    seeds = [seed + 10000 * k for k in range(NOISE_SEEDS if noise else 1)]
    runs = [steady_and_push(params, u_max, noise, s) for s in seeds]
    shown = next((x for x in runs if x["fell_at"] is None), runs[0])   # plot a run that stayed up, if any
    r = {"trace": shown["trace"], "trace_fell_at": shown["fell_at"], "runs": len(runs),
         "up": sum(x["fell_at"] is None for x in runs)}
    falls = [x for x in runs if x["fell_at"] is not None]
    r["falls"] = [(x["fell_at"], x["fault"]) for x in falls]
    r["fell_at"] = runs[0]["fell_at"]
    r["fault"] = runs[0]["fault"]
    ok = [x for x in runs if not math.isnan(x["rms_theta"])]
    if ok:
        ss = [(t >= SS_START) & (t < SS_END) for t in (x["trace"]["t"] for x in ok)]
        pool = lambda key: np.concatenate([x["trace"][key][m] for x, m in zip(ok, ss)])
        th, xx, u = pool("theta"), pool("x"), pool("u")
        r.update(rms_theta=float(np.sqrt(np.mean(th ** 2))), peak_theta=float(np.max(np.abs(th))),
                 rms_x=float(np.sqrt(np.mean(xx ** 2))), peak_x=float(np.max(np.abs(xx))),
                 rms_u=float(np.sqrt(np.mean(u ** 2))), n_steady=len(ok))
        st = [x["settle"] for x in ok if math.isfinite(x["settle"])]
        r["settle"] = float(np.median(st)) if st else math.inf
        r["n_settled"] = len(st)
    else:
        r.update(rms_theta=math.nan, peak_theta=math.nan, rms_x=math.nan, peak_x=math.nan, rms_u=math.nan,
                 settle=math.nan, n_steady=0, n_settled=0)
    recs = [recovery(params, u_max, noise, s) for s in seeds[:RECOVERY_SEEDS if noise else 1]]
    r["recovered"] = float(np.median(recs))
    r["recovered_all"] = recs
    return r


def robustness(params: dict, u_max: float = 30.0) -> dict:
    nominal = rig.plant_config(MODEL)
    cases = []
    for levels in itertools.product(ROBUST_LEVELS, repeat=len(ROBUST_FACTORS)):
        f = dict(zip(ROBUST_FACTORS, levels))
        cfg = rig.plant_config(MODEL, M=nominal.M * f["M"], m=nominal.m * f["m"], I=nominal.I * f["I"],
                               b=nominal.b * f["b"], actuator_full_scale=nominal.actuator_full_scale * f["gain"])
        # the firmware still believes in the nominal 30 N full scale: a gain error
        up = stays_up({**params, "u_max": u_max, "u_full_scale": nominal.actuator_full_scale}, 0.02, cfg,
                      20.0, push_at=10.0)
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


def _rec(r) -> str:
    recs = r["recovered_all"]
    if len(recs) == 1:
        return f"{recs[0]:.4f}"
    return f"{r['recovered']:.4f} ({min(recs):.3f}–{max(recs):.3f})"


def markdown(rows, bnd, robust, model) -> str:
    L = bounds.effective_length(model)
    lines = [
        "| controller | u_max [N] | noise [rad] | stays up | falls: when (why) | RMS θ [rad] | peak θ [rad] | RMS x [m] | peak x [m] | "
        "RMS u [N] | push settle [s] | θ0 recovered [rad] | LP bound [rad] |",
        "| --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        if not r["falls"]:
            fell = "—"
        else:
            faults = sorted({f for _, f in r["falls"]})
            fell = (f"median {np.median([t for t, _ in r['falls']]):.1f} s" if len(r["falls"]) > 1
                    else f"{r['falls'][0][0]:.2f} s") + f" ({', '.join(faults)})"
        lines.append(
            f"| {r['controller']} | {r['u_max']:g} | {r['noise']:g} | {r['up']}/{r['runs']} | {fell} | {_f(r['rms_theta'], '.4f')} | "
            f"{_f(r['peak_theta'], '.4f')} | {_f(r['rms_x'], '.3f')} | {_f(r['peak_x'], '.3f')} | "
            f"{_f(r['rms_u'], '.2f')} | {_f(r['settle'], '.2f')} | {_rec(r)} | "
            f"{bnd[r['u_max']]:.4f} |")
    lines.append("")
    lines.append(f"Linear bound with unlimited force: x_max / L = {model.limits['x_max']:g} / {L:.3f} = {bounds.xi_bound(model):.4f} rad "
                 f"(L = (I + m l²)/(m l), the equivalent point pendulum). LP bound: the same with |u| ≤ u_max "
                 "on the sampled linear model.")
    if robust:
        for name, rb in robust.items():
            lines.append(f"Robustness ({name}, 30 N, M, m, I, b, actuator gain each ×0.8/1.0/1.2, {rb['n']} plants): "
                         f"{rb['up']}/{rb['n']} = {100 * rb['fraction']:.1f} % stay up.")
            down = [c for c in rb["cases"] if not c["up"]]
            if down:
                lines.append("Plants that fell: " + "; ".join(
                    ", ".join(f"{k} ×{c[k]:g}" for k in ROBUST_FACTORS if c[k] != 1.0) or "nominal" for c in down) + ".")
    return "\n".join(lines)


# ---- the generated part of docs/control.md ------------------------------------------------------------
DOC_BEGIN = "<!-- generated by: python -m benchmarks.control_benchmark --write-doc docs/control.md (begin) -->"
DOC_END = "<!-- generated (end) -->"
# The deterministic rows (no added noise): what `--check` recomputes and compares with the doc in CI.
CHECK_NOISES = (0.0,)


def targets_table(rows, robust) -> str:
    """The default's targets against its measured figures (30 N, no added noise)."""
    r = next((r for r in rows if r["controller"] == "default" and r["u_max"] == 30.0 and r["noise"] == 0.0), None)
    if r is None:
        return ""
    def met(ok):
        return "met" if ok else "NOT met"
    lines = ["| target | measured | |", "| --- | --- | --- |",
             f"| steady-state peak \\|θ\\| ≤ 0.005 rad | {_f(r['peak_theta'], '.4f')} rad | {met(r['peak_theta'] <= 0.005)} |",
             f"| steady-state peak \\|x\\| ≤ 0.07 m | {_f(r['peak_x'], '.3f')} m | {met(r['peak_x'] <= 0.07)} |",
             f"| recovery from θ0 ≥ 0.04 rad inside the rail | {r['recovered']:.4f} rad (LP bound {r['bound']:.4f}) | "
             f"{met(r['recovered'] >= 0.04)} |"]
    rb = robust.get("default")
    if rb:
        lines.append(f"| ≥ 95 % of the ±20 % plants stay up | {rb['up']}/{rb['n']} = {100 * rb['fraction']:.1f} % | "
                     f"{met(rb['fraction'] >= 0.95)} |")
    return "\n".join(lines)


def doc_block(rows, bnd, robust, model) -> str:
    parts = [DOC_BEGIN, "", "### The table", "", markdown(rows, bnd, robust, model), ""]
    parts += ["- " + c for c in claims(model)]
    parts += ["", "### The default's targets", "", "Seed 002, 30 N, quantisation, no added noise:", "",
              targets_table(rows, robust), "", DOC_END]
    return "\n".join(parts)


def write_doc(path, block: str) -> None:
    from pathlib import Path
    text = Path(path).read_text()
    if DOC_BEGIN not in text or DOC_END not in text:
        raise SystemExit(f"{path}: no generated block (the lines {DOC_BEGIN!r} ... {DOC_END!r})")
    head, rest = text.split(DOC_BEGIN, 1)
    _, tail = rest.split(DOC_END, 1)
    Path(path).write_text(head + block + tail)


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
    colors = {"paper": "tab:red", "lqr-fd": "tab:orange", "default": "tab:blue", "candidate": "tab:green"}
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
    return [f"one angle count {qt:.7g} rad -> finite-difference rate step {qt / rig.TICK_S:.3f} rad/s",
            f"one cart count {qx:.3g} m -> finite-difference speed step {qx / rig.TICK_S:.4f} m/s "
            f"({qx * 3600:.3f} m per 3600-count revolution)",
            f"equivalent pendulum length L = (I + m l^2)/(m l) = {L:.4f} m; sqrt(g/L) = {math.sqrt(model.params['g'] / L):.4f} rad/s; "
            f"x_max / L = {bounds.xi_bound(model):.4f} rad",
            _default_matches_design(model)]


def _default_matches_design(model) -> str:
    shipped = shipped_default()
    designed = firmware_params(design(model, simulate=False))
    rel = max(abs(designed[k] - shipped[k]) / max(abs(designed[k]), 1e-30) for k in shipped if designed[k] != 0 or shipped[k] != 0)
    return (f"firmware defaults (param_table.def) vs `pendulum gains` (design(seed002)): largest relative "
            f"difference {rel:.1e} ({'the same design' if rel < 1e-5 else 'DIFFERENT'})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="docs/control.png", help="plot file (PNG)")
    ap.add_argument("--json", help="also write the figures (without traces) to this JSON file")
    ap.add_argument("--candidate", choices=sorted(CANDIDATES), help="also bench a proposed default design")
    ap.add_argument("--no-robustness", action="store_true", help="skip the 243-plant grid")
    ap.add_argument("--quick", action="store_true", help="30 N, no noise, default only (smoke test)")
    ap.add_argument("--write-doc", metavar="MD", help="also replace the generated block of this Markdown file "
                                                      "(docs/control.md) with the table, claims and targets")
    ap.add_argument("--check", metavar="MD", help="recompute only the deterministic rows (no added noise) and compare "
                                                  "them with the table in MD; exit 1 if any differs (CI)")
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
    names = ["default"] if args.quick else list(ctl)
    for ci, name in enumerate(names):
        for u_max in u_maxes:
            for noise in noises:
                seed = 1000 + 100 * ci + 10 * int(u_max) + (1 if noise else 0)
                log(f"[{time.time() - t_start:6.1f} s] {name:9} u_max {u_max:g} N noise {noise:g}: steady/push ...")
                r = bench_row(ctl[name], u_max, noise, seed)
                r.update(controller=name, u_max=u_max, noise=noise, seed=seed, bound=bnd[u_max],
                         xi_bound=bounds.xi_bound(model))
                rows.append(r)
    if args.check:
        problems = check_doc(args.check, rows, bnd, model)
        for p in problems:
            print(p)
        print(f"{args.check}: {len(rows) - len(problems)}/{len(rows)} deterministic rows as documented"
              + ("" if not problems else "; rerun: python -m benchmarks.control_benchmark --write-doc " + args.check))
        return 1 if problems else 0
    robust = {}
    if not args.no_robustness and not args.quick:
        for name in [n for n in ("default", "candidate") if n in ctl]:
            log(f"[{time.time() - t_start:6.1f} s] robustness grid for {name} ...")
            robust[name] = robustness(ctl[name])
    print(markdown(rows, bnd, robust, model))
    print()
    for c in claims(model):
        print("- " + c)
    if args.out:
        plot(rows, robust, args.out)
        log(f"wrote {args.out}")
    if args.write_doc:
        write_doc(args.write_doc, doc_block(rows, bnd, robust, model))
        log(f"wrote the generated block of {args.write_doc}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": [{k: v for k, v in r.items() if k != "trace"} for r in rows],
                       "robustness": {k: {kk: vv for kk, vv in v.items()} for k, v in robust.items()},
                       "bounds": bnd, "controllers": ctl}, f, indent=1, default=float)
    log(f"done in {time.time() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
