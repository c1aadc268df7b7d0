"""Issue 12's targets: the experiments run by the firmware on simulated rigs whose parameters the identification
is not told (quantisation and angle noise on, at most 60 s of rig time), identified against the base model
seed002 (Table I), and the controller designed from the identified model run on the same rig. The four rigs
of the issue, and a VFD with a ramp and a pivot with damping.

  L within 3 %; full-scale force or speed within 5 %; tau within 10 %; the identified design's steady
  peak |theta| <= 0.005 rad and peak |x| <= 0.07 m (docs/control.md's measurement).
"""

import pytest

import identify_rigs as R
from host.identify import build, experiments as ex, fit
from host.model.catalog import load_model

pytestmark = pytest.mark.slow


def identify(name, tmp_path):
    rig = R.open_rig(name)
    logs = R.standard_experiments(rig, tmp_path)
    assert rig.rig_seconds <= 60.0
    exps = [e for path in logs for e in ex.load(path)]
    base = load_model("seed002")
    kind = rig.truth.actuator_kind  # the user knows what drive the rig has, not its numbers
    falls = [e for e in exps if e.kind == "fall"]
    excites = [e for e in exps if e.kind == "excite"]
    pend = fit.fit_fall(falls, base.params["g"], base.effective_length())
    act = fit.fit_vfd(excites) if kind == "vfd" else fit.fit_force(excites)
    model, _, _ = build.identified_model(base, pend, act, kind)
    return rig, pend, act, model


@pytest.mark.parametrize("name", ["table1", "pivot", "vfd", "coulomb", "vfd_ramp", "damped"])
def test_identified_model_meets_the_targets_on_a_hidden_rig(name, tmp_path):
    rig, pend, act, model = identify(name, tmp_path)
    truth, kind = rig.truth, rig.truth.actuator_kind
    assert R.rel_error(model.effective_length(), truth.effective_length()) <= 0.03
    assert R.rel_error(model.actuator["full_scale"], truth.actuator["full_scale"]) <= 0.05
    if kind == "vfd":
        assert R.rel_error(model.actuator["tau"], truth.actuator["tau"]) <= 0.10
        if truth.actuator["accel_max"] == 0:
            assert not act.estimates["accel_max"].determined  # the hidden drive has no ramp: none seen
        else:
            assert R.rel_error(model.actuator["accel_max"], truth.actuator["accel_max"]) <= 0.10
    else:
        assert model.params["coulomb"] == pytest.approx(truth.params["coulomb"], abs=0.2)

    if truth.params["c"] > 0:
        # a fall alone cannot tell L from the damping; the released chirps can (docs/identification.md)
        J = truth.params["I"] + truth.params["m"] * truth.params["l"] ** 2
        assert pend.estimates["zeta"].value == pytest.approx(truth.params["c"] / J, rel=0.5)

    loop = R.closed_loop(truth, R.design_params(model))
    assert loop["state"] == "RUNNING"
    assert loop["peak_theta"] <= 0.005
    assert loop["peak_x"] <= 0.07
