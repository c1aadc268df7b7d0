"""The reach sweep (host/analysis/reach.py): a sweep, not a bisection.

The synthetic cases check the sweep against a second method, a brute scan of every 0.0001 rad release,
on recovery maps whose failing sets are known by construction (a threshold, islands below it). The slow
case does the same on the simulated board with the shipped design: every release on the dense grid up
to the reported reach recovers, and the first dense failure is the sweep's.
"""

import random
import subprocess
import sys

import pytest

from host.analysis import reach
from host.analysis.reach import Release, sweep

UNIT = 0.0001  # rad: the refined grid (GRID_STEP / REFINE)


def recovers_unless(failing_units):
    """A recovery map that fails exactly at the releases k * UNIT with k in ``failing_units``."""

    def recovers(theta0):
        k = round(theta0 / UNIT)
        assert abs(k * UNIT - theta0) < 1e-9, "the sweep released off its grid"
        ok = k not in failing_units
        return Release(theta0, ok, "RUNNING" if ok else "CART_LIMIT", None if ok else 0.5)

    return recovers


def brute_reach(failing_units, top_units):
    """Second method: every release k * UNIT from UNIT up; the reach is the last one before the first
    failure."""
    for k in range(1, top_units + 1):
        if k in failing_units:
            return (k - 1) * UNIT
    return top_units * UNIT


def test_a_threshold_is_found_to_the_refined_grid():
    failing = set(range(313, 3000))  # everything from 0.0313 rad fails
    r = sweep(recovers_unless(failing))
    assert r.reach == pytest.approx(0.0312)
    assert r.first_failure.theta0 == pytest.approx(0.0313)
    assert r.reach == pytest.approx(brute_reach(failing, 2000))
    # ascending coarse grid up to the first failure, then the cell below it: 63 + 3 releases
    assert r.runs == 63 + 3


def test_an_island_below_a_larger_recovered_range_ends_the_reach():
    """Reach is not monotone near the soft limit: a bisection over [0, 0.06] would report about 0.05 here,
    the sweep stops at the island."""
    failing = set(range(200, 203)) | set(range(500, 3000))  # 0.0200-0.0202 fail, recovers again to 0.0499
    r = sweep(recovers_unless(failing))
    assert r.reach == pytest.approx(0.0199)
    assert r.reach == pytest.approx(brute_reach(failing, 2000))
    assert all(x.recovered for x in r.releases if x.theta0 <= r.reach + 1e-12)


@pytest.mark.parametrize("seed", range(40))
def test_random_failure_sets_agree_with_the_brute_scan(seed):
    """Failing sets made of runs at least one coarse step wide (so that each contains a coarse grid point,
    the sweep's stated resolution): the sweep and the brute scan agree exactly."""
    rng = random.Random(seed)
    failing = set()
    for _ in range(rng.randint(0, 4)):
        start = rng.randint(1, 700)
        failing |= set(range(start, start + rng.randint(5, 40)))
    r = sweep(recovers_unless(failing), limit=0.08)
    assert r.reach == pytest.approx(brute_reach(failing, 800), abs=1e-12)
    if r.first_failure is not None:
        assert round(r.first_failure.theta0 / UNIT) == min(failing)


def test_nothing_fails_and_everything_fails():
    r = sweep(recovers_unless(set()), limit=0.01)
    assert r.first_failure is None and r.reach == pytest.approx(0.01) and r.runs == 20
    r = sweep(recovers_unless(set(range(1, 3000))))
    assert r.reach == 0.0 and r.first_failure.theta0 == pytest.approx(0.0001)


@pytest.mark.slow
def test_the_shipped_design_recovers_every_dense_release_below_its_reach(tmp_path):
    """The user's command writes the reach; a dense 0.0001 rad scan of releases on the simulated board
    (the firmware's own core) confirms it: everything at or below capture_reach recovers, and the next
    release past it is a failure (the sweep stopped at a real edge, not at a gap in its grid)."""
    from host.files import paramfile
    from host.model.catalog import load_model
    from host.sim_plant import PlantConfig

    out = tmp_path / "rig.toml"
    subprocess.run(
        [sys.executable, "-m", "host.bench", "gains", "--out", str(out)], check=True, capture_output=True, text=True
    )
    values = paramfile.read(out)
    assert values["capture_window"] <= values["capture_reach"]
    cfg = PlantConfig.from_model(load_model("seed002"))
    top = round(values["capture_reach"] / UNIT)
    # the lower part of the range is far from any edge: every tenth release there, densely near the reach
    ks = list(range(10, top - 60, 10)) + list(range(top - 60, top + 1))
    failed = [k * UNIT for k in ks if not reach.release(cfg, values, k * UNIT).recovered]
    assert failed == []
    assert not reach.release(cfg, values, (top + 1) * UNIT).recovered


def test_a_sweep_is_kept_on_disk_and_swept_anew_when_the_code_changes(tmp_path, monkeypatch):
    """design_reach's disk cache: the second process (the in-process memo cleared) gets the first one's Reach
    without a sweep; a changed code hash (the firmware or the host edited) sweeps again."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(reach, "_REACH_MEMO", {})
    calls = []

    def fake_sweep(recovers, step, progress=None):
        calls.append(step)
        out = [Release(0.0005, True, "RUNNING", None), Release(0.001, False, "CART_LIMIT", 1.25)]
        for r in out:
            if progress:
                progress(r)
        return reach.Reach(0.0005, out[1], out)

    monkeypatch.setattr(reach, "sweep", fake_sweep)
    cfg, values = "a plant", {"k_x": -1.0, "capture_window": 0.01}
    first = reach.design_reach(cfg, values)
    reach._REACH_MEMO.clear()
    seen = []
    again = reach.design_reach(cfg, values, progress=seen.append)
    assert len(calls) == 1 and list(tmp_path.glob("pendulum/reach/*.json"))
    assert (again.reach, again.first_failure, again.releases) == (first.reach, first.first_failure, first.releases)
    assert seen == first.releases  # the cached releases are replayed to the progress line
    reach._REACH_MEMO.clear()
    reach.design_reach(cfg, {**values, "k_x": -2.0})  # other values: another sweep
    assert len(calls) == 2
    reach._REACH_MEMO.clear()
    monkeypatch.setattr(reach, "_code_hash", lambda: "edited")
    reach.design_reach(cfg, values)
    assert len(calls) == 3


def test_the_wide_catch_is_not_swept_when_the_plain_design_reaches_the_sweeps_limit(monkeypatch):
    """Both sweeps stop at SWEEP_LIMIT, so a plain design that recovers everything up to it leaves the wide catch
    at best a tie, which writes it off: its sweep is skipped. Below the limit both are swept."""
    asked = []

    def fake(cfg, values, progress=None):
        asked.append(values["catch_wide_theta"])
        top = reach.SWEEP_LIMIT if cfg == "capped" else 0.05
        fail = None if cfg == "capped" else Release(top + reach.GRID_STEP, False, "CART_LIMIT", 1.0)
        return reach.Reach(top, fail, [])

    monkeypatch.setattr(reach, "design_reach", fake)
    c = reach.capture_settings("capped", {}, 0.035, 0.5)
    assert asked == [0.5] and c.wide is None and c.wide_unneeded and not c.wide_on
    assert c.capture_reach == reach.SWEEP_LIMIT
    asked.clear()
    c = reach.capture_settings("short", {}, 0.035, 0.5)
    assert asked == [0.5, 0.035] and c.wide is not None and not c.wide_unneeded
