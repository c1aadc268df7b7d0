"""Issue #10, item 4: tuning while it balances -- pendulum get / set / flash --live / params --port against
the simulated board (the firmware core with the plant, behind a pty). The truth is the board's own read-back
through a separate client and the firmware table's LIVE flags."""

from __future__ import annotations

import json
import time

import pytest

from host import bench
from host.firmware import defs as fd
from host.files import paramfile
from host.link import protocol as P
from host.link.client import Client
from inproc_board import InProcBoard

TABLE = fd.params_by_name()
NOT_LIVE = next(p.name for p in fd.load_params() if not p.live and p.name.startswith("obs_"))
# what "nothing changed" is checked on: every LIVE parameter and every one a gains file carries
WATCHED = tuple(p.name for p in fd.load_params() if p.live or p.name.startswith(("obs_", "k_", "estimator")))


def run(capsys, *argv):
    rc = bench.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def board_values(path, *names):
    with Client(path, timeout=2) as c:
        c.hello()
        return c.get_params(names or None)


def state(path):
    with Client(path, timeout=2) as c:
        c.hello()
        return c.status().state_name


@pytest.fixture
def running():
    """A simulated board balancing: cleared, referenced where it stands, armed, RUNNING."""
    from host.sim_plant import SimBoard

    with InProcBoard(sim=SimBoard(theta0=0.01)) as b:
        with Client(b.path, timeout=2) as c:
            c.hello()
            c.clear_fault()
            c.zero_cart()
            c.arm()
            deadline = time.monotonic() + 30
            while c.status().state_name != "RUNNING":
                assert time.monotonic() < deadline, "the simulated board did not reach RUNNING"
                time.sleep(0.05)
        yield b


@pytest.fixture
def idle():
    with InProcBoard() as b:
        with Client(b.path, timeout=2) as c:
            c.hello()
            c.clear_fault()
        yield b


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_get_reads_the_board_not_the_table(capsys, idle):
    with Client(idle.path, timeout=2) as c:
        c.hello()
        c.set_params({"k_x": -71.5})
    rc, out, err = run(capsys, "get", "--port", idle.path, "k_x", "u_max", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["values"] == {"k_x": P.f32(-71.5), "u_max": P.f32(TABLE["u_max"].default)}
    rc, out, err = run(capsys, "get", "--port", idle.path)  # all, as a flashable parameter file
    assert rc == 0
    assert paramfile.loads(out) == pytest.approx(board_values(idle.path))
    rc, out, err = run(capsys, "get", "--port", idle.path, "k_xx")
    assert rc == 2 and "k_x" in err and len(err.strip().splitlines()) == 1


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_set_live_while_running_reads_back(capsys, running):
    rc, out, err = run(capsys, "set", "--port", running.path, "k_x=-70", "k_xdot=-140", "--json")
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["state"] == "RUNNING" and rep["verified"] and set(rep["changed"]) == {"k_x", "k_xdot"}
    assert board_values(running.path, "k_x", "k_xdot") == {"k_x": -70.0, "k_xdot": -140.0}
    assert state(running.path) == "RUNNING"


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_set_not_live_while_running_is_refused_and_changes_nothing(capsys, running):
    before = board_values(running.path, *WATCHED)
    rc, out, err = run(capsys, "set", "--port", running.path, "k_x=-70", f"{NOT_LIVE}=0.5")
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert NOT_LIVE in err and "LIVE" in err and "RUNNING" in err and "disarm" in err
    assert board_values(running.path, *WATCHED) == before


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_set_is_all_or_none_against_the_boards_rules(capsys, idle):
    before = board_values(idle.path, *WATCHED)
    # k_x alone is fine; u_max above u_full_scale breaks a rule the board enforces
    rc, out, err = run(capsys, "set", "--port", idle.path, "k_x=-80", f"u_max={TABLE['u_full_scale'].default + 5}")
    assert rc == 2 and "u_max" in err and "nothing" in err
    assert board_values(idle.path, *WATCHED) == before
    rc, out, err = run(capsys, "set", "--port", idle.path, "k_x=1e9")  # outside the table's range
    assert rc == 2 and "k_x" in err and "range" in err
    rc, out, err = run(capsys, "set", "--port", idle.path, "k_x")
    assert rc == 2 and "NAME=VALUE" in err
    rc, out, err = run(capsys, "set", "--port", idle.path, f"{NOT_LIVE}=0.5")  # IDLE: any parameter
    assert rc == 0, err
    assert board_values(idle.path, NOT_LIVE)[NOT_LIVE] == 0.5


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_flash_live_new_gains_while_running(capsys, tmp_path, running):
    new = tmp_path / "new.toml"
    rc, out, err = run(capsys, "gains", "--q", "20,1,10,1", "--r", "0.02", "--out", new, "--no-reach")
    assert rc == 0, err
    values = paramfile.read(new)
    rc, out, err = run(capsys, "flash", "--port", running.path, new)  # without --live: refused
    assert rc == 2 and "--live" in err
    rc, out, err = run(capsys, "flash", "--port", running.path, "--live", new, "--json")
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["state"] == "RUNNING" and rep["skipped_same"]
    assert all(not TABLE[n].live for n in rep["skipped_same"])
    got = board_values(running.path, "k_x", "k_xdot", "k_theta", "k_thetadot")
    assert got == {k: P.f32(values[k]) for k in got}
    assert state(running.path) == "RUNNING"


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
@pytest.mark.slow
def test_flash_live_refuses_a_file_whose_observer_differs(capsys, tmp_path, running):
    other = tmp_path / "other.toml"
    assert run(capsys, "gains", "--force-noise", "5", "--q", "20,1,10,1", "--r", "0.02", "--out", other)[0] == 0
    before = board_values(running.path, *WATCHED)
    rc, out, err = run(capsys, "flash", "--port", running.path, "--live", other)
    assert rc == 2 and "not LIVE" in err and "obs_" in err and "nothing" in err
    assert board_values(running.path, *WATCHED) == before


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
@pytest.mark.slow
def test_params_port_shows_table_and_board_side_by_side(capsys, idle):
    with Client(idle.path, timeout=2) as c:
        c.hello()
        c.set_params({"k_x": -71.5})
    rc, out, err = run(capsys, "params", "--port", idle.path, "--json")
    assert rc == 0, err
    rows = {r["name"]: r for r in json.loads(out)["params"]}
    assert rows["k_x"]["board"] == P.f32(-71.5) and rows["k_x"]["default"] == TABLE["k_x"].default
    assert all(rows[n]["board"] == P.f32(TABLE[n].default) or TABLE[n].is_integer for n in rows if n != "k_x")
    rc, out, err = run(capsys, "params", "--port", idle.path)
    rows = {ln.split()[1]: ln.split() for ln in out.splitlines()[1:]}  # id name type default board[*] ...
    assert rows["k_x"][4] == "-71.5*" and not rows["k_xdot"][4].endswith("*")
