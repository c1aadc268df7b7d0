"""Issue 19's fault-injection campaign (benchmarks/stop_campaign.py): in every case the cart reaches the rail's
end stop (|x| = 0.46 m, the plant's own) at <= 0.10 m/s or not at all. The truth is the simulated plant's
physics; the board runs the firmware's core and is driven over the wire protocol only."""

import pytest

from benchmarks import stop_campaign as sc


def _check(cases):
    bad = [f"{c.group}: {c.name}: {c.impact:.3f} m/s ({c.end})" for c in cases if not c.ok]
    assert not bad, "\n".join(bad)


def test_quick_campaign_every_case_stays_off_the_end_stop():
    cases = sc.campaign(quick=True)
    groups = {c.group for c in cases}
    assert groups == {
        "release",
        "push",
        "wide-stop",
        "wide-heartbeat",
        "homing",
        "excite",
        "vfd-release",
        "vfd-homing",
        "vfd-excite",
    }
    _check(cases)


def test_homing_faults_are_named():
    """Each miswiring ends in its own documented fault (docs/protocol.md "Homing")."""
    ends = {c.name: c.end for c in sc.homing("homing", lambda: sc.rig.plant_config(sc.MODEL))}
    assert ends["healthy"] == "IDLE"
    assert ends["stuck -x switch"] == "FAULT HOMING"
    assert ends["inverted cart encoder"] == "FAULT DIRECTION"
    assert ends["inverted drive direction"] == "FAULT DIRECTION"
    assert ends["dead -x switch"] in ("FAULT STALL", "FAULT DIRECTION", "FAULT HOMING")


@pytest.mark.slow
def test_full_campaign_every_case_stays_off_the_end_stop():
    _check(sc.campaign(quick=False))
