"""The board subcommands (host/cli/board.py) against the firmware core on a pty, driven
through the command line's main (host/bench.py). No timing assertions."""

from __future__ import annotations

import json

import pytest

import host
from host.cli import board as cli_board
from host.files import logfile
from host.files import paramfile
from host.firmware import defs as fd
from host.link import protocol as P
from host.link.client import Client


def run(capsys, *argv):
    from host import bench

    rc = bench.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def defaults():
    """The board's values after boot: the table's defaults, design_id 1 (the test board accepts the shipped
    design, tests/inproc_board.py)."""
    d = {p.name: (int(p.default) if p.is_integer else P.f32(p.default)) for p in fd.load_params()}
    d["design_id"] = 1
    return d


def board_params(path):
    with Client(path, timeout=2) as c:
        c.connect()
        return c.get_params()


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_hello_and_status_json(capsys, board):
    rc, out, _ = run(capsys, "hello", "--port", board.path, "--json")
    d = json.loads(out)
    assert rc == 0 and d["compatible"] and d["param_table_hash"] == f"0x{fd.table_hash():04X}"
    assert d["state"] == "FAULT" and d["fault"] == "PARAMS_INVALID" and d["params_defaulted"]
    rc, out, _ = run(capsys, "status", "--port", board.path, "--json")
    d = json.loads(out)
    assert rc == 0 and d["state"] == "FAULT" and "PARAMS_INVALID" in d["faults_since_clear"]
    rc, out, _ = run(capsys, "status", "--port", board.path)
    assert rc == 0 and "state" in out and "FAULT" in out


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_actions(capsys, board):
    rc, out, _ = run(capsys, "clear", "--port", board.path, "--json")
    assert rc == 0 and json.loads(out)["state"] == "IDLE"
    rc, out, err = run(capsys, "arm", "--port", board.path)
    assert rc == 2 and "NOT_REFERENCED" in err and "home" in err  # not referenced since boot
    rc, out, _ = run(capsys, "zero", "--port", board.path, "--json")  # the simulated cart starts centred
    assert rc == 0
    rc, out, _ = run(capsys, "arm", "--port", board.path, "--json")
    assert rc == 0 and json.loads(out)["state"] in ("ARMED", "RUNNING")
    rc, out, _ = run(capsys, "disarm", "--port", board.path, "--json")
    assert rc == 0 and json.loads(out)["state"] == "IDLE"
    rc, out, _ = run(capsys, "stop", "--port", board.path, "--json")
    assert rc == 0 and json.loads(out)["fault"] == "STOP_REQUESTED"
    rc, out, err = run(capsys, "disarm", "--port", board.path)
    assert rc == 2 and "WRONG_STATE" in err and len(err.strip().splitlines()) == 1


def test_no_board_is_one_line(capsys, tmp_path):
    rc, out, err = run(capsys, "status", "--port", str(tmp_path / "missing"), "--timeout", "0.2")
    assert rc == 2 and "cannot open" in err and len(err.strip().splitlines()) == 1
    rc, out, err = run(capsys, "status", "--port", "loop://", "--timeout", "0.1")
    assert rc == 2 and "HELLO" in err and len(err.strip().splitlines()) == 1


def design_file(tmp_path, **changes):
    from host import bench

    path = tmp_path / "rig.toml"
    assert bench.main(["gains", "--out", str(path), "--no-reach"]) == 0  # a design to flash: its reach is not checked
    values = paramfile.read(path)
    values.update(changes)
    path.write_text("\n".join(f"{k} = {v!r}" if isinstance(v, float) else f"{k} = {v}" for k, v in values.items()))
    return path, values


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_flash_uploads_and_verifies(capsys, tmp_path, board):
    path, values = design_file(tmp_path, k_x=-5.5, capture_ticks=40, angle_limit=0.25)
    capsys.readouterr()
    rc, out, err = run(capsys, "flash", "--port", board.path, str(path), "--json")
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["verified"] and rep["written"] == len(values) and not rep["saved"]
    assert set(rep["changed"]) >= {"k_x", "capture_ticks", "angle_limit"}
    got = board_params(board.path)
    for k, v in values.items():
        assert got[k] == (P.f32(v) if fd.params_by_name()[k].type == "F32" else v)
    rc, out, err = run(capsys, "flash", "--port", board.path, str(path), "--save")
    assert rc == 0 and "saved to EEPROM" in out


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_flash_out_of_range_applies_nothing(capsys, tmp_path, board):
    path, _ = design_file(tmp_path, k_x=-5.5, capture_ticks=5000)  # capture_ticks max is 1000
    capsys.readouterr()
    rc, out, err = run(capsys, "flash", "--port", board.path, str(path))
    assert rc == 2 and "capture_ticks" in err and len(err.strip().splitlines()) == 1
    assert board_params(board.path) == defaults()


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_flash_board_refusal_names_param_and_rolls_back(capsys, tmp_path, board):
    # in range for the table, but against a cross-parameter rule the board checks (u_max <= u_full_scale),
    # and in a later frame than k_x, so the board did accept the first frame(s)
    path, _ = design_file(tmp_path, k_x=-5.5, u_max=45.0)
    capsys.readouterr()
    rc, out, err = run(capsys, "flash", "--port", board.path, str(path))
    assert rc == 2 and "u_max" in err and "PARAMS_INVALID" in err and "nothing was applied" in err
    assert board_params(board.path) == defaults()


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_flash_refused_while_running(capsys, tmp_path, simboard):
    path, _ = design_file(tmp_path)
    capsys.readouterr()
    with Client(simboard.path, timeout=2) as c:
        c.connect()
        c.clear_fault()
        c.zero_cart()
        c.arm()
    rc, out, err = run(capsys, "flash", "--port", simboard.path, str(path))
    assert rc == 2 and ("RUNNING" in err or "ARMED" in err) and "disarm" in err


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_log_plot_and_header(capsys, tmp_path, simboard):
    with Client(simboard.path, timeout=2) as c:
        c.connect()
        c.clear_fault()
        c.zero_cart()
        c.arm()
    csv_path = tmp_path / "run.csv"
    rc, out, err = run(capsys, "log", "--port", simboard.path, "--duration", "1.0", "--out", str(csv_path), "--json")
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["frames"] > 10 and rep["dropped"] == 0
    meta, params, cols = logfile.read(csv_path)
    assert meta["firmware_version"] == host.__version__ and int(meta["protocol_version"]) == P.PROTOCOL_VERSION
    assert meta["param_table_hash"] == f"0x{fd.table_hash():04X}" and "start_time" in meta
    assert set(params) == {p.name for p in fd.load_params()}
    assert meta["end_frames"] == rep["frames"] and meta["end_dropped"] == 0
    assert len(cols["t_s"]) == rep["frames"]
    assert set(logfile.COLUMNS) <= set(cols)
    running = cols["state"] == P.STATE["RUNNING"]
    assert running.any()
    # the raw sensors, converted with the logged calibration, agree with the firmware's estimates
    assert abs(cols["x_raw"][running] - cols["x"][running]).max() < 0.02
    assert abs(cols["theta_raw"][running] - cols["theta"][running]).max() < 0.05
    rc, out, err = run(capsys, "plot", str(csv_path), "--out", str(tmp_path / "run.png"))
    assert rc == 0, err
    assert (tmp_path / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_rejects_a_non_log(capsys, tmp_path):
    bad = tmp_path / "x.csv"
    bad.write_text("# nothing\n")
    rc, out, err = run(capsys, "plot", str(bad))
    assert rc == 2 and "x.csv" in err
    # a binary file: one line naming it, not the decoder's message alone
    bad.write_bytes(b"ab\x00\xffcd\n")
    rc, out, err = run(capsys, "plot", str(bad))
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "x.csv: not a text file" in err and "pendulum log" in err and "codec" not in err


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_monitor_json(capsys, board):
    rc, out, err = run(capsys, "monitor", "--port", board.path, "--duration", "0.6", "--json", "--decimation", "2")
    assert rc == 0, err
    lines = [json.loads(l) for l in out.splitlines() if l.strip()]
    assert lines and all("theta" in l and "state" in l for l in lines)
    assert all({"xdot", "thetadot", "flags", "capture_window_distance"} <= set(l) for l in lines)
    # the rate is frames per second of board time: none before two frames, then the board's 100 Hz / 2,
    # however the first frames bunched up in the pipe (it once read 20290.6 Hz)
    assert lines[0]["rate_hz"] is None
    assert all(l["rate_hz"] == pytest.approx(50.0, rel=0.05) for l in lines[1:] if l["rate_hz"] is not None)
    assert "sensor_ok" in lines[-1]["flags"]


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_monitor_shows_the_capture_window_distance_while_armed(capsys, board):
    from host.link.client import Client

    with Client(board.path) as c:
        c.hello()
        if c.status().state_name == "FAULT":
            c.clear_fault()
        c.zero_cart()
        window = c.get_param("capture_window")
        c.arm()
    rc, out, err = run(capsys, "monitor", "--port", board.path, "--duration", "0.3", "--json", "--decimation", "5")
    lines = [json.loads(l) for l in out.splitlines() if l.strip()]
    armed = [l for l in lines if l["state"] == "ARMED"]
    assert armed, lines
    for l in armed:  # the bare core's angle port holds a fixed code: the distance is |theta| - window
        assert l["capture_window_distance"] == pytest.approx(abs(l["theta"]) - window, abs=1e-4)


def test_register_on_a_plain_parser():
    import argparse
    from host.cli.common import shared_parser

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    cli_board.register(sub, shared_parser())
    for name in (
        "hello",
        "status",
        "flash",
        "arm",
        "disarm",
        "stop",
        "clear",
        "zero",
        "home",
        "log",
        "plot",
        "monitor",
    ):
        assert name in sub.choices
    args = parser.parse_args(["log", "--port", "x", "--duration", "2", "--out", "r.csv"])
    assert args.decimation == 1 and args.handler is cli_board.cmd_log


# Real time: the heartbeat is a wall-clock contract (the host's keep-alive against the board's timeout).
def test_arm_says_when_an_earlier_heartbeat_is_still_active(capsys, simboard):
    with Client(simboard.path, timeout=2) as c:
        c.connect()
        c.clear_fault()
        c.zero_cart()
        c.heartbeat(5000)  # set by an earlier `arm --heartbeat 5000`, say
    rc, out, err = run(capsys, "arm", "--port", simboard.path)
    assert rc == 0 and "heartbeat 5000 ms is active" in out, out + err
