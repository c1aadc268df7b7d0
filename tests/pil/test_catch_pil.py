"""The catch on the real AVR binary (simavr, closed loop with host.sim_plant's plant): the shipped
parameters recover a release at the reach `pendulum gains` swept on the native core (docs/control.md
"Reach under the controlled stop"), with the control step inside its budget; a release beyond it ends in
the controlled stop, the cart braked short of the rail-end switch; the wide catch recovers at its own
swept reach and its step stays inside the budget too."""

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

# the native core's sweep at the default limits (pendulum gains; docs/control.md): wide catch off 0.0462 rad
# (0.0463 fails), wide catch on 0.0437 (0.0438 fails). The AVR's float library rounds differently from the
# host's and its plant runs sub-millisecond: measured here, the shipped design recovers 0.0461 on the AVR, the
# wide catch 0.043 but not 0.0436 - its edge moves by up to 0.0007 rad between the two, one reason
# capture_window is 0.9 of the swept reach.
SHIPPED_REACH = 0.0461
WIDE_REACH = 0.043
BEYOND = 0.050  # past every swept reach, below the 0.0561 LP bound


def _release(params: dict, seconds: float, theta0: float):
    rig = pil.PilRig(theta0=theta0)
    try:
        rig.run(0.03)
        info = rig.request(proto.Hello())
        window = theta0 + 0.005
        rig.set_params({**params, "capture_window": window, "capture_reach": window, "capture_ticks": 1})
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


def _shipped():
    return gains.firmware_params(gains.design(catalog.load_model("seed002"), simulate=False))


def test_the_shipped_catch_recovers_at_its_reach_and_a_release_beyond_it_brakes_short_of_the_switch(avr_build):
    shipped = _shipped()
    assert shipped["catch_wide_theta"] == gains.CATCH_OFF  # a design writes the wide catch off
    status, xs, state, steps = _release(shipped, 8.0, SHIPPED_REACH)
    assert status.state == proto.STATE["RUNNING"], status.fault_name
    assert max(abs(x) for x in xs) < 0.45  # the rail-end switch never closed
    assert max(abs(x) for x in xs) > 5.0 * SHIPPED_REACH  # the cart ran out under the pendulum (L theta0)
    assert abs(state[2]) < 0.01  # caught
    assert max(steps) <= 16_000  # the step budget, the catch included
    status, xs, state, _ = _release(shipped, 8.0, BEYOND)
    assert status.state == proto.STATE["FAULT"] and status.fault_name == "CART_LIMIT"
    assert max(abs(x) for x in xs) < 0.45  # braked to rest before the switch


def test_the_wide_catch_recovers_at_its_swept_reach_within_the_step_budget(avr_build):
    wide = {**_shipped(), "catch_wide_theta": gains.WIDE_CATCH_THETA}
    status, xs, state, steps = _release(wide, 10.0, WIDE_REACH)
    assert status.state == proto.STATE["RUNNING"], status.fault_name
    assert max(abs(x) for x in xs) < 0.45
    assert abs(state[2]) < 0.01
    assert max(steps) <= 16_000
