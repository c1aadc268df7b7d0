"""benchmarks/noise_campaign.py (issue 23): the linear analysis behind docs/control.md's corrected noise text,
and a short fixed-seed run (the 20-seed, 300 s figures are the campaign's --check)."""

import numpy as np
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


def test_time_varying_start_begins_by_averaging_the_cart_and_ends_at_the_steady_filter():
    """The Riccati recursion from the held start's covariance: its first gain weighs the cart's reading against a
    start as uncertain as the reading itself (x's variance q^2/12 each: L00 = 1/2, by hand), and after 5000
    ticks it is the steady filter that scipy's DARE solver gives (noise_filter: a second method)."""
    model = load_model("seed002")
    L = nc.time_varying_gains(model, ticks=5000)
    assert abs(L[0, 0, 0] - 0.5) < 1e-12 and abs(L[1, 0, 0] - 1.0 / 3.0) < 1e-3
    steady = nc.noise_filter(model, force_std=nc.SENSOR_FORCE_STD)
    assert np.max(np.abs(L[-1] - steady)) < 1e-3 * np.max(np.abs(steady))


def test_the_simulated_core_takes_a_played_gain():
    """sim_set_observer_gain replaces L in the core's RAM: GET_PARAM over the wire reads the played values back."""
    from benchmarks import rig
    from host.firmware.defs import params_by_name
    from host.link import protocol as pr

    board, link = rig.start(rig.plant_config("seed002"), nc.shipped_default(), 0.01)
    played = [[0.5, 0.0], [0.25, 0.001], [-3.0, 0.005], [-4.0, 0.002]]
    board.core.set_observer_gain(played)
    ids = params_by_name()
    got = [[link.command(pr.GetParam(ids[f"obs_l{i}{j}"].id)).value for j in range(2)] for i in range(4)]
    assert np.allclose(got, played, rtol=1e-6)


def test_a_played_time_varying_start_holds_where_the_steady_filter_falls():
    """The cart on a count's edge, the paper's noise, 2 seeds x 30 s: the steady sensor filter falls within 5 s of
    the release (the count's bias step), the same design with the time-varying start stays up."""
    model = load_model("seed002")
    sensor = nc.controllers(model)["sensor filter, held start, cart on a count's edge"]
    schedule = nc.time_varying_gains(model)
    for seed in nc.SEEDS[:2]:
        assert nc.release(sensor, nc.NOISE, seed, 30.0).fell_at < 5.0
        assert nc.release(sensor, nc.NOISE, seed, 30.0, schedule=schedule).fell_at is None
