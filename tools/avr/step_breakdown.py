#!/usr/bin/env python3
"""Where the control step's cycles go (issue 13): the AVR image on simavr, closed loop with the seed002
plant, RUNNING with telemetry off, one variant of the controller per run; the differences of the medians
attribute the cycles to the estimator and the law.

    python3 tools/avr/step_breakdown.py [--no-build] [--seconds S]

Variants: IDLE (sensors, panel, supervisor, outputs: no estimate, no law); RUNNING with finite differences
(+ rates, LQR, saturation, DAC code); RUNNING with the shipped observer (4-state Kalman, catch at the
release from 0.03 rad, then the LQR towards the returning target); the same with the angle-zero error
row (``pendulum gains --bias-noise 1e-4``); that one released at 0.01 rad (no catch, x_ref = 0); and both
released at 0.05 rad, beyond ``catch_wide_theta``, so the wide catch (four gains, the turn test) runs;
and the controlled stop (BRAKING, cycles.braking_stop): the shipped design released at 0.05 rad, beyond its
reach, until the predictive soft limit starts the stop (that tick, then the braking ticks), and a diverging
observer whose ESTIMATOR fault starts it after the observer and the law have run in the same tick.
Each figure without the interrupts served meanwhile, and their max with them.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "pil"))
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parents[1]))

import pil  # noqa: E402
from cycles import DIVERGING_OBSERVER, bench_args, braking_stop, measure_running, running_steps  # noqa: E402
from host import gains  # noqa: E402
from host.link import protocol as proto  # noqa: E402
from host.model import catalog  # noqa: E402


def run_variant(params: dict, seconds: float, theta0: float, hold_s: float = 0.4):
    with pil.PilRig(theta0=theta0) as rig:
        rig.run(0.05)
        info = rig.request(proto.Hello())
        rig.set_params(params)
        if info.state == proto.STATE["FAULT"]:
            rig.command(proto.ClearFault())
        rig.command(proto.TelemetryCfg(0))
        rig.run(0.1)
        idle_total, idle_pure = running_steps(rig, 0)
        rig.command(proto.ZeroCart())
        rig.run(0.02)
        rig.command(proto.Arm())
        rig.run(hold_s)
        if not rig.released:
            raise SystemExit("the firmware did not reach RUNNING")
        total, pure, _ = measure_running(rig, seconds, telemetry=0)
    return (idle_total, idle_pure), (total, pure)


def main() -> int:
    parsed = bench_args(__doc__)
    if parsed is None:
        return 1
    args = parsed[0]
    model = catalog.load_model("seed002")
    shipped = gains.firmware_params(gains.design(model, simulate=False))
    fdiff = gains.firmware_params(gains.design(model, simulate=False, observer="none", catch_scale=0.0))
    bias = gains.firmware_params(gains.design(model, simulate=False, bias_std=gains.OFFSET_FREE_BIAS_NOISE))
    rows = []
    (idle_t, idle_p), fd_run = run_variant(fdiff, args.seconds, 0.01)
    rows.append(("IDLE: sensors, panel, supervisor, outputs", idle_t, idle_p))
    rows.append(("RUNNING, finite differences + LQR + DAC code", *fd_run))
    rows.append(("RUNNING, shipped observer + catch / LQR to the target", *run_variant(shipped, args.seconds, 0.03)[1]))
    rows.append(
        ("RUNNING, observer with the angle-zero row, caught from 0.03", *run_variant(bias, args.seconds, 0.03)[1])
    )
    rows.append(
        ("RUNNING, observer with the angle-zero row, from 0.01 (no catch)", *run_variant(bias, args.seconds, 0.01)[1])
    )
    # the wide catch takes the cart to about 0.45 m: the supervisor's limits at their maxima, as the benchmark's
    wide = {
        "capture_window": 0.06,
        "capture_reach": 0.06,
        "capture_ticks": 1,
        "angle_limit": 0.354,
        "cart_soft_limit": 0.42,
    }  # + soft_limit_margin 0.02 <= rail_switch_x 0.45 (0.43 + 0.02 rounds above it)
    rows.append(
        (
            "RUNNING, shipped observer + wide catch from 0.05 / LQR to the target",
            *run_variant({**shipped, **wide}, args.seconds, 0.05)[1],
        )
    )
    rows.append(
        ("RUNNING, angle-zero row + wide catch from 0.05", *run_variant({**bias, **wide}, args.seconds, 0.05)[1])
    )
    # a commissioned force drive's friction compensation (u_comp > 0: the ramp's compare and multiply)
    rows.append(
        (
            "RUNNING, angle-zero row, caught from 0.03, u_comp 1 N",
            *run_variant({**bias, "u_comp": 1.0}, args.seconds, 0.03)[1],
        )
    )
    # the noise design (a model with theta_noise_std): the held start, then the time-varying start's gains, computed
    # by core_background between ticks (its kf_start_ticks longer than the run, so every RUNNING tick takes one;
    # on this noise-free plant, which starts the cart on a count's edge, both fall within a second: the maxima
    # are what counts)
    noisy = gains.firmware_params(gains.design(model, simulate=False, angle_noise=0.0346))
    noisy["kf_start_ticks"] = 10000  # its 200-tick hold: 2.1 s in ARMED before the measurement
    quiet = {**noisy, "kf_start_ticks": 0}
    rows.append(("RUNNING, noise design, the time-varying start's gain", *run_variant(noisy, 2.0, 0.01, 2.1)[1]))
    rows.append(("RUNNING, noise design, steady gain (kf_start_ticks 0)", *run_variant(quiet, 2.0, 0.01, 2.1)[1]))
    for name, params, theta0, seconds in (
        ("shipped, released at 0.05 (CART_LIMIT)", shipped, 0.05, args.seconds),
        ("diverging observer (ESTIMATOR)", {**shipped, **DIVERGING_OBSERVER}, 0.03, 1.0),
    ):
        r = braking_stop(params, theta0, seconds)
        if not r["start"]:
            raise SystemExit(f"{name}: no braking stop (state {r['state']}, fault {r['fault']})")
        rows.append((f"BRAKING start: the tick that latches it, {name}", [r["start"][0][0]], [r["start"][0][1]]))
        if r["braking"]:
            rows.append(
                (f"BRAKING: the braking ticks, {name}", [t for t, _ in r["braking"]], [p for _, p in r["braking"]])
            )
    print("control step cycles (debug pin high, SPI excluded), ATmega2560 @ 16 MHz on simavr:")
    print(f"  {'variant':76s} {'median':>7s} {'max':>7s} {'max with ISRs':>14s}")
    top = []
    for name, total, pure in rows:
        top.append(max(pure))
        print(f"  {name:76s} {int(statistics.median(pure)):7d} {max(pure):7d} {max(total):14d}")
    # by the maxima: the finite-difference design falls within a second (then the steps are IDLE's),
    # and the budget is a worst case anyway
    print(f"  rates by finite difference, LQR, saturation, DAC code (max RUNNING fd - max IDLE): {top[1] - top[0]:6d}")
    print(f"  the observer's correction (its prediction runs between ticks), the catch / target: {top[2] - top[1]:6d}")
    print(f"  the angle-zero error row (caught from 0.03 rad, both with the catch):             {top[3] - top[2]:6d}")
    print(f"  the wide catch in place of the catch (from 0.05 rad against 0.03 rad):             {top[5] - top[2]:6d}")
    slowest = max(rows, key=lambda row: max(row[2]))
    print(f"  the slowest step measured: {max(slowest[2])} ({max(slowest[1])} with interrupts), {slowest[0]}")
    brakes = [row for row in rows if row[0].startswith("BRAKING")]
    worst = max(brakes, key=lambda row: max(row[2]))
    print(f"  the slowest step of a controlled stop: {max(worst[2])} ({max(worst[1])} with interrupts), {worst[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
