"""Gain design against independent truth: control.place, first-principles Riccati, eigenvalues."""

import cmath

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from host import gains
from host.errors import DesignError
from host.model.catalog import load_model
from host.model.plant import MEAS_C

POLES = [-1 + 2j, -1 - 2j, -3, -4]


@pytest.fixture(params=["seed000", "seed001", "seed002"])
def AB(request):
    return load_model(request.param).linearise()


def test_ackermann_and_bass_gura_match_control_place(AB):
    A, B = AB
    Kp = np.asarray(control.place(A, B, POLES))
    Ka = gains.ackermann(A, B, POLES)
    Kb = gains.bass_gura(A, B, POLES)
    assert np.allclose(Ka, Kp, rtol=1e-6, atol=1e-8)
    assert np.allclose(Kb, Kp, rtol=1e-6, atol=1e-8)


def test_closed_loop_eigenvalues_are_the_requested_poles(AB):
    A, B = AB
    for K in (gains.ackermann(A, B, POLES), gains.place(A, B, POLES)):
        ev = gains.sort_poles(np.linalg.eigvals(A - B @ K))
        assert np.allclose(ev, gains.sort_poles(POLES), atol=1e-6)


def test_repeated_poles_ackermann(AB):
    A, B = AB
    K = gains.ackermann(A, B, [-2, -2, -2, -2])
    assert np.allclose(np.poly(A - B @ K), np.poly([-2, -2, -2, -2]), atol=1e-6)


def test_lqr_matches_python_control(AB):
    # gains.lqr solves the Riccati equation with scipy; python-control (slycot or its own path) is the check
    A, B = AB
    Q, R = np.diag([1.0, 2.0, 3.0, 4.0]), np.array([[0.5]])
    Kc, _, _ = control.lqr(A, B, Q, R)
    assert np.allclose(gains.lqr(A, B, Q, R), Kc, rtol=1e-7)


def test_dlqr_matches_python_control(AB):
    A, B = AB
    Ad, Bd = gains.c2d(A, B, 0.01)
    Q, R = np.diag([1.0, 2.0, 3.0, 4.0]), np.array([[0.5]])
    Kc, _, _ = control.dlqr(Ad, Bd, Q, R)
    K = gains.dlqr(Ad, Bd, Q, R)
    assert K.shape == (1, 4) and np.allclose(K, Kc, rtol=1e-7)
    assert max(abs(np.linalg.eigvals(Ad - Bd @ K))) < 1


def test_c2d_matches_scipy(AB):
    A, B = AB
    Ad, Bd = gains.c2d(A, B, 0.01)
    Ad2, Bd2, *_ = scipy.signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), 0.01, "zoh")
    assert np.allclose(Ad, Ad2) and np.allclose(Bd, Bd2)


def test_kalman_filter_gain_is_the_current_estimator_form():
    m = load_model("seed002")
    A, B = m.linearise()
    Ad, Bd = gains.c2d(A, B, 0.01)
    Rv = gains.quantisation_noise(m)
    assert np.diag(Rv) == pytest.approx([5e-5**2 / 12, 0.0046927**2 / 12])
    Qw = gains.default_process_noise(Bd)
    L, P = gains.kalman_filter_gain(Ad, Bd, MEAS_C, Qw, Rv)
    # python-control's dlqe gives the predictor gain A L and the same a-priori P
    Lp, Pc, _ = control.dlqe(Ad, np.eye(4), MEAS_C, Qw, Rv)
    assert np.allclose(Pc, P, rtol=1e-6, atol=1e-14)
    assert np.allclose(Lp, Ad @ L, rtol=1e-6, atol=1e-10)
    # the error of the firmware's update x_bar' = A (x_bar + L (y - C x_bar)) decays
    assert max(abs(gains.observer_poles(Ad, MEAS_C, L))) < 1


def test_kalman_filter_gain_matches_simulated_riccati_recursion():
    """Iterate the filter's covariance update by hand to steady state."""
    m = load_model("seed002")
    Ad, Bd = gains.c2d(*m.linearise(), 0.01)
    Rv, Qw = gains.quantisation_noise(m), gains.default_process_noise(Bd)
    P = np.eye(4)
    for _ in range(20000):
        L = P @ MEAS_C.T @ np.linalg.inv(MEAS_C @ P @ MEAS_C.T + Rv)
        Pf = (np.eye(4) - L @ MEAS_C) @ P
        P = Ad @ Pf @ Ad.T + Qw
    L_ref = P @ MEAS_C.T @ np.linalg.inv(MEAS_C @ P @ MEAS_C.T + Rv)
    L, _ = gains.kalman_filter_gain(Ad, Bd, MEAS_C, Qw, Rv)
    assert np.allclose(L, L_ref, rtol=1e-4, atol=1e-9)


def test_placed_observer_poles():
    m = load_model("seed002")
    Ad, _ = gains.c2d(*m.linearise(), 0.01)
    want = [0.5, 0.6, 0.7, 0.8]
    L = gains.observer_place(Ad, MEAS_C, want)
    assert np.allclose(sorted(gains.observer_poles(Ad, MEAS_C, L).real), want, atol=1e-8)


def test_discrete_pole_placement_maps_s_to_z():
    m = load_model("seed002")
    d = gains.design(m, method="dplace", poles=POLES, simulate=False)
    want = gains.sort_poles([cmath.exp(p * 0.01) for p in POLES])
    assert np.allclose(d.closed_loop, want, atol=1e-9)


def test_delay_design_is_stable_on_the_augmented_plant():
    m = load_model("seed002")
    d = gains.design(m, method="dlqr", delay=True, simulate=False)
    assert d.K.shape == (1, 5)
    Aa, Ba = gains.augment_delay(d.Ad, d.Bd)
    assert max(abs(np.linalg.eigvals(Aa - Ba @ d.K))) < 1
    with pytest.raises(DesignError, match="5 gains"):
        gains.firmware_params(d)


def test_augment_delay_structure():
    Ad, Bd = np.eye(2) * 0.5, np.array([[1.0], [2.0]])
    Aa, Ba = gains.augment_delay(Ad, Bd)
    # x1 = Ad x0 + Bd u_prev0 ; u_prev1 = u0
    z = np.array([1.0, 1.0, 3.0])
    assert np.allclose(Aa @ z + Ba[:, 0] * 7.0, [0.5 + 3, 0.5 + 6, 7.0])


def test_default_design_is_stable_and_recovers():
    m = load_model("seed002")
    d = gains.design(m)
    assert d.method == "dlqr" and d.discrete and d.observer.kind == "kalman"
    assert max(abs(z) for z in d.closed_loop) < 1
    assert np.all(d.K < 0)
    assert d.saturation["theta0"] == 0.04 and d.saturation["stayed_inside"]
    r = gains.simulate_recovery(m, d.K, theta0=0.04, observer=d.observer)
    assert r["stayed_inside"] and r["peak_x"] < m.limits["x_max"]


def test_saturation_check_reports_demand_vs_limit():
    m = load_model("seed002")
    d = gains.design(m, simulate=False)
    small = gains.simulate_recovery(m, d.K, theta0=0.005, observer=d.observer)
    big = gains.simulate_recovery(m, d.K, theta0=0.04, observer=d.observer)
    assert not small["saturates"] and big["saturates"]
    assert big["peak_u_demand"] > 30.0 == big["u_max"]


@pytest.mark.parametrize("angle_noise, passes", [(0.0, False), (0.0346, True)])
def test_saturation_check_predicts_the_soft_limit_the_firmware_enforces(angle_noise, passes):
    """The check's stopping point against the board's 0.40 m soft limit, and the verdict of a second method:
    the same release (0.04 rad, catch off) on the simulated board, which runs the firmware's own limit."""
    from host.analysis import reach
    from host.sim_plant import PlantConfig

    m = load_model("seed002")
    d = gains.design(m, angle_noise=angle_noise)
    s = d.saturation
    assert s["soft_limit"] == 0.40 and s["brake_decel"] > 0
    # physics: where the cart turns back it is at rest, so its stopping point is its position then
    assert s["peak_x_stop"] >= s["peak_x"] - 1e-3
    assert s["soft_limit_passed"] is passes and (s["soft_limit_at_s"] is not None) is passes
    # the rail is not the soft limit: both stay inside ±0.46 m by the model's own limits
    assert s["stayed_inside"] and s["peak_x"] < m.limits["x_max"]
    board = reach.release(
        PlantConfig.from_model(m), {**gains.firmware_params(d), "catch_wide_theta": gains.CATCH_OFF}, 0.04
    )
    assert board.recovered is not passes and (board.end == "CART_LIMIT") is passes


@pytest.mark.parametrize(
    "poles, msg",
    [
        ([-1, -2, -3], "need 4 poles"),
        ([-1 + 1j, -1 + 1j, -2, -3], "no conjugate partner"),
        ("a,b,c,d", "cannot read poles"),
    ],
)
def test_unplaceable_pole_sets(poles, msg):
    A, B = load_model("seed000").linearise()
    with pytest.raises(DesignError, match=msg):
        gains.ackermann(A, B, gains.parse_poles(poles) if isinstance(poles, str) else poles)


def test_repeated_poles_with_place_explain_themselves():
    A, B = load_model("seed000").linearise()
    with pytest.raises(DesignError, match="repeated pole.*ackermann"):
        gains.place(A, B, [-1 + 1.732j, -1 - 1.732j, -5, -5])


def test_uncontrollable_pair_rejected():
    A = np.diag([1.0, 2.0, 3.0, 4.0])
    B = np.array([[1.0], [1.0], [1.0], [0.0]])  # the mode at 4 is not reached
    for f in (gains.ackermann, gains.bass_gura, gains.place):
        with pytest.raises(DesignError, match="not controllable"):
            f(A, B, POLES)
    with pytest.raises(DesignError, match="not controllable"):
        gains.lqr(A, B, np.eye(4), 1.0)


def test_bad_weights_rejected():
    A, B = load_model("seed000").linearise()
    with pytest.raises(DesignError, match="R must be a positive"):
        gains.lqr(A, B, np.eye(4), -1.0)
    with pytest.raises(DesignError, match="positive semi-definite"):
        gains.lqr(A, B, np.diag([1, -1, 1, 1.0]), 1.0)


def test_pole_info_damping_and_frequency():
    i = gains.pole_info(-1 + 3**0.5 * 1j, discrete=False)
    assert i["wn"] == pytest.approx(2.0) and i["zeta"] == pytest.approx(0.5)
    z = cmath.exp((-1 + 3**0.5 * 1j) * 0.01)
    j = gains.pole_info(z, discrete=True)
    assert j["s"] == pytest.approx([-1, 3**0.5]) and j["zeta"] == pytest.approx(0.5)
