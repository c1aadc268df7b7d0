"""Fault-injection campaign: how fast does the cart reach the rail's end stop? (issue 19, item 7)

Every case runs the firmware's own core on the simulated board (host/sim_plant.py), driven over the wire
protocol as a host would (benchmarks/rig.py), and reads the plant's true end-stop impacts
(``Plant.end_stop_impacts``: |xdot| each time the cart runs into |x| = x_max, 0.46 m). The target: every
case reaches the end stop at <= 0.10 m/s, or not at all.

The cases:

* ``release``: the pendulum released from rest at theta0 = 0.030 ... 0.070 rad, at u_max 30 N and 10 N,
  with the default limits and with every limit at the largest the rules accept (cart_soft_limit 0.43 m,
  angle_limit 0.354 rad, capture_window at theta0);
* ``push``: a disturbance the loop cannot hold, during RUNNING (40, 50, 60 N on the cart for 0.2 s, both
  ways: more than the drive's 30 N, but an impulse braking can still absorb before the rail end. Beyond
  that physics decides, not the firmware: 80 N for 0.2 s leaves the cart at about 1.6 m/s 0.16 m out,
  which needs 0.33 m more to stop at 3.84 m/s^2 -- past the 0.46 m end stop whatever the firmware does);
* ``wide-stop``, ``wide-heartbeat``: the wide catch enabled (catch_wide_theta 0.035) at the largest limits,
  released at 0.050 rad, a STOP sent, or the host falling silent with a heartbeat set, at each point of
  the catch;
* ``homing``: HOME with the cart at rest at +0.2 m and a dead -x switch, a stuck -x switch, an inverted
  cart encoder (x_invert wrong), an inverted drive direction (dir_invert wrong), and a healthy rig;
* ``excite``: EXCITE steps and chirps at u_max (the largest amplitude) for their full duration;
* ``vfd-*``: the releases, the homing and the experiments on the VFD rig (seed 002 with issue 13's
  speed-mode drive) with the VFD design of ``pendulum gains``.

Usage (from the repository root, the venv active)::

    python -m benchmarks.stop_campaign            # the whole campaign: a table of impact speeds
    python -m benchmarks.stop_campaign --quick    # a coarse grid of every case (the fast test's)
    python -m benchmarks.stop_campaign --json     # one JSON object

Exit 1 when a case hits the end stop above 0.10 m/s.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field

import numpy as np

from benchmarks import rig
from host.firmware.defs import params_by_name
from host.link import protocol as pr
from host.procedures.excite import SIGNALS
from host.sim_plant import STATE_NAMES, SimBoard, corelib

IMPACT_LIMIT = 0.10  # m/s: the target
MODEL = "seed002"
_P = params_by_name()
DEFAULT_LIMITS = {"cart_soft_limit": _P["cart_soft_limit"].default, "angle_limit": _P["angle_limit"].default}
LARGEST_LIMITS = dict(rig.BENCH_SUPERVISOR)


@dataclass
class Case:
    group: str
    name: str
    impact: float = 0.0  # the largest end-stop impact speed [m/s] (0: never reached)
    end: str = ""  # the board's state and fault at the end
    notes: list = field(default_factory=list)

    @property
    def hit(self) -> bool:
        return self.impact > 0.0

    @property
    def ok(self) -> bool:
        return self.impact <= IMPACT_LIMIT


def _impact(board: SimBoard) -> float:
    return max(board.plant.end_stop_impacts, default=0.0)


def _end(board: SimBoard) -> str:
    snap = board.snapshot()
    from host.sim_plant import FAULT_NAMES

    return STATE_NAMES.get(snap.state, str(snap.state)) + (f" {FAULT_NAMES.get(snap.fault)}" if snap.fault else "")


def _ticks(board: SimBoard, seconds: float) -> None:
    for _ in range(int(round(seconds / rig.TICK_S))):
        board.tick()


def release(cfg, params: dict, theta0: float, seconds: float = 6.0) -> SimBoard:
    board, _ = rig.start(cfg, params, theta0, capture_window=theta0 + 0.01)
    _ticks(board, seconds)
    return board


def releases(group: str, cfg_of, params: dict, u_maxes, grid) -> list[Case]:
    out = []
    for u_max in u_maxes:
        for limits_name, limits in (("default limits", DEFAULT_LIMITS), ("largest limits", LARGEST_LIMITS)):
            for th in grid:
                cfg = cfg_of()
                p = {**limits, **params}
                if u_max is not None:
                    p.update(u_max=u_max, u_full_scale=cfg.actuator_full_scale)
                board = release(cfg, p, float(th))
                out.append(
                    Case(
                        group,
                        f"{limits_name}, u_max {u_max if u_max is not None else p.get('u_max')}, theta0 {th:.3f}",
                        _impact(board),
                        _end(board),
                    )
                )
    return out


def pushes(forces, cfg_of) -> list[Case]:
    out = []
    for f in forces:
        cfg = cfg_of()
        board, _ = rig.start(cfg, dict(DEFAULT_LIMITS), 0.005)
        _ticks(board, 1.0)
        board.push(f, 0.2)
        _ticks(board, 5.0)
        out.append(Case("push", f"{f:+.0f} N for 0.2 s in RUNNING", _impact(board), _end(board)))
    return out


WIDE = {"catch_wide_theta": 0.035}


def wide_catch_interrupted(kind: str, delays, cfg_of) -> list[Case]:
    """STOP, or host silence with a heartbeat, at each delay [s] after the release of a wide catch."""
    out = []
    for delay in delays:
        cfg = cfg_of()
        params = {**LARGEST_LIMITS, **WIDE}
        if kind == "stop":
            board, link = rig.start(cfg, params, 0.050, capture_window=0.06)
            _ticks(board, delay)
            link.ok(pr.Stop())
        else:
            board = SimBoard(cfg, theta0=0.050, hold=True)
            link = rig.Link(board)
            board.tick()
            link.ok(pr.ClearFault())
            link.set_params(
                {**rig.BENCH_SUPERVISOR, **params, "capture_window": 0.06, "capture_reach": 0.06, "capture_ticks": 1}
            )
            link.ok(pr.ZeroCart())
            timeout_ms = max(10, int(round(delay * 1000)))
            link.ok(pr.Heartbeat(timeout_ms))
            link.ok(pr.Arm())  # the host says nothing more: silence from here
        _ticks(board, 5.0)
        out.append(
            Case(
                f"wide-{kind}",
                f"{'STOP' if kind == 'stop' else 'heartbeat'} at {delay:.2f} s",
                _impact(board),
                _end(board),
            )
        )
    return out


def homing(group: str, cfg_of, params: dict | None = None) -> list[Case]:
    """HOME on rigs with a fault each; the cart at rest at +0.2 m, unreferenced."""
    cases = (
        ("healthy", {}, None),
        ("dead -x switch", {}, "dead"),
        ("stuck -x switch", {}, "stuck"),
        ("inverted cart encoder", {"x_invert": True}, None),
        ("inverted drive direction", {"dir_invert": True}, None),
    )
    out = []
    for name, miswire, switch in cases:
        cfg = cfg_of().miswire(**miswire) if miswire else cfg_of()
        board = SimBoard(cfg, theta0=0.0, x0=0.2, hold=True)
        link = rig.Link(board)
        board.tick()
        link.ok(pr.ClearFault())  # the blank EEPROM's PARAMS_INVALID, before the switch goes bad
        if params:
            link.set_params(params)
        real = board.limit_switches
        if switch == "dead":
            board.limit_switches = lambda: real() & ~corelib.IN_LIMIT_NEG
        elif switch == "stuck":
            board.limit_switches = lambda: real() | corelib.IN_LIMIT_NEG
        board.tick()
        link.ok(pr.Home())
        _ticks(board, 40.0)
        out.append(Case(group, name, _impact(board), _end(board)))
    return out


def experiments(group: str, cfg_of, u_max: float, params: dict | None = None) -> list[Case]:
    """EXCITE at the largest amplitude: a step for 10 s, a chirp 0.2-2 Hz for 20 s, a PRBS for 20 s."""
    out = []
    for name, amp_frac, duration, f0, f1 in (
        ("step", 1.0, 10.0, 0.0, 0.0),
        ("chirp", 1.0, 20.0, 0.2, 2.0),
        ("prbs", 1.0, 20.0, 5.0, 0.0),
    ):
        cfg = cfg_of()
        board = SimBoard(cfg, theta0=0.0, hold=True)
        link = rig.Link(board)
        board.tick()
        link.ok(pr.ClearFault())
        link.set_params({**DEFAULT_LIMITS, **(params or {})})
        link.ok(pr.ZeroCart())
        board.tick()
        link.ok(pr.Excite(SIGNALS.index(name), amp_frac * u_max, duration, f0, f1))
        _ticks(board, duration + 3.0)
        out.append(Case(group, f"{name} at {amp_frac * u_max:g} for {duration:g} s", _impact(board), _end(board)))
    return out


def campaign(quick: bool = False) -> list[Case]:
    from benchmarks.control_benchmark import vfd_model
    from host.gains import design, firmware_params
    from host.model.catalog import load_model

    grid = np.arange(0.030, 0.0701, 0.010 if quick else 0.001)

    def force():
        return rig.plant_config(MODEL)

    cases = releases("release", force, {}, (30.0, 10.0), grid)
    cases += pushes((60.0, -60.0) if quick else (40.0, -40.0, 50.0, -50.0, 60.0, -60.0), force)
    delays = (0.1, 0.3) if quick else tuple(np.arange(0.05, 0.801, 0.05))
    cases += wide_catch_interrupted("stop", delays, force)
    cases += wide_catch_interrupted("heartbeat", delays, force)
    cases += homing("homing", force)
    cases += experiments("excite", force, 30.0)
    vm = vfd_model(load_model(MODEL))
    vfd_params = firmware_params(design(vm, simulate=False))

    def vfd():
        return rig.PlantConfig.from_model(vm)

    cases += releases("vfd-release", vfd, vfd_params, (None,), grid[::2] if not quick else grid[:2])
    cases += homing(
        "vfd-homing", vfd, {k: vfd_params[k] for k in ("drive_kind", "brake_decel", "u_max", "u_full_scale")}
    )
    cases += experiments("vfd-excite", vfd, vfd_params["u_max"], vfd_params)
    return cases


def summarise(cases: list[Case]) -> list[dict]:
    rows = []
    for group in dict.fromkeys(c.group for c in cases):
        g = [c for c in cases if c.group == group]
        worst = max(g, key=lambda c: c.impact)
        rows.append(
            {
                "case": group,
                "runs": len(g),
                "hit the end stop": sum(c.hit for c in g),
                f"above {IMPACT_LIMIT:g} m/s": sum(not c.ok for c in g),
                "worst [m/s]": round(worst.impact, 3),
                "worst run": worst.name if worst.hit else "",
                "ends": sorted({c.end for c in g}),
            }
        )
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.stop_campaign", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a coarse grid of every case")
    ap.add_argument("--json", action="store_true", help="one JSON object")
    args = ap.parse_args(argv)
    cases = campaign(args.quick)
    rows = summarise(cases)
    bad = [c for c in cases if not c.ok]
    if args.json:
        print(json.dumps({"rows": rows, "failures": [vars(c) for c in bad]}, indent=1))
    else:
        print("| case | runs | hit the end stop | above 0.10 m/s | worst [m/s] | worst run | how they end |")
        print("| --- | ---: | ---: | ---: | ---: | --- | --- |")
        for r in rows:
            print(
                f"| {r['case']} | {r['runs']} | {r['hit the end stop']} | {r[f'above {IMPACT_LIMIT:g} m/s']} | "
                f"{r['worst [m/s]']:.3f} | {r['worst run']} | {', '.join(r['ends'])} |"
            )
        for c in bad:
            print(f"FAIL {c.group}: {c.name}: {c.impact:.3f} m/s ({c.end})", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
