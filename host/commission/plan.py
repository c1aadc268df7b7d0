"""Experiments planned from what was measured on the rig (``pendulum commission``).

Each planner is a small formula with its assumptions stated, so that the experiments adapt to a rig the
defaults were not made for (a short pendulum falls in a fraction of a second; a friction rig does not move
at a small amplitude; a VFD's amplitude is a speed):

* a fall from rest at theta0 follows theta(t) = theta0 cosh(omega t) (no damping, small angles), so it
  reaches the angle limit after acosh(limit / theta0) / omega seconds;
* a cosine command of acceleration amplitude a at frequency f (the firmware's chirp) moves the cart from rest
  between 0 and 2 a / (2 pi f)^2; the sweep of a chirp adds a drift (a numerical check of a 1-4 Hz chirp
  over 10 s: twice as far), so the planned travel is 4 a / (2 pi f_start)^2;
  a speed command of amplitude V moves it by V / (2 pi f), twice that with the drift;
* a force drive moves the cart only above its breakaway command (Coulomb friction plus dead band), found
  by a staircase of short steps: every excitation stays above a multiple of it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

FALL_TARGET_S = 1.5  # s: a fall long enough to fit omega and the damping well
FALL_MIN_COUNTS = 2.0  # the release at least this many angle counts from upright (a hand can hold that)
FALL_MAX_THETA0 = 0.025  # rad: the documented release, never more
# s: the board's FALL ends at the angle limit; this only bounds it (pendulum excite's default)
FALL_DURATION_S = 5.0
TRAVEL_M = 0.25  # m: the most an excitation may move the cart from where it starts (the soft limit is 0.40)
BREAKAWAY_MARGIN = 2.5  # an excitation's amplitude is at least this many times the breakaway command
STEP_S = 1.0  # s: a VFD's speed step (identify fits excitations of at least 1 s)
BREAKAWAY_STEPS = (0.01, 0.02, 0.03, 0.045, 0.06, 0.08, 0.10, 0.13, 0.16, 0.20)  # fractions of full scale
BREAKAWAY_STEP_S = 0.4  # s per step of the staircase
BREAKAWAY_TRAVEL_M = 0.004  # m: the cart has broken away when a step moves it this far


@dataclass
class Excitation:
    """One EXCITE: ``signal`` (step, chirp, fall), amplitude in the drive's unit (N or m/s), duration [s],
    band [Hz] (chirp), where the pendulum starts and whether the hand lets go when it starts."""

    name: str
    signal: str
    amplitude: float = 0.0
    duration: float = 0.0
    f_start: float = 0.0
    f_end: float = 0.0
    theta0: float = 0.0
    released: bool = False
    angle_limit: float | None = None  # the board's angle_limit for this experiment (None: unchanged)

    def as_dict(self) -> dict:
        return asdict(self)


def fall_time(omega: float, theta0: float, limit: float) -> float:
    """Seconds a fall from rest at ``theta0`` takes to reach ``limit`` (theta0 cosh(omega t))."""
    return math.acosh(max(limit / abs(theta0), 1.0)) / omega


def falls(omega: float, theta_count: float, angle_limit: float, angle_limit_max: float) -> list[Excitation]:
    """Three falls (+, -, + a little further) that last about FALL_TARGET_S each.

    The release angle is the one that gives FALL_TARGET_S at the board's angle limit, within
    [FALL_MIN_COUNTS counts, FALL_MAX_THETA0]; where even the smallest release falls faster than that (a
    short pendulum) the angle limit is raised towards ``angle_limit_max`` for the falls."""
    smallest = FALL_MIN_COUNTS * theta_count
    limit = angle_limit
    if fall_time(omega, smallest, limit) < FALL_TARGET_S:
        limit = angle_limit_max
    theta0 = limit / math.cosh(omega * FALL_TARGET_S)
    theta0 = min(max(theta0, smallest), FALL_MAX_THETA0)
    raised = limit if limit != angle_limit else None
    return [
        Excitation(
            f"fall{i + 1}", "fall", duration=FALL_DURATION_S, theta0=s * theta0 * k, released=True, angle_limit=raised
        )
        for i, (s, k) in enumerate(((1, 1.0), (-1, 1.0), (1, 1.25)))
    ]


def chirp_amplitude(accel_full: float, f_start: float, breakaway: float, travel: float = TRAVEL_M) -> float:
    """A force chirp's amplitude as a fraction of full scale: the cart's travel (4 a / (2 pi f_start)^2)
    within ``travel``, at most 0.6 of full scale (below the DAC's clip, with room for the observer) and at
    least BREAKAWAY_MARGIN times the breakaway command (where the two conflict, the breakaway wins: a chirp
    that does not move the cart measures nothing)."""
    a = travel * (2 * math.pi * f_start) ** 2 / 4.0
    n = min(a / accel_full, 0.6)
    return min(max(n, BREAKAWAY_MARGIN * breakaway), 0.8)


def speed_amplitude(full_speed: float, f_start: float, travel: float = TRAVEL_M) -> float:
    """A VFD chirp's amplitude as a fraction of full scale: the travel (twice V / (2 pi f_start)) within
    ``travel``, at most 0.5 of full scale."""
    v = travel * 2 * math.pi * f_start / 2.0
    return min(v / full_speed, 0.5)


def released_band(omega: float) -> tuple[float, float]:
    """The released chirps' band [Hz]: around the pendulum's own rate, and not below 0.7 Hz (slower moves
    the cart too far before the pendulum falls)."""
    f = omega / (2 * math.pi)
    return max(0.7, 0.6 * f), min(max(1.5, 1.8 * f), 5.0)


def experiments(
    kind: str,
    omega: float,
    theta_count: float,
    u_full: float,
    accel_full: float | None,
    breakaway: float,
    angle_limit: float,
    angle_limit_max: float,
) -> list[Excitation]:
    """Every experiment after the first fall and the breakaway staircase, in the order they run.

    ``u_full`` is the drive's full scale in its unit (N for a force drive, m/s for a VFD), ``accel_full``
    the full-scale acceleration measured by the staircase (force drives; None for a VFD), ``breakaway`` the
    breakaway command as a fraction of full scale (0 for a VFD)."""
    out = falls(omega, theta_count, angle_limit, angle_limit_max)
    f0, f1 = released_band(omega)
    if kind == "vfd":
        n = speed_amplitude(u_full, f0)
        out += [
            Excitation("released1", "chirp", n * u_full, 2.5, f0, f1, theta0=+0.01, released=True),
            Excitation("released2", "chirp", n * u_full, 2.5, f0, f1, theta0=-0.01, released=True),
        ]
        g0 = 0.5
        ns = speed_amplitude(u_full, g0)
        out += [
            Excitation("drive_chirp", "chirp", ns * u_full, 10.0, g0, 3.0),
            # a step identify can fit (MIN_EXCITE_S, 1 s) with its travel, at most V T, inside TRAVEL_M
            Excitation("drive_step", "step", min(0.25 * u_full, TRAVEL_M / (1.2 * STEP_S)), STEP_S),
        ]
        return out
    if accel_full is None:
        raise ValueError("a force drive's experiments need the full-scale acceleration the staircase measured")
    n = chirp_amplitude(accel_full, f0, breakaway)
    out += [
        Excitation("released1", "chirp", n * u_full, 2.5, f0, f1, theta0=+0.01, released=True),
        Excitation("released2", "chirp", n * u_full, 2.5, f0, f1, theta0=-0.01, released=True),
    ]
    n1 = chirp_amplitude(accel_full, 1.0, breakaway)
    n2 = max(n1 / 3.0, BREAKAWAY_MARGIN * breakaway)
    out += [
        Excitation("drive_chirp", "chirp", n1 * u_full, 10.0, 1.0, 4.0),
        Excitation("drive_chirp_slow", "chirp", n2 * u_full, 8.0, 1.0, 3.0),
    ]
    return out


def first_run_limits(u_max: float, soft_limit: float) -> dict:
    """The first closed-loop run's reduced limits: 0.7 of u_max (a design error shows as a weak loop, not a
    violent one) and the soft limit at 0.6 of its value (a runaway brakes early)."""
    return {"u_max": 0.7 * u_max, "cart_soft_limit": 0.6 * soft_limit}
