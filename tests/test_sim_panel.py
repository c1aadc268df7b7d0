"""`pendulum sim --panel`: lines on the simulator's stdin act on the simulated rig at its next tick."""

from __future__ import annotations

import io

from host.cli.sim_panel import Panel
from host.firmware import corelib
from host.sim_plant import SimBoard


def test_panel_commands_act_at_the_next_tick():
    board = SimBoard(theta0=0.0)
    out, err = io.StringIO(), io.StringIO()
    panel = Panel(board, out=out, err=err)
    panel.feed(io.StringIO("jog+\nhold 0.05\ncart 0.1\nbogus 3\nwhere\n")).join(timeout=5)
    board.tick()
    assert board.switches == corelib.IN_BTN_JOG_POS
    assert board.plant.hold_theta == 0.05 and abs(board.plant.state[0] - 0.1) < 0.01
    assert out.getvalue().startswith("where x=0.1") and "unknown command 'bogus 3'" in err.getvalue()
    panel.commands.put("release")
    panel.commands.put("arm")  # momentary: pressed, then released by itself
    board.tick()
    assert board.switches == corelib.IN_BTN_ARM
    for _ in range(12):
        board.tick()
    assert board.switches == 0
    panel.commands.put("let-go")
    board.tick()
    assert board.plant.hold_theta is None
