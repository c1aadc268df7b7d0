"""4, end to end with real processes: `pendulum sim --panel` on a miswired rig (the person's hands are lines on
its stdin), `pendulum calibrate` in another process on its pty, and a driver (this test) that reads the
prompts and does at the simulated rig what each one asks, answering from the rig's true state (`where`),
never from the board. Then `pendulum run` shows the loop holding with the calibration. Slow: real time."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from host.firmware import defs as fd
from host.files import paramfile
from host.link.client import Client

REPO = Path(__file__).resolve().parent.parent
RPC = fd.params_by_name()["theta_rad_per_count"].default
ZERO = fd.params_by_name()["theta_zero_code"].default


class Rig:
    def __init__(self, proc):
        self.p = proc

    def do(self, *commands: str) -> None:
        for c in commands:
            self.p.stdin.write(c + "\n")
        self.p.stdin.flush()

    def x(self) -> float:
        self.do("where")
        while True:
            line = self.p.stdout.readline()
            assert line, "pendulum sim ended"
            if line.startswith("where "):
                return float(dict(kv.split("=") for kv in line.split()[1:])["x"])


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
@pytest.mark.slow
def test_calibrate_against_a_miswired_pendulum_sim_through_its_panel(tmp_path):
    link = tmp_path / "board.pty"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "host",
            "sim",
            "--link",
            str(link),
            "--panel",
            "--speed",
            "2",
            "--theta0",
            "0",
            "--noise",
            str(RPC),
            "--invert-direction",
            "--invert-cart",
            "--zero-code-offset",
            "5",
        ],
        cwd=REPO,
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    cal = None
    try:
        deadline = time.monotonic() + 30
        while not link.exists():
            assert sim.poll() is None and time.monotonic() < deadline, "pendulum sim did not start"
            time.sleep(0.05)
        rig = Rig(sim)
        with Client(str(link), timeout=2) as c:
            c.connect()
            c.clear_fault()  # first boot: blank EEPROM
        out = tmp_path / "cal.toml"
        cal = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "host",
                "calibrate",
                "--port",
                str(link),
                "--switch-distance",
                "0.9",
                "--out",
                str(out),
            ],
            cwd=REPO,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

        def enter(text: str = "") -> None:
            cal.stdin.write(text + "\n")
            cal.stdin.flush()

        x0 = 0.0
        steps = []
        for line in cal.stdout:
            if not line.startswith("["):
                continue
            steps.append(line.strip())
            if "Hold the pendulum upright" in line:
                rig.do("hold 0")
                enter()
            elif "Tilt the pendulum towards +x" in line:
                rig.do("hold 0.06")
                enter()
            elif "The next step jogs the cart" in line:
                rig.do("hold 0", "cart 0")
                enter()
            elif "until the host says release" in line:
                x0 = rig.x()
                rig.do("jog+")
            elif "Release the jog button" in line:
                rig.do("release")
            elif "Did the cart move towards +x" in line:
                enter("y" if rig.x() > x0 else "n")
            elif "jog -x button until the cart stops" in line:
                rig.do("jog-")
            elif "Now hold the panel's jog +x button" in line:
                rig.do("release", "jog+")  # let go of jog -x first (both held is no jog)
            elif "Move the cart to the middle" in line:
                rig.do("release", "cart 0")
            else:
                pytest.fail(f"unexpected prompt: {line}")
        cal.wait(timeout=30)
        assert cal.returncode == 0, cal.stderr.read() + "\n" + "\n".join(steps)
        v = paramfile.read(out)
        assert v["dir_invert"] == 1 and v["x_invert"] == 1 and v["theta_invert"] == 0
        assert abs(v["theta_zero_code"] - (ZERO + 5)) < 0.3
        assert v["x_m_per_count"] == pytest.approx(fd.params_by_name()["x_m_per_count"].default, rel=0.02)

        rig.do("hold 0.02")  # and with it the loop holds
        r = subprocess.run(
            [sys.executable, "-m", "host", "run", "--port", str(link), "--duration", "4", "--json"],
            cwd=REPO,
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0, r.stderr
        rep = json.loads(r.stdout.strip().splitlines()[-1])
        assert rep["ended"] == "duration" and rep["fault"] == "NONE" and rep["running_s"] > 0
    finally:
        if cal is not None and cal.poll() is None:
            cal.kill()
        sim.send_signal(signal.SIGTERM)
        sim.communicate(timeout=20)
