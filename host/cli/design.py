"""The design subcommands: ``gains`` (state feedback and the firmware's observer), ``models``, ``params``,
``reproduce``."""

from __future__ import annotations

import argparse
import json

import host
from host.cli.common import complex_pair, floats, fmt_complex, fmt_matrix, writable
from host.errors import UserError
from host.firmware.defs import TICK_S


# ---- gains ---------------------------------------------------------------------
def _add_gains(sub, shared):
    from host.design.methods import METHODS  # not host.gains: the parser is built at every command's start

    p = sub.add_parser(
        "gains",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="design state-feedback gains and the firmware's observer",
        description="Design K (u = -K x, state order x, xdot, theta, thetadot) and the observer "
        "the firmware runs, for a plant model.\n\nWith no method options this is the "
        "project's recommended design for the rig (seed002): discrete LQR at 10 ms "
        "(Bryson's rule Q, R) plus the steady-state Kalman estimator fed by the "
        "sensors' quantisation noise.",
        epilog="examples:\n"
        "  pendulum gains                                  # recommended rig design\n"
        "  pendulum gains --out rig.toml                   # parameter file for pendulum flash\n"
        "  pendulum gains --model seed000 --method ackermann --poles=-1+1.732j,-1-1.732j,-5,-5\n"
        "  pendulum gains --model seed001 --method lqr --q 1,1,1,1 --r 1 --native-order\n"
        "  pendulum gains --method dplace --poles=-3,-4,-5,-6 --observer poles "
        "--observer-poles 0.5,0.5,0.6,0.6\n"
        "  pendulum gains --model my_rig.toml --json\n"
        "(poles that start with '-' need --poles=... so they are not read as options)",
    )
    p.add_argument(
        "--model", default="seed002", help="built-in model name (seed000, seed001, seed002 = rig) or a TOML file path"
    )
    p.add_argument(
        "--method", choices=METHODS, default="dlqr", help="dlqr (default), lqr, place, ackermann, bass-gura, dplace"
    )
    p.add_argument(
        "--poles",
        help="desired closed-loop poles, e.g. '-1+1.732j,-1-1.732j,-5,-5' "
        "(s plane; z plane for dplace with --poles-in-z)",
    )
    p.add_argument("--poles-in-z", action="store_true", help="dplace: --poles are z-plane poles")
    p.add_argument(
        "--q",
        help="LQR state weights, 4 numbers in (x, xdot, theta, thetadot) order "
        "(in the model's native order with --native-order)",
    )
    p.add_argument("--r", type=float, help="LQR input weight")
    p.add_argument("--ts", type=float, default=TICK_S, help=f"sample period [s] (firmware: {TICK_S:g})")
    p.add_argument(
        "--delay",
        action="store_true",
        help="design for one sample of computation delay (augmented state; "
        "not flashable: the firmware applies u in the same tick)",
    )
    p.add_argument(
        "--observer",
        choices=("kalman", "poles", "none"),
        default="kalman",
        help="kalman (default): steady-state Kalman filter from quantisation noise; "
        "poles: placed estimator poles (z plane); none: finite differences",
    )
    p.add_argument("--observer-poles", help="z-plane estimator poles for --observer poles")
    p.add_argument(
        "--force-noise",
        type=float,
        default=None,
        help="Kalman process noise: std of a disturbance on u [N, or m/s for a vfd actuator] (default 1.0 N, "
        "1e-05 N with an angle noise, 0.03 m/s)",
    )
    p.add_argument(
        "--angle-noise",
        type=float,
        default=None,
        metavar="RAD",
        help="Kalman: std of the angle sensor's noise beyond quantisation [rad] (+-a uniform is "
        "a/sqrt(3)); default the model file's sensors.theta_noise_std, else 0. Above 0: the noise design "
        "(held start over 2 s, the firmware's time-varying start, no catch; docs/control.md), which holds only "
        "on an exact model: for the simulated board, not a real rig",
    )
    p.add_argument(
        "--bias-noise",
        type=float,
        default=None,
        metavar="RAD",
        help="Kalman: random walk of the angle-zero error per tick [rad], estimated as a fifth "
        "state (obs_l40, obs_l41), e.g. 1e-4 for a zero off by up to a count; "
        "0 = no such state (default)",
    )
    p.add_argument(
        "--angle-state-noise",
        metavar="THETA,THETADOT",
        help="Kalman: std of white process noise per tick on theta [rad] and thetadot [rad/s], so "
        "that the filter trusts the measured angle over its model's pendulum (default 0,0; 3e-3,2e-3 "
        "holds L 1.0-6 m on Table I's cart, docs/control.md)",
    )
    p.add_argument(
        "--theta0", type=float, default=0.04, help="initial angle [rad] of the saturation-check recovery (default 0.04)"
    )
    p.add_argument("--u-max", type=float, help="actuator limit [N, or m/s for a vfd actuator] (default: the model's)")
    p.add_argument(
        "--native-order",
        action="store_true",
        help="also show K in the model's own state order (e.g. seed001's x, phi, xdot, phidot); "
        "--q is then read in that order",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        help="write a firmware parameter file (TOML) for pendulum flash; "
        "refused (exit 2) for a design this report calls unstable or "
        "not recovered, unless --force",
    )
    p.add_argument("--force", action="store_true", help="--out: write the file even for such a design")
    p.add_argument(
        "--no-reach",
        action="store_true",
        help="skip the reach sweep and the model tolerance on the simulated board (a few seconds; without the "
        "sweep --out leaves capture_window, capture_reach and the wide catch at the firmware's defaults)",
    )
    p.set_defaults(handler=cmd_gains)


def design_from_args(args):
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy
    from host.gains import design
    from host.model.catalog import load_model
    from host.model.plant import order_transform

    model = load_model(args.model)
    Q = R = None
    if args.q is not None or args.r is not None:
        if args.q is not None:
            floats(args.q, 4, "--q")
        if args.q is None or args.r is None:
            raise UserError("give both --q and --r (or neither, for Bryson's rule)")
        q = np.array(floats(args.q, 4, "--q"))
        if args.native_order and model.kind == "linear":
            T = order_transform(model.native_order, model.angle_sign)
            Qm = T @ np.diag(q) @ T.T  # x_n' Q_n x_n = x' (T Q_n T') x with x_n = T^-1 x, T orthogonal
            Q = Qm
        else:
            Q = q
        R = args.r
    if args.method in ("lqr", "dlqr") and args.poles:
        raise UserError(f"--poles is not used by --method {args.method}")
    if args.method not in ("lqr", "dlqr") and (args.q or args.r is not None):
        raise UserError(f"--q/--r are not used by --method {args.method}")
    if args.method not in ("lqr", "dlqr") and not args.poles:
        raise UserError(f"--method {args.method} needs --poles (e.g. --poles=-1+1.732j,-1-1.732j,-5,-5)")
    if args.observer == "poles" and not args.observer_poles:
        raise UserError("--observer poles needs --observer-poles (z plane, e.g. --observer-poles 0.5,0.5,0.6,0.6)")
    if args.delay and args.method not in ("dlqr", "dplace"):
        raise UserError("--delay needs a discrete method (--method dlqr or dplace)")
    d = design(
        model,
        method=args.method,
        poles=args.poles,
        Q=Q,
        R=R,
        ts=args.ts,
        delay=args.delay,
        poles_in_z=args.poles_in_z,
        observer=args.observer,
        observer_poles_z=args.observer_poles,
        force_std=args.force_noise,
        theta0=args.theta0,
        u_max=args.u_max,
        angle_noise=args.angle_noise,
        bias_std=args.bias_noise,
        angle_state_std=(
            floats(args.angle_state_noise, 2, "--angle-state-noise") if args.angle_state_noise is not None else None
        ),
    )
    return model, d


def design_to_json(model, d, native=False) -> dict:
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy
    from host.gains import pole_info

    out = {
        "model": model.name,
        "model_source": model.source,
        "method": d.method,
        "actuator": dict(model.actuator),
        "u_unit": model.u_unit,
        "discrete": d.discrete,
        "ts": d.ts,
        "delay": d.delay,
        "state_order": d.state_order,
        "K": [float(v) for v in d.K.ravel()],
        "closed_loop_poles": [complex_pair(p) for p in d.closed_loop],
        "closed_loop_poles_plane": "z" if d.discrete else "s",
        "closed_loop_poles_z": [complex_pair(p) for p in d.closed_loop_z],
        "pole_details": [pole_info(p, d.discrete, d.ts) for p in d.closed_loop],
        "open_loop_poles": [complex_pair(p) for p in d.open_loop],
        "controllability_rank": d.controllability["rank"],
        "observability_rank": d.observability["rank"],
        "A": d.A.tolist(),
        "B": d.B.ravel().tolist(),
        "Ad": d.Ad.tolist(),
        "Bd": d.Bd.ravel().tolist(),
        "notes": d.notes,
    }
    if d.poles_requested is not None:
        out["poles_requested"] = [complex_pair(p) for p in d.poles_requested]
    if d.Q is not None:
        out["Q"] = np.diag(d.Q).tolist() if np.allclose(d.Q, np.diag(np.diag(d.Q))) else d.Q.tolist()
        out["R"] = d.R
    if d.observer is not None:
        ob = d.observer
        out["observer"] = {
            "kind": ob.kind,
            "form": "current estimator: x_hat = x_bar + L (y - C x_bar); u = sat(-K x_hat); x_bar = A x_hat + B u",
            "A": ob.A.tolist(),
            "B": ob.B.tolist(),
            "L": ob.L.tolist(),
            "L_bias": [float(v) for v in ob.L_bias],
            "poles_z": [complex_pair(p) for p in ob.poles_z],
        }
        if ob.kind == "kalman":
            out["observer"]["measurement_variance"] = [float(v) for v in ob.Rv]
            out["observer"]["force_noise_std"] = ob.force_std
            out["observer"]["angle_noise_std"] = ob.angle_noise
            out["observer"]["bias_noise_std"] = ob.bias_std
            out["observer"]["angle_state_noise_std"] = list(ob.angle_state_std)
    if d.saturation is not None:
        out["saturation_check"] = {
            k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v) if isinstance(v, (float, np.floating)) else v)
            for k, v in d.saturation.items()
        }
    nat = native_gain(model, d) if native else None
    if nat is not None:
        out["native_state_order"], out["K_native"] = nat
    return out


def native_gain(model, d):
    """(the model's own state order, K in it) for --native-order, the same for text and JSON; None with
    --delay (K then has the delayed input as a fifth state). A physical model's own order is the project's."""
    from host.model.plant import gain_to_native

    if d.delay:
        return None
    if model.kind == "linear":
        return list(model.native_order), gain_to_native(d.K, model.native_order, model.angle_sign).ravel().tolist()
    return list(d.state_order), [float(v) for v in d.K.ravel()]


def _print_design(model, d, native, verbose):
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy
    from host.gains import pole_info

    w = print
    w(f"model   {model.name}: {model.description}")
    w(
        f"actuator {model.actuator_kind}: u in {model.u_unit}, full scale {model.actuator['full_scale']:g} "
        f"{model.u_unit}" + (f", lag {model.actuator['tau']:g} s" if model.actuator_kind == "vfd" else "")
    )
    w(
        f"method  {d.method}"
        + (f" (discrete, ZOH at {d.ts * 1e3:g} ms)" if d.discrete else " (continuous)")
        + (" with one sample of computation delay" if d.delay else "")
    )
    w(f"open-loop poles (s): {', '.join(fmt_complex(p) for p in sorted(d.open_loop, key=lambda c: c.real))}")
    w(
        f"controllable: rank {d.controllability['rank']}/4   observable from (x, theta): "
        f"rank {d.observability['rank']}/4"
    )
    if d.Q is not None:
        w(f"Q = diag({', '.join(f'{v:.6g}' for v in np.diag(d.Q))})   R = {d.R:.6g}")
    for n in d.notes:
        w(f"note    {n}")
    w("")
    w(f"K ({', '.join(d.state_order)}), u = -K x:")
    w("    [" + ", ".join(f"{v:.6g}" for v in d.K.ravel()) + "]")
    nat = native_gain(model, d) if native else None
    if nat is not None:
        order, Kn = nat
        w(f"K in the model's own order ({', '.join(order)}):")
        w("    [" + ", ".join(f"{v:.6g}" for v in Kn) + "]")
    w("")
    w(f"closed-loop poles ({'z' if d.discrete else 's'} plane design; s = ln(z)/Ts):")
    w(f"    {'s':>22}  {'z':>24}  {'|z|':>8}  {'zeta':>7}  {'wn [rad/s]':>10}")
    for p in d.closed_loop:
        i = pole_info(p, d.discrete, d.ts)
        s, z = complex(*i["s"]), complex(*i["z"])
        w(f"    {fmt_complex(s):>22}  {fmt_complex(z, 7):>24}  {i['abs_z']:8.5f}  {i['zeta']:7.4f}  {i['wn']:10.4g}")
    if not d.discrete:
        w(f"  sampled at {d.ts * 1e3:g} ms, max |z| = {max(abs(z) for z in d.closed_loop_z):.5f}")
    if d.observer is not None:
        ob = d.observer
        w("")
        w(
            f"observer ({ob.kind}), firmware form: x_hat = x_bar + L (y - C x_bar); "
            "u = sat(-K x_hat); x_bar = A x_hat + B u"
        )
        if ob.kind == "kalman":
            w(
                f"  measurement variances (q^2/12 + noise^2): x {ob.Rv[0]:.4g} m^2, theta {ob.Rv[1]:.4g} rad^2 "
                f"(angle noise std {ob.angle_noise:g} rad); input noise std {ob.force_std:g} {model.u_unit}; "
                f"angle-zero error random walk {ob.bias_std:g} rad/tick; angle states' noise "
                f"{ob.angle_state_std[0]:g} rad, {ob.angle_state_std[1]:g} rad/s per tick"
            )
        w("  L (columns x, theta; last row: the angle-zero error d, measured theta = theta + d):")
        w(fmt_matrix(np.vstack([ob.L, np.asarray(ob.L_bias).reshape(1, 2)])))
        if verbose:
            w("  A:")
            w(fmt_matrix(ob.A))
            w("  B: [" + ", ".join(f"{v:.7g}" for v in ob.B) + "]")
        w("  estimator poles (z): " + ", ".join(fmt_complex(p) for p in ob.poles_z))
    if d.catch is not None:
        c = d.catch

        def gains_of(prefix, names):
            return "[" + ", ".join(f"{c[prefix + n]:.6g}" for n in names) + "]"

        w("")
        w('catch laws (firmware, docs/protocol.md "Catch"), chosen once from |theta_hat| at the RUNNING entry:')
        w(
            f"  from {c['catch_theta_min']:g} rad, the catch: u = -kc (xdot, theta, thetadot), "
            f"kc = {gains_of('kc_', ('xdot', 'theta', 'thetadot'))}; hand-over once the pendulum stands still"
        )
        from host.gains import CATCH_OFF, WIDE_CATCH_THETA

        wide_on = c["catch_wide_theta"] < CATCH_OFF
        w(
            f"  {'from %g rad' % c['catch_wide_theta'] if wide_on else 'off (catch_wide_theta 1 rad)'}, the wide "
            f"catch: u = -kw x, kw = {gains_of('kw_', ('x', 'xdot', 'theta', 'thetadot'))}; hand-over as the cart "
            "turns back"
        )
        if not wide_on:
            w(
                f"    written off: its threshold would be {WIDE_CATCH_THETA:g} rad, enabled by hand only after a sweep "
                "of every release below it passes on this rig's model (issue 19; docs/control.md)"
            )
        w(f"  then the LQR towards a cart target returning to x = 0 at {c['return_rate']:.4g} 1/s")
        w(
            '  every limit is a braking stop before the soft limit (docs/protocol.md "Stopping"): a catch that runs '
            "the cart towards the rail ends in CART_LIMIT where its stopping point passes cart_soft_limit"
        )
    if d.saturation is not None:
        s = d.saturation
        w("")
        w(
            f"saturation check: recovery from theta0 = {s['theta0']:g} rad "
            f"({'observer on quantised sensors' if s['with_observer'] else 'full state'}, nonlinear plant)"
        )
        w(
            f"  peak |u| demanded {s['peak_u_demand']:.4g} {model.u_unit} vs limit {s['u_max']:g} {model.u_unit}"
            f" -> {'SATURATES' if s['saturates'] else 'within limit'}"
        )
        w(
            f"  peak |x| {s['peak_x']:.3f} m, peak |theta| {s['peak_theta']:.4f} rad, "
            f"{'recovered inside the limits' if s['stayed_inside'] else 'NOT recovered inside the limits'}"
            f" (rail ±{model.limits['x_max']:g} m, angle ±{model.limits['theta_max']:g} rad)"
        )
        if "peak_x_stop" in s:
            w(
                f"  stopping point (braking at {s['brake_decel']:.3g} m/s^2) at most {s['peak_x_stop']:.3f} m: "
                + (
                    f"passes the board's default cart_soft_limit {s['soft_limit']:g} m at {s['soft_limit_at_s']:.2f} s"
                    " (on the board: CART_LIMIT, a braking stop; this check runs the linear design without a "
                    "catch, the reach sweep runs the firmware and is the verdict)"
                    if s["soft_limit_passed"]
                    else f"inside the board's default cart_soft_limit {s['soft_limit']:g} m"
                )
            )


def cmd_gains(args) -> int:
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy
    from host.files import paramfile
    from host.gains import firmware_params

    if args.out:
        writable(args.out)
    model, d = design_from_args(args)
    # a value outside the firmware's table (a gain beyond +-1e5, say) cannot be loaded: no sweep, and --out refuses
    try:
        paramfile.validate(firmware_params(d))
        refusal = None
    except paramfile.ParamFileError as e:
        refusal = f"the firmware would refuse it: {e}"
    capture = None if args.no_reach or refusal else reach_of(model, d, quiet=args.json)
    tolerance = None if capture is None else tolerance_of(model, with_capture(firmware_params(d), capture))
    problems = design_problems(d, capture) + ([refusal] if refusal else [])
    refused = bool(args.out and problems and not args.force)
    if args.out and args.force and refusal:
        raise UserError(f"not writing {args.out}, even with --force: {refusal}; change the design")
    if args.out and not refused:
        values = with_capture(firmware_params(d), capture)
        header = [
            f"pendulum gains parameter file (host {host.__version__})",
            f"model: {model.name} ({model.source})",
            f"method: {d.method}"
            + (f", Ts = {d.ts:g} s" if d.discrete else ", continuous")
            + (f", Q = diag({', '.join(f'{v:.6g}' for v in np.diag(d.Q))}), R = {d.R:.6g}" if d.Q is not None else "")
            + (f", poles {', '.join(fmt_complex(p) for p in d.poles_requested)}" if d.poles_requested else ""),
            f"observer: {d.observer.kind if d.observer else 'none (finite differences)'}",
            "state order (x, xdot, theta, thetadot), SI, u = -K x, u in "
            + ("m/s (a VFD's speed command)" if model.actuator_kind == "vfd" else "N"),
        ]
        paramfile.write(args.out, values, header)
    if args.json:
        out = design_to_json(model, d, args.native_order)
        out["problems"] = problems
        if capture is not None:
            out["reach"] = capture_to_json(capture)
        if tolerance is not None:
            out["model_tolerance"] = [
                {
                    "factor": o.factor,
                    "level": o.level,
                    "recovered": o.release.recovered,
                    "end": o.release.end,
                    "at_s": None if o.release.at_s is None else round(o.release.at_s, 2),
                }
                for o in tolerance
            ]
        if args.out and not refused:
            out["written"] = args.out
        print(json.dumps(out))
    else:
        _print_design(model, d, args.native_order, args.verbose)
        _print_capture(model, d, capture, "--no-reach" if args.no_reach else refusal)
        if tolerance is not None:
            _print_tolerance(tolerance)
        if args.out and not refused:
            print(
                f"\nwrote {args.out} ({len(with_capture(firmware_params(d), capture))} parameters)"
                + (f" despite: {'; '.join(problems)} (--force)" if problems else "")
            )
    if refused:
        raise UserError(
            f"not writing {args.out}: {'; '.join(problems)}; change the design, or add --force to write it anyway"
        )
    return 0


def reach_of(model, d, quiet=False):
    """The reach sweep of the design on its model's simulated board (host.analysis.reach), or None where
    there is nothing to simulate: a linear model without physical parameters, a one-sample-delay design."""
    import sys
    from host.analysis import reach
    from host.gains import CATCH_OFF, WIDE_CATCH_THETA, firmware_params
    from host.sim_plant import PlantConfig

    if model.kind != "cart_pendulum" or d.delay or d.K.shape[1] != 4:
        return None
    cfg = PlantConfig.from_model(model)
    count = {"n": 0}

    def progress(label, r):
        count["n"] += 1
        if not quiet and sys.stderr.isatty() and count["n"] % 10 == 0:
            print(f"\rreach sweep ({label}): {r.theta0:.4f} rad ...", end="", file=sys.stderr, flush=True)

    wide = WIDE_CATCH_THETA if d.catch is not None else None
    out = reach.capture_settings(cfg, firmware_params(d), wide, CATCH_OFF, progress)
    if not quiet and sys.stderr.isatty():
        print("\r" + " " * 60 + "\r", end="", file=sys.stderr, flush=True)
    return out


def tolerance_of(model, values: dict):
    """The design's firmware parameters ``values`` on the model's simulated rig with each of its cart mass,
    pendulum mass, inertia, cart friction and drive gain a little off (host.analysis.reach.model_tolerance)."""
    from host.analysis import reach
    from host.sim_plant import PlantConfig

    return reach.model_tolerance(PlantConfig.from_model(model), values)


def _print_tolerance(tolerance) -> None:
    from host.analysis.reach import TOLERANCE_OFF, TOLERANCE_S, TOLERANCE_THETA0

    falls = [o for o in tolerance if not o.release.recovered]
    head = (
        f"model tolerance (the simulated board, no noise; M, m, I, b and the drive's gain each "
        f"{100 * TOLERANCE_OFF:g} % off the model, one at a time; released at {TOLERANCE_THETA0:g} rad, "
        f"{TOLERANCE_S:g} s): "
    )
    if not falls:
        print(f"{head}held on all {len(tolerance)} rigs")
        return
    print(
        f"{head}FALLS on {len(falls)} of {len(tolerance)}: "
        + ", ".join(
            f"{o.factor} x{o.level:g} ({o.release.end}"
            + (f" {o.release.at_s:.1f} s after the release)" if o.release.at_s is not None else ")")
            for o in falls
        )
    )
    print('  on a rig, this design needs a model closer than that (docs/usage.md, "Model tolerance")')


def with_capture(values: dict, capture) -> dict:
    """The parameter file's values with the sweep's capture_window, capture_reach and wide catch."""
    if capture is None or capture.capture_reach <= 0:
        return values
    from host.gains import CATCH_OFF, WIDE_CATCH_THETA

    return {**values, **capture.values(CATCH_OFF, WIDE_CATCH_THETA)}


def capture_to_json(c) -> dict:
    def one(r):
        if r is None:
            return None
        f = r.first_failure
        return {
            "reach": r.reach,
            "releases": r.runs,
            "first_failure": None if f is None else {"theta0": f.theta0, "end": f.end, "at_s": f.at_s},
        }

    from host.analysis.reach import GRID_STEP

    return {
        "grid_step": GRID_STEP,
        "wide_catch_off": one(c.plain),
        "wide_catch_on": one(c.wide),
        "wide_catch_written": c.wide_on,
        "wide_catch_unneeded": c.wide_unneeded,
        "capture_reach": c.capture_reach,
        "capture_window": c.capture_window,
    }


def _print_capture(model, d, c, skipped: str | None) -> None:
    """``skipped``: why the sweep did not run when that was not the model's or the design's kind (--no-reach, or
    the firmware's refusal of a value)."""
    from host.analysis.reach import CAPTURE_WINDOW_FRACTION, GRID_STEP, REFINE

    print("")
    if c is None:
        why = (
            skipped
            if skipped
            else "the model has no physical parameters to simulate"
            if model.kind != "cart_pendulum"
            else "a one-sample-delay design cannot run on the firmware"
        )
        print(f"reach: not swept ({why}); a parameter file keeps the firmware's capture_window and capture_reach")
        return
    print(
        f"reach (releases from rest on the simulated board, the firmware's own core, this model, no added "
        f"noise, the firmware's default limits; every release on a {GRID_STEP:g} rad grid, "
        f"{GRID_STEP / REFINE:g} rad "
        "in the last cell, below it recovered):"
    )
    print(f"  wide catch off: {c.plain.describe()}")
    if c.wide_unneeded:
        print(
            "  wide catch on:  not swept: the design recovers every release up to the sweep's limit, which the wide "
            "catch cannot pass; written off"
        )
    if c.wide is not None:
        print(f"  wide catch on:  {c.wide.describe()}")
        print(
            f"  the wide catch is written {'ON' if c.wide_on else 'off'}"
            + ("" if c.wide_on else ": it reaches no further than the design without it")
        )
    print(
        f"  capture_reach {c.capture_reach:g} rad, capture_window {c.capture_window:g} rad "
        f"({CAPTURE_WINDOW_FRACTION:g} of the reach: a hand lets go with the pendulum moving a little)"
    )


def design_problems(d, capture=None) -> list[str]:
    """Why the design's own report says it should not be flashed: an unstable sampled loop or observer,
    no recovery inside the limits in the saturation check, or no release recovered in the reach sweep."""
    out = []
    if capture is not None and capture.capture_reach <= 0:
        out.append(
            "no release recovered in the reach sweep on the simulated board (even 0.0005 rad: "
            + (capture.plain.first_failure.end if capture.plain.first_failure else "?")
            + ")"
        )
    if d.closed_loop_z is not None and len(d.closed_loop_z) and max(abs(z) for z in d.closed_loop_z) >= 1:
        out.append(f"the sampled closed loop is unstable (max |z| = {max(abs(z) for z in d.closed_loop_z):.4f})")
    if d.observer is not None and max(abs(z) for z in d.observer.poles_z) >= 1:
        out.append(f"the observer is unstable (max |z| = {max(abs(z) for z in d.observer.poles_z):.4f})")
    unstable = any("unstable" in o for o in out)  # then that is the whole story: the release check is moot
    if d.saturation is not None and not d.saturation["stayed_inside"] and not unstable:
        out.append(
            f"the saturation check did not recover from theta0 = {d.saturation['theta0']:g} rad inside "
            "the limits (a smaller --theta0, the largest release you will make, or a larger --u-max if the "
            "drive has it; "
            + (
                "the reach sweep above says which releases this design does recover)"
                if capture is not None
                else "the reach sweep, without --no-reach, says which releases this design does recover)"
            )
        )
    return out


# ---- small informational commands ------------------------------------------------
def _add_models(sub, shared):
    p = sub.add_parser(
        "models",
        parents=[shared],
        help="list the built-in models (plants and Lagrangians)",
        description="The built-in models: plants for gains and sim (kind cart_pendulum or linear; "
        "'rig' is an alias of seed002) and Lagrangians for derive and analyze (every "
        "cart_pendulum plant is also one). A TOML file path works wherever a name does.",
    )
    p.set_defaults(handler=cmd_models)


def _lagrangian_description(path) -> str:
    import tomllib

    try:
        return str(tomllib.loads(path.read_text()).get("model", {}).get("description", ""))
    except (OSError, tomllib.TOMLDecodeError):
        return ""


def cmd_models(args) -> int:
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy
    from host.model.catalog import ALIASES, LAGRANGIAN_DIR, builtin_lagrangian_names, builtin_names, load_model

    rows = []
    for n in builtin_names():
        m = load_model(n)
        A, _ = m.linearise()
        rows.append(
            {
                "name": n,
                "aliases": sorted(a for a, target in ALIASES.items() if target == n),
                "kind": m.kind,
                "description": m.description,
                "source": m.source,
                "used_by": "gains, sim, derive, analyze" if m.kind == "cart_pendulum" else "gains",
                "open_loop_poles": [complex_pair(p) for p in np.linalg.eigvals(A)],
            }
        )
    for n in builtin_lagrangian_names():
        path = LAGRANGIAN_DIR / f"{n}.toml"
        rows.append(
            {
                "name": n,
                "kind": "lagrangian",
                "description": _lagrangian_description(path),
                "source": str(path),
                "used_by": "derive, analyze",
            }
        )
    if args.json:
        print(json.dumps({"models": rows}))
    else:
        labels = [" = ".join(map(str, [r["name"], *r.get("aliases", [])])) for r in rows]  # seed002 = rig
        width = max(map(len, labels)) + 2
        for label, r in zip(labels, rows):
            print(f"{label:{width}} {r['kind']:14} {r['used_by']:28} {r['description']}")
    return 0


def _add_params(sub, shared):
    p = sub.add_parser(
        "params",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="show the firmware parameter table (and a board's values with --port)",
        description="The firmware's parameter table: id, name, type, default, range, unit, LIVE "
        "(changeable while RUNNING). With --port, the board's current values next to the "
        "defaults (* marks a value that differs). --check FILE validates a parameter "
        "file: names, ranges and the cross-parameter rules the board enforces (a "
        "parameter the file leaves out counts with its default, or with the board's "
        "value when --port is given).",
        epilog="examples:\n  pendulum params\n  pendulum params --port /tmp/pendulum\n"
        "  pendulum params --check rig.toml [--port /tmp/pendulum]",
    )
    p.add_argument("--check", metavar="FILE", help="validate a parameter file against the table and the rules")
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for each reply with --port (default 1)")
    p.set_defaults(handler=cmd_params)


def _board_values(args) -> dict | None:
    if not args.port:
        return None
    from host.link.client import Client

    with Client(args.port, baud=args.baud, timeout=args.timeout) as c:
        c.hello(attempts=3)
        return c.get_params()


def cmd_params(args) -> int:
    from host.errors import ParamFileError
    from host.firmware import defs as fd
    from host.files import paramfile

    board = _board_values(args)
    if args.check:
        vals = paramfile.read(args.check)
        broken = paramfile.broken_rules(vals, board, "board's")
        if broken:
            raise ParamFileError(f"{args.check}: " + "; ".join(broken))
        if args.json:
            print(json.dumps({"file": args.check, "valid": True, "values": vals}))
        else:
            print(
                f"{args.check}: {len(vals)} parameters, all inside the firmware's ranges, and the "
                f"cross-parameter rules hold (with the {'board' if board else 'default'} values of the others)"
            )
        return 0
    ps = fd.load_params()
    if args.json:
        rows = [dict(p.__dict__, **({"board": board[p.name]} if board else {})) for p in ps]
        print(json.dumps({"hash": fd.table_hash(), "params": rows, **({"port": args.port} if board else {})}))
    else:
        print(
            f"parameter table hash 0x{fd.table_hash():04X} ({len(ps)} parameters)"
            + (f"; board values from {args.port} (* = differs from the default)" if board else "")
        )
        for p in ps:
            col = ""
            if board:
                from host.procedures.session import same_value

                v = board[p.name]
                col = f" {v:>12.7g}{' ' if same_value(p, p.default, v) else '*'}"
            print(
                f"{p.id:4} {p.name:20} {p.type:4} {p.default:>12g}{col} [{p.min:g}, {p.max:g}] {p.unit:8} "
                f"{'LIVE' if p.live else '    '} {p.description}"
            )
    return 0


def _add_reproduce(sub, shared):
    p = sub.add_parser(
        "reproduce", parents=[shared], help="the papers' published figures next to ours (docs/reproduction.md)"
    )
    p.set_defaults(handler=cmd_reproduce)


def cmd_reproduce(args) -> int:
    import numpy as np  # here, not at the top: every command's start builds the parser without numpy
    from host.analysis import reproduce

    if args.json:

        def enc(v):
            if isinstance(v, complex):
                return [v.real, v.imag]
            if isinstance(v, (np.floating, float)):
                return float(v)
            return v

        print(
            json.dumps(
                {
                    "rows": [{k: enc(v) for k, v in r.items()} for r in reproduce.table()],
                    "seed002_reported_K_search": {
                        k: (list(v) if isinstance(v, tuple) else v)
                        for k, v in reproduce.seed002_reported_K_search().items()
                    },
                }
            )
        )
    else:
        print(reproduce.markdown())
    return 0


def register(sub, shared) -> None:
    for add in (_add_gains, _add_models, _add_params, _add_reproduce):
        add(sub, shared)
