"""The jog's speed governor (issue 19: plausibility checks on the jog). Before it, a calibration's jog to
the far switch (x_m_per_count at its minimum, so the board cannot brake: it thinks the cart is at rest)
met the seed 002 end stop at 0.79 m/s. Truth is the plant's own speed and end-stop impacts."""

from host.firmware import corelib
from host.firmware.defs import TICK_S, params_by_name
from host.link import protocol as pr
from host.link.lockstep import LockstepLink
from host.model.catalog import load_model
from host.sim_plant import PlantConfig, SimBoard

GOVERNED = params_by_name()["jog_max_counts"].default  # counts per tick


def _jog_to_the_end(values: dict, seconds: float = 20.0):
    cfg = PlantConfig.from_model(load_model("seed002"))
    board = SimBoard(cfg, theta0=0.0, hold=True)
    link = LockstepLink(board)
    board.tick()
    link.ok(pr.ClearFault())
    if values:
        link.set_params(values)
    board.switches = corelib.IN_BTN_JOG_POS
    top = 0.0
    for _ in range(int(seconds / TICK_S)):
        board.tick()
        top = max(top, board.plant.state[1])
    return cfg, board, top


def test_a_calibration_jog_coasts_into_the_end_stop_below_the_governed_speed():
    cfg, board, top = _jog_to_the_end({"x_m_per_count": params_by_name()["x_m_per_count"].min})
    governed = GOVERNED * cfg.x_m_per_count / TICK_S  # 0.075 m/s on this rig
    assert top <= governed + 0.01  # a tick's push past the governor at most
    assert board.plant.end_stop_impacts and max(board.plant.end_stop_impacts) <= 0.10


def test_a_calibrated_jog_stops_braked_at_the_soft_limit():
    """docs/protocol.md "Jog": not where the stopping point would pass the soft limit."""
    cfg, board, top = _jog_to_the_end({})
    assert top <= GOVERNED * cfg.x_m_per_count / TICK_S + 0.01
    assert not board.plant.end_stop_impacts
    assert 0.9 * params_by_name()["cart_soft_limit"].default < board.plant.state[0]
    # the braking stop may overrun the soft limit by soft_limit_margin (param_table.def), no more
    P = params_by_name()
    assert board.plant.state[0] <= P["cart_soft_limit"].default + P["soft_limit_margin"].default
