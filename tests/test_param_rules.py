"""The cross-parameter rules: written once (RULE lines of firmware/src/param_table.def), enforced
by the firmware, known to the host. Each rule is broken on purpose through the firmware core and
must be refused with PARAMS_INVALID naming the rule's parameter, leaving the set unchanged."""

from __future__ import annotations

import math

import pytest

from host.firmware import defs as fd
from host.link import protocol as P
from host.firmware.corelib import CoreLib
from host.sim_plant import gray_from_code

PARAMS = fd.params_by_name()


@pytest.fixture(scope="module")
def core():
    c = CoreLib()
    c.init()
    c.tick(gray_from_code(152))  # one valid angle sample
    return c


def ask(core: CoreLib, msg: P.Message) -> P.Message:
    core.rx(P.encode(msg, 7))
    frames = P.StreamDecoder().feed(core.tx())
    assert len(frames) == 1
    return P.parse(frames[0])


def get(core: CoreLib, name: str):
    return ask(core, P.GetParam(PARAMS[name].id)).value


def violation(rule: fd.Rule, values: dict) -> tuple[str, float]:
    """One parameter change, inside its own range, that breaks the rule: lhs >= rhs (LT), lhs > rhs (LE)
    (a RULE_SUM: lhs + plus against rhs, by moving lhs)."""
    lhs, rhs = PARAMS[rule.lhs], PARAMS[rule.rhs]
    a, b = values[rule.lhs], values[rule.rhs]
    if rule.plus:
        b = b - values[rule.plus]
    if lhs.is_integer:
        target = math.ceil(b) if rule.op == "LT" else math.floor(b) + 1
    else:
        target = b if rule.op == "LT" else b + 0.01
    if lhs.min <= target <= lhs.max:
        return rule.lhs, target
    if rhs.is_integer:
        target = math.floor(a) if rule.op == "LT" else math.ceil(a) - 1
    else:
        target = a if rule.op == "LT" else a - 0.01
    assert rhs.min <= target <= rhs.max, f"cannot break {rule} inside the parameters' ranges"
    return rule.rhs, target


def test_the_table_has_rules_and_they_hold_for_the_defaults():
    rules = fd.load_rules()
    assert len(rules) >= 4
    defaults = {p.name: p.default for p in fd.load_params()}
    assert all(r.holds(defaults) for r in rules)


@pytest.mark.parametrize("rule", fd.load_rules(), ids=str)
def test_the_firmware_refuses_a_set_that_breaks_the_rule(core, rule):
    values = {name: get(core, name) for name in rule.names}
    name, bad = violation(rule, values)
    reply = ask(core, P.SetParam.from_values({name: bad}))
    assert isinstance(reply, P.Nack)
    assert reply.error == P.ERR["PARAMS_INVALID"]
    assert reply.detail == PARAMS[rule.blame].id
    assert get(core, name) == pytest.approx(values[name])  # nothing applied


def test_tied_parameters_change_together_in_one_frame(core):
    # u_max 40 alone breaks u_max <= u_full_scale (30); with u_full_scale 40 in the same frame it is fine
    assert isinstance(ask(core, P.SetParam.from_values({"u_max": 40.0})), P.Nack)
    assert isinstance(ask(core, P.SetParam.from_values({"u_max": 40.0, "u_full_scale": 40.0})), P.Ack)
    assert get(core, "u_max") == 40.0 and get(core, "u_full_scale") == 40.0
    assert isinstance(ask(core, P.SetParam.from_values({"u_max": 30.0, "u_full_scale": 30.0})), P.Ack)


def test_the_client_groups_every_rules_parameters_into_one_frame():
    groups = fd.related_groups()
    for rule in fd.load_rules():
        assert any(set(rule.names) <= set(g) for g in groups), rule
