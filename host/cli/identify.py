"""The identification subcommands: ``excite`` (run an experiment on the board and log it), ``identify``
(fit the logs, write a model file) and ``validate`` (replay a closed-loop log through a model).
docs/identification.md is the walk-through."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from host.cli.common import open_board, writable
from host.errors import IdentifyError, UserError

UNIDENTIFIABLE = (
    "m and l separately (a fall gives only L = (I + m l^2)/(m l); kept from the base model, the "
    "design needs only L and the small coupling m l/(M + m))",
    "the moving mass M + m (the cart's motion gives force per mass; weigh it, or keep the base "
    "model's: the controller does not depend on it)",
)


# ---- excite ------------------------------------------------------------------------------------
def _add_excite(sub, shared):
    p = sub.add_parser(
        "excite",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="run an identification experiment on the board (step, chirp, prbs or a fall test) and log it",
        description="The board runs the experiment from IDLE, with every supervisor limit active (soft limits, "
        "switches, STOP, heartbeat), and turns the drive off at its end; this command logs every "
        "tick to --out. step/chirp/prbs drive the cart with AMPLITUDE (in u's unit: N, or m/s with a "
        "vfd's u_full_scale) for DURATION seconds: hold the pendulum still (or let it rest on its "
        "stop) meanwhile. fall: the drive stays off; hold the pendulum upright, start, let go: it is "
        "logged until |theta| passes angle_limit. The cart must be referenced (pendulum zero / home).",
        epilog="examples:\n"
        "  pendulum excite fall --out fall1.csv                      # x3, from both sides\n"
        "  pendulum excite chirp --amplitude 12 --duration 10 --f-start 1 --f-end 4 --out chirp.csv\n"
        "  pendulum excite step --amplitude 0.3 --duration 0.8 --out step.csv   # a vfd: 0.3 m/s\n"
        "  pendulum excite prbs --amplitude 10 --duration 8 --f-start 5 --out prbs.csv\n"
        "then: pendulum identify fall1.csv chirp.csv --out rig_id.toml\n"
        "limits (the board's): |amplitude| <= u_max, duration <= 30 s, chirp <= 10 Hz, PRBS <= 50 bit/s; "
        "the cart must stay inside cart_soft_limit (a fault ends the experiment).",
    )
    p.add_argument("signal", choices=("step", "chirp", "prbs", "fall"))
    p.add_argument(
        "--amplitude",
        type=float,
        default=0.0,
        help="command amplitude in u's unit (step: signed; chirp/prbs: +-|A|; fall: 0)",
    )
    p.add_argument(
        "--duration", type=float, default=None, help="seconds (default 5 for fall: the longest wait; 10 otherwise)"
    )
    p.add_argument("--f-start", type=float, default=0.0, help="chirp: start frequency [Hz]; prbs: bit rate [bit/s]")
    p.add_argument("--f-end", type=float, default=0.0, help="chirp: end frequency [Hz]")
    p.add_argument("--out", required=True, help="log file (CSV, as pendulum log)")
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for each reply (default 1)")
    p.set_defaults(handler=cmd_excite)


def cmd_excite(args) -> int:
    from host.procedures import excite

    duration = args.duration if args.duration is not None else (5.0 if args.signal == "fall" else 10.0)
    writable(args.out)
    with open_board(args) as c:
        rep = excite.run(c, args.out, args.signal, args.amplitude, duration, args.f_start, args.f_end)
    if args.json:
        print(json.dumps(rep))
    else:
        end = rep["ended_in"] + (f" {rep['fault']}" if rep["ended_in"] == "FAULT" else "")
        print(
            f"wrote {rep['out']}: {args.signal}, {rep['experiment_s']:.2f} s of experiment, ended in {end}, "
            f"{rep['frames']} frames, dropped {rep['dropped']}"
        )
    return 0


# ---- identify ------------------------------------------------------------------------------------
def _add_identify(sub, shared):
    p = sub.add_parser(
        "identify",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="fit fall tests and excitations (logs of pendulum excite) and write a model file",
        description="Fit what the controller depends on from experiment logs: fall tests give the pendulum's "
        "equivalent length L = (I + m l^2)/(m l) and the pivot damping; excitations give the "
        "actuator (force: full-scale force, dead band, viscous and Coulomb friction; vfd: full-scale "
        "speed, lag tau, ramp). Prints estimates with one-sigma uncertainties and the fit quality, "
        "and with --out writes a model TOML for pendulum gains and pendulum sim.",
        epilog="examples:\n"
        "  pendulum identify fall1.csv fall2.csv chirp.csv --out rig_id.toml\n"
        "  pendulum identify fall*.csv chirp.csv --actuator vfd --out rig_id.toml --plot\n"
        "  pendulum gains --model rig_id.toml --out rig.toml   # then: pendulum flash rig.toml\n"
        "  pendulum identify fall*.csv chirp.csv --cart-mass 6.3 --out rig_id.toml   "
        "# newtons from a weighed mass\n"
        "limits: what the logs cannot determine (m and l separately) comes from --base; a force drive's\n"
        "full scale is measured as an acceleration, its newtons need the moving mass (--cart-mass, else\n"
        "the base model's M + m, an assumption the report names). pendulum commission runs all of it.",
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help="telemetry logs holding FALL or EXCITE rows")
    p.add_argument("--base", default="seed002", help="model the undetermined parameters come from (default seed002)")
    p.add_argument(
        "--actuator",
        choices=("force", "vfd"),
        help="actuator kind to fit the excitations with (default: the base model's)",
    )
    p.add_argument(
        "--cart-mass",
        type=float,
        metavar="KG",
        help="the moving mass (cart and pendulum), weighed [kg]: the force drive's newtons",
    )
    p.add_argument("--name", default="identified", help="the written model's name (default identified)")
    p.add_argument("--out", metavar="MODEL.toml", help="write the identified model")
    p.add_argument(
        "--plot",
        nargs="?",
        const="",
        metavar="PNG",
        help="overlay measurement and model per experiment (default: identify.png beside --out or the first log)",
    )
    p.set_defaults(handler=cmd_identify)


def _log_sensors(experiments) -> dict:
    params = experiments[0].params
    return {k: params[k] for k in ("x_m_per_count", "theta_rad_per_count") if k in params}


def cmd_identify(args) -> int:
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy
    from host.identify import build, experiments as ex, fit
    from host.model.catalog import load_model
    from host.model.plant import model_to_toml

    if args.out:
        writable(args.out)
    base = load_model(args.base)
    if base.kind != "cart_pendulum":
        raise UserError(f"--base {args.base} is a {base.kind} model: give a physical (cart_pendulum) model")
    kind = args.actuator or base.actuator_kind
    exps = []
    for path in args.logs:
        found = [e for e in ex.load(path) if e.kind in ("fall", "excite")]
        for e in found:
            if (
                e.kind == "excite"
                and e.signal != "fall"
                and np.ptp(e.theta) > ex.RELEASED_COUNTS * e.theta_count
                and not any(f.kind == "fall" and f.path == e.path for f in found)
            ):
                # the pendulum moved (let go) but its fall was too short to serve: say so, not silently
                print(
                    f"note: {Path(path).name}: the pendulum was let go, but its fall before angle_limit lasts "
                    f"less than {ex.MIN_FALL_S:g} s: used for the actuator only",
                    file=sys.stderr,
                )
        if not found:
            raise IdentifyError(
                f"{path}: holds only a closed-loop run (RUNNING rows), no experiment: record "
                "fall tests and excitations with pendulum excite (closed-loop logs are for "
                "pendulum validate)"
            )
        exps += found
    falls = [e for e in exps if e.kind == "fall"]
    excites = [e for e in exps if e.kind == "excite"]
    pend = fit.fit_fall(falls, base.params["g"], base.effective_length()) if falls else None
    act = (fit.fit_vfd(excites) if kind == "vfd" else fit.fit_force(excites)) if excites else None
    if args.cart_mass is not None and not args.cart_mass > 0:
        raise UserError("--cart-mass must be positive [kg]")
    try:
        model, comments, notes = build.identified_model(
            base, pend, act, kind, args.name, _log_sensors(exps), moving_mass=args.cart_mass
        )
    except ValueError as e:
        raise UserError(str(e)) from None
    rig_s = sum(e.duration for e in exps)
    header = (
        f"identified by pendulum identify from {len(falls)} fall test(s) and {len(excites)} excitation(s), "
        f"{rig_s:.1f} s of rig time:\n"
        + "\n".join(f"  {Path(e.path).name} ({e.kind}, {e.duration:.1f} s)" for e in exps)
        + f"\nbase model: {base.name} ({base.source})"
    )
    if args.out:
        Path(args.out).write_text(model_to_toml(model, comments, header))
    png = None
    if args.plot is not None:
        png = (
            Path(args.plot)
            if args.plot
            else (Path(args.out).with_suffix(".png") if args.out else Path(args.logs[0]).with_name("identify.png"))
        )
        _plot_fits([r for r in (pend, act) if r is not None], png, kind)
    results = {"pendulum": pend, "actuator": act}
    if args.json:
        out = {
            "logs": [e.path for e in exps],
            "rig_seconds": rig_s,
            "actuator_kind": kind,
            "estimates": {k: {n: v.as_dict() for n, v in r.estimates.items()} for k, r in results.items() if r},
            "fit_percent": {
                f"{Path(s.experiment.path).name}:{s.signal}": s.fit_percent
                for r in results.values()
                if r
                for s in r.series
            },
            "not_identifiable": list(UNIDENTIFIABLE),
            "notes": notes,
            "model": {"params": model.params, "actuator": model.actuator, "limits": model.limits},
            "written": args.out,
            "plot": str(png) if png else None,
        }
        print(json.dumps(out))
        return 0
    print(
        f"identified from {len(args.logs)} log(s): {len(falls)} fall test(s), {len(excites)} excitation(s), "
        f"{rig_s:.1f} s of rig time"
    )
    if pend is not None:
        print("pendulum (fall tests):")
        for n in ("L", "omega", "zeta"):
            if n in pend.estimates:
                print(f"  {n:<18} {pend.estimates[n].text()}")
        _print_quality(pend, "theta", "rad")
    else:
        print("pendulum: no fall test given: L kept from the base model")
    if act is not None:
        print(f"actuator ({kind}, excitations):")
        for n, est in act.estimates.items():
            print(f"  {n:<18} {est.text()}")
        if kind == "force":
            a = model.actuator
            mass = model.params["M"] + model.params["m"]
            print(
                f"  = full_scale {a['full_scale']:.4g} N, deadband {a['deadband']:.3g} N, b {model.params['b']:.4g} "
                f"kg/s, coulomb {model.params['coulomb']:.3g} N with M + m = {mass:g} kg "
                + ("(--cart-mass)" if args.cart_mass else "(the base model's: an assumption; --cart-mass KG)")
            )
        _print_quality(act, "x", "m")
    else:
        print("actuator: no excitation given: kept from the base model")
    print("not identifiable from these experiments:")
    for u in UNIDENTIFIABLE:
        print(f"  {u}")
    if args.out:
        print(f"wrote {args.out}: pendulum gains --model {args.out} --out PARAMS.toml")
    if png:
        print(f"plot: {png}")
    return 0


def _print_quality(r, what, unit):
    for s in r.series:
        print(f"  fit {Path(s.experiment.path).name}: {s.fit_percent:.1f} % ({what} RMS error {s.rms:.3g} {unit})")


def _plot_fits(results, png: Path, kind: str) -> None:
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = [s for r in results for s in r.series]
    fig, axes = plt.subplots(len(series), 1, figsize=(10, 2.6 * len(series)), squeeze=False)
    for ax, s in zip(axes[:, 0], series):
        e = s.experiment
        scale, unit = (np.degrees(1.0), "deg") if s.signal == "theta" else (1000.0, "mm")
        ax.step(s.t, s.measured * scale, where="post", color="0.5", lw=0.9, label="measured")
        ax.plot(
            s.t,
            s.model * scale,
            color="C1",
            lw=1.2,
            label="model" + (" (0.5 s predictions from the measured state)" if s.signal == "x" else ""),
        )
        ax.set_ylabel(f"{'θ' if s.signal == 'theta' else 'x'} [{unit}]")
        ax.set_title(f"{Path(e.path).name}: {e.kind} ({e.signal}), fit {s.fit_percent:.1f} %", fontsize=9)
        if e.kind == "excite":
            a2 = ax.twinx()
            a2.plot(s.t, e.n, color="C0", lw=0.6, alpha=0.5)
            a2.set_ylabel("command [full scale]", color="C0", fontsize=8)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1, 0].set_xlabel("t [s] from the experiment's start")
    fig.suptitle(f"identification: measured vs model (actuator {kind})")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


# ---- validate ------------------------------------------------------------------------------------
def _add_validate(sub, shared):
    p = sub.add_parser(
        "validate",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="replay a closed-loop log's measured command through a model and report how well it predicts",
        description="Replay the command the board sent in a closed-loop log (RUNNING rows) through the model, "
        "restarting from the firmware's estimate every --horizon seconds (the upright pendulum is "
        "unstable: a replay from the start alone diverges for any model short of perfect), and "
        "report how well it predicts the measured theta and x (fit %: 100 exact, 0 no better than "
        "the mean; RMS errors).",
        epilog="example:\n  pendulum validate run.csv --model rig_id.toml --plot\n"
        "verdict GOOD when theta's RMS error is at most one angle count "
        "(or 3 x the log's own sample noise) and\n"
        "x's fit is at least 50 % (or its error within 20 cart counts); POOR otherwise, with the reason "
        "(exit status 0 either way; --json: verdict).",
    )
    p.add_argument("log", metavar="LOG", help="a telemetry log with RUNNING rows (pendulum log)")
    p.add_argument("--model", required=True, help="model name or TOML file")
    p.add_argument(
        "--horizon",
        type=float,
        help="seconds predicted from each restart (default 1.5/omega of the model, within 0.2-1 s: 1 s for seed 002)",
    )
    p.add_argument(
        "--plot", nargs="?", const="", metavar="PNG", help="measured vs predicted (default LOG.validate.png)"
    )
    p.set_defaults(handler=cmd_validate)


def cmd_validate(args) -> int:
    from host.identify import experiments as ex
    from host.identify.validate import replay
    from host.model.catalog import load_model
    from host.identify.validate import default_horizon, verdict

    if args.horizon is not None and not args.horizon > 0:
        raise UserError("--horizon must be positive")
    model = load_model(args.model)
    horizon = args.horizon if args.horizon is not None else default_horizon(model)
    runs = ex.load(args.log, want="closed_loop")
    e = max(runs, key=lambda r: r.duration)
    v = replay(model, e, horizon)
    good, why = verdict(v)
    png = None
    if args.plot is not None:
        png = Path(args.plot) if args.plot else Path(args.log).with_suffix(".validate.png")
        _plot_validation(v, png, model.name)
    if args.json:
        print(
            json.dumps(
                {
                    **v.as_dict(),
                    "model": model.name,
                    "plot": str(png) if png else None,
                    "verdict": "GOOD" if good else "POOR",
                    "why": why,
                }
            )
        )
        return 0
    print(
        f"{Path(args.log).name}: {e.duration:.1f} s of closed loop, model {model.name} ({model.actuator_kind}), "
        f"{horizon:.3g}-s predictions from the firmware's estimate"
    )
    q = e.theta_count
    print(
        f"  theta: fit {v.theta.fit_percent:.1f} %, RMS error {v.theta.rms:.3g} rad (the angle's quantisation "
        f"alone is {q / 12**0.5:.3g} rad RMS)"
    )
    print(f"  x:     fit {v.x.fit_percent:.1f} %, RMS error {v.x.rms:.3g} m")
    print(
        "verdict: GOOD (the model predicts the run to the sensors' resolution)"
        if good
        else "verdict: POOR: " + "; ".join(why)
    )
    if png:
        print(f"plot: {png}")
    return 0


def _plot_validation(v, png: Path, name: str) -> None:
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(10, 6))
    for ax, s, scale, label in ((axes[0], v.theta, np.degrees(1.0), "θ [deg]"), (axes[1], v.x, 1000.0, "x [mm]")):
        ax.step(s.t, s.measured * scale, where="post", color="0.5", lw=0.9, label="measured")
        ax.plot(s.t, s.model * scale, color="C1", lw=1.0, label=f"model {name}, {v.horizon:g}-s predictions")
        ax.set_ylabel(label)
        ax.set_title(f"fit {s.fit_percent:.1f} %, RMS error {s.rms:.3g}", fontsize=9)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s] from the start of RUNNING")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def register(sub, shared) -> None:
    _add_excite(sub, shared)
    _add_identify(sub, shared)
    _add_validate(sub, shared)
