"""End to end with real processes and a real pty: `pendulum sim` in one process (the firmware's own
core inside), the `pendulum` CLI in others, talking over the pseudo-terminal as they would over USB."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from host.firmware import defs as fd
from host.link.client import Client
from waiting import wait_until

REPO = Path(__file__).resolve().parent.parent
SPEED = 4.0  # the simulated board runs at 4x real time; the bench counts board time (log --duration)


def pendulum(*args: str, check: bool = True, timeout: float = 120) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "host", *args], cwd=REPO, capture_output=True, text=True, timeout=timeout)
    if check:
        assert r.returncode == 0, f"pendulum {' '.join(args)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    return r


class Sim:
    def __init__(self, tmp: Path, *extra: str):
        self.link = tmp / "board.pty"
        self.eeprom = tmp / "board.eeprom"
        self.extra = extra
        self.proc = None

    def start(self) -> "Sim":
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "host",
                "sim",
                "--link",
                str(self.link),
                "--eeprom",
                str(self.eeprom),
                "--speed",
                str(SPEED),
                *self.extra,
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        deadline = time.monotonic() + 30
        while not self.link.exists():
            assert self.proc.poll() is None, self.proc.stderr.read()
            assert time.monotonic() < deadline, "pendulum sim did not create its link"
            time.sleep(0.05)
        return self

    def stop(self) -> str:
        self.proc.send_signal(signal.SIGTERM)
        _, err = self.proc.communicate(timeout=20)
        assert not self.link.exists(), "the link outlived the simulator"
        return err

    @property
    def port(self) -> str:
        return str(self.link)


@pytest.fixture
def sim(tmp_path):
    s = Sim(tmp_path, "--theta0", "0.02").start()
    yield s
    if s.proc.poll() is None:
        s.stop()


def read_log(path: Path) -> list[dict]:
    rows = [line for line in path.read_text().splitlines() if line and not line.startswith("#")]
    return list(csv.DictReader(rows))


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
def test_design_flash_arm_log_on_the_simulated_board(sim, tmp_path):
    gains = tmp_path / "gains.toml"
    pendulum("gains", "--out", str(gains))
    info = json.loads(pendulum("hello", "--port", sim.port, "--json").stdout)
    assert info["fault"] == "PARAMS_INVALID"  # a blank EEPROM: defaults loaded and reported
    pendulum("clear", "--port", sim.port)
    pendulum("flash", "--port", sim.port, str(gains), "--save")
    pendulum("zero", "--port", sim.port)  # the simulated cart starts at the centre
    pendulum("arm", "--port", sim.port)
    log = tmp_path / "run.csv"
    rep = json.loads(pendulum("log", "--port", sim.port, "--duration", "4", "--out", str(log), "--json").stdout)
    assert rep["dropped"] == 0 and rep["corrupted"] == 0
    rows = read_log(log)
    assert len(rows) == 4 * 100  # --duration is board time (4 s of ticks), whatever the board's speed
    assert {int(r["state"]) for r in rows} == {fd.codes("STATE")["RUNNING"]}
    # the rig's limits: +-20.3 deg of pendulum, +-0.46 m of rail
    assert max(abs(float(r["theta"])) for r in rows) < 0.354
    assert max(abs(float(r["x"])) for r in rows) < 0.46
    status = json.loads(pendulum("status", "--port", sim.port, "--json").stdout)
    assert status["state"] == "RUNNING"
    png = tmp_path / "run.png"
    pendulum("plot", str(log), "--out", str(png))
    assert png.stat().st_size > 10_000
    pendulum("stop", "--port", sim.port)
    sim.stop()

    # the saved design survives a restart of the simulated board
    again = Sim(tmp_path).start()
    try:
        info = json.loads(pendulum("hello", "--port", again.port, "--json").stdout)
        assert info["fault"] == "NONE" and not info["params_defaulted"]
    finally:
        again.stop()


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
def test_push_beyond_recovery_latches_a_fault_with_the_drive_off(tmp_path):
    push_at = 40.0  # simulated seconds: 10 s of wall time at 4x, well after clear and arm
    sim = Sim(tmp_path, "--theta0", "0.0", "--push", f"{push_at}:300:0.3").start()
    try:
        pendulum("clear", "--port", sim.port)
        pendulum("zero", "--port", sim.port)
        pendulum("arm", "--port", sim.port)
        with Client(sim.port) as c:
            c.hello()
            before = c.status()
            assert before.state_name in ("ARMED", "RUNNING") and before.tick * 0.01 < push_at, "armed too late"
        deadline = time.monotonic() + 60
        while True:
            status = json.loads(pendulum("status", "--port", sim.port, "--json").stdout)
            if status["state"] == "FAULT" or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert status["state"] == "FAULT"
        assert status["fault"] in ("ANGLE_LIMIT", "CART_LIMIT", "LIMIT_SWITCH")
        with Client(sim.port) as c:
            c.hello()
            c.telemetry(1)
            t = next(iter(c.telemetry_frames(count=1)))
            assert t.dac_code == 0 and t.u == 0.0
    finally:
        sim.stop()


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
def test_garbage_on_the_line_is_counted_and_control_goes_on(sim):
    with Client(sim.port) as c:
        c.hello(check=True)
        c.clear_fault()
        c.zero_cart()
        c.arm()
        wait_until(lambda: c.status().state_name != "ARMED", "the board to leave ARMED (the loop closing)")
        assert c.status().state_name == "RUNNING"
        before = c.status()
        # a truncated frame, random bytes, a frame with a bad CRC, an oversized run of bytes
        c.write_raw(b"\x05\x01\x02\x00")
        c.write_raw(bytes(range(1, 200)) + b"\x00")
        c.write_raw(b"\x06\x0d\x07\x99\x99\x99\x00")
        c.write_raw(b"\x11" * 300 + b"\x00")
        errors = lambda s: s.rx_crc_errors + s.rx_cobs_errors + s.rx_overflows + s.rx_too_short  # noqa: E731
        counted = lambda st: st if errors(st) >= errors(before) + 3 else None  # noqa: E731
        after = wait_until(lambda: counted(c.status()), "the board to count the garbage as receive errors")
        assert after.state_name == "RUNNING" and after.fault_name == "NONE"
        assert errors(after) >= errors(before) + 3
        assert after.overruns == 0
        c.telemetry(1)
        frames = list(c.telemetry_frames(count=50))
        assert len(frames) == 50 and all(f.state_name == "RUNNING" for f in frames)


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
def test_corrupt_eeprom_file_boots_with_defaults_and_the_fault_flag(tmp_path):
    sim = Sim(tmp_path).start()
    pendulum("clear", "--port", sim.port)
    with Client(sim.port) as c:
        c.hello()
        c.set_params({"capture_ticks": 42})
        c.save()
    sim.stop()
    image = bytearray(sim.eeprom.read_bytes())
    image[10] ^= 0xFF  # a value byte in the first slot ...
    image[512 + 10] ^= 0xFF  # ... and in the second
    sim.eeprom.write_bytes(bytes(image))
    again = Sim(tmp_path).start()
    try:
        info = json.loads(pendulum("hello", "--port", again.port, "--json").stdout)
        assert info["params_defaulted"] and info["fault"] == "PARAMS_INVALID"
        with Client(again.port) as c:
            c.hello()
            assert c.get_param("capture_ticks") == 20  # the table's default
    finally:
        again.stop()


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
def test_flash_with_one_value_out_of_range_applies_nothing(sim, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("k_x = -5.0\nk_theta = -150.0\nangle_limit = 0.9\n")  # angle_limit max is 0.354
    r = pendulum("flash", "--port", sim.port, str(bad), check=False)
    assert r.returncode == 2 and "angle_limit" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    with Client(sim.port) as c:
        c.hello()
        assert c.get_param("k_x") == pytest.approx(-62.24862)
        assert c.get_param("angle_limit") == pytest.approx(0.30)
