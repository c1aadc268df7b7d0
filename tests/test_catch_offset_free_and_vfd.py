"""The catch, the offset-free design and the VFD design (issue 13) on the simulated board (the firmware core
compiled natively, host.sim_plant): the angle-zero error state makes the cart position offset-free, the catch
recovers beyond the plain LQR and hands over inside the rail, the swept reach stays below the rail bound, the
observer design follows the stated angle noise, and the VFD design holds the VFD rig.
Truth is the plant's own state and the physics (the rail bound x_max / L), not the firmware's figures."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # benchmarks/ is not an installed package

from benchmarks import bounds, control_benchmark as cb  # noqa: E402
from host.analysis import reach  # noqa: E402
from host.gains import OFFSET_FREE_BIAS_NOISE, design, firmware_params  # noqa: E402
from host.model.catalog import load_model  # noqa: E402
from host.model.plant import model_from_dict  # noqa: E402


@pytest.mark.slow
def test_one_count_zero_error_moves_the_plain_design_and_not_the_offset_free_one():
    model = load_model("seed002")
    plain = firmware_params(design(model, simulate=False))
    free = firmware_params(design(model, simulate=False, bias_std=OFFSET_FREE_BIAS_NOISE))
    for counts in (1.0, -1.0):
        before = cb.zero_error(plain, 30.0, counts)
        # the plain loop holds the measured angle at zero: the cart settles ~60 m per rad of error away
        assert before["fell_at"] is None and before["mean_x"] > 0.2
        after = cb.zero_error(free, 30.0, counts)
        assert after["fell_at"] is None
        assert after["mean_x"] <= 0.01 and after["peak_x"] <= 0.07, (counts, after)
        assert after["peak_theta"] <= 0.005


@pytest.mark.slow
def test_the_catch_recovers_beyond_the_plain_lqr_and_stays_under_the_rail_bound():
    model = load_model("seed002")
    ctl = cb.controllers(model)
    cfg = cb.rig.plant_config(cb.MODEL)
    theta0 = 0.048  # plain LQR: 0.044 rad at most; the LP bound with 30 N: 0.056
    assert theta0 < bounds.lp_bound(model, 30.0)
    assert not cb.stays_up({**ctl["before"], "u_max": 30.0}, theta0, cfg, cb.RECOVERY_S)
    board, _ = cb.rig.start(cfg, {**ctl["default"], "u_max": 30.0}, theta0, capture_window=theta0 + 0.01)
    tr = cb.rig.run(board, 20.0)
    assert tr.fell_at is None
    x = np.array(tr.x)
    # the cart runs out under the pendulum (xi = L theta0 ~ 0.26 m) and comes back after the hand-over
    assert x.max() > bounds.effective_length(model) * theta0
    assert abs(x[-1]) < 0.5 * x.max() and abs(tr.theta[-1]) < 0.01


@pytest.mark.slow
def test_the_swept_reach_lies_below_the_rail_bound_and_issue_13s_targets_end_in_a_braking_stop():
    """Issue 13 asked for 0.053 rad at 30 N and 0.040 rad at 10 N. Under issue 19's predictive soft limit (a
    braking stop where the cart would stop past cart_soft_limit, inside the rail switches) the design no
    longer reaches them: its swept reach stays below the force-limited LP bound (an independent bound, with
    no soft limit at all), a release at the old target ends in a controlled stop with the rail switch never
    closed, and nothing beyond the bound recovers."""
    model = load_model("seed002")
    default = cb.controllers(model)["default"]
    for u_max, target in ((30.0, 0.053), (10.0, 0.040)):
        cfg = cb.rig.plant_config(cb.MODEL)
        bound = bounds.lp_bound(model, u_max)
        swept = reach.design_reach(cfg, {**cb.rig.BENCH_SUPERVISOR, **default, "u_max": u_max})
        assert 0.5 * bound < swept.reach < bound, (u_max, swept.describe())
        assert swept.reach < target
        board, _ = cb.rig.start(cfg, {**default, "u_max": u_max}, target, capture_window=target + 0.01)
        tr = cb.rig.run(board, 20.0)
        assert tr.fault == "CART_LIMIT", (u_max, tr.fault)
        assert max(abs(v) for v in tr.x) < 0.45  # braked before the rail-end switch
        beyond = bound + 0.002
        assert not cb.stays_up({**default, "u_max": u_max}, beyond, cb.rig.plant_config(cb.MODEL), cb.RECOVERY_S)


def test_angle_noise_option_and_model_field_give_the_same_slower_observer():
    model = load_model("seed002")
    quiet = design(model, simulate=False)
    noisy = design(model, simulate=False, angle_noise=0.0346)
    data = __import__("tomllib").loads(Path(model.source).read_text())
    data["sensors"]["theta_noise_std"] = 0.0346
    from_file = design(model_from_dict(data, "noisy"), simulate=False)
    assert np.allclose(noisy.observer.L, from_file.observer.L)
    # told of more angle noise, the filter trusts the angle less
    assert abs(noisy.observer.L[2, 1]) < abs(quiet.observer.L[2, 1])
    assert noisy.observer.Rv[1] > 0.0346**2


def test_vfd_design_holds_the_vfd_rig_within_the_targets():
    model = load_model("seed002")
    vf = cb.vfd_figures(model)["vfd"]
    assert vf["fell_at"] is None
    assert vf["peak_theta"] <= 0.005 and vf["peak_x"] <= 0.07


def test_catch_tuner_finds_the_shipped_factors_under_the_rail_switch(capsys):
    """The tuner's objective at the shipped factors: both releases peak under the 0.45 m rail-end switch."""
    from benchmarks import catch_tune

    assert catch_tune.main(["--evals", "0"]) == 0
    out = capsys.readouterr().out
    peak = float(out.split("worse peak |x| of the two releases: ")[1].split(" m")[0])
    assert peak < 0.45
    assert "theta0 recovered at 30 N" in out and "theta0 recovered at 10 N" in out
