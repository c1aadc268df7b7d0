"""The settled reach (issue 23 item 5): a recovered release that is also back near the centre.

host.analysis.reach.settled_release's verdict is checked against a second method: the same release set up by
the benchmarks' own harness (benchmarks/rig.py: its own link and capture settings), ticked 10 s, and the band
read off the plant's true trace; and docs/control.md's block against the benchmark that writes it."""

import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import rig
from benchmarks.settled_reach import values_with
from host.analysis import reach

ROOT = Path(__file__).resolve().parent.parent


def _back_by_trace(catch_theta_min: float, theta0: float) -> bool:
    cfg = rig.plant_config("seed002")
    board, _ = rig.start(cfg, values_with(catch_theta_min), theta0, capture_window=max(0.05, theta0 + 0.01))
    trace = rig.run(board, reach.RECOVERY_S, stop_on_fall=False)
    if trace.fell_at is not None:
        return False
    last = int(round(reach.BACK_HOLD_S / 0.01))
    return all(
        abs(x) <= reach.BACK_X and abs(th) <= reach.BACK_THETA for x, th in zip(trace.x[-last:], trace.theta[-last:])
    )


@pytest.mark.parametrize(
    "catch_theta_min, theta0",
    [(0.02, 0.010), (0.02, 0.030), (1.0, 0.030), (0.037, 0.036), (0.037, 0.040)],
)
def test_settled_release_agrees_with_the_plant_trace(catch_theta_min, theta0):
    cfg = rig.plant_config("seed002")
    verdict = reach.settled_release(cfg, values_with(catch_theta_min), theta0)
    assert verdict.recovered == _back_by_trace(catch_theta_min, theta0), verdict


def test_a_caught_release_is_up_but_not_back():
    """Released at 0.03 rad the shipped catch recovers the pendulum (plain release: up for 10 s) but leaves the
    cart away from the centre; with the catch off the LQR brings it back."""
    cfg = rig.plant_config("seed002")
    assert reach.release(cfg, values_with(0.02), 0.03).recovered
    away = reach.settled_release(cfg, values_with(0.02), 0.03)
    assert not away.recovered and away.end == "away"
    assert reach.settled_release(cfg, values_with(1.0), 0.03).recovered


@pytest.mark.slow
def test_documented_settled_reach_block_matches_the_benchmark():
    r = subprocess.run(
        [sys.executable, "-m", "benchmarks.settled_reach", "--check", "docs/control.md"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout + r.stderr
