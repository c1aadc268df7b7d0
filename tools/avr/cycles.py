#!/usr/bin/env python3
"""Benchmark of the real AVR image on simavr (processor in the loop): prints cycle figures.

    python3 tools/avr/cycles.py [--no-build] [--seconds S]

Figures (ATmega2560 at 16 MHz, 160,000 cycles per 10 ms tick), all from the cycle counter of the
simulated chip running build/avr/firmware.elf in closed loop with host.sim_plant's model:

* control step: PIN_DEBUG_STEP high time while RUNNING, telemetry off (sensor reads, estimator,
  control law, saturation, DAC word and direction; the SPI transfer is after the pin falls);
  shown with and without the interrupts served meanwhile;
* whole tick: the same with telemetry at 100 Hz (the frame is encoded inside core_tick), and the
  CPU time the main loop spends per tick (awake cycles), with simavr's fixed 100 us per SPI byte
  replaced by the board's 18 cycles per byte at F_CPU/4;
* the controlled stop (BRAKING): a release beyond the reach, whose catch runs the cart into the
  predictive soft limit: the tick that latches CART_LIMIT and starts the braking stop, and the braking
  ticks; and a diverging observer (obs_a11 = 30): the tick that runs the observer and the law, latches
  ESTIMATOR and starts the stop, the slowest path into BRAKING;
* one quadrature ISR (INT4/INT5, acceptance to RETI), and the other interrupts for comparison;
* the highest quadrature edge rate at which the count stays exact: bursts of edges at rising
  rates on an IDLE board with telemetry at 100 Hz (timer, UART interrupts competing).

Targets of issue 5: control step <= 16,000 cycles, whole tick <= 32,000, ISR <= 200.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "pil"))
sys.path.insert(0, str(HERE.parents[1]))

# E402: these resolve only after the sys.path inserts above (pil from tools/avr/pil, host from the checkout)
import pil  # noqa: E402
from host import gains  # noqa: E402
from host.model import catalog  # noqa: E402
from host.link import protocol as proto  # noqa: E402

TARGET_STEP, TARGET_TICK, TARGET_ISR = 16_000, 32_000, 200
TARGET_JITTER_US = 20.0  # issue 11, 2c: sampling jitter under a command storm
TARGET_STEP_DELAY = 2_000  # issue 19: cycles from the tick interrupt to the step start, under any command load
VECTOR_NAME = {v: k for k, v in pil.VECTOR.items()}


def summary(values) -> str:
    if not values:
        return "n/a"
    return (
        f"min {min(values):6d}  median {int(statistics.median(values)):6d}  max {max(values):6d}"
        f"  ({max(values) / 16:.0f} us)"
    )


def running_steps(rig: pil.PilRig, since: int):
    """(total, without ISRs) of the steps that started at or after cycle `since`."""
    s = [(f - r, f - r - i) for r, f, i in rig.board.steps if r >= since]
    return [a for a, _ in s], [b for _, b in s]


def measure_running(rig: pil.PilRig, seconds: float, telemetry: int):
    rig.command(proto.TelemetryCfg(telemetry))
    rig.run(0.05)
    start = rig.board.cycle
    awake0, spi0 = rig.board.awake, rig.board.spi_bytes
    rig.board.steps.clear()
    rig.run(seconds)
    ticks = (rig.board.cycle - start) / pil.TICK_CYCLES
    spi = rig.board.spi_bytes - spi0
    awake = (rig.board.awake - awake0) - spi * (pil.SIMAVR_SPI_CYCLES_PER_BYTE - pil.BOARD_SPI_CYCLES_PER_BYTE)
    total, pure = running_steps(rig, start)
    return total, pure, awake / ticks


def step_states(board: pil.PilBoard, since: int):
    """The steps that started at or after `since`, each as (total, without ISRs, state after it): the state
    read from the pins the sketch writes after core_tick (RUNNING lamp: RUNNING; the drive enabled without
    it: BRAKING, or a jog or homing, which these runs do not start; else "other": IDLE, ARMED, FAULT)."""
    changes = sorted((c, name, level) for name, c, level in board.pin_log)
    levels: dict[str, int] = {}
    steps = [s for s in board.steps if s[0] >= since]
    out, k = [], 0
    for i, (rise, fall, isr) in enumerate(steps):
        until = steps[i + 1][0] if i + 1 < len(steps) else board.cycle
        while k < len(changes) and changes[k][0] < until:
            levels[changes[k][1]] = changes[k][2]
            k += 1
        if levels.get("lamp_running"):
            state = "RUNNING"
        elif levels.get("enable"):
            state = "BRAKING"
        else:
            state = "other"
        out.append((fall - rise, fall - rise - isr, state))
    return out


# an observer whose x-dot estimate grows 30-fold per tick: not a finite number within a few hundred ms of RUNNING
DIVERGING_OBSERVER = {"obs_a11": 30.0}


def braking_stop(params: dict, theta0: float = 0.05, seconds: float = 3.0):
    """The controlled stop's steps, telemetry off: released at theta0 (beyond the shipped reach, inside the
    capture window set for it), the catch runs the cart out until the predictive soft limit (CART_LIMIT)
    starts a braking stop, which brakes it to rest and ends in FAULT. Returns {"running", "start",
    "braking": [(total, without ISRs)], "fault", "state"}: "start" is the tick that latched the fault and
    began the stop (its event frame encoded there too), "braking" the ticks after it while the drive
    brakes, up to the one that ends the stop with the drive off."""
    window = theta0 + 0.005
    with pil.PilRig(theta0=theta0) as rig:
        rig.run(0.03)
        info = rig.request(proto.Hello())
        rig.set_params({**params, "capture_window": window, "capture_reach": window, "capture_ticks": 1})
        if info.state == proto.STATE["FAULT"]:
            rig.command(proto.ClearFault())
        rig.command(proto.TelemetryCfg(0))
        rig.command(proto.ZeroCart())
        start = rig.board.cycle
        rig.command(proto.Arm())
        rig.run(seconds)
        status = rig.request(proto.GetStatus())
        steps = step_states(rig.board, start)
    res = {"running": [], "start": [], "braking": [], "fault": status.fault_name, "state": status.state_name}
    prev = None
    for total, pure, state in steps:
        if state == "RUNNING":
            res["running"].append((total, pure))
        elif prev == "RUNNING" and state == "BRAKING":
            res["start"].append((total, pure))
        elif prev == "BRAKING":
            res["braking"].append((total, pure))  # the last one ends the stop: the drive off after it
        prev = state
    return res


def edge_rate_sweep(intervals, burst: int = 2000, repeats: int = 4):
    """Smallest edge interval (cycles) at which the count stays exact, and the sweep's lines.

    Each rate: `burst` edges forward, then the same back; the firmware's count (GET_STATUS) must
    have moved by exactly +burst at the turn and come back to where it was, with no illegal
    transition counted; `repeats` times, each starting at another phase of the tick and of the
    UART traffic."""
    lines = []
    best = None
    with pil.PilBoard() as b:
        b.set_gray(pil.gray_from_code(153))
        b.run_ms(30)
        info = b.request(proto.Hello())
        if info.state == proto.STATE["FAULT"]:
            b.request(proto.ClearFault())
        b.request(proto.TelemetryCfg(1))
        for interval in intervals:
            out_err = back_err = illegal = 0
            for k in range(repeats):
                b.run(1 + 7919 * k)  # another phase
                st0 = b.request(proto.GetStatus())
                here = b.run(1).quad_count
                b.quad_to(here + burst, interval)
                b.run(burst * interval + pil.TICK_CYCLES)
                st1 = b.request(proto.GetStatus())
                b.quad_to(here, interval)
                b.run(burst * interval + pil.TICK_CYCLES)
                st2 = b.request(proto.GetStatus())
                out_err += abs((st1.quad_count - st0.quad_count) - burst)
                back_err += abs(st2.quad_count - st1.quad_count + burst)
                illegal += st2.quad_illegal - st0.quad_illegal
            exact = out_err == 0 and back_err == 0 and illegal == 0
            lines.append(
                f"  {interval:5d} cycles/edge  {16e3 / interval:7.1f} k edges/s   "
                f"|count error| out {out_err:5d} "
                f"back {back_err:5d}   illegal transitions {illegal:4d}   {'exact' if exact else 'LOST'}"
            )
            if exact:
                best = interval
            else:
                break
    return best, lines


# LIVE parameters a storm re-sends at their current values (10 pairs: the review's 10-pair SET_PARAM)
STORM_PARAMS = (
    "k_x",
    "k_xdot",
    "k_theta",
    "k_thetadot",
    "u_max",
    "u_deadband",
    "angle_limit",
    "cart_soft_limit",
    "capture_window",
    "capture_ticks",
)


def sampling_jitter(params: dict, seconds: float = 3.0):
    """Issue 11, 2c: when the inputs are sampled, relative to the 10 ms tick, while RUNNING under a
    command storm (a 10-pair SET_PARAM of LIVE parameters back to back at the line rate, and a
    GET_STATUS every 50 ms). The Timer1 interrupt samples the Gray port, the switches and the count:
    its entry cycle against the ideal tick (a whole number of 160 000 cycles after the first) is the
    sampling instant's jitter. The main loop's step start (debug pin rise), where the inputs were
    read before 2c, shows the delay a frame in progress still adds to the step."""
    from host.firmware import defs as fd

    table = fd.params_by_name()
    live = {k: params.get(k, table[k].default) for k in STORM_PARAMS}
    with pil.PilRig(theta0=0.03) as rig:
        rig.run(0.05)
        info = rig.request(proto.Hello())
        rig.set_params(params)
        if info.state == proto.STATE["FAULT"]:
            rig.command(proto.ClearFault())
        rig.command(proto.SaveParams(), timeout_ms=pil.SAVE_TIMEOUT_MS)  # the deepest call paths, for the stack peak
        rig.command(proto.ZeroCart())
        rig.command(proto.TelemetryCfg(1))
        rig.command(proto.Arm())
        rig.run(0.4)
        if not rig.released:
            return None
        rig.board.log_isr(pil.VECTOR["TIMER1_COMPA"])
        rig.board.isr_entries.clear()
        rig.board.frames.clear()
        overruns_before = rig.request(proto.GetStatus()).overruns  # SAVE_PARAMS above counts its missed ticks
        start = rig.board.cycle
        frame = proto.SetParam.from_values(dict(list(live.items())[:10]))
        line_ms = len(proto.encode(frame, 0)) * 10 / 115.2  # bytes at 11.52 bytes per ms
        state = {"next": 0.0, "status": 0.0}

        def storm(r):
            t = r.time_s * 1000.0
            if t >= state["next"]:
                r.board.send(frame)
                state["next"] = t + line_ms
            if t >= state["status"]:
                r.board.send(proto.GetStatus())
                state["status"] = t + 50.0
            r.board.frames.clear()

        rig.run(seconds, every=storm)
        rig.run(0.1)
        rig.board.frames.clear()
        status = rig.request(proto.GetStatus())
        stack = rig.board.stack_peak()
        entries = [c for v, c in rig.board.isr_entries if c >= start]
        rises = [rise for rise, _, _ in rig.board.steps if rise >= start]
    tick = pil.TICK_CYCLES
    e0 = entries[0]
    phase = [((c - e0 + tick // 2) % tick) - tick // 2 for c in entries]
    delays = []
    for rise in rises:
        before = [c for c in entries if c <= rise]
        if before:
            delays.append(rise - before[-1])
    return {
        "n": len(entries),
        "jitter": max(phase) - min(phase),
        "delay_min": min(delays),
        "delay_max": max(delays),
        "delays": delays,
        "state": status.state_name,
        "overruns": status.overruns - overruns_before,
        "stack": stack,
        "sent_ms": line_ms,
        "rx_errors": status.rx_errors,
        "rx_ok": status.rx_ok,
        "nacks": status.nacks_sent,
    }


def bench_args(doc: str):
    """The options every PIL benchmark here takes, parsed; the AVR image built first unless --no-build.
    None when the build failed (its output printed), else (args, the build's report)."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-build", action="store_true", help="use build/avr/firmware.elf as it is")
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per measurement")
    args = ap.parse_args()
    if args.no_build:
        return args, ""
    r = subprocess.run([sys.executable, str(HERE / "build.py")], capture_output=True, text=True)
    if r.returncode:
        print(r.stdout + r.stderr)
        return None
    return args, r.stdout.rstrip()


def main() -> int:
    parsed = bench_args(__doc__)
    if parsed is None:
        return 1
    args, built = parsed
    if built:
        print(built)
        print()

    d = gains.design(catalog.load_model("seed002"))
    with pil.PilRig(theta0=0.03) as rig:
        rig.run(0.05)
        info = rig.request(proto.Hello())
        rig.set_params(gains.firmware_params(d))
        if info.state == proto.STATE["FAULT"]:
            rig.command(proto.ClearFault())
        rig.command(proto.TelemetryCfg(0))
        rig.run(0.1)
        idle_total, idle_pure = running_steps(rig, 0)
        rig.board.isr_stats(reset=True)
        rig.command(proto.ZeroCart())  # the rig's cart starts at the centre: referenced there
        rig.run(0.02)
        rig.command(proto.Arm())
        rig.run(0.4)  # capture: 20 ticks inside the window, then the hand lets go
        if not rig.released:
            print("the firmware did not reach RUNNING")
            return 1
        obs_total, obs_pure, _ = measure_running(rig, args.seconds, telemetry=0)
        tick_total, tick_pure, awake_per_tick = measure_running(rig, args.seconds, telemetry=1)
        isr = rig.board.isr_stats()
        status = rig.request(proto.GetStatus())

    print("ATmega2560 @ 16 MHz, simavr 1.6, build/avr/firmware.elf, closed loop with the seed002 plant")
    print(f"  state after the runs: {status.state_name}, overruns {status.overruns}, tx_dropped {status.tx_dropped}")
    print()
    print("control step (debug pin high; SPI excluded), cycles:")
    print(f"  IDLE, telemetry off                 {summary(idle_pure)}")
    print(f"  RUNNING, observer, telemetry off    {summary(obs_pure)}   target <= {TARGET_STEP}")
    print(f"    same, with interrupts served      {summary(obs_total)}")
    print("whole tick, cycles:")
    print(f"  RUNNING, telemetry 100 Hz           {summary(tick_pure)}   target <= {TARGET_TICK}")
    print(f"    same, with interrupts served      {summary(tick_total)}")
    print(
        f"  CPU busy per tick (main loop + all interrupts; SPI at board speed): {awake_per_tick:8.0f} cycles "
        f"= {100 * awake_per_tick / pil.TICK_CYCLES:.1f} % of the tick"
    )
    print("interrupts while RUNNING with telemetry (acceptance to RETI), cycles:")
    for vec, (n, total, lo, hi) in sorted(isr.items()):
        name = VECTOR_NAME.get(vec, f"vector {vec}")
        mark = f"   target <= {TARGET_ISR}" if vec in (pil.VECTOR["INT4"], pil.VECTOR["INT5"]) else ""
        print(f"  {name:14s} n={n:7d}  min {lo:4d}  mean {total / n:6.1f}  max {hi:4d}{mark}")

    shipped = gains.firmware_params(d)
    stops = [
        ("release at 0.05 rad, CART_LIMIT", braking_stop(shipped, 0.05, seconds=args.seconds)),
        ("diverging observer, ESTIMATOR", braking_stop({**shipped, **DIVERGING_OBSERVER}, 0.03, seconds=1.0)),
    ]
    print("control step, controlled stop (telemetry off), cycles without interrupts (max with them):")
    brake_max = 0
    for name, r in stops:
        if not r["start"]:
            print(f"  {name}: no braking stop (state {r['state']}, fault {r['fault']})")
            brake_max = TARGET_STEP + 1
            continue
        start_t, start_p = r["start"][0]
        line = f"  {name:34s} the tick that starts the stop {start_p:6d} ({start_t:6d})"
        if r["braking"]:
            line += (
                f"   braking ticks max {max(p for _, p in r['braking']):6d} ({max(t for t, _ in r['braking']):6d})"
                f" over {len(r['braking'])} ticks"
            )
        print(f"{line}   -> {r['state']} {r['fault']}")
        brake_max = max(brake_max, start_p, *(p for _, p in r["braking"]))
    print(f"  slowest step of a controlled stop {brake_max}   target <= {TARGET_STEP}")

    intervals = [1600, 800, 400, 300, 250, 220, 200, 180, 160, 140, 120, 100]
    best, lines = edge_rate_sweep(intervals)
    print("quadrature: 4 x (2000 edges out and back) per rate, IDLE, telemetry 100 Hz:")
    print("\n".join(lines))
    if best:
        print(
            f"  highest exact rate: one edge per {best} cycles = {16e6 / best / 1000:.1f} k edges/s "
            f"(x4: {16e6 / best / 4 / 900:.1f} rev/s of a 900-pulse encoder; "
            f"{16e6 / best * 5e-5:.2f} m/s at the default 5e-5 m per count)"
        )
    jit = sampling_jitter(gains.firmware_params(d), seconds=args.seconds)
    print("sampling instant, RUNNING, command storm (10-pair SET_PARAM back to back, GET_STATUS every 50 ms):")
    if jit is None:
        print("  the firmware did not reach RUNNING")
    else:
        print(
            f"  Timer1 ISR entry (Gray port, switches, count sampled there) vs the ideal tick over {jit['n']} ticks: "
            f"jitter {jit['jitter']} cycles = {jit['jitter'] / 16:.1f} us   target <= {TARGET_JITTER_US:.0f} us"
        )
        print(
            f"  step start (debug pin rise, where the inputs were read before) after the tick: "
            f"{jit['delay_min']} .. {jit['delay_max']} cycles = "
            f"{jit['delay_min'] / 16:.0f} .. {jit['delay_max'] / 16:.0f} us"
            f"   target <= {TARGET_STEP_DELAY}"
        )
        print(
            f"  state after the storm: {jit['state']}, overruns during it {jit['overruns']} (target 0), "
            f"frames received {jit['rx_ok']}, receive errors {jit['rx_errors']}"
        )
        size = json.loads((HERE.parents[1] / "build" / "avr" / "size.json").read_text())
        total = size["ram"] + jit["stack"]
        print(
            f"RAM: static {size['ram']} B (.data + .bss + .noinit) + stack peak {jit['stack']} B (lowest SP seen: "
            f"boot, SAVE_PARAMS, telemetry, the storm, RUNNING) = {total} B of the chip's 8192 B "
            f"({100 * total / 8192:.1f} %; {8192 - total} B left)"
        )
    ok = (
        obs_pure
        and max(obs_pure) <= TARGET_STEP
        and tick_pure
        and max(tick_pure) <= TARGET_TICK
        and brake_max <= TARGET_STEP
        and jit is not None
        and jit["jitter"] / 16 <= TARGET_JITTER_US
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
