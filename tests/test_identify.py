"""Identification: the experiments over the wire (EXCITE, FALL), what a log must hold, one-line errors for bad
input, parameters the data cannot determine, the written model, and validate against the rig's hidden truth."""

import tomllib

import numpy as np
import pytest

import identify_rigs as R
from host import bench
from host.errors import BoardRefused, IdentifyError
from host.identify import experiments as ex, fit
from host.identify.validate import replay
from host.procedures import excite
from host.link.client import Client
from host.model.catalog import load_model
from host.model.plant import model_from_dict
from host.sim_plant import PlantConfig, SimBoard
from lockstep_port import LockstepPort


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """One fall and one short chirp on the Table I rig, and a closed-loop run (about 12 s of rig time)."""
    where = tmp_path_factory.mktemp("identify")
    rig = R.open_rig("table1")
    rig.run(where / "fall.csv", "fall", theta0=0.02)
    rig.run(where / "chirp.csv", "chirp", 15.0, 4.0, 1.0, 4.0)
    rig.park(0.03)  # released at 0.03 rad: a recovery, beyond quantisation
    # held 1 s in ARMED, so the release falls inside the log whatever the header costs in ticks (record reads
    # every parameter first: 76 since issue 19, and the catch had run its course before the first row)
    rig.client.set_params({"capture_ticks": 100})
    rig.client.arm()
    path = where / "run.csv"
    c = rig.client
    from host.procedures.session import record

    assert record(c, path, None, frames=800)["frames"] == 800
    st = c.status()
    assert st.state_name == "RUNNING", st.fault_name
    rig.client.disarm()
    rig.run(where / "big.csv", "step", 25.0, 3.0)  # runs into cart_soft_limit

    rig.park()
    rig.run(where / "full.csv", "step", 30.0, 0.3)  # the DAC at 4095
    rig.park()
    return {
        "where": where,
        "fall": where / "fall.csv",
        "chirp": where / "chirp.csv",
        "big": where / "big.csv",
        "full": where / "full.csv",
        "run": path,
        "rig": rig,
    }


def _cli(capsys, *argv):
    code = bench.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_a_fall_test_is_logged_from_release_to_angle_limit(logs):
    (e,) = ex.load(logs["fall"])
    assert e.kind == "fall" and np.all(e.n == 0)  # the drive stays off
    assert abs(e.theta[0]) < 0.03 and abs(e.theta[-1]) <= 0.3 + 0.005 and abs(e.theta[-1]) > 0.25


def test_identify_from_a_fall_and_a_chirp_writes_a_model_gains_and_sim_accept(logs, capsys, tmp_path):
    out = tmp_path / "rig_id.toml"
    code, text, err = _cli(capsys, "identify", logs["fall"], logs["chirp"], "--out", out, "--plot", tmp_path / "id.png")
    assert code == 0, err
    assert "L " in text and "±" in text and "fit fall.csv" in text and "not identifiable" in text
    model = model_from_dict(tomllib.loads(out.read_text()), str(out))
    truth = R.rig_model("table1")
    assert R.rel_error(model.effective_length(), truth.effective_length()) < 0.03
    assert R.rel_error(model.actuator["full_scale"], 30.0) < 0.05
    assert (tmp_path / "id.png").stat().st_size > 10000
    code, text, err = _cli(capsys, "gains", "--model", out, "--no-reach")  # the model designs (its reach: test_reach)
    assert code == 0, err
    PlantConfig.from_model(load_model(str(out)))


def test_a_closed_loop_log_is_no_experiment(logs, capsys):
    code, _, err = _cli(capsys, "identify", logs["run"])
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "no experiment" in err and "pendulum excite" in err


def test_a_fall_test_is_no_excitation_and_the_reverse(logs):
    with pytest.raises(IdentifyError, match="holds no excitation .* pendulum excite step"):
        ex.load(logs["fall"], want="excite")
    with pytest.raises(IdentifyError, match="holds no fall test"):
        ex.load(logs["chirp"], want="fall")


def test_an_experiment_cut_short_by_a_fault_is_refused(logs):
    with pytest.raises(IdentifyError, match="cut short by FAULT CART_LIMIT .*clipped"):
        ex.load(logs["big"])


def test_a_saturated_experiment_is_refused(logs):
    # a full-scale step is refused either for its saturation or, since issue 19's predictive soft limit stops
    # a cart accelerating at the drive's full force within 0.3 s, as cut short by that braking stop
    with pytest.raises(IdentifyError, match="full scale .*saturated|cut short by FAULT CART_LIMIT"):
        ex.load(logs["full"])


def _rewrite(src, dst, keep):
    lines = src.read_text().splitlines(keepends=True)
    body = [i for i, ln in enumerate(lines) if ln[0].isdigit()]
    drop = {i for k, i in enumerate(body) if not keep(k)}
    dst.write_text("".join(ln for i, ln in enumerate(lines) if i not in drop))
    return dst


def test_dropped_frames_and_decimated_logs_are_refused(logs, tmp_path):
    lost = _rewrite(logs["fall"], tmp_path / "lost.csv", lambda k: k not in (100, 101, 102))
    with pytest.raises(IdentifyError, match="3 telemetry frame.* missing"):
        ex.load(lost)
    half = _rewrite(logs["fall"], tmp_path / "half.csv", lambda k: k % 2 == 0)
    with pytest.raises(IdentifyError, match="every 2 ticks .*decimation 1"):
        ex.load(half)


def test_a_too_short_fall_is_refused(logs, tmp_path):
    n = len(ex.load(logs["fall"])[0].t)
    short = _rewrite(logs["fall"], tmp_path / "short.csv", lambda k: k < 25 or k > n + 20)  # 0.25 s < 0.3 s
    with pytest.raises(IdentifyError, match="too short"):
        ex.load(short)


def test_a_parameter_the_data_cannot_determine_is_not_printed_as_a_number(logs, capsys):
    # one fall of an undamped pendulum: no pivot damping above the angle resolution -> 'not determined'
    code, text, _ = _cli(capsys, "identify", logs["fall"])
    assert code == 0
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("zeta"))
    assert "not determined" in line and "no pivot damping seen" in line
    assert not any(ch.isdigit() for ch in line.split("(")[0])
    assert "actuator: no excitation given" in text
    est = fit.Estimate("accel_max", None, None, "m/s^2", "never reached")
    assert not est.determined and est.text() == "not determined (never reached)"


def test_excite_refuses_what_is_outside_its_limits_with_the_reason(logs, tmp_path):
    c = logs["rig"].client
    logs["rig"].board.run(1.2)
    with pytest.raises(BoardRefused, match="amplitude 40 .*u_max = 30"):
        excite.run(c, str(tmp_path / "a.csv"), "step", 40.0, 1.0)
    with pytest.raises(BoardRefused, match=r"duration 40 s must be in \(0, 30\]"):
        excite.run(c, str(tmp_path / "b.csv"), "chirp", 5.0, 40.0, 1.0, 2.0)
    with pytest.raises(BoardRefused, match="f_end 20 must be"):
        excite.run(c, str(tmp_path / "c.csv"), "chirp", 5.0, 4.0, 1.0, 20.0)
    with pytest.raises(BoardRefused, match="must be 0 for a fall test"):
        excite.run(c, str(tmp_path / "d.csv"), "fall", 1.0, 4.0)


def test_excite_is_refused_while_the_cart_is_unreferenced(tmp_path):
    board = SimBoard(PlantConfig.from_model("seed002"), theta0=0.02)
    with Client(port=LockstepPort(board)) as c:
        c.hello()
        c.clear_fault()
        with pytest.raises(BoardRefused, match="not referenced"):
            excite.run(c, str(tmp_path / "e.csv"), "chirp", 5.0, 4.0, 1.0, 2.0)


def test_validate_predicts_the_true_rig_better_than_a_wrong_model(logs, capsys, tmp_path):
    (run,) = ex.load(logs["run"], want="closed_loop")
    right = replay(R.rig_model("table1"), run, horizon=1.0)
    wrong = R.rig_model("table1")
    wrong.params["I"] *= 3  # L about 3 times too long
    bad = replay(wrong, run, horizon=1.0)
    # the true model's 1-s predictions of theta: about the angle's measurement noise (quantisation and the
    # rig's noise, 0.0018 rad RMS) plus the estimate's error grown over the horizon; the wrong L's twice that
    assert right.theta.rms < 0.6 * bad.theta.rms
    assert right.x.fit_percent > 90
    code, text, err = _cli(capsys, "validate", logs["run"], "--model", "seed002", "--plot", tmp_path / "v.png")
    assert code == 0, err
    assert "theta: fit" in text and (tmp_path / "v.png").exists()


def test_a_prbs_without_one_whole_bit_is_refused(logs, tmp_path):
    with pytest.raises(BoardRefused, match=r"bit rate 0.1 must be in \[1/duration, 50\]"):
        excite.run(logs["rig"].client, str(tmp_path / "p.csv"), "prbs", 5.0, 4.0, 0.1)


def test_the_compiled_cart_prediction_is_the_array_rk4_bit_for_bit():
    """fit._simulate_cart (the actuator fit's windowed prediction, compiled C, one window at a time) against
    the numpy reference that steps all windows side by side: the same series to the last bit for the force law
    (with and without a dead zone and Coulomb friction, speeds exactly 0) and the VFD law (with and without a
    ramp), a window that does not divide the series, and a diverging trial that is held at 100 m."""
    import numpy as np
    from host.identify import kernels
    from host.identify.fit import CartLaw, _simulate_cart, _simulate_cart_generic

    assert kernels.compiled(), "the compiled kernels did not build (stderr says why)"

    rng = np.random.default_rng(12)
    count = 437
    x = np.cumsum(rng.normal(0.0, 1e-4, count))
    v = rng.normal(0.0, 0.05, count)
    v[::7] = 0.0
    n = np.clip(rng.normal(0.0, 0.3, count), -1.0, 1.0)
    n[::5] = 0.02  # inside a dead zone of 0.05
    laws = [
        CartLaw("force", (4.8, 0.0, 0.0, 0.0)),
        CartLaw("force", (4.8, 0.3, 0.56, 0.05)),
        CartLaw("vfd", (1.0, 0.05, 0.0, 0.0)),
        CartLaw("vfd", (1.0, 0.05, 2.5, 0.0)),
        CartLaw("force", (1e6, 0.0, 0.0, 0.0)),  # diverges: held at 100 m, speed 0
    ]
    for law in laws:
        for window in (50, 13):
            got = _simulate_cart(law, x, v, n, window)
            assert np.array_equal(got, _simulate_cart_generic(law, x, v, n, window)), (law, window)
    assert np.max(np.abs(_simulate_cart(laws[-1], x, v, n, 50))) == 100.0


def test_the_compiled_fall_simulation_is_the_generic_rk4_bit_for_bit():
    """fit._simulate_fall (the fall fit's inner loop, compiled C) against rk4_step of pendulum_accel_given_cart
    in Python: the same series to the last bit, damped and undamped, short and long pendulums, a moving cart, a
    diverging trial. The test machine has a C compiler: the kernel must be the compiled one, not the fallback."""
    import numpy as np
    from host.identify import kernels
    from host.identify.fit import _simulate_fall, _simulate_fall_generic

    assert kernels.compiled(), "the compiled fall kernel did not build (stderr says why)"

    rng = np.random.default_rng(11)
    for L in (0.3, 1.0, 5.5, 0.01):
        for zeta in (0.0, 0.07):
            xdd = rng.normal(0.0, 2.0, 120)
            th0, thd0 = rng.uniform(-0.05, 0.05), rng.uniform(-0.1, 0.1)
            assert np.array_equal(
                _simulate_fall(L, zeta, th0, thd0, xdd, 9.8), _simulate_fall_generic(L, zeta, th0, thd0, xdd, 9.8)
            )
