"""The reach of a design: the largest release angle from which *every* smaller release recovers.

A release: the simulated board (:class:`host.sim_plant.SimBoard`, the firmware's own core) is loaded with
the design's parameters over the wire protocol, armed with the pendulum held at theta0 and let go as the
board enters RUNNING; it *recovers* when, for ``seconds``, the board stays RUNNING (no fault: a braking
stop before the soft limit counts as a failure) and the plant stays inside its mechanical limits, or
earlier once the plant has stayed settled for a second (|theta| < 0.005 rad, slow, the cart within half
the rail: the loop's linear region, from which nothing fails later).

The reach is a sweep, not a bisection (reach is not monotone near the soft limit: a release can fail
below one that recovers): releases at every multiple of ``step`` from ``step`` up, until the first one
that fails; then the last grid cell below that failure is swept again at ``step / refine``. The reach is
the last release that recovered before the first failure, so every release on the swept grid below it
recovered.

Assumptions (what the figure does not cover): releases from rest (a hand that lets go with the pendulum
moving starts it elsewhere), the cart at the centre, one sign of theta0 (plant and controller are odd:
-theta0 mirrors +theta0), the model's nominal physics, and the angle noise of ``cfg``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

from host.cache import cache_dir, write_atomically
from host.firmware.defs import TICK_S, params_by_name
from host.link import protocol as pr
from host.link.lockstep import LockstepLink
from host.sim_plant import FAULT_NAMES, STATE_NAMES, STATE_RUNNING, PlantConfig, SimBoard

GRID_STEP = 0.0005  # rad: the grid (docs/control.md "Reach")
REFINE = 5  # the last cell below the first failure swept again at GRID_STEP / REFINE
RECOVERY_S = 10.0  # s: the catch is over well within this
SWEEP_LIMIT = 0.2  # rad: no design here recovers beyond; the sweep stops there
# A release is over early once the plant has stayed this calm for SETTLED_S (the plant's true state)
SETTLED_THETA = 0.005  # rad
SETTLED_THETADOT = 0.02  # rad/s
SETTLED_XDOT = 0.02  # m/s
SETTLED_X_FRACTION = 0.5  # of the rail's half-travel
SETTLED_S = 1.0


@dataclass
class Release:
    theta0: float
    recovered: bool
    end: str  # "RUNNING", a fault name, or "limits" (the plant's mechanical limits)
    at_s: float | None  # when it failed [s after the release]


@dataclass
class Reach:
    """The sweep's answer: ``reach`` [rad], every swept release at or below it recovered."""

    reach: float
    first_failure: Release | None  # None: nothing failed up to SWEEP_LIMIT
    releases: list[Release] = field(default_factory=list)

    @property
    def runs(self) -> int:
        return len(self.releases)

    def describe(self) -> str:
        if self.first_failure is None:
            return f"every release up to {self.reach:.4f} rad recovered ({self.runs} releases)"
        f = self.first_failure
        return (
            f"{self.reach:.4f} rad: every release below it recovered, {f.theta0:.4f} rad failed "
            f"({f.end} after {f.at_s:.2f} s; {self.runs} releases)"
        )


def _released(cfg: PlantConfig, values: dict, theta0: float) -> tuple[SimBoard, Release | None]:
    """A fresh board loaded with ``values``, the pendulum held at ``theta0`` and the loop just closed (RUNNING,
    let go); or the failure that keeps it from closing.

    ``values`` are firmware parameters (param_table.def names); the capture window is opened to theta0
    beyond theta0 by the angle's quantisation and noise (and ``capture_reach`` with it, the rule
    capture_window <= capture_reach) so that the board starts RUNNING at the release, the pendulum still
    held at theta0: the reach is what is being measured. A design with ``held_start`` is held for its own
    ``capture_ticks`` first, as a person holds it (its start depends on the hold), any other released at once.
    """
    board = SimBoard(cfg, theta0=theta0, hold=True)
    link = LockstepLink(board)
    board.tick()  # one sample first: before it the core has no valid angle
    link.ok(pr.ClearFault())  # the blank EEPROM's PARAMS_INVALID
    # the held pendulum must read inside the window: theta0 plus the angle's quantisation and noise
    window = max(values.get("capture_window", 0.0), theta0 + cfg.angle_noise + 2.0 * cfg.theta_rad_per_count)
    angle_limit = values.get("angle_limit", params_by_name()["angle_limit"].default)
    if window >= angle_limit:
        return board, Release(theta0, False, "ANGLE_LIMIT", 0.0)  # no window below the angle limit can hold it
    hold = int(values.get("capture_ticks", 1)) if values.get("held_start") else 1
    link.set_params(
        {
            **values,
            "capture_window": window,
            "capture_ticks": hold,
            "capture_reach": max(values.get("capture_reach", 0.0), window),
            "x_m_per_count": cfg.x_m_per_count,
            "theta_rad_per_count": cfg.theta_rad_per_count,
        }
    )
    link.zero_and_run(max_ticks=50 + hold)  # the simulated cart starts at the centre: referenced there
    return board, None


def _failed(board: SimBoard, cfg: PlantConfig, theta0: float, t0: float) -> Release | None:
    """The failure this tick ended the release with (the board left RUNNING, or the plant its mechanical
    limits), or None."""
    s = board.plant.state
    snap = board.last_snapshot  # the core's state after this tick's step (what board.snapshot() reads)
    assert snap is not None
    if snap.state != STATE_RUNNING:
        end = FAULT_NAMES.get(snap.fault, str(snap.fault)) if snap.fault else STATE_NAMES.get(snap.state, "?")
        return Release(theta0, False, end, board.time_s - t0)
    if abs(s[2]) >= cfg.theta_max or abs(s[0]) >= cfg.x_max or not all(math.isfinite(v) for v in s):
        return Release(theta0, False, "limits", board.time_s - t0)
    return None


def release(cfg: PlantConfig, values: dict, theta0: float, seconds: float = RECOVERY_S) -> Release:
    """One release of the pendulum from rest at ``theta0`` on a fresh board loaded with ``values``
    (:func:`_released`); it recovers when the board stays RUNNING and the plant inside its limits for
    ``seconds``, or earlier once the plant has stayed settled for SETTLED_S."""
    board, refused = _released(cfg, values, theta0)
    if refused is not None:
        return refused
    t0 = board.time_s
    settled = 0
    for _ in range(int(round(seconds / TICK_S))):
        board.tick()
        s = board.plant.state
        # settled near upright with the cart slow and well inside the rail: inside the loop's linear region, where
        # nothing that recovers this far fails later; the release ends early (a sweep of a long reach is long)
        calm = (
            abs(s[2]) < SETTLED_THETA
            and abs(s[3]) < SETTLED_THETADOT
            and abs(s[1]) < SETTLED_XDOT
            and abs(s[0]) < SETTLED_X_FRACTION * cfg.x_max
        )
        settled = settled + 1 if calm else 0
        if settled * TICK_S >= SETTLED_S:
            return Release(theta0, True, "RUNNING", None)
        failed = _failed(board, cfg, theta0, t0)
        if failed is not None:
            return failed
    return Release(theta0, True, "RUNNING", None)


# "Up and back" (issue 23 item 5): a recovery that also brings the cart home
BACK_X = 0.05  # m: |x| within this of the centre ...
BACK_THETA = 0.01  # rad: ... and |theta| within this ...
BACK_HOLD_S = 1.0  # s: ... for the last second of the release (docs/control.md "Settled reach")


def settled_release(
    cfg: PlantConfig,
    values: dict,
    theta0: float,
    seconds: float = RECOVERY_S,
    x_band: float = BACK_X,
    theta_band: float = BACK_THETA,
) -> Release:
    """One release as :func:`release`, stricter: it counts only when the loop is also *back* -- RUNNING for the
    whole ``seconds`` (no early end) and, over its last BACK_HOLD_S, the plant's true |x| <= ``x_band`` and
    |theta| <= ``theta_band``. ``end`` is "away" for a release that stayed up but did not come back in time."""
    board, refused = _released(cfg, values, theta0)
    if refused is not None:
        return refused
    t0 = board.time_s
    n = int(round(seconds / TICK_S))
    hold = int(round(BACK_HOLD_S / TICK_S))
    inside = 0
    for _ in range(n):
        board.tick()
        failed = _failed(board, cfg, theta0, t0)
        if failed is not None:
            return failed
        s = board.plant.state
        inside = inside + 1 if abs(s[0]) <= x_band and abs(s[2]) <= theta_band else 0
    if inside >= hold:
        return Release(theta0, True, "RUNNING", None)
    return Release(theta0, False, "away", seconds)


def sweep(
    recovers: Callable[[float], Release],
    step: float = GRID_STEP,
    refine: int = REFINE,
    limit: float = SWEEP_LIMIT,
    progress: Callable[[Release], None] | None = None,
) -> Reach:
    """The reach of ``recovers`` (theta0 -> :class:`Release`): ascending releases on the grid
    ``step, 2 step, ...`` up to ``limit`` until the first failure, then the cell below it at
    ``step / refine``. Deterministic for a deterministic ``recovers``."""
    done: list[Release] = []

    def run(th: float) -> Release:
        r = recovers(th)
        done.append(r)
        if progress:
            progress(r)
        return r

    last_ok = 0.0
    n = int(math.floor(limit / step + 1e-9))
    for k in range(1, n + 1):
        r = run(round(k * step, 9))
        if not r.recovered:
            failure = r
            break
        last_ok = r.theta0
    else:
        return Reach(last_ok, None, done)
    fine = step / refine
    cell = last_ok
    for j in range(1, refine):
        r = run(round(cell + j * fine, 9))
        if not r.recovered:
            failure = r
            break
        last_ok = r.theta0
    return Reach(last_ok, failure, done)


# design_reach's results: a release is deterministic (the plant's noise is seeded, every board a fresh core), so
# the same sweep asked again is the same Reach; its releases are replayed to ``progress``. Kept in this process
# and on disk (the user's cache, beside the simulated board's library), keyed by the sweep's arguments and a
# hash of everything that decides a release: the core's sources (host.firmware.corelib.sources_hash) and every
# host module (the plant, the lockstep link, the protocol, this sweep). A second `pendulum gains` of one design,
# or a commission resumed at its design, then takes no sweep; any change to the firmware or the host sweeps anew.
_REACH_MEMO: dict[tuple, Reach] = {}


@functools.lru_cache(maxsize=None)
def _code_hash() -> str:
    from host.firmware import corelib

    h = hashlib.sha256(corelib.sources_hash().encode())
    host = Path(__file__).resolve().parents[1]
    for path in sorted(host.rglob("*.py")):
        h.update(path.relative_to(host).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _disk_path(key: tuple) -> Path:
    digest = hashlib.sha256(repr((key, _code_hash())).encode()).hexdigest()[:24]
    return cache_dir() / "reach" / f"{digest}.json"


def _disk_load(key: tuple) -> Reach | None:
    try:
        d = json.loads(_disk_path(key).read_text())
        releases = [Release(**r) for r in d["releases"]]
        first = Release(**d["first_failure"]) if d["first_failure"] is not None else None
        return Reach(float(d["reach"]), first, releases)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _disk_store(key: tuple, r: Reach) -> None:
    doc = {
        "reach": r.reach,
        "first_failure": asdict(r.first_failure) if r.first_failure else None,
        "releases": [asdict(x) for x in r.releases],
    }
    write_atomically(_disk_path(key), json.dumps(doc))  # not writable: the next run sweeps again


def design_reach(
    cfg: PlantConfig,
    values: dict,
    seconds: float = RECOVERY_S,
    step: float = GRID_STEP,
    progress: Callable[[Release], None] | None = None,
) -> Reach:
    """The reach of the firmware parameters ``values`` on the plant ``cfg`` (:func:`sweep` of
    :func:`release`); computed once for the same arguments and code (kept in this process and in the user's
    cache, ``$XDG_CACHE_HOME/pendulum/reach``)."""
    key = (repr(cfg), repr(sorted(values.items())), seconds, step, REFINE, SWEEP_LIMIT, RECOVERY_S)
    done = _REACH_MEMO.get(key)
    if done is None:
        done = _disk_load(key)
        if done is None:
            done = sweep(lambda th: release(cfg, values, th, seconds), step=step, progress=progress)
            _disk_store(key, done)
        elif progress:
            for r in done.releases:
                progress(r)
        _REACH_MEMO[key] = done
    elif progress:
        for r in done.releases:
            progress(r)
    return Reach(done.reach, done.first_failure, list(done.releases))


# ---- model tolerance: the design on rigs a little unlike its model ---------------------------------------------
TOLERANCE_FACTORS = ("M", "m", "I", "b", "gain")  # cart mass, pendulum mass, inertia, cart friction, drive gain
TOLERANCE_OFF = 0.05  # each one 5 % off, one at a time
TOLERANCE_THETA0 = 0.01  # rad: a small release, so that a failure is the model's, not the reach's
TOLERANCE_S = 20.0  # s of RUNNING without a fault (no early end: a mismatch can take seconds to grow)


@dataclass
class OffModel:
    factor: str  # one of TOLERANCE_FACTORS
    level: float  # the rig's value over the model's
    release: Release


def off_model(cfg: PlantConfig, factors: dict) -> PlantConfig:
    """``cfg``'s rig with M, m, I, b and the drive's gain (keys of TOLERANCE_FACTORS; a missing key is 1) scaled:
    the board keeps the full scale it is told, so ``gain`` is a drive whose force per code is off."""
    f = {k: float(factors.get(k, 1.0)) for k in TOLERANCE_FACTORS}
    return replace(
        cfg,
        M=cfg.M * f["M"],
        m=cfg.m * f["m"],
        I=cfg.I * f["I"],
        b=cfg.b * f["b"],
        actuator_full_scale=cfg.actuator_full_scale * f["gain"],
    )


def model_tolerance(cfg: PlantConfig, values: dict, off: float = TOLERANCE_OFF) -> list[OffModel]:
    """The firmware parameters ``values`` on ``cfg``'s rig with each of TOLERANCE_FACTORS ``1 - off`` and ``1 + off``
    times the model's, one at a time: released from rest at TOLERANCE_THETA0 (held first as :func:`release`
    holds), recovered when RUNNING lasts TOLERANCE_S with the plant inside its limits. Kept in the user's cache
    like the reach."""
    key = ("tolerance", repr(cfg), repr(sorted(values.items())), off, TOLERANCE_THETA0, TOLERANCE_S)
    try:
        doc = json.loads(_disk_path(key).read_text())
        return [OffModel(d["factor"], float(d["level"]), Release(**d["release"])) for d in doc]
    except (OSError, ValueError, KeyError, TypeError):
        pass
    out = []
    for fac in TOLERANCE_FACTORS:
        for level in (1.0 - off, 1.0 + off):
            r = settled_release(off_model(cfg, {fac: level}), values, TOLERANCE_THETA0, TOLERANCE_S, math.inf, math.inf)
            out.append(OffModel(fac, level, r))
    write_atomically(
        _disk_path(key), json.dumps([{"factor": o.factor, "level": o.level, "release": asdict(o.release)} for o in out])
    )
    return out


# capture_window as a fraction of the reach: the sweep releases from rest, a hand lets go with the pendulum
# moving a little; the window leaves that much room inside the verified reach
CAPTURE_WINDOW_FRACTION = 0.9
CAPTURE_WINDOW_MIN = 0.001  # rad: param_table.def's minimum of capture_window


@dataclass
class Capture:
    """What a design may write about its reach (``pendulum gains``)."""

    plain: Reach  # the design with the wide catch off
    wide: Reach | None  # with the wide catch on at its threshold (None: the design has none, or see below)
    wide_on: bool  # the wide catch goes into the file: its sweep reaches further
    capture_reach: float  # rad: the reach of what is written
    capture_window: float  # rad: CAPTURE_WINDOW_FRACTION of it, on the 0.0005 rad grid
    wide_unneeded: bool = False  # not swept: the plain design recovers every release up to SWEEP_LIMIT

    def values(self, catch_off: float, wide_theta: float) -> dict:
        return {
            "capture_reach": self.capture_reach,
            "capture_window": self.capture_window,
            "catch_wide_theta": wide_theta if self.wide_on else catch_off,
        }


def capture_settings(
    cfg: PlantConfig,
    values: dict,
    wide_theta: float | None,
    catch_off: float,
    progress: Callable[[str, Release], None] | None = None,
) -> Capture:
    """Sweeps the design ``values`` (firmware parameters, the wide catch off) and, when ``wide_theta`` is
    given, the same with ``catch_wide_theta`` = wide_theta; the wide catch is written on only where its
    sweep's reach is larger. ``capture_reach`` is the chosen reach, ``capture_window`` a fraction of it."""

    def tell(label):
        return (lambda r: progress(label, r)) if progress else None

    plain = design_reach(cfg, {**values, "catch_wide_theta": catch_off}, progress=tell("wide catch off"))
    wide = None
    # a plain design that recovers every release up to SWEEP_LIMIT leaves the wide catch nothing to reach: the
    # sweep stops there for both, so the wide one could only tie, and a tie writes it off
    unneeded = wide_theta is not None and plain.first_failure is None
    if wide_theta is not None and not unneeded:
        wide = design_reach(cfg, {**values, "catch_wide_theta": wide_theta}, progress=tell("wide catch on"))
    wide_on = wide is not None and wide.reach > plain.reach
    chosen = wide.reach if wide_on and wide is not None else plain.reach
    window = math.floor(CAPTURE_WINDOW_FRACTION * chosen / GRID_STEP) * GRID_STEP
    return Capture(plain, wide, wide_on, round(chosen, 6), round(max(window, CAPTURE_WINDOW_MIN), 6), unneeded)
