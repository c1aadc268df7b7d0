"""The identification experiments as they appear in telemetry logs.

The firmware runs the experiments (EXCITE and FALL states, docs/protocol.md), so their timing is the board's;
``pendulum excite`` logs them at 100 Hz like ``pendulum log``.  This module cuts a log into the part the
identification uses and refuses, in one line, a log that cannot serve: the wrong kind, too short, cut short by a
fault, saturated, or with frames missing.

What is taken from a log (:class:`Experiment`): the measured cart position and angle (``x_raw``,
``theta_raw``: the sensors through the logged calibration, not the estimates) and the drive command as a
fraction of full scale, ``n = sign(u) dac_code / 4095`` (so the identification does not depend on the
firmware's ``u_full_scale`` at the time).  Row k holds the sensors sampled at tick k and the command written
in tick k, held until tick k + 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from host.errors import IdentifyError
from host.firmware.defs import DAC_MAX_CODE, TICK_S
from host.files import logfile
from host.model.limits import DEFAULT_LIMITS

DAC_FULL = DAC_MAX_CODE  # the firmware's full-scale code (dac_word.h)
# Least a log must hold to be worth fitting (below this the estimates mean nothing).
# A fall of a 0.3 m pendulum (omega 5.7 rad/s) from two counts to a 0.1 rad window lasts 0.75 s; the fit needs
# the growth, not seconds: 30 samples and a rise of 0.03 rad (six counts of seed 002's encoder) pin omega
MIN_FALL_S = 0.3  # seconds of falling
MIN_FALL_RISE = 0.03  # rad: the fall must get this far from where it started
MIN_EXCITE_S = 1.0  # seconds of excitation
MIN_EXCITE_TRAVEL = 0.01  # m: the cart must move at least this much
RELEASED_COUNTS = 6  # an excitation whose angle moves more than this many counts had the pendulum free


@dataclass
class Experiment:
    """One experiment's rows of a log.

    ``kind`` is ``fall`` (drive off, pendulum falling), ``excite`` (a signal on the drive) or ``closed_loop``
    (RUNNING rows, for :mod:`host.identify.validate`).  Arrays are per tick from the experiment's start.
    """

    path: str
    kind: str
    signal: str
    t: np.ndarray
    x: np.ndarray  # measured cart position [m]
    theta: np.ndarray  # measured angle [rad]
    n: np.ndarray  # drive command, fraction of full scale (signed)
    u: np.ndarray  # the firmware's u (its own unit) as logged
    params: dict
    meta: dict
    estimate: np.ndarray | None = None  # (n, 4) the firmware's estimates (closed_loop)
    notes: list = field(default_factory=list)

    @property
    def name(self) -> str:
        return Path(self.path).name

    @property
    def duration(self) -> float:
        return len(self.t) * TICK_S  # ticks logged: a 1-s experiment is 100 rows

    @property
    def x_count(self) -> float:
        return float(self.params.get("x_m_per_count", 5e-5))

    @property
    def theta_count(self) -> float:
        return float(self.params.get("theta_rad_per_count", 0.0046927))


def _segments(states: np.ndarray, wanted: set[str]) -> list[tuple[int, int]]:
    """[start, end) row ranges of consecutive rows whose state is in ``wanted``."""
    out, start = [], None
    for i, s in enumerate(states):
        if s in wanted and start is None:
            start = i
        elif s not in wanted and start is not None:
            out.append((start, i))
            start = None
    if start is not None:
        out.append((start, len(states)))
    return out


def _check_frames(path: str, cols: dict, a: int, b: int, meta: dict) -> None:
    ticks = cols["tick"][a:b]
    gaps = np.diff(ticks)
    if len(gaps) and np.any(gaps != 1):
        bad = int(np.sum(gaps[gaps > 1] - 1))
        first = float(cols["t_s"][a + int(np.argmax(gaps != 1))])
        step = int(np.median(gaps))
        why = (
            f"it was logged every {step} ticks (telemetry decimation {step}); record at decimation 1"
            if step > 1
            else f"{bad} telemetry frame(s) missing from t = {first:.2f} s on; record it again "
            "on a free link (no other program on the port)"
        )
        raise IdentifyError(f"{path}: the experiment is not complete tick by tick: {why}")


def _command(cols: dict, a: int, b: int) -> np.ndarray:
    code = cols["dac_code"][a:b] / DAC_FULL
    return np.where(cols["u"][a:b] < 0, -code, np.where(cols["u"][a:b] > 0, code, 0.0))


def load(path: str | Path, want: str | None = None) -> list[Experiment]:
    """The experiments in one log (a log from ``pendulum excite`` holds one; ``pendulum log`` may hold more).

    Parameters
    ----------
    path : str or Path
        A telemetry log (:mod:`host.files.logfile`).
    want : {'fall', 'excite', 'closed_loop'}, optional
        Only experiments of this kind; a log with none of them is an :class:`IdentifyError` naming what it
        holds instead.

    Returns
    -------
    list of Experiment

    Raises
    ------
    IdentifyError
        No experiment (of that kind); an experiment cut short by a fault, saturated, too short, or with
        missing frames.
    """
    path = str(path)
    meta, params, cols = logfile.read(path)
    for need in ("tick", "state_name", "theta_raw", "x_raw", "dac_code", "u"):
        if need not in cols:
            raise IdentifyError(f"{path}: column {need} missing: not a log of pendulum log / pendulum excite")
    states = cols["state_name"]
    kinds = {"fall": {"FALL"}, "excite": {"EXCITE"}, "closed_loop": {"RUNNING"}}
    found = []
    for kind, names in kinds.items():
        if want is not None and kind != want and not (want == "fall" and kind == "excite"):
            continue
        for a, b in _segments(states, names):
            found.append(_experiment(path, kind, meta, params, cols, a, b))
            if kind == "excite" and want in (None, "fall"):
                released = _released_part(found[-1])
                if released is not None:
                    found.append(released)
    if want == "fall":
        found = [e for e in found if e.kind == "fall"]
    if not found:
        seen = ", ".join(sorted(set(states.tolist()))) or "no rows"
        noun, how = {
            "fall": ("fall test (FALL rows)", "record one with pendulum excite fall"),
            "excite": ("excitation (EXCITE rows)", "record one with pendulum excite step|chirp|prbs"),
            "closed_loop": ("closed-loop run (RUNNING rows)", "record one with pendulum log while armed"),
            None: ("experiment (FALL or EXCITE rows)", "record one with pendulum excite"),
        }[want]
        raise IdentifyError(f"{path}: holds no {noun} (states in the log: {seen}); {how}")
    found.sort(key=lambda e: e.t[0])
    return found


def _released_part(e: Experiment) -> Experiment | None:
    """An excitation with the pendulum let go (it moved by more than RELEASED_COUNTS counts) is also a
    pendulum experiment: the cart's measured acceleration drives it (L thdd = g theta - xdd), which pins L
    apart from the pivot damping where a fall alone cannot.  Its rows until |theta| reaches angle_limit (or
    the stop), when they last MIN_FALL_S; else None."""
    if np.ptp(e.theta) <= RELEASED_COUNTS * e.theta_count:
        return None
    limit = min(float(e.params.get("angle_limit", 0.3)), DEFAULT_LIMITS["theta_max"] - 2 * e.theta_count)
    over = np.nonzero(np.abs(e.theta) >= limit)[0]
    k = int(over[0]) if over.size else len(e.theta)
    if k * TICK_S < MIN_FALL_S:
        return None
    return Experiment(
        path=e.path,
        kind="fall",
        signal=f"released {e.signal}",
        t=e.t[:k],
        x=e.x[:k],
        theta=e.theta[:k],
        n=e.n[:k],
        u=e.u[:k],
        params=e.params,
        meta=e.meta,
        notes=["the pendulum was let go during the excitation"],
    )


def _experiment(path, kind, meta, params, cols, a, b) -> Experiment:
    _check_frames(path, cols, a, b, meta)
    after = cols["state_name"][b] if b < len(cols["state_name"]) else None
    t = cols["t_s"][a:b] - cols["t_s"][a]
    e = Experiment(
        path=path,
        kind=kind,
        signal=str(meta.get("experiment_signal", kind)),
        t=t,
        x=cols["x_raw"][a:b].astype(float),
        theta=cols["theta_raw"][a:b].astype(float),
        n=_command(cols, a, b),
        u=cols["u"][a:b].astype(float),
        params=params,
        meta=meta,
    )
    if kind == "closed_loop":
        e.estimate = np.column_stack([cols[k][a:b] for k in ("x", "xdot", "theta", "thetadot")])
        return e
    if not np.all(np.isfinite(e.theta)) or not np.all(np.isfinite(e.x)):
        raise IdentifyError(
            f"{path}: theta_raw/x_raw are not numbers: the log lacks the calibration "
            "parameters (theta_zero_code, theta_rad_per_count, x_m_per_count)"
        )
    # a fault's controlled stop shows BRAKING with the fault named before FAULT itself
    faulted_after = after == "FAULT" or (
        after == "BRAKING" and "fault_name" in cols and cols["fault_name"][b] != "NONE"
    )
    if faulted_after:
        fault = cols["fault_name"][b] if "fault_name" in cols else "?"
        raise IdentifyError(
            f"{path}: the {kind} experiment was cut short by FAULT {fault} at t = "
            f"{t[-1]:.2f} s (clipped): use a smaller amplitude or a shorter duration, and start "
            "with the cart at the centre"
        )
    if after is None:
        e.notes.append("the log ends during the experiment")
    if kind == "fall":
        rise = float(np.max(np.abs(e.theta - e.theta[0])))
        if e.duration < MIN_FALL_S or rise < MIN_FALL_RISE:
            raise IdentifyError(
                f"{path}: the fall lasts {e.duration:.2f} s and moves {rise:.3f} rad: too short "
                f"to fit (need >= {MIN_FALL_S:g} s and {MIN_FALL_RISE:g} rad): release the "
                "pendulum closer to upright, or raise angle_limit"
            )
    else:
        full = np.abs(cols["dac_code"][a:b]) >= DAC_FULL
        if np.mean(full) > 0.02:
            raise IdentifyError(
                f"{path}: the drive was at full scale (DAC code {DAC_FULL}) in "
                f"{100 * np.mean(full):.0f} % of the excitation (saturated): the amplitude must "
                "stay below u_full_scale"
            )
        travel = float(np.ptp(e.x))
        if e.duration < MIN_EXCITE_S or travel < MIN_EXCITE_TRAVEL:
            raise IdentifyError(
                f"{path}: the excitation lasts {e.duration:.2f} s and moves the cart "
                f"{travel * 1000:.1f} mm: too short to fit (need >= {MIN_EXCITE_S:g} s and "
                f"{MIN_EXCITE_TRAVEL * 1000:g} mm): a longer duration or a larger amplitude"
            )
        if kind == "excite" and np.any(np.abs(e.x) >= float(params.get("cart_soft_limit", np.inf)) - 1e-9):
            raise IdentifyError(f"{path}: the cart reached cart_soft_limit during the excitation (clipped)")
    return e
