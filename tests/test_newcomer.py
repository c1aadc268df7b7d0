"""Issue #10, item 3: the rough edges a new user hit, each pinned (in process; the subprocess ones are in
test_newcomer_e2e.py). Truth comes from the firmware's tables (host.firmware.defs), the files written and
the board's own answers, never from the messages' exact wording beyond the names they must contain."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import threading

import numpy as np
import pytest

from host import bench
from host.errors import PortBusy
from host.firmware import corelib
from host.firmware import defs as fd
from host.files import logfile
from host.link import protocol as P
from host.link.client import Client
from inproc_board import InProcBoard
from waiting import wait_board_ticks, wait_until

FAULT_DESCRIPTIONS = {c.name: c.description for c in fd.load_protocol()[1]["FAULT"]}


def run(capsys, *argv):
    rc = bench.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str) -> bool:
    return len(err.strip().splitlines()) == 1 and "Traceback" not in err


def unwritable(tmp_path, name: str) -> str:
    """A path no user (root included) can create: its folder is a regular file."""
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    return str(blocker / name)


# ---- 3c: unwritable --out is one line, before any long work -------------------------------------------
# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_unwritable_out_is_one_line_for_gains_plot_log_and_demo(capsys, tmp_path, board):
    rc, out, err = run(capsys, "gains", "--out", unwritable(tmp_path, "rig.toml"))
    assert rc == 2 and one_line(err) and "rig.toml" in err
    rc, out, err = run(capsys, "gains", "--out", "/proc/rig.toml")  # root passes os.access; this refuses
    assert rc == 2 and one_line(err)
    log = tmp_path / "run.csv"
    logfile.LogWriter(log, {}, {}).close()
    rc, out, err = run(capsys, "plot", log, "--out", unwritable(tmp_path, "run.png"))
    assert rc == 2 and one_line(err) and "run.png" in err
    rc, out, err = run(capsys, "log", "--port", board.path, "--duration", 30, "--out", unwritable(tmp_path, "r.csv"))
    assert rc == 2 and one_line(err) and "r.csv" in err
    rc, out, err = run(capsys, "demo", "--out-dir", unwritable(tmp_path, "demo"))
    assert rc == 2 and one_line(err) and "--out-dir" in err


# ---- 3d: one client per port; a log with gaps says so in its exit status ----------------------------
# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_second_client_gets_port_busy(capsys, board):
    with Client(board.path, timeout=1) as first:
        first.hello()
        with pytest.raises(PortBusy, match="port busy"):
            Client(board.path)
        rc, out, err = run(capsys, "status", "--port", board.path)
        assert rc == 2 and one_line(err) and "port busy" in err and board.path in err
        assert first.status().state_name == "FAULT"  # the first client is undisturbed
    rc, out, err = run(capsys, "status", "--port", board.path)
    assert rc == 0, err


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
@pytest.mark.slow
def test_log_with_corrupted_frames_exits_nonzero(capsys, tmp_path, board):
    from host.cli.board import EXIT_GAPS

    hits = {"n": 0}

    def mangle(data: bytes) -> bytes:  # break a byte in every 20th tick of telemetry (replies are short)
        if len(data) < 40:
            return data
        hits["n"] += 1
        if hits["n"] % 20 == 0:
            return data[:-5] + bytes([data[-5] ^ 0x55]) + data[-4:]
        return data

    out_csv = tmp_path / "run.csv"  # (a clean log exits 0: test_cli_board.test_log_plot_and_header)
    board.mangle = mangle
    rc, out, err = run(capsys, "log", "--port", board.path, "--duration", 1.0, "--out", out_csv, "--json")
    board.mangle = None
    rep = json.loads(out)
    assert rep["dropped"] + rep["corrupted"] > 0
    assert rc == EXIT_GAPS != 0 and "dropped" in err
    meta, _, _ = logfile.read(out_csv)
    assert meta["end_dropped"] + meta["end_corrupted"] > 0


# ---- 3e: refusals name the state, the cause and the next command ----------------------------------------
# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_arm_on_first_boot_names_the_fault_and_pendulum_clear(capsys, board):
    rc, out, err = run(capsys, "arm", "--port", board.path)
    assert rc == 2 and one_line(err)
    assert "FAULT PARAMS_INVALID" in err and "pendulum clear" in err and "detail" not in err


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_unsafe_names_the_switch_or_the_stop_button(capsys, board):
    assert run(capsys, "clear", "--port", board.path)[0] == 0
    assert run(capsys, "zero", "--port", board.path)[0] == 0  # referenced: ARM's next check is the switches
    board.switches = corelib.IN_LIMIT_NEG
    wait_board_ticks(board, 2, "a tick of the board with the -x switch closed")  # the core has sampled it
    rc, out, err = run(capsys, "arm", "--port", board.path)
    assert rc == 2 and one_line(err) and "UNSAFE" in err and "-x" in err and "switch" in err
    board.switches = corelib.IN_BTN_STOP  # held: latches STOP_REQUESTED, and clear is UNSAFE
    stop_requested = fd.codes("FAULT")["STOP_REQUESTED"]
    wait_until(
        lambda: board.call(lambda core: core.snapshot().fault) == stop_requested,
        "the board to latch FAULT STOP_REQUESTED with the stop button held",
    )
    rc, out, err = run(capsys, "clear", "--port", board.path)
    assert rc == 2 and one_line(err) and "UNSAFE" in err and "stop button" in err and "STOP_REQUESTED" in err
    board.switches = 0
    wait_board_ticks(board, 2, "a tick of the board with the stop button released")
    assert run(capsys, "clear", "--port", board.path)[0] == 0


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_no_internal_detail_text_in_refusals(capsys, tmp_path, board):
    path = tmp_path / "bad.toml"
    path.write_text("u_max = 45.0\n")  # in range, against the rule u_max <= u_full_scale
    rc, out, err = run(capsys, "flash", "--port", board.path, path)
    assert rc == 2 and one_line(err) and "u_max" in err and "detail" not in err


# ---- 3f: a log cut short is kept and marked ---------------------------------------------------------------
# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_log_cut_short_is_kept_and_marked_incomplete(capsys, tmp_path):
    b = InProcBoard().start()
    out_csv = tmp_path / "run.csv"
    # the board goes away mid-log: after the log's 78 GET_PARAMs (one reply per 10 ms tick: ~0.8 s) and some frames
    threading.Timer(2.0, b.close).start()
    rc, out, err = run(capsys, "log", "--port", b.path, "--duration", 20, "--timeout", 0.3, "--out", out_csv)
    assert rc == 2 and one_line(err) and "cut short" in err and "kept" in err and str(out_csv) in err
    meta, _, cols = logfile.read(out_csv)
    assert meta["end_complete"] == "False" and float(meta["planned_duration_s"]) == 20
    assert meta["end_frames"] == len(cols["t_s"]) > 0
    assert 0 < meta["end_board_seconds"] < 20 and meta["end_wall_seconds"] > 0


# ---- 3k: monitor into a pipe, --plot without a display, --decimation 0 -------------------------------------
# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_monitor_without_a_terminal_writes_a_line_per_frame(capsys, board):
    rc, out, err = run(capsys, "monitor", "--port", board.path, "--duration", 0.6, "--decimation", 2)
    assert rc == 0, err
    assert "\r" not in out
    lines = out.strip().splitlines()
    frames = int(lines[-1].split()[0])  # the summary: "N frames, dropped ..."
    assert frames > 5 and len(lines) == frames + 1
    assert all("theta" in ln for ln in lines[:-1])


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_monitor_refuses_decimation_0_and_plot_without_display(capsys, monkeypatch, board):
    rc, out, err = run(capsys, "monitor", "--port", board.path, "--decimation", 0)
    assert rc == 2 and one_line(err) and "--decimation" in err
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rc, out, err = run(capsys, "monitor", "--port", board.path, "--plot", "--duration", 1)
    assert rc == 2 and one_line(err) and "display" in err


# ---- 3l: logs load with pandas / numpy / csv, states and faults in words -----------------------------------
def frame(tick, state="RUNNING", fault="NONE", flags=0b111):
    return P.Telemetry(
        tick=tick,
        gray_raw=0b10111100,
        quad_count=40,
        x=0.002,
        xdot=0.0,
        theta=0.01,
        thetadot=0.0,
        u=1.5,
        dac_code=205,
        state=P.STATE[state],
        fault=P.FAULT[fault],
        flags=flags,
        step_us=0,
        overruns=0,
        quad_illegal=0,
        rx_errors=0,
    )


def write_log(path):
    params = {p.name: p.default for p in fd.load_params()}
    w = logfile.LogWriter(path, {"start_time": "2026-01-01T00:00:00+00:00", "tick_s": fd.TICK_S}, params)
    for i in range(5):
        w.write(frame(100 + i), i)
    w.write(frame(105, "FAULT", "ANGLE_LIMIT", 0b100), 5)
    w.close({"frames": 6, "dropped": 0, "complete": True})


def test_log_loads_with_numpy_and_csv_and_says_states_in_words(tmp_path):
    path = tmp_path / "run.csv"
    write_log(path)
    a = np.genfromtxt(path, names=True, delimiter=",", comments="#", dtype=None, encoding="utf-8")
    assert a.dtype.names[:3] == ("t_s", "tick", "seq") and set(logfile.COLUMNS) == set(a.dtype.names)
    assert list(a["tick"]) == [100, 101, 102, 103, 104, 105]
    assert list(a["state_name"]) == ["RUNNING"] * 5 + ["FAULT"] and a["fault_name"][-1] == "ANGLE_LIMIT"
    assert a["state"][-1] == P.STATE["FAULT"] and a["flag_names"][0] == "direction|drive_enabled|sensor_ok"
    f = np.genfromtxt(path, names=True, delimiter=",", comments="#")  # floats: numbers intact
    assert f["theta"][0] == pytest.approx(0.01)
    rows = list(csv.DictReader(ln for ln in io.StringIO(path.read_text()) if not ln.startswith("#")))
    assert rows[-1]["fault_name"] == "ANGLE_LIMIT" and len(rows) == 6
    text = path.read_text()
    for name, code in P.FAULT.items():  # a reader needs no protocol doc for the codes either
        assert f"{code}={name}" in text
    meta, params, cols = logfile.read(path)  # our own reader keeps working
    assert list(cols["state_name"]) == list(a["state_name"]) and meta["end_frames"] == 6


def test_log_loads_with_pandas(tmp_path):
    """docs/logs.md promises pandas reads a log as it is; pandas is in the test extra (not the bench's needs)."""
    import pandas as pd

    path = tmp_path / "run.csv"
    write_log(path)
    df = pd.read_csv(path, comment="#")
    assert list(df.columns) == list(logfile.COLUMNS) and len(df) == 6
    assert df["state_name"].iloc[-1] == "FAULT" and df["tick"].iloc[0] == 100


# ---- 3m: --native-order K in the JSON as in the text ------------------------------------------------------
@pytest.mark.parametrize("model", [pytest.param("seed001", marks=pytest.mark.slow), "seed002"])
def test_native_order_k_in_json_and_text(capsys, model):
    rc, out, _ = run(capsys, "gains", "--model", model, "--native-order", "--observer", "none")
    assert rc == 0
    lines = out.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("K in the model's own order"))
    text_k = [float(v) for v in lines[i + 1].strip(" []").split(",")]
    order = lines[i].split("(")[1].split(")")[0].split(", ")
    rc, out, _ = run(capsys, "gains", "--model", model, "--native-order", "--observer", "none", "--json")
    d = json.loads(out)
    assert d["native_state_order"] == order and d["K_native"] == pytest.approx(text_k, rel=1e-5)


# ---- 3j: params --check knows the board's rules; gains --out refuses a bad design ---------------------------
def test_params_check_applies_the_cross_parameter_rules(capsys, tmp_path):
    from host.files import paramfile

    table = fd.params_by_name()
    defaults = {n: p.default for n, p in table.items()}
    for rule in fd.load_rules():
        path = tmp_path / "bad.toml"
        lhs, rhs = table[rule.lhs], table[rule.rhs]
        step = 0 if rule.op == "LT" else 0.01
        up = math.floor(rhs.default) + 1 if lhs.is_integer else rhs.default + step
        values = {rule.lhs: up}  # lhs raised to (or past) rhs's default
        if not lhs.min <= up <= lhs.max:  # or rhs lowered to lhs's default
            values = {rule.rhs: math.ceil(lhs.default) - 1 if rhs.is_integer else lhs.default - step}
        assert not rule.holds({**defaults, **values}), rule
        path.write_text(paramfile.dumps(values))
        rc, out, err = run(capsys, "params", "--check", path)
        assert rc == 2 and one_line(err) and rule.blame in err and str(rule) in err, (rule, values, err)
    good = tmp_path / "good.toml"
    assert run(capsys, "gains", "--out", good)[0] == 0
    rc, out, err = run(capsys, "params", "--check", good)
    assert rc == 0 and "rules hold" in out


@pytest.mark.slow
def test_gains_out_refuses_an_unstable_design_unless_forced(capsys, tmp_path):
    path = tmp_path / "bad.toml"
    args = ["gains", "--method", "place", "--poles=1,2,3,4", "--out", path]  # right-half-plane poles
    rc, out, err = run(capsys, *args)
    assert rc == 2 and one_line(err) and "unstable" in err and "--force" in err and not path.exists()
    assert "saturation check" not in err  # an unstable loop is the one cause worth the line
    rc, out, err = run(capsys, *args, "--force")
    assert rc == 0 and path.exists() and "despite" in out
    # (the recommended design is written without a word: test_cli.test_gains_out_writes_valid_param_file)


def test_gains_answers_a_design_the_firmware_cannot_load_in_one_line(capsys, tmp_path):
    """Poles at -60..-90 rad/s on seed002 need k_x of about -1e8 N/m, beyond param_table.def's +-1e5: no
    traceback from the reach sweep's SET_PARAM, but the sweep skipped with the firmware's reason, and --out
    refused, also with --force (a file the board would refuse to load). A negative force noise: one line too."""
    path = tmp_path / "wild.toml"
    args = ["gains", "--method", "place", "--poles=-60,-70,-80,-90"]
    rc, out, err = run(capsys, *args)
    assert rc == 0 and "not swept (the firmware would refuse it: parameter k_x" in out
    for extra in ([], ["--force"]):
        rc, out, err = run(capsys, *args, "--out", path, *extra)
        assert rc == 2 and one_line(err) and "outside its range [-100000, 100000]" in err and not path.exists()
    rc, out, err = run(capsys, "gains", "--angle-noise", "0.0346", "--force-noise", "-1")
    assert rc == 2 and one_line(err) and "--force-noise" in err and ">= 0" in err


def test_gains_out_refuses_a_release_past_the_rail_and_points_at_a_sweep_that_ran(capsys, tmp_path):
    """0.3 rad is far past the seed-002 design's reach: the saturation check's refusal, whose advice names the
    reach sweep only as output above when the sweep ran (here --no-reach: it did not)."""
    path = tmp_path / "bad.toml"
    rc, out, err = run(capsys, "gains", "--theta0", "0.3", "--no-reach", "--out", path)
    assert rc == 2 and one_line(err) and "saturation check did not recover" in err and not path.exists()
    assert "not swept (--no-reach)" in out and "sweep above" not in err and "without --no-reach" in err


# ---- 3i: sim --link does not take over a live board's link -------------------------------------------------
def test_sim_link_refuses_a_live_link_and_replaces_a_dangling_one(capsys, tmp_path):
    from host.sim_plant import claim_link

    master, slave = os.openpty()
    try:
        live = tmp_path / "live"
        os.symlink(os.ttyname(slave), live)
        rc, out, err = run(capsys, "sim", "--link", live, "--duration", 0.1, "--lockstep")
        assert rc == 2 and one_line(err) and "live board" in err
        assert os.readlink(live) == os.ttyname(slave)  # left alone
    finally:
        os.close(master)
        os.close(slave)
    dangling = tmp_path / "dangling"
    os.symlink(str(tmp_path / "gone"), dangling)
    claim_link(str(dangling))
    assert not os.path.lexists(dangling)
    plain = tmp_path / "file"
    plain.write_text("keep me")
    with pytest.raises(OSError):
        claim_link(str(plain))
    assert plain.read_text() == "keep me"
    rc, out, err = run(capsys, "sim", "--link", dangling, "--duration", 0.1, "--lockstep")
    assert rc == 0 and not os.path.lexists(dangling)  # used, then removed on exit


# ---- 3h: the simulated hand puts the pendulum and the cart back when the board is idle again ----------------
def test_simulated_session_goes_on_after_a_stop_and_a_fall():
    from host.sim_plant import HAND_DELAY_S, SimBoard
    from test_sim_plant import FAULT, MSG, STATE, Host, rig

    board = SimBoard(rig(), theta0=0.02, x0=0.0)
    host = Host(board)
    host.run(1)
    assert host.command("CLEAR_FAULT") == MSG["ACK"]
    host.command("ZERO_CART")
    for round_ in range(2):
        assert host.command("ARM") == MSG["ACK"], round_
        host.run(100)
        assert board.snapshot().state == STATE["RUNNING"]
        if round_ == 0:
            assert host.command("STOP") == MSG["ACK"]  # a stop: the pendulum falls over
        else:
            board.push(200.0, 0.3)  # a fall: the cart ends on the rail
        host.run(int(0.5 / fd.TICK_S))
        assert board.snapshot().state == STATE["FAULT"]
        if round_ == 1:
            assert abs(board.plant.state[0]) > 0.3 or abs(board.plant.state[2]) > 0.25
        host.run(int(HAND_DELAY_S / fd.TICK_S) + 5)  # the hand puts everything back
        x, xd, th, thd = board.plant.state
        assert (x, xd, th, thd) == (0.0, 0.0, 0.02, 0.0) and board.plant.hold_theta == 0.02
        assert host.command("CLEAR_FAULT") == MSG["ACK"], round_  # no switch closed any more
        assert board.snapshot().state == STATE["IDLE"]
    assert board.hand_resets == 2
    assert host.command("ARM") == MSG["ACK"]  # and a third run starts
    host.run(100)
    assert board.snapshot().state == STATE["RUNNING"] and board.snapshot().fault == FAULT["NONE"]


def test_no_hold_means_no_hand():
    from host.sim_plant import HAND_DELAY_S, SimBoard
    from test_sim_plant import Host, rig

    board = SimBoard(rig(), theta0=0.05, hold=False)
    host = Host(board)
    host.run(int(HAND_DELAY_S / fd.TICK_S) * 3)
    assert board.hand_resets == 0 and board.plant.hold_theta is None and abs(board.plant.state[2]) > 0.3


# ---- 3g: the plot labels its limit lines and shading, shows FAULT stretches and marks pushes ----------------
@pytest.mark.slow
def test_plot_labels_limits_running_fault_and_marks(tmp_path, monkeypatch):
    import matplotlib.figure
    from host.files.plot import plot

    path = tmp_path / "run.csv"
    write_log(path)  # 5 frames RUNNING, then FAULT ANGLE_LIMIT
    seen = {}

    def capture(fig, out, **kw):
        seen["labels"] = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
        seen["title"] = fig.texts[0].get_text() if fig.texts else ""
        seen["vlines"] = sum(
            1
            for ax in fig.axes
            for ln in ax.get_lines()
            if ln.get_label() == "5 N push" or (len(set(ln.get_xdata())) == 1 and ln.get_linestyle() == ":")
        )

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", capture)
    plot(path, tmp_path / "run.png", marks=[(0.02, "5 N push")])
    labels = " | ".join(seen["labels"])
    for want in ("angle_limit", "cart_soft_limit", "u_max", "RUNNING", "FAULT ANGLE_LIMIT", "5 N push"):
        assert want in labels, (want, labels)
    assert seen["vlines"] == 3  # the mark on every axis
    plot(path, tmp_path / "run.png")
    assert "5 N push" not in " | ".join(seen["labels"]) and "INCOMPLETE" not in seen["title"]


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_unsafe_names_the_soft_limit_with_the_measured_x(capsys):
    from host.sim_plant import SimBoard

    with InProcBoard(sim=SimBoard(theta0=0.01)) as b:
        assert run(capsys, "clear", "--port", b.path)[0] == 0
        assert run(capsys, "zero", "--port", b.path)[0] == 0  # referenced at the centre
        limit = fd.params_by_name()["cart_soft_limit"].default
        x = (limit + b.sim.plant_cfg.limit_switch_at) / 2  # past the soft limit, before the switch
        b.call(lambda core: b.sim.plant.state.__setitem__(0, x))  # a person pushes the cart there
        wait_until(
            lambda: f"{b.call(lambda core: core.snapshot().x):+.3f}" == f"{x:+.3f}",
            f"the board to measure the cart at x = {x:+.3f} m",
        )
        rc, out, err = run(capsys, "arm", "--port", b.path)
        assert rc == 2 and one_line(err) and "UNSAFE" in err and "cart_soft_limit" in err
        assert f"{x:+.3f}" in err and "switch" not in err
