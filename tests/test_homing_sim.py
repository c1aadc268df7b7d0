"""HOME on the simulated board (issue 11 item 2b), in lockstep (no wall clock): the firmware core's
homing against host.sim_plant's cart and its rail-end switches at |x| = 0.45 m. ARM is refused with
NOT_REFERENCED until the cart is referenced; HOME finds the -x switch, sets x from its position
(home_switch_x = -0.45 m, where the simulated switch is) and brings the cart to the centre."""

from __future__ import annotations

import pytest

from host.link import protocol as P
from host.sim_plant import PlantConfig, SimBoard


class Lockstep:
    def __init__(self, board: SimBoard):
        self.board, self.seq, self.frames = board, 0, []
        self.dec = P.StreamDecoder()

    def ask(self, msg: P.Message) -> P.Message:
        self.seq = (self.seq + 1) & 0xFF
        self.board.write(P.encode(msg, self.seq))
        for _ in range(20):
            self.board.tick()
            for f in self.dec.feed(self.board.read()):
                if f.seq == self.seq and f.type != P.MSG["TELEMETRY"]:
                    return P.parse(f)
        raise AssertionError(f"no reply to {msg.name}")


@pytest.fixture
def sim():
    board = SimBoard(PlantConfig.from_model("seed002"), x0=0.12, theta0=0.02, hold=True)
    link = Lockstep(board)
    board.tick()
    assert isinstance(link.ask(P.ClearFault()), P.Ack)  # blank EEPROM: defaults, FAULT PARAMS_INVALID
    return board, link


def test_arm_refused_until_referenced_then_home_references(sim):
    board, link = sim
    refused = link.ask(P.Arm())
    assert isinstance(refused, P.Nack) and refused.error_name == "NOT_REFERENCED"
    assert "referenced" in refused.describe()
    assert "referenced" not in P.flag_names(link.ask(P.GetStatus()).flags)
    assert isinstance(link.ask(P.Home()), P.Ack)
    xs, vs = [], []
    for _ in range(3000):
        board.tick()
        xs.append(board.plant.state[0])
        vs.append(abs(board.plant.state[1]))
        if board.snapshot().state != P.STATE["HOMING"]:
            break
    snap = board.snapshot()
    assert snap.state == P.STATE["IDLE"], P.FAULT_NAME.get(snap.fault, snap.fault)
    assert min(xs) <= -0.45 and min(xs) > -0.46  # on the -x switch, short of the end stop
    assert max(vs) < 0.13  # slowly: home_speed 0.1 m/s
    assert abs(board.plant.state[0]) < 0.003  # at the centre
    assert abs(snap.x - board.plant.state[0]) < 0.0005  # the board's x is the cart's
    status = link.ask(P.GetStatus())
    assert "referenced" in P.flag_names(status.flags)
    assert isinstance(link.ask(P.Arm()), P.Ack)


def test_zero_references_a_centred_cart(sim):
    _, link = sim
    assert isinstance(link.ask(P.ZeroCart()), P.Ack)
    assert isinstance(link.ask(P.Arm()), P.Ack)


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
@pytest.mark.slow
def test_pendulum_home_on_the_simulated_board(capsys):
    """`pendulum home` over a pty against the simulated board in real time (home_speed at its
    maximum 0.3 m/s so that it takes a few seconds)."""
    from host import bench
    from host.link.client import Client
    from inproc_board import InProcBoard

    with InProcBoard(sim=SimBoard(x0=0.1)) as b:
        with Client(b.path, timeout=2) as c:
            c.connect()
            c.clear_fault()
            c.set_params({"home_speed": 0.3})
        rc = bench.main(["home", "--port", b.path, "--json"])
        out, err = capsys.readouterr()
        assert rc == 0, err
        import json

        assert json.loads(out)["state"] == "IDLE"
        assert abs(b.sim.plant.state[0]) < 0.005
        rc = bench.main(["arm", "--port", b.path])
        out, err = capsys.readouterr()
        assert rc == 0, err
