"""`pendulum serve` end to end, as a user runs it: `pendulum sim` and `pendulum serve` in their own processes,
the other commands in theirs, given the same --port as without a server.

# Real time: real processes on a real pty (the server's whole job is to own one).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from host.files import logfile
from test_e2e import REPO, Sim, pendulum
from waiting import ctrl_c_works, wait_until

pytestmark = pytest.mark.slow


class Server:
    def __init__(self, port: str, tmp: Path):
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "host",
                "serve",
                "--port",
                port,
                "--http-port",
                "0",
                "--json",
                "--log-dir",
                str(tmp / "logs"),
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        line = self.proc.stdout.readline()
        assert line, "pendulum serve did not start: " + self.proc.stderr.read()
        self.rec = json.loads(line)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.communicate(timeout=20)


@pytest.fixture
def served(tmp_path):
    sim = Sim(tmp_path, "--theta0", "0.01").start()
    srv = Server(sim.port, tmp_path)
    yield sim, srv
    srv.stop()
    if sim.proc.poll() is None:
        sim.stop()


def _arm(port: str) -> None:
    pendulum("clear", "--port", port, check=False)
    pendulum("zero", "--port", port)
    pendulum("arm", "--port", port)


def test_a_log_records_the_commands_of_others_and_names_the_fault(served, tmp_path):
    sim, srv = served
    port = sim.port
    _arm(port)
    out = tmp_path / "run.csv"
    log = subprocess.Popen(
        [sys.executable, "-m", "host", "log", "--port", port, "--duration", "30", "--out", str(out), "--no-progress"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_until(lambda: out.exists() and out.stat().st_size > 2000, timeout=30, what="the log to start")
    # while the log holds the board (through the server), another command changes a LIVE gain, then stops
    r = pendulum("set", "--port", port, "k_x=-58")
    assert "-58" in r.stdout
    pendulum("stop", "--port", port)
    stdout, stderr = log.communicate(timeout=60)
    assert log.returncode == 2, (stdout, stderr)
    assert "FAULT STOP_REQUESTED" in stderr and "during the log" in stderr
    meta, params, cols = logfile.read(out)
    events = meta["events"]
    sets = [e for e in events if e.get("command") == "SET_PARAM"]
    assert len(sets) == 1 and sets[0]["changes"]["k_x"][1] == -58.0
    assert sets[0]["changes"]["k_x"][0] == pytest.approx(params["k_x"], rel=1e-6)  # the old value, as logged
    assert "pendulum set" in sets[0]["source"]
    stops = [e for e in events if e.get("command") == "STOP"]
    states = [e for e in events if e["kind"] == "state"]
    assert stops and states and states[-1]["state"] == "FAULT" and states[-1]["fault"] == "STOP_REQUESTED"
    # stamped on the board's tick, in order, and the rows after the SET are the new gain's
    ticks = [e["tick"] for e in events]
    assert ticks == sorted(ticks)
    assert cols["tick"][0] <= sets[0]["tick"] <= stops[0]["tick"] <= cols["tick"][-1]
    # the plot reads past the events and marks them
    pendulum("plot", str(out))
    assert out.with_suffix(".png").stat().st_size > 10_000


def test_ctrl_c_on_a_log_says_the_board_still_runs(served, tmp_path):
    sim, srv = served
    _arm(sim.port)
    out = tmp_path / "run.csv"
    log = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "host",
            "log",
            "--port",
            sim.port,
            "--duration",
            "60",
            "--out",
            str(out),
            "--no-progress",
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=ctrl_c_works,
    )
    wait_until(lambda: out.exists() and out.stat().st_size > 2000, timeout=30, what="the log to start")
    log.send_signal(signal.SIGINT)
    _, stderr = log.communicate(timeout=30)
    assert log.returncode == 130
    assert "still RUNNING" in stderr and "pendulum stop" in stderr
    st = json.loads(pendulum("status", "--port", sim.port, "--json").stdout)
    assert st["state"] == "RUNNING"
    pendulum("stop", "--port", sim.port)


def test_the_board_faults_heartbeat_when_the_server_is_killed(tmp_path):
    # at real speed: a heartbeat is wall-clock on the host's side and board time on the board's
    sim = Sim(tmp_path, "--theta0", "0.01", "--speed", "1").start()
    srv = Server(sim.port, tmp_path)
    try:
        _heartbeat_after_kill(sim, srv)
    finally:
        srv.stop()
        if sim.proc.poll() is None:
            sim.stop()


def _heartbeat_after_kill(sim, srv):
    pendulum("clear", "--port", sim.port, check=False)
    pendulum("zero", "--port", sim.port)
    # a supervised run through the server: its HEARTBEAT frames reach the board through the server
    run = subprocess.Popen(
        [sys.executable, "-m", "host", "run", "--port", sim.port, "--heartbeat", "300", "--duration", "60"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_until(
        lambda: json.loads(pendulum("status", "--port", sim.port, "--json").stdout)["state"] == "RUNNING",
        timeout=30,
        what="the run to start",
    )
    srv.proc.send_signal(signal.SIGKILL)
    srv.proc.wait(10)
    run.communicate(timeout=30)
    assert run.returncode != 0  # the run lost its board: it says so
    # the server is gone: the port is free again, the same command opens it directly
    seen: list = []

    def heartbeat_fault() -> bool:
        r = pendulum("status", "--port", sim.port, "--json", check=False)
        seen[:] = [r.returncode, r.stdout, r.stderr[-300:]]
        return r.returncode == 0 and json.loads(r.stdout)["fault"] == "HEARTBEAT"

    # every valid frame counts as a heartbeat (protocol.md), a status poll's too: poll far apart
    # (1 s against the 300 ms timeout) so the polls themselves do not keep the board supervised
    try:
        wait_until(heartbeat_fault, timeout=20, what="FAULT HEARTBEAT", poll_s=1.0)
    except AssertionError as e:  # what the board said last, for the reader of a failure
        raise AssertionError(f"{e}; the last status: {seen}") from None


def test_only_one_server_per_port(served, tmp_path):
    sim, srv = served
    r = subprocess.run(
        [sys.executable, "-m", "host", "serve", "--port", sim.port, "--http-port", "0"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2 and "already owned" in r.stderr


def test_the_server_survives_the_board_going_away_and_coming_back(served, tmp_path):
    sim, srv = served
    pendulum("status", "--port", sim.port)
    sim.stop()  # the board is gone (a pulled cable, a reset)
    r = pendulum("status", "--port", sim.port, check=False, timeout=30)
    assert r.returncode == 2  # nothing answers; the server is still there
    assert srv.proc.poll() is None
    again = Sim(tmp_path, "--theta0", "0.01").start()  # the same link again: the server reopens it by itself
    try:
        wait_until(
            lambda: pendulum("status", "--port", sim.port, check=False).returncode == 0,
            timeout=30,
            what="the server to reconnect",
        )
        from host.link.server_port import ControlConnection

        info = ControlConnection(srv.rec).request("info")
        assert info["connected"] and info["port"] == sim.port
    finally:
        srv.stop()
        again.stop()


def test_a_log_that_cannot_be_plotted_gets_the_plots_reason(served, tmp_path):
    import urllib.error
    import urllib.request

    _, srv = served
    (tmp_path / "logs").mkdir(exist_ok=True)
    (tmp_path / "logs" / "bad.csv").write_text("not,a,log\n1,2,3\n")
    req = urllib.request.Request(
        srv.rec["http"].rstrip("/") + "/api/logs/bad.csv/plot.png", headers={"X-Pendulum-Token": srv.rec["token"]}
    )
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=60)
    assert e.value.code == 422
    said = json.loads(e.value.read())["error"]
    assert said.startswith("the log's plot failed: ") and "missing" in said and "Traceback" not in said
    # a log that is not there: the API's JSON refusal too
    req = urllib.request.Request(
        srv.rec["http"].rstrip("/") + "/api/logs/nothing.csv", headers={"X-Pendulum-Token": srv.rec["token"]}
    )
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=60)
    assert e.value.code == 404 and "no log 'nothing.csv'" in json.loads(e.value.read())["error"]
