"""Drive a :class:`host.sim_plant.SimBoard` over its serial protocol, in lockstep.

Everything the benchmark does to the board goes through the wire protocol
(CLEAR_FAULT, SET_PARAM, ARM), exactly as a host would; measurements come from
the plant's true state (``board.plant.state``) and the core's snapshot.
"""

from __future__ import annotations

import math

import numpy as np
from dataclasses import dataclass, field
from typing import Callable

from host.firmware.defs import TICK_S, params_by_name
from host.link import protocol as pr
from host.link.lockstep import LockstepLink
from host.model.catalog import load_model
from host.sim_plant import PlantConfig, SimBoard, STATE_RUNNING

# Benchmark limits: the rig's mechanical ones (seed002.toml: pendulum window ±20.3°, rail ±0.46 m).
_RIG_LIMITS = load_model("seed002").limits
THETA_LIMIT = _RIG_LIMITS["theta_max"]
X_LIMIT = _RIG_LIMITS["x_max"]

# Supervisor settings used on every bench run: the largest the firmware accepts, so that the bench, not a
# soft limit, decides "fell": angle_limit at its maximum, cart_soft_limit at the largest its rule allows
# (cart_soft_limit + soft_limit_margin <= rail_switch_x, the defaults: 0.43 m); the rail-end switches
# (closing at 0.45 m in the simulator) still latch LIMIT_SWITCH, which counts as a failure.
_P = params_by_name()


def largest_soft_limit(rail_switch_x: float, soft_limit_margin: float) -> float:
    """The largest cart_soft_limit the firmware's float32 rule cart_soft_limit + soft_limit_margin <=
    rail_switch_x accepts (0.43 + 0.02 rounds above 0.45 in float32: the answer is a hair below 0.43)."""
    rail, margin = np.float32(rail_switch_x), np.float32(soft_limit_margin)
    limit = np.float32(rail - margin)
    while np.float32(limit + margin) > rail:
        limit = np.nextafter(limit, np.float32(0))
    return float(limit)


BENCH_SUPERVISOR = {
    "angle_limit": _P["angle_limit"].max,
    "cart_soft_limit": largest_soft_limit(_P["rail_switch_x"].default, _P["soft_limit_margin"].default),
}


# the lockstep host lives in host.link.lockstep (the reach sweep uses it too)
Link = LockstepLink


def plant_config(model: str = "seed002", angle_noise: float = 0.0, seed: int = 0, **overrides) -> PlantConfig:
    return PlantConfig.from_model(model, angle_noise=angle_noise, seed=seed, **overrides)


def off_model(model: str, factors: dict) -> PlantConfig:
    """``model``'s simulated rig with its cart mass, pendulum mass, inertia, cart friction and the drive's gain
    scaled by ``factors`` (keys M, m, I, b, gain; a missing key is 1; host.analysis.reach.off_model)."""
    from host.analysis.reach import off_model as scaled

    return scaled(plant_config(model), factors)


def start(
    cfg: PlantConfig,
    params: dict,
    theta0: float,
    capture_window: float = 0.05,
    capture_ticks: int = 1,
    x0: float = 0.0,
) -> tuple[SimBoard, Link]:
    """Boot a board, clear the blank-EEPROM fault, load `params`, arm it with the pendulum held
    at theta0 and tick until RUNNING (the simulated hand lets go at that tick). `capture_ticks`: the
    ARMED ticks inside the window before RUNNING, i.e. how long the hand holds the pendulum still while
    the observer runs (1: released at once, the bench's default; benchmarks/noise_campaign.py holds 2 s). ``x0``:
    where the cart rests [m] (0: exactly on a count's edge; the board is referenced there either way)."""
    board = SimBoard(cfg, theta0=theta0, hold=True, x0=x0)
    link = Link(board)
    board.tick()  # one sample first: before it the core has no valid angle
    link.ok(pr.ClearFault())
    values = dict(BENCH_SUPERVISOR)
    # the bench releases where it likes: the design's verified reach (capture_reach) is what it measures,
    # so it is raised with the window (the rule capture_window <= capture_reach)
    values.update({"capture_window": capture_window, "capture_ticks": capture_ticks})
    # the bench runs the design it is given on the plant it is given (also a mismatched one, on purpose): accepted
    values["design_id"] = 1
    values.update(params)
    values["capture_reach"] = max(values.get("capture_reach", 0.0), values["capture_window"])
    link.set_params(values)
    # the simulated cart starts at the centre: referenced there
    link.zero_and_run(max_ticks=50 + int(values["capture_ticks"]))
    return board, link


@dataclass
class Trace:
    t: list = field(default_factory=list)
    x: list = field(default_factory=list)
    theta: list = field(default_factory=list)
    u: list = field(default_factory=list)
    fell_at: float | None = None
    fault: str | None = None


def run(
    board: SimBoard,
    seconds: float,
    trace: Trace | None = None,
    t0: float = 0.0,
    stop_on_fall: bool = True,
    before_tick: Callable[[int], None] | None = None,
) -> Trace:
    """Ticks `seconds`, recording the true x, theta and the applied u after every tick; ``before_tick(k)``, if
    given, runs before the k-th of them (k from 0)."""
    tr = trace or Trace()
    n = int(round(seconds / TICK_S))
    for k in range(n):
        if before_tick is not None:
            before_tick(k)
        board.tick()
        s = board.plant.state
        snap = board.last_snapshot  # the core's state after this tick's step (what board.snapshot() reads)
        assert snap is not None
        tr.t.append(board.time_s - t0)
        tr.x.append(s[0])
        tr.theta.append(s[2])
        tr.u.append(snap.u if snap.state == STATE_RUNNING else 0.0)
        if tr.fell_at is None:
            bad = (
                abs(s[2]) >= THETA_LIMIT
                or abs(s[0]) >= X_LIMIT
                or snap.state != STATE_RUNNING
                or not (math.isfinite(s[0]) and math.isfinite(s[1]) and math.isfinite(s[2]) and math.isfinite(s[3]))
            )
            if bad:
                tr.fell_at = board.time_s - t0
                if snap.state != STATE_RUNNING:
                    from host.sim_plant import FAULT_NAMES

                    tr.fault = FAULT_NAMES.get(snap.fault, str(snap.fault))
                else:
                    tr.fault = "limits"
                if stop_on_fall:
                    break
    return tr
