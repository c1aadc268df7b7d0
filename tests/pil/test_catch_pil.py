"""Issue 13 on the real AVR binary (simavr, closed loop with host.sim_plant's plant): the catch the
shipped parameters run recovers a release from beyond the plain LQR's reach and hands the cart back to
the LQR inside the rail, and the control step stays within its budget while it does."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "avr" / "pil"))
sys.path.insert(0, str(ROOT))

import pil  # noqa: E402
from host import gains  # noqa: E402
from host.link import protocol as proto  # noqa: E402
from host.model import catalog  # noqa: E402

pytestmark = pytest.mark.slow

THETA0 = 0.048   # the plain LQR recovers 0.044 rad at most (docs/control.md); the LP bound is 0.056


def _release(params: dict, seconds: float, theta0: float = THETA0):
    rig = pil.PilRig(theta0=theta0)
    try:
        rig.run(0.03)
        info = rig.request(proto.Hello())
        rig.set_params({**params, "capture_window": theta0 + 0.01, "capture_ticks": 1,
                        "angle_limit": 0.354, "cart_soft_limit": 0.46})
        if info.state == proto.STATE["FAULT"]:
            rig.command(proto.ClearFault())
        rig.command(proto.TelemetryCfg(0))
        rig.command(proto.ZeroCart())
        rig.command(proto.Arm())
        xs = []

        def watch(r):
            if r.released:
                xs.append(r.plant.state[0])

        rig.run(seconds, every=watch)
        status = rig.request(proto.GetStatus())
        steps = [f - r - i for r, f, i in rig.board.steps]
        return status, xs, rig.plant.state, steps
    finally:
        rig.close()


def test_catch_recovers_beyond_the_plain_lqr_and_hands_back_inside_the_rail(avr_build):
    model = catalog.load_model("seed002")
    shipped = gains.firmware_params(gains.design(model, simulate=False))
    status, xs, state, steps = _release(shipped, 8.0)
    assert status.state == proto.STATE["RUNNING"], status.fault_name
    assert max(abs(x) for x in xs) < 0.45                        # the rail-end switch never closed
    assert max(xs) > 5.0 * THETA0                                # the cart ran out under the pendulum (L theta0)
    assert abs(state[2]) < 0.01 and abs(xs[-1]) < max(xs)        # caught, and on its way back
    assert max(steps) <= 16_000                                  # the step budget, the catch included
    plain = {**shipped, "catch_theta_min": gains.CATCH_OFF, "catch_wide_theta": gains.CATCH_OFF}
    status, _, _, _ = _release(plain, 8.0)
    assert status.state == proto.STATE["FAULT"]                  # without the catch: the switch


def test_the_wide_catch_recovers_issue_13s_target_on_the_avr(avr_build):
    """0.053 rad at 30 N (issue 13: 95 % of the 0.0561 LP bound) on the AVR binary, inside the rail."""
    model = catalog.load_model("seed002")
    shipped = gains.firmware_params(gains.design(model, simulate=False))
    status, xs, state, steps = _release(shipped, 10.0, theta0=0.053)
    assert status.state == proto.STATE["RUNNING"], status.fault_name
    assert max(abs(x) for x in xs) < 0.45
    assert abs(state[2]) < 0.01 and abs(xs[-1]) < max(xs)
    assert max(steps) <= 16_000
