"""Actuator kinds (force, vfd) in the model files, the equations of motion, the gain design and the simulator."""

import math
import tomllib

import numpy as np
import pytest

from host.errors import ModelError
from host.firmware.defs import TICK_S
from host.gains import design, firmware_params
from host.model.catalog import load_model
from host.model.dynamics import cart_pendulum_accel, drive_force, pendulum_accel_given_cart, vfd_derivative
from host.model.plant import model_from_dict, model_to_toml
from host.sim_plant import Plant, PlantConfig


def _seed002(**actuator) -> dict:
    data = tomllib.loads(model_to_toml(load_model("seed002")))
    if actuator:
        data["actuator"] = actuator
        if actuator.get("kind") == "vfd":
            del data["limits"]["u_max"]
    return data


def vfd_model(tau=0.1, full=0.8, **kw):
    return model_from_dict(_seed002(kind="vfd", full_scale=full, tau=tau, **kw), "vfd-test")


def test_a_model_without_actuator_is_a_force_actuator_at_the_firmwares_full_scale():
    m = load_model("seed002")
    assert m.actuator == {"kind": "force", "full_scale": 30.0, "deadband": 0.0}
    assert m.u_unit == "N"


def test_model_file_round_trips_through_toml():
    m = vfd_model(accel_max=3.0)
    back = model_from_dict(tomllib.loads(model_to_toml(m)), "back")
    assert back.actuator == m.actuator and back.params == m.params and back.limits == m.limits


def test_vfd_u_max_is_a_speed_defaulting_to_the_full_scale():
    m = vfd_model(full=0.8)
    assert m.u_unit == "m/s" and m.u_max == pytest.approx(0.8)


@pytest.mark.parametrize(
    "actuator, words",
    [
        ({"kind": "vfd", "full_scale": 0.8}, "needs actuator.tau"),
        ({"kind": "vfd", "tau": 0.1}, "needs actuator.full_scale"),
        ({"kind": "vfd", "full_scale": 0.8, "tau": -0.1}, "tau must be positive"),
        ({"kind": "force", "tau": 0.1}, "unknown key actuator.tau"),
        ({"kind": "hydraulic"}, "actuator.kind must be one of force, vfd"),
        ({"kind": "force", "full_scale": 10.0}, "limits.u_max (30) exceeds actuator.full_scale"),
    ],
)
def test_bad_actuator_tables_are_refused_in_one_line(actuator, words):
    with pytest.raises(ModelError, match=words.replace("(", r"\(").replace(")", r"\)")):
        model_from_dict(_seed002(**actuator), "bad")


def test_vfd_pendulum_equation_is_the_force_models_second_equation():
    """Independent check: the force that gives the cart the VFD's acceleration, put through the full two-equation
    model, gives the same angular acceleration."""
    p = load_model("seed002").params
    rng = np.random.default_rng(3)
    for _ in range(50):
        th, thd, xdd = rng.uniform(-0.3, 0.3), rng.uniform(-2, 2), rng.uniform(-5, 5)
        # xdd is affine in the force: find F with xdd(F) = xdd
        a0 = cart_pendulum_accel(p["M"], p["m"], p["l"], p["I"], p["g"], 0.01, th, thd, 0.0)[0]
        a1 = cart_pendulum_accel(p["M"], p["m"], p["l"], p["I"], p["g"], 0.01, th, thd, 1.0)[0]
        F = (xdd - a0) / (a1 - a0)
        want = cart_pendulum_accel(p["M"], p["m"], p["l"], p["I"], p["g"], 0.01, th, thd, F)[1]
        got = pendulum_accel_given_cart(p["m"], p["l"], p["I"], p["g"], 0.01, th, thd, xdd)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_vfd_linearisation_is_the_numeric_jacobian():
    m = vfd_model()
    A, B = m.linearise()
    An, Bn = m.numeric_jacobian()
    assert np.allclose(A, An, atol=1e-7) and np.allclose(B, Bn, atol=1e-7)
    L = m.effective_length()
    assert sorted(np.linalg.eigvals(A).real) == pytest.approx([-10.0, -math.sqrt(9.8 / L), 0.0, math.sqrt(9.8 / L)])


def test_vfd_speed_follows_the_command_with_its_lag_and_ramp():
    m = vfd_model(tau=0.1, accel_max=2.0)
    s = [0.0, 0.0, 0.0, 0.0]
    assert vfd_derivative(m.params, m.actuator, s, 0.05)[1] == pytest.approx(0.5)  # (0.05 - 0) / 0.1
    assert vfd_derivative(m.params, m.actuator, s, 0.8)[1] == pytest.approx(2.0)  # the ramp
    assert drive_force(10.0, 2.0) == 8.0 and drive_force(-1.5, 2.0) == 0.0 and drive_force(-3.0, 2.0) == -1.0


def test_simulated_vfd_step_response_is_first_order():
    cfg = PlantConfig.from_model(vfd_model(tau=0.1, full=0.8))
    assert (cfg.vfd_tau, cfg.vfd_full_speed) == (0.1, 0.8)
    plant = Plant(cfg)
    plant.hold_theta = 0.0
    for k in range(1, 31):
        plant.step(TICK_S, 0.4)
        assert plant.state[1] == pytest.approx(0.4 * (1 - math.exp(-k * TICK_S / 0.1)), rel=1e-4)


def test_gains_design_for_a_vfd_in_speed_units():
    m = vfd_model()
    d = design(m, simulate=True)
    assert max(abs(z) for z in d.closed_loop) < 1
    assert d.saturation["stayed_inside"]
    fw = firmware_params(d)
    assert fw["u_full_scale"] == pytest.approx(0.8) and fw["u_max"] == pytest.approx(0.8)
    # Bryson's R is on the speed: 1/0.8^2
    assert d.R == pytest.approx(1 / 0.8**2)


def test_force_design_parameter_file_keeps_the_firmware_scale():
    fw = firmware_params(design(load_model("seed002"), simulate=False))
    assert fw["u_full_scale"] == 30.0 and fw["u_max"] == 30.0


def test_pendulum_sim_runs_a_vfd_model_file(tmp_path, capsys):
    from host import bench

    path = tmp_path / "vfd.toml"
    path.write_text(model_to_toml(vfd_model()))
    code = bench.main(["sim", "--model", str(path), "--lockstep", "--duration", "0.2"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert f"model {path}" in out.out and "stopped after 0.20 simulated s" in out.err
