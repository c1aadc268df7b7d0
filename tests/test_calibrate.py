"""4, guided calibration, against the simulated board on rigs miswired on purpose (PlantConfig.miswire, the
`pendulum sim` options). The truth is the miswiring injected; a simulated person (SimPerson) does what the
prompts say with the plant itself -- holds and tilts the pendulum, presses the panel's jog buttons, pushes the
cart -- and answers from what it sees on the rig, never from the board. The procedure must find each fault,
and with its output the loop must hold. The board runs in lockstep (tests/lockstep_port.py): no timing."""

from __future__ import annotations


import pytest

from host.firmware import corelib
from host.firmware import defs as fd
from host.files import paramfile
from host.procedures.calibrate import Calibration, CalibrationError
from host.link.client import Client
from host.sim_plant import PlantConfig, SimBoard
from host.simulation.person import LockstepPort, SimPerson

RPC = fd.params_by_name()["theta_rad_per_count"].default
DEFAULT_ZERO = fd.params_by_name()["theta_zero_code"].default


def rig(**miswiring) -> SimBoard:
    cfg = PlantConfig.from_model("seed002", angle_noise=RPC, seed=3)  # a hand's wobble: ~1 count of flicker
    cfg.miswire(**miswiring)
    board = SimBoard(cfg, theta0=0.0, hold=True)
    board.tick()
    return board


def connect(board: SimBoard) -> Client:
    c = Client(port=LockstepPort(board), timeout=1.0)
    c.connect()
    if c.status().state_name == "FAULT":  # first boot: blank EEPROM
        c.clear_fault()
    return c


def holds(board: SimBoard, c: Client, seconds: float = 5.0, theta: float = 0.02) -> dict:
    """Arm with the pendulum held at theta; after RUNNING, `seconds` of balancing must stay RUNNING."""
    board.plant.hold_theta = theta
    board.plant.state[2] = theta
    soft = c.get_param("cart_soft_limit")
    c.arm()
    c.telemetry(1)
    peak_x = peak_th = 0.0
    running = 0
    for t in c.telemetry_frames(count=int(seconds / fd.TICK_S) + 100, idle_timeout=5):
        if t.state_name == "FAULT":
            break
        if t.state_name == "RUNNING":
            running += 1
            peak_x = max(peak_x, abs(board.plant.state[0]))
            peak_th = max(peak_th, abs(board.plant.state[2]))
    c.telemetry(0)
    st = c.status()
    return {
        "state": st.state_name,
        "fault": st.fault_name,
        "running_s": running * fd.TICK_S,
        "peak_x": peak_x,
        "peak_theta": peak_th,
        "soft": soft,
    }


CASES = {
    "as built": {},
    "zero offset": {"zero_code_offset": 6.3},
    "inverted angle": {"theta_invert": True},
    "inverted cart": {"x_invert": True},
    "inverted direction": {"dir_invert": True},
    "metres per count": {"x_m_per_count": 8.0e-5},
    "everything": {
        "zero_code_offset": -4.6,
        "theta_invert": True,
        "x_invert": True,
        "dir_invert": True,
        "x_m_per_count": 3.5e-5,
    },
}


@pytest.mark.parametrize("case", CASES)
def test_calibration_finds_the_miswiring_and_the_loop_then_holds(case):
    board = rig(**CASES[case])
    cfg = board.plant_cfg
    with connect(board) as c:
        person = SimPerson(board)
        res = Calibration(c, person, switch_distance=2 * cfg.limit_switch_at).run()
        v = res.values
        assert abs(v["theta_zero_code"] - cfg.theta_zero_code) < 0.25  # a fraction of a count
        assert v["gray_min_code"] <= v["theta_zero_code"] <= v["gray_max_code"]
        assert v["theta_invert"] == int(cfg.theta_invert)
        assert v["x_invert"] == int(cfg.x_invert)
        assert v["dir_invert"] == int(cfg.dir_invert)
        assert v["x_m_per_count"] == pytest.approx(cfg.x_m_per_count, rel=0.02)
        assert v["cart_soft_limit"] == pytest.approx(cfg.limit_switch_at - 0.05, abs=0.01)
        assert c.get_params(list(v)) == pytest.approx(v, rel=1e-5)  # applied on the board
        assert abs(board.plant.state[0]) < 0.006  # zeroed in the middle
        r = holds(board, c)
    assert r["state"] == "RUNNING", r
    assert r["running_s"] >= 5.0 and r["peak_x"] < r["soft"] and r["peak_theta"] < 0.1


@pytest.mark.parametrize("case", ["inverted angle", "inverted direction", "zero offset"])
def test_without_calibration_the_miswired_rig_does_not_hold(case):
    """The negative control: the same rig on the firmware's defaults falls (so the test above means something)."""
    board = rig(**CASES[case] if case != "zero offset" else {"zero_code_offset": 8.0})
    with connect(board) as c:
        c.zero_cart()
        # held where the board's angle reads inside the capture window (the zero offset reads 0.0375 rad more)
        r = holds(board, c, theta=-0.02 if case == "zero offset" else 0.02)
    assert r["running_s"] > 0 and r["state"] == "FAULT", r  # the loop closed, and lost the pendulum or the cart


def test_an_old_zero_far_off_does_not_stop_the_jogs():
    """The board booted with the cart at the -x end (x = 0 there); the person then pushed it to the middle:
    by the board's x it stands beyond the soft limit, where a jog +x is refused -- unless the procedure
    keeps the soft limit out of the way."""
    cfg = PlantConfig.from_model("seed002", angle_noise=RPC, seed=3)
    board = SimBoard(cfg, theta0=0.0, x0=-0.44, hold=True)
    board.tick()
    with connect(board) as c:
        c.zero_cart()  # referenced at the -x end
        board.plant.state[0] = 0.0  # pushed by hand to the middle: x reads +0.44
        res = Calibration(c, SimPerson(board), switch_distance=0.9).run()
        assert res.values["x_m_per_count"] == pytest.approx(cfg.x_m_per_count, rel=0.02)


def test_measured_distance_instead_of_the_switch_distance():
    board = rig(x_m_per_count=6.5e-5, x_invert=True)
    with connect(board) as c:
        person = SimPerson(board)
        res = Calibration(c, person, measure_distance=True).run()
        assert {"mark", "move"} <= set(person.said)
        assert res.values["x_m_per_count"] == pytest.approx(6.5e-5, rel=0.01)
        assert res.values["cart_soft_limit"] == pytest.approx(0.40, abs=0.01)
        assert holds(board, c)["state"] == "RUNNING"


def test_asks_the_switch_distance_when_not_given():
    board = rig()
    with connect(board) as c:
        person = SimPerson(board)
        Calibration(c, person).run()
    assert "switch_distance" in person.asked and "measured" not in person.asked


def test_refuses_a_board_in_fault_and_changes_nothing():
    board = SimBoard(PlantConfig.from_model("seed002"), theta0=0.0)
    board.tick()
    with Client(port=LockstepPort(board), timeout=1.0) as c:
        c.connect()
        before = c.get_params()
        with pytest.raises(Exception, match="pendulum clear"):
            Calibration(c, SimPerson(board), switch_distance=0.9).run()
        assert c.get_params() == before


def test_an_unplugged_angle_encoder_is_named():
    board = rig()
    with connect(board) as c:
        board.gray_port = lambda: 0  # unplugged, all lines pulled down: code 0
        with pytest.raises(CalibrationError, match="plugged"):
            Calibration(c, SimPerson(board), switch_distance=0.9).run()


def test_swapped_limit_switches_are_named_and_the_board_is_put_back():
    board = rig()
    real = board.limit_switches

    def swapped():
        bits = real()
        return (corelib.IN_LIMIT_POS if bits & corelib.IN_LIMIT_NEG else 0) | (
            corelib.IN_LIMIT_NEG if bits & corelib.IN_LIMIT_POS else 0
        )

    board.limit_switches = swapped
    with connect(board) as c:
        before = c.get_params(["x_invert", "dir_invert", "x_m_per_count"])
        with pytest.raises(CalibrationError, match="swapped"):
            Calibration(c, SimPerson(board), switch_distance=0.9).run()
        assert c.get_params(["x_invert", "dir_invert", "x_m_per_count"]) == before


def test_cli_writes_the_parameter_file_and_saves(tmp_path, monkeypatch, capsys):
    """`pendulum calibrate` through the command line's main: its prompts answered by the simulated person."""
    from host import bench
    from host.cli import calibrate as cli

    board = rig(dir_invert=True, zero_code_offset=3.0)
    person = SimPerson(board)
    port = LockstepPort(board)
    monkeypatch.setattr(cli, "_client", lambda args: Client(port=port, timeout=1.0))
    monkeypatch.setattr(cli, "TerminalOperator", lambda args: person)
    with Client(port=port, timeout=1.0) as c:
        c.connect()
        c.clear_fault()
    out = tmp_path / "cal.toml"
    rc = bench.main(["calibrate", "--port", "sim", "--out", str(out), "--switch-distance", "0.9", "--save"])
    text = capsys.readouterr()
    assert rc == 0, text.err
    values = paramfile.read(out)
    assert values["dir_invert"] == 1 and abs(values["theta_zero_code"] - (DEFAULT_ZERO + 3.0)) < 0.25
    assert "saved" in text.out
    image = board.core.eeprom()
    assert image != b"\xff" * len(image)  # SAVE_PARAMS wrote the EEPROM (blank is 0xFF)
    fresh = SimBoard(board.plant_cfg, theta0=0.0)  # and a power cycle keeps it
    fresh.core.load_eeprom(image)
    fresh.core.init(0)
    with Client(port=LockstepPort(fresh), timeout=1.0) as c:
        c.connect()
        assert c.get_param("dir_invert") == 1


def test_terminal_prompts_read_one_line_each_and_a_closed_stdin_is_one_line(monkeypatch, capsys):
    from host.cli.calibrate import TerminalOperator
    from host.errors import UserError

    answers = iter(["", "maybe", "y", "abc", "-1", "0.9"])
    monkeypatch.setattr("builtins.input", lambda prompt="": next(answers))
    op = TerminalOperator(type("Args", (), {"json": False})())
    op.instruct("upright", "Hold the pendulum upright")
    assert op.ask_yes_no("moved_pos", "Did the cart move towards +x?") is True
    assert op.ask_number("switch_distance", "Distance?") == 0.9
    out = capsys.readouterr().out
    assert "[1] Hold the pendulum upright" in out and "answer y or n" in out and "positive number" in out

    def closed(prompt=""):
        raise EOFError

    monkeypatch.setattr("builtins.input", closed)
    with pytest.raises(UserError, match="stdin closed"):
        op.ask_yes_no("moved_pos", "Did the cart move towards +x?")
    capsys.readouterr()
    quiet = TerminalOperator(type("Args", (), {"json": True})())  # --json: prompts on stderr
    monkeypatch.setattr("builtins.input", lambda prompt="": "n")
    assert quiet.ask_yes_no("moved_pos", "Did the cart move towards +x?") is False
    out, err = capsys.readouterr()
    assert out == "" and "towards +x" in err


@pytest.mark.parametrize("command", ["calibrate", "run", "arm", "sim"])
def test_help_has_examples(command, capsys):
    from host import bench

    with pytest.raises(SystemExit):
        bench.main([command, "--help"])
    out = capsys.readouterr().out
    assert "example" in out and "pendulum " + command in out


def test_cli_simulate_finds_the_miswiring_and_the_loop_holds(tmp_path, capsys):
    """`pendulum calibrate --simulate`: the no-rig demonstration, a miswired simulated rig and person."""
    import json
    from host import bench

    out = tmp_path / "sim-cal.toml"
    rc = bench.main(
        [
            "calibrate",
            "--simulate",
            "--invert-direction",
            "--invert-cart",
            "--zero-code-offset",
            "-3.5",
            "--out",
            str(out),
            "--json",
        ]
    )
    o, e = capsys.readouterr()
    assert rc == 0, e
    d = json.loads(o)
    assert d["values"]["dir_invert"] == 1 and d["values"]["x_invert"] == 1
    assert abs(d["values"]["theta_zero_code"] - (DEFAULT_ZERO - 3.5)) < 0.25
    assert d["simulated"]["loop"].startswith("the loop held")
    assert "simulated person" in e and paramfile.read(out)["dir_invert"] == 1
