"""pendulum commission (issue 20) run as a user runs it, unattended on simulated boards of rigs unlike Table I
(tests/rigs/*.toml, each with its own truth), with the simulated person following the prompts.

Truth is each rig's model file (L = (I + m l^2)/(m l), the drive's full scale per moving mass, tau) and the
plant's own physics; the planner's formulas are checked against a numerical integration."""

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from host import bench
from host.commission import plan
from host.model.catalog import load_model

RIGS = Path(__file__).resolve().parent / "rigs"

# name -> the flags a user of that rig gives (docs/commissioning.md step 7)
FAMILY = tomllib.loads((RIGS / "family.toml").read_text())


def commission(capsys, name, tmp_path, *extra):
    out = tmp_path / name
    rc = bench.main(
        [
            "commission",
            "--simulate",
            "--model",
            str(RIGS / f"{name}.toml"),
            "--dir",
            str(out),
            "--json",
            *FAMILY[name],
            *extra,
        ]
    )
    text, err = capsys.readouterr()
    assert rc == 0, err[-2000:]
    return json.loads(text), err


def check_targets(name, rep):
    truth = load_model(str(RIGS / f"{name}.toml"))
    got = load_model(rep["identify"]["model"])
    assert got.effective_length() == pytest.approx(truth.effective_length(), rel=0.03)
    if truth.actuator_kind == "vfd":
        assert got.actuator["full_scale"] == pytest.approx(truth.actuator["full_scale"], rel=0.05)
        assert got.actuator["tau"] == pytest.approx(truth.actuator["tau"], rel=0.10)
    else:
        # an acceleration: what the experiments measure (the newtons need the mass, --cart-mass)
        mass = lambda m: m.params["M"] + m.params["m"]  # noqa: E731
        assert got.actuator["full_scale"] / mass(got) == pytest.approx(
            truth.actuator["full_scale"] / mass(truth), rel=0.05
        )
    assert rep["rig_seconds"] <= 60.0
    assert rep["validate"]["verdict"] == "PASS"
    run = rep["first_run"]
    assert run["peak_theta"] <= 0.005 and run["peak_x"] <= 0.07


def test_fall_time_matches_a_numerical_fall():
    omega, theta0, limit = 3.0, 0.004, 0.3
    t, th, thd, h = 0.0, theta0, 0.0, 1e-4
    while th < limit:  # theta'' = omega^2 theta, semi-implicit Euler
        thd += omega**2 * th * h
        th += thd * h
        t += h
    assert plan.fall_time(omega, theta0, limit) == pytest.approx(t, rel=2e-3)


def test_a_short_pendulums_falls_raise_the_angle_limit_and_start_nearer_upright():
    count = 0.0046927
    short = plan.falls(math.sqrt(9.8 / 0.3), count, 0.3, 0.354)
    assert all(f.angle_limit == 0.354 for f in short)
    assert abs(short[0].theta0) == pytest.approx(plan.FALL_MIN_COUNTS * count)
    long = plan.falls(math.sqrt(9.8 / 5.5), count, 0.3, 0.354)
    assert all(f.angle_limit is None for f in long)
    assert plan.fall_time(math.sqrt(9.8 / 5.5), long[0].theta0, 0.3) >= plan.FALL_TARGET_S - 1e-9


@pytest.mark.parametrize("f0, f1, dur", [(1.0, 4.0, 10.0), (1.0, 3.0, 8.0), (0.7, 1.5, 2.5)])
def test_a_chirps_planned_travel_holds_for_a_simulated_cart(f0, f1, dur):
    """x'' = a cos(phase(t)), the firmware's chirp (excite.cpp: cos, so a force drive's speed has no drift at a
    fixed frequency), from rest, no friction: the largest excursion stays within the planned travel (the
    planner's 4 a / (2 pi f_start)^2) for the planner's bands."""
    accel_full = 4.8
    n = plan.chirp_amplitude(accel_full, f0, breakaway=0.0)
    a, h = n * accel_full, 1e-4
    t = np.arange(0.0, dur, h)
    phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / dur * t**2)
    v = np.cumsum(a * np.cos(phase)) * h
    x = np.cumsum(v) * h
    assert np.max(np.abs(x)) <= plan.TRAVEL_M


def test_a_friction_rigs_chirp_stays_above_its_breakaway():
    assert plan.chirp_amplitude(4.8, 1.0, breakaway=0.15) >= plan.BREAKAWAY_MARGIN * 0.15


# ~37 s, most of it the identification's least-squares fits (Python RK4): over the fast set's budget
@pytest.mark.slow
def test_commission_a_quick_vfd_rig_unattended_and_resume(capsys, tmp_path):
    rep, err = commission(capsys, "vfd_quick", tmp_path)
    check_targets("vfd_quick", rep)
    assert "let it go as soon as the cart starts to move" in err  # the person was told, and did
    # pendulum validate's verdict: the identified model predicts the run; seed 002's (Table I, a 5.5 m pendulum
    # on a force drive) does not
    log = rep["first_run"]["log"]
    for model, want in ((rep["identify"]["model"], "GOOD"), ("seed002", "POOR")):
        assert bench.main(["validate", log, "--model", model, "--json"]) == 0
        assert json.loads(capsys.readouterr()[0])["verdict"] == want, model
    # a second run finds every step done and changes nothing
    again, err = commission(capsys, "vfd_quick", tmp_path)
    assert err.count("done before") == 10
    assert again["design"] == rep["design"]


FAST_MEMBER = "long_6m"  # ~14 s on this machine (the fall fit's RK4 unrolled): the fast set's member


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in FAMILY if n not in ("vfd_quick", FAST_MEMBER)])
def test_commission_every_member_of_the_rig_family(capsys, tmp_path, name):
    rep, _ = commission(capsys, name, tmp_path)
    check_targets(name, rep)


def test_commission_a_6_m_pendulum_unattended(capsys, tmp_path):
    """One member of the family in the fast set: the procedure a user runs, end to end, and the issue's targets
    against the rig file's own truth."""
    rep, err = commission(capsys, FAST_MEMBER, tmp_path)
    check_targets(FAST_MEMBER, rep)
    assert "NOT_DESIGNED" not in err  # the first closed loop ran on the rig's own design


def test_sim_keeps_a_vfd_models_own_drive():
    """Issue 20: `pendulum sim --model FILE` with a VFD model simulated a 30 N force drive (--vfd-tau 0 won)."""
    from host.cli import sim

    args = bench.build_parser().parse_args(["sim", "--model", str(RIGS / "vfd_quick.toml")])
    cfg = sim.plant_config(args)
    assert (cfg.vfd_tau, cfg.vfd_full_speed) == (0.05, 1.0)
    forced = sim.plant_config(bench.build_parser().parse_args(["sim", "--vfd-tau", "0.2"]))
    assert forced.vfd_tau == 0.2
    force = sim.plant_config(bench.build_parser().parse_args(["sim", "--model", "seed002"]))
    assert force.vfd_tau == 0.0


def test_log_duration_is_board_time(tmp_path):
    """Issue 20: `log --duration` counted wall-clock seconds. A lockstep board runs far faster than real time;
    20 s asked is 20 s of the board's ticks (2000 frames at 100 Hz), whatever the host's clock did."""
    from host.files import logfile
    from host.procedures import session
    from host.link.client import Client
    from host.simulation.person import LockstepPort
    from host.sim_plant import PlantConfig, SimBoard

    board = SimBoard(PlantConfig.from_model("seed002"), theta0=0.0)
    board.tick()
    with Client(port=LockstepPort(board)) as c:
        c.connect()
        rep = session.record(c, str(tmp_path / "run.csv"), 20.0)
    _, _, cols = logfile.read(str(tmp_path / "run.csv"))
    assert rep["board_seconds"] == pytest.approx(20.0, abs=0.011)
    assert len(cols["tick"]) == pytest.approx(2000, abs=1)


def test_calibrate_simulate_takes_the_rigs_model(capsys, tmp_path):
    rc = bench.main(
        [
            "calibrate",
            "--simulate",
            "--model",
            str(RIGS / "short_deadband.toml"),
            "--out",
            str(tmp_path / "cal.toml"),
            "--json",
        ]
    )
    out, err = capsys.readouterr()
    assert rc == 0, err
    d = json.loads(out)
    assert d["values"]["x_m_per_count"] == pytest.approx(5e-5, rel=0.01)
    assert "simulated" in d


def test_every_planned_excitation_is_one_identify_accepts():
    """The plan's experiments meet identify's minimum lengths (host/identify/experiments.py), for both drives:
    a planned log that identify refuses is rig time spent for nothing (the VFD's 0.6 s step was)."""
    from host.identify import experiments as ex

    for kind, accel in (("force", 4.8), ("vfd", None)):
        for e in plan.experiments(kind, 1.34, 0.0046927, 30.0 if kind == "force" else 1.0, accel, 0.0, 0.3, 0.354):
            if e.signal != "fall":
                assert e.duration >= ex.MIN_EXCITE_S, (kind, e.name)


def test_the_array_dynamics_of_the_fit_match_the_plants():
    """identify's vectorised friction, dead zone and VFD law (host/identify/fit.py) against the scalar
    functions the simulated plant integrates (host/model/dynamics.py)."""
    from host.identify import fit
    from host.model import dynamics as dyn

    v = np.array([-0.3, -0.01, 0.0, 0.02, 0.4])
    n = np.array([-0.5, -0.02, 0.0, 0.01, 0.6])
    for b, c in ((0.0, 0.0), (0.3, 2.0)):
        assert list(fit._cart_friction(b, c, v)) == [dyn.cart_friction(b, c, float(x)) for x in v]
    for d in (0.0, 0.015):
        assert list(fit._drive_force(n, d)) == pytest.approx([dyn.drive_force(float(u), d) for u in n])
    for amax in (0.0, 1.0):
        assert list(fit._vfd_cart_accel(n, v, 0.1, amax)) == pytest.approx(
            [dyn.vfd_cart_accel(float(u), float(x), 0.1, amax) for u, x in zip(n, v)]
        )
