"""Issue 19, item 6: under a command storm while RUNNING (10-pair SET_PARAM back to back at the line rate,
GET_STATUS every 50 ms, telemetry at 100 Hz) the control step starts within 2,000 cycles of the tick
interrupt and no tick overruns; every frame is still received and answered in order.

Before the fix the main loop handed received bytes to the core whenever they came, so a frame's command
(up to ~72 000 cycles for the SET_PARAM) ran across the tick: the step started 91 ... 72,642 cycles late.
The measurement is tools/avr/cycles.py's (the benchmark prints the same figures)."""

from __future__ import annotations

import sys

import pil
import pytest

sys.path.insert(0, str(pil.ROOT / "tools" / "avr"))
import cycles  # noqa: E402

pytestmark = pytest.mark.slow


def test_command_storm_does_not_delay_the_step(avr_build):
    from host import gains
    from host.model import catalog

    params = gains.firmware_params(gains.design(catalog.load_model("seed002")))
    r = cycles.sampling_jitter(params, seconds=3.0)
    assert r is not None, "the firmware did not reach RUNNING"
    print(
        f"step start after the tick: {r['delay_min']} .. {r['delay_max']} cycles over {len(r['delays'])} ticks; "
        f"overruns {r['overruns']}; sampling jitter {r['jitter']} cycles; frames received {r['rx_ok']}"
    )
    assert r["state"] == "RUNNING"
    assert len(r["delays"]) >= 295, "a step every tick of the 3 s"
    assert r["delay_max"] <= cycles.TARGET_STEP_DELAY, sorted(r["delays"])[-5:]
    assert r["overruns"] == 0
    assert r["rx_errors"] == 0 and r["nacks"] == 0
    assert r["rx_ok"] >= 3.0 * 1000 / r["sent_ms"] * 0.95, "the storm's frames were all taken (none left behind)"
    assert r["jitter"] / 16 <= cycles.TARGET_JITTER_US
