"""Smoke test of the control benchmark (benchmarks/control_benchmark.py): one short row runs on the
simulated board and gives finite figures, and the shipped default holds the pendulum.
The slow test recomputes the deterministic rows of docs/control.md (`--check`); no timing assertions."""

import math
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # benchmarks/ is not an installed package

from benchmarks import bounds, control_benchmark as cb  # noqa: E402
from host.model.catalog import load_model  # noqa: E402


def test_default_holds_the_pendulum_and_figures_are_finite():
    r = cb.steady_and_push(cb.shipped_default(), 30.0, 0.0, seed=1)
    assert r["fell_at"] is None
    for k in ("rms_theta", "peak_theta", "rms_x", "peak_x", "rms_u", "settle"):
        assert math.isfinite(r[k]), k
    assert r["peak_theta"] < 0.01 and r["peak_x"] < 0.1


def test_finite_difference_row_runs_and_reports_the_fall():
    ctl = cb.controllers(load_model(cb.MODEL))
    r = cb.steady_and_push(ctl["paper"], 30.0, 0.0, seed=1)
    assert r["fell_at"] is not None and r["fault"]
    assert math.isinf(cb.settle_time(r["trace"]["t"], r["trace"]["x"], r["trace"]["theta"], cb.PUSH_AT, r["fell_at"]))


def test_linear_bound_is_rail_over_equivalent_length():
    m = load_model("seed002")
    assert abs(bounds.effective_length(m) - 5.4949) < 1e-3
    assert abs(bounds.xi_bound(m) - 0.46 / 5.4949) < 1e-4


@pytest.mark.slow
def test_documented_table_matches_the_benchmark():
    # docs/control.md's deterministic rows (no added noise), recomputed: the table cannot go stale
    r = subprocess.run(
        [sys.executable, "-m", "benchmarks.control_benchmark", "--check", "docs/control.md", "--out", ""],
        cwd=Path(__file__).resolve().parent.parent,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
