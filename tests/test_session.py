"""2e, host supervision: `pendulum run` (arm under a heartbeat, live view and log, disarm at the end) and
`pendulum arm --heartbeat MS`, against the firmware core driving the simulated plant on a pty. The slow test
kills the host with SIGKILL and asserts what the board did about it. No timing assertions: states are polled
with generous deadlines."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from host.firmware import corelib
from host.firmware import defs as fd
from host.files import logfile
from host.link.client import Client
from inproc_board import InProcBoard
from test_e2e import Sim
from waiting import ctrl_c_works

REPO = Path(__file__).resolve().parent.parent


def run(capsys, *argv):
    from host import bench

    rc = bench.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def ready(port: str) -> None:
    """First boot: acknowledge PARAMS_INVALID, reference the cart where it stands (the sim starts centred)."""
    with Client(port, timeout=2) as c:
        c.connect()
        if c.status().state_name == "FAULT":
            c.clear_fault()
        c.zero_cart()


def wait_state(port: str, want: str, deadline_s: float = 20.0, poll_s: float = 0.05):
    """Polls GET_STATUS until the state is `want`. Every frame feeds the board's heartbeat: to watch a
    heartbeat expire, poll_s must be longer than its timeout."""
    end = time.monotonic() + deadline_s
    with Client(port, timeout=2) as c:
        c.connect()
        while True:
            time.sleep(poll_s)
            st = c.status()
            if st.state_name == want or time.monotonic() > end:
                return st


def hand_has_reset(port: str, idle_since_tick: int, deadline_s: float = 60.0) -> None:
    """Waits, on the board's own clock, until the simulated hand has put the pendulum back: HAND_DELAY_S
    (plus a margin) of board ticks since `idle_since_tick`, a tick at which the drive was already off."""
    from host.sim_plant import HAND_DELAY_S

    want = idle_since_tick + int(round(1.5 * HAND_DELAY_S / fd.TICK_S))
    end = time.monotonic() + deadline_s
    with Client(port, timeout=2) as c:
        c.connect()
        while (tick := c.status().tick) < want:
            assert time.monotonic() < end, f"the board's clock stood at tick {tick} < {want} after {deadline_s:g} s"
            time.sleep(0.05)


@pytest.fixture
def simboard():
    from host.sim_plant import SimBoard

    with InProcBoard(sim=SimBoard(theta0=0.02), tick_s=0.005) as b:  # twice real time
        ready(b.path)
        yield b


@contextlib.contextmanager
def sim_process(tmp_path):
    """`pendulum sim` in its own process at real speed, as a user runs it (tests/test_e2e.py's ``Sim``): yields
    its pty's link and the environment for the commands run against it; SIGTERM and its end afterwards."""
    sim = Sim(tmp_path, "--theta0", "0.02", "--speed", "1").start()
    try:
        yield sim.link, dict(os.environ, PYTHONUNBUFFERED="1")
    finally:
        sim.stop()


def run_process(link, env, *args, **popen) -> subprocess.Popen:
    """`pendulum run --json` on ``link`` in its own process, as a user runs it (its live view on stdout)."""
    return subprocess.Popen(
        [sys.executable, "-m", "host", "run", "--port", str(link), "--json", *args],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )


# Real time: the heartbeat is a wall-clock contract (the host's keep-alive against the board's timeout).
def test_run_arms_logs_and_disarms_at_the_end(capsys, simboard, tmp_path):
    out = tmp_path / "run.csv"
    rc, text, err = run(
        capsys, "run", "--port", simboard.path, "--duration", "1", "--heartbeat", "400", "--out", str(out), "--json"
    )
    assert rc == 0, err
    lines = [json.loads(line) for line in text.splitlines()]
    rep = lines[-1]
    assert rep["ended"] == "duration" and rep["disarmed"] and rep["state"] == "IDLE" and rep["fault"] == "NONE"
    assert "RUNNING" in {d.get("state") for d in lines[:-1]}
    assert rep["running_s"] > 0  # the loop closed and held while supervised
    meta, params, cols = logfile.read(out)
    assert "RUNNING" in set(cols["state_name"]) and str(meta["heartbeat_ms"]) == "400"
    with Client(simboard.path, timeout=2) as c:
        c.connect()
        st = c.status()
    assert st.state_name == "IDLE" and st.heartbeat_timeout_ms == 0  # put back as it was
    assert st.telemetry_decimation == 0


# Real time: the heartbeat is a wall-clock contract (the host's keep-alive against the board's timeout).
def test_run_ends_with_a_named_fault_when_the_board_faults(capsys, simboard):
    def press_stop():  # the panel STOP, pressed once the loop runs
        end = time.monotonic() + 20
        while simboard.call(lambda core: simboard.sim.state_name()) != "RUNNING" and time.monotonic() < end:
            time.sleep(0.02)
        time.sleep(0.3)
        simboard.call(lambda core: setattr(simboard.sim, "switches", corelib.IN_BTN_STOP))

    threading.Thread(target=press_stop, daemon=True).start()
    rc, text, err = run(capsys, "run", "--port", simboard.path, "--duration", "20", "--json")
    simboard.call(lambda core: setattr(simboard.sim, "switches", 0))
    assert rc == 2 and "STOP_REQUESTED" in err and "pendulum clear" in err
    rep = json.loads(text.splitlines()[-1])
    assert rep["ended"] == "fault" and rep["fault"] == "STOP_REQUESTED" and rep["state"] == "FAULT"


# Real time: the heartbeat is a wall-clock contract (the host's keep-alive against the board's timeout).
def test_ctrl_c_ends_the_session_and_disarms(simboard):
    """Ctrl-C (KeyboardInterrupt) while RUNNING: the session ends normally, disarmed, heartbeat as before."""
    from host.procedures import supervise

    def on_frame(t, stats, elapsed):
        if t.state_name == "RUNNING" and stats.received > 50:
            raise KeyboardInterrupt

    with Client(simboard.path, timeout=2) as c:
        c.connect()
        rep = supervise.run(c, None, heartbeat_ms=300, duration=20, on_frame=on_frame)
        st = c.status()
    assert rep["ended"] == "interrupted" and rep["disarmed"] and rep["state"] == "IDLE"
    assert st.state_name == "IDLE" and st.heartbeat_timeout_ms == 0 and st.telemetry_decimation == 0


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_run_refuses_a_board_in_fault_without_arming(capsys):
    from host.sim_plant import SimBoard

    with InProcBoard(sim=SimBoard()) as b:  # blank EEPROM: FAULT PARAMS_INVALID
        rc, _, err = run(capsys, "run", "--port", b.path, "--duration", "1")
        assert rc == 2 and "PARAMS_INVALID" in err and "pendulum clear" in err
        assert b.call(lambda core: b.sim.state_name()) == "FAULT"


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_run_refuses_an_unreferenced_cart_with_the_next_step(capsys):
    from host.sim_plant import SimBoard

    with InProcBoard(sim=SimBoard()) as b:
        with Client(b.path, timeout=2) as c:
            c.connect()
            c.clear_fault()  # IDLE, but the cart never zeroed nor homed
        rc, _, err = run(capsys, "run", "--port", b.path, "--duration", "1")
        assert rc == 2 and "REFERENCED" in err and ("pendulum zero" in err or "pendulum home" in err)
        with Client(b.path, timeout=2) as c:
            c.connect()
            st = c.status()
        assert st.state_name == "IDLE" and st.heartbeat_timeout_ms == 0 and st.telemetry_decimation == 0


def test_run_heartbeat_out_of_range_is_one_line(capsys):
    rc, _, err = run(capsys, "run", "--port", "loop://", "--heartbeat", "10")
    assert rc == 2 and "--heartbeat" in err and "50" in err


# Real time: the heartbeat is a wall-clock contract (the host's keep-alive against the board's timeout).
def test_arm_with_heartbeat_faults_when_nobody_feeds_it(capsys, simboard):
    rc, _, err = run(capsys, "arm", "--port", simboard.path, "--heartbeat", "200")
    assert rc == 0, err
    st = wait_state(simboard.path, "FAULT", poll_s=1.0)  # this process says nothing for 1 s at a time
    assert st.state_name == "FAULT" and st.fault_name == "HEARTBEAT" and st.heartbeat_timeout_ms == 200
    assert not st.flags & 0b10  # drive_enabled off


# Real time: the heartbeat is a wall-clock contract (the host's keep-alive against the board's timeout).
@pytest.mark.slow
def test_arm_heartbeat_then_log_keeps_it_fed_and_the_board_faults_after(capsys, simboard, tmp_path):
    """The documented pair: `arm --heartbeat MS` then `pendulum log` -- the log keeps the heartbeat fed while
    it runs (the loop stays RUNNING), and once it ends the board latches FAULT HEARTBEAT."""
    rc, _, err = run(capsys, "arm", "--port", simboard.path, "--heartbeat", "1000")
    assert rc == 0, err
    rc, _, err = run(capsys, "log", "--port", simboard.path, "--duration", "3", "--out", str(tmp_path / "r.csv"))
    assert rc in (0, 1), err
    from host.files import logfile as lf

    _, _, cols = lf.read(tmp_path / "r.csv")
    assert set(cols["state_name"][-50:]) == {"RUNNING"}  # still balancing at the log's end: fed throughout
    st = wait_state(simboard.path, "FAULT", poll_s=1.5)
    assert st.fault_name == "HEARTBEAT" and not st.flags & 0b10


# Real time: the command opens its port by path, and only a board ticking on its own clock can sit behind a pty.
def test_plain_arm_leaves_the_heartbeat_alone(capsys, simboard):
    rc, _, err = run(capsys, "arm", "--port", simboard.path)
    assert rc == 0, err
    with Client(simboard.path, timeout=2) as c:
        c.connect()
        assert c.status().heartbeat_timeout_ms == 0
        c.disarm()


# Real time: the heartbeat is a wall-clock contract (the host's keep-alive against the board's timeout).
@pytest.mark.slow
def test_sigkill_of_the_host_leaves_the_drive_off(tmp_path):
    """`pendulum run` in its own process, killed with SIGKILL while RUNNING: the board latches FAULT
    HEARTBEAT and the drive is off (the delay is measured by benchmarks/heartbeat_kill.py, not here)."""
    host = None
    with sim_process(tmp_path) as (link, env):
        try:
            ready(str(link))
            host = run_process(link, env, "--heartbeat", "300")
            running = 0
            for line in host.stdout:  # the live view, one JSON line per state change / 0.5 s
                if json.loads(line).get("state") == "RUNNING":
                    running += 1
                    if running >= 3:  # balancing for a second or so
                        break
            assert running >= 3, host.stderr.read()
            host.send_signal(signal.SIGKILL)
            host.wait(timeout=10)
            st = wait_state(str(link), "FAULT", poll_s=1.0)
            assert st.state_name == "FAULT" and st.fault_name == "HEARTBEAT"
            assert not st.flags & 0b10  # drive_enabled off
            with Client(str(link), timeout=2) as c:  # and the plant coasts: DAC code 0, enable off
                c.connect()
                c.telemetry(1)
                t = next(c.telemetry_frames(count=1))
                assert t.dac_code == 0 and not t.flags & 0b10 and t.state_name == "FAULT"
                c.telemetry(0)
        finally:
            if host is not None and host.poll() is None:
                host.kill()


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
@pytest.mark.slow
def test_sigint_and_sigterm_end_the_run_disarmed(tmp_path):
    """Ctrl-C (SIGINT) and SIGTERM to `pendulum run` in its own process: exit 0, the board IDLE (disarmed)."""
    with sim_process(tmp_path) as (link, env):
        st = None  # the previous run's final status (from the 2nd run on)
        for n, sig in enumerate((signal.SIGINT, signal.SIGTERM)):
            if n:  # the simulated hand puts the pendulum back once the
                hand_has_reset(str(link), st.tick)  # drive has been off for HAND_DELAY_S of board time
            ready(str(link))
            # a long heartbeat: a busy test machine must not stall the host into FAULT HEARTBEAT here
            host = run_process(link, env, "--heartbeat", "5000", preexec_fn=ctrl_c_works)
            seen = False
            for line in host.stdout:
                if json.loads(line).get("state") == "RUNNING":
                    seen = True
                    break
            assert seen, host.communicate(timeout=20)[1]
            host.send_signal(sig)
            out, err = host.communicate(timeout=20)
            assert host.returncode == 0, err
            rep = json.loads(out.strip().splitlines()[-1])
            assert rep["ended"] == "interrupted" and rep["state"] == "IDLE" and rep["disarmed"], rep
            st = wait_state(str(link), "IDLE", deadline_s=5)
            assert st.state_name == "IDLE" and st.heartbeat_timeout_ms == 0
