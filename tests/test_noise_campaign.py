"""benchmarks/noise_campaign.py (issue 23): the linear analysis behind docs/control.md's corrected noise text,
and a short fixed-seed run (the 20-seed, 300 s figures are the campaign's --check)."""

import pytest

from benchmarks import noise_campaign as nc
from host.model.catalog import load_model


def test_clopper_pearson_bounds():
    assert nc.clopper_pearson(0, 20)[0] == 0.0
    lo, hi = nc.clopper_pearson(19, 20)
    assert 0.75 < lo < 0.76 and hi < 1.0  # 19/20: 0.751-0.999
    assert nc.clopper_pearson(20, 20)[1] == 1.0


def test_old_bound_needs_its_unstated_state_noise():
    """The withdrawn bound (sigma_x >= 0.123 m, P <= 0.46) comes from 1e-12 state noise in the filter; with the
    sensor noise alone the same loops reach sigma_x < 0.08 m and P(up 300 s) > 0.99 (Gaussian, Rice)."""
    lin = nc.linear_bound(load_model("seed002"))
    old = [v for v in lin if v["filter"].startswith("1e-12")]
    only = [v for v in lin if v["filter"] == "sensor noise only"]
    assert min(v["sigma_x"] for v in old) > 0.12 and max(v["p_up"] for v in old) < 0.5
    assert max(v["sigma_x"] for v in only) < 0.08 and min(v["p_up"] for v in only) > 0.99


def test_noise_filter_leans_on_the_cart():
    """The sensor-only filter's angle gain from the angle itself is several times smaller than the default's
    0.083, and its gain from the cart's innovation to theta is large: theta is inferred through the model."""
    L = nc.noise_filter(load_model("seed002"))
    assert abs(L[2, 1]) < 0.03 and abs(L[2, 0]) > 1.0


@pytest.mark.slow
def test_campaign_rows_run():
    rows = nc.compute(load_model("seed002"), names={"default"}, seeds=nc.SEEDS[:2])
    r = rows["default"]
    assert r["noisy"]["seeds"] == 2 and len(r["noisy"]["falls"]) + r["noisy"]["up"] == 2
    assert r["clean"]["fell_at"] is None and r["clean"]["peak_x"] < 0.07


def test_held_start_keeps_the_noise_design_up_without_noise():
    """held_start 1 (the observer takes the held pendulum as held while ARMED): the noise design, which falls
    after the 2 s hold when its observer runs the model with u = 0 (3.67 s), holds the noise-free release, and
    its estimate at release is the held angle's mean (not spoiled by the hold)."""
    ctl = nc.controllers(load_model("seed002"))
    assert nc.clean_row(ctl["noise"])["fell_at"] is not None
    held = nc.clean_row(ctl["noise, held start"])
    assert held["fell_at"] is None and held["peak_x"] < 0.2
