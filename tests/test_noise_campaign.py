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
    assert abs(L[0, 2, 1] - 1.0 / nc.HOLD_TICKS) < 1e-12  # theta's: 1 / (n + 1), the held mean of n = 199
    steady = nc.noise_filter(model, force_std=nc.SENSOR_FORCE_STD)
    assert np.max(np.abs(L[-1] - steady)) < 1e-3 * np.max(np.abs(steady))


def test_the_firmware_computes_the_gains_of_an_independent_float64_recursion():
    """The noise design on the simulated board (the firmware's own kalman_start.cpp, float32, between ticks): the
    gain each RUNNING tick takes is the float64 recursion's (nc.time_varying_gains, written from the equations)
    within 1e-3 of each column's largest entry, the 1000th is the last, and then the step is on the steady obs_l."""
    from benchmarks import rig

    model = load_model("seed002")
    design = nc.noise_design(model)
    cfg = rig.plant_config(nc.MODEL, angle_noise=nc.NOISE, seed=nc.SEEDS[0])
    board, _ = rig.start(
        cfg,
        {**nc.shipped_default(), **design, "u_max": nc.U_MAX, "u_full_scale": cfg.actuator_full_scale},
        nc.THETA0_STEADY,
        capture_window=nc.NOISY_WINDOW,
        capture_ticks=nc.HOLD_TICKS,
    )
    taken = []
    rig.run(board, 10.5, before_tick=lambda k: taken.append(board.core.kalman_start_gain()))
    ref = nc.time_varying_gains(model)
    for k, (ready, L) in enumerate(taken):
        if k + 1 < design["kf_start_ticks"]:
            assert ready == k + 2  # computed one tick ahead: the next step's gain is there before it
            err = np.max(np.abs(np.array(L) - ref[k + 1]), axis=0) / np.max(np.abs(ref[k + 1]), axis=0)
            assert np.all(err < 1e-3), (k, err)
    assert taken[-1][0] == design["kf_start_ticks"]


def test_the_time_varying_start_holds_where_the_steady_filter_falls():
    """The cart on a count's edge, the paper's noise, 2 seeds x 30 s: the steady sensor filter falls within 5 s of
    the release (the count's bias step); the noise design, the same filter with the firmware's time-varying start,
    stays up."""
    ctl = nc.controllers(load_model("seed002"))
    sensor = ctl["sensor filter, held start, cart on a count's edge"]
    design = ctl["noise design (pendulum gains): held and time-varying start, cart on a count's edge"]
    for seed in nc.SEEDS[:2]:
        assert nc.release(sensor, nc.NOISE, seed, 30.0).fell_at < 5.0
        assert nc.release(design, nc.NOISE, seed, 30.0).fell_at is None


@pytest.mark.slow
def test_the_noise_design_needs_its_force_model_exact_where_the_default_does_not():
    """The noise design reads theta from the cart's reaction to the lean: by hand from the cart's and the
    pendulum's equations ((M + m) x'' + m l theta'' = u - b x', (I + m l^2) theta'' + m l x'' = m g l theta), the lean
    acts on the cart like a force of m^2 g l^2 / (I + m l^2) = 0.0113 N per rad on seed 002 (16 g of pendulum, a
    6.23 kg cart): the cart's mass or the drive's gain 0.1 % off is a force error it takes for an angle, and it
    falls without noise; the default, which reads theta from its sensor, holds the same rigs at 20 % off."""
    m = load_model("seed002")
    p = m.params
    by_hand = p["m"] ** 2 * p["g"] * p["l"] ** 2 / (p["I"] + p["m"] * p["l"] ** 2)
    A, B = m.linearise()
    assert by_hand == pytest.approx(0.0113, abs=1e-4)
    assert abs(A[1, 2] / B[1, 0]) == pytest.approx(by_hand, rel=1e-3)
    tol = nc.tolerance(m)
    noisy, default = tol["noise design"], tol["default"]
    for fac in ("M", "b", "gain"):
        assert all(t is not None and t < nc.TOLERANCE_S for t in noisy[fac].values()), (fac, noisy[fac])
        assert all(t is None for t in default[fac].values()), (fac, default[fac])
    assert all(t is None for t in noisy["I"].values())  # the pendulum's own inertia it does not need exact


@pytest.mark.slow
def test_gains_reports_the_model_tolerance_the_benchmark_measures(capsys):
    """`pendulum gains --json`'s model tolerance (host.analysis.reach, 5 % off, 20 s after a 0.01 rad release)
    against the benchmark's own runs (benchmarks/rig.py, its model-tolerance table at 60 s): the default holds
    every rig, the noise design falls on each one 5 % off in M, b or the drive's gain."""
    import json

    from host import bench

    def tolerance(*args):
        assert bench.main(["gains", "--json", *args]) == 0
        return {(o["factor"], o["level"]): o for o in json.loads(capsys.readouterr().out)["model_tolerance"]}

    default, noisy = tolerance(), tolerance("--angle-noise", "0.0346")
    assert len(default) == 10 and all(o["recovered"] for o in default.values())
    bench_table = nc.tolerance(load_model("seed002"))["noise design"]
    for fac in ("M", "b", "gain"):
        for level in (0.95, 1.05):
            o = noisy[(fac, level)]
            assert not o["recovered"] and o["end"] == "CART_LIMIT"
            assert bench_table[fac][level] is not None  # the benchmark's run falls too


def test_gains_for_a_noisy_angle_writes_the_noise_design(tmp_path, capsys):
    """`pendulum gains --angle-noise 0.0346 --out F` (the paper's +-0.06 rad as a std): the held start over 2 s, the
    firmware's time-varying start told the same noise, no catch; and the steady obs_l it writes is where an
    independent recursion of the same noises ends (5000 ticks), so the start's hand-over to obs_l meets it."""
    from host import bench
    from host.files import paramfile

    f = tmp_path / "noisy.toml"
    assert bench.main(["gains", "--angle-noise", "0.0346", "--no-reach", "--out", str(f)]) == 0
    out = capsys.readouterr().out
    assert (
        "noise design" in out
        and "WARNING" in out
        and "0.1 % off" in out
        and "0.0113 N of cart force per rad of lean" in out
    )
    v = paramfile.read(f)
    assert v["held_start"] == 1 and v["capture_ticks"] == 200 and v["kf_start_ticks"] == 1000
    assert v["kf_theta_noise_std"] == pytest.approx(0.0346) and v["kf_force_std"] == pytest.approx(1e-5)
    assert v["catch_theta_min"] == 1.0 and v["catch_wide_theta"] == 1.0
    steady = np.array([[v[f"obs_l{i}{j}"] for j in range(2)] for i in range(4)])
    limit = nc.time_varying_gains(load_model("seed002"), ticks=5000, force_std=1e-5)[-1]
    assert np.max(np.abs(steady - limit), axis=0) == pytest.approx(0, abs=2e-3 * np.max(np.abs(limit)))


def test_the_noise_design_captures_under_noise_through_a_narrow_window():
    """Under the paper's noise the raw angle leaves a 0.0415 rad window on about one tick in three, so a capture on
    the raw angle (held_start 0: the default design) never sees 200 consecutive ticks inside; the noise design's
    held start tests the held mean instead and captures after the 2 s hold, then stays up 20 s."""
    from benchmarks import rig
    from host.link.lockstep import BoardError

    model = load_model("seed002")
    cfg = rig.plant_config(nc.MODEL, angle_noise=nc.NOISE, seed=nc.SEEDS[0])
    limits = {"u_max": nc.U_MAX, "u_full_scale": cfg.actuator_full_scale}
    with pytest.raises(BoardError, match="did not reach RUNNING"):
        rig.start(cfg, {**nc.shipped_default(), **limits}, nc.THETA0_STEADY, capture_window=0.0415, capture_ticks=200)
    design = {**nc.shipped_default(), **nc.noise_design(model), **limits}
    board, _ = rig.start(cfg, design, nc.THETA0_STEADY, capture_window=0.0415, capture_ticks=nc.HOLD_TICKS)
    assert rig.run(board, 20.0).fell_at is None


def test_the_observer_predicts_the_output_the_drive_held_during_the_step():
    """The board applies a step's output about 1 ms after its sample, the drive holding the previous one meanwhile.
    The firmware's prediction blends the two u over the step's measured time (docs/protocol.md "Estimators"): with
    that delay on the simulated board and its step time reported, the noise design holds the noise-free release
    30 s; told nothing (a platform that does not measure its step), the same design falls within 5 s of it."""
    from benchmarks import rig

    model = load_model("seed002")
    design = {**nc.shipped_default(), **nc.noise_design(model)}
    for reported in (True, False):
        cfg = rig.plant_config(nc.MODEL, step_delay_s=0.001, step_delay_reported=reported)
        board, _ = rig.start(
            cfg,
            {**design, "u_max": nc.U_MAX, "u_full_scale": cfg.actuator_full_scale},
            nc.THETA0_STEADY,
            capture_ticks=nc.HOLD_TICKS,
        )
        released = board.time_s
        fell = rig.run(board, 30.0).fell_at
        if reported:
            assert fell is None
        else:
            assert fell is not None and fell < released + 5.0, (fell, released)


def test_gains_sweeps_the_noise_designs_reach_with_its_hold(tmp_path, capsys):
    """The reach sweep holds a held_start design for its own capture_ticks before each release, as it is used (released
    at once, its start has no held mean and every release fails): `pendulum gains --angle-noise 0.0346 --out F`
    writes a swept reach (0.0382 rad when this was written; the default's is 0.0472), not a refusal."""
    from host import bench
    from host.files import paramfile

    f = tmp_path / "noisy.toml"
    assert bench.main(["gains", "--angle-noise", "0.0346", "--out", str(f)]) == 0
    v = paramfile.read(f)
    assert v["capture_reach"] > 0.03 and v["capture_window"] <= v["capture_reach"]
    assert "failed (CART_LIMIT" in capsys.readouterr().out  # a sweep to its first failure, not a bisection
