"""``pendulum demo``: the whole bench story with no rig attached.

Design the recommended gains for the rig model, start the simulated board (a separate
``pendulum sim`` process on a pseudo-terminal, the firmware's own core inside), flash the design
and read it back, arm, log telemetry, stop, plot, and summarise — the same steps, through the same
serial protocol, that a lab session runs on the real rig.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from host.errors import BoardError, UserError
from host.model.catalog import load_model


def register(sub, shared) -> None:
    p = sub.add_parser(
        "demo", parents=[shared], formatter_class=argparse.RawDescriptionHelpFormatter,
        help="the whole story on the simulated board: design, flash, arm, log, stop, plot",
        description=__doc__.split("\n\n")[1].replace("\n", " "),
        epilog="writes into --out-dir: gains.toml (the design), run.csv (the log), run.png (the plot),\n"
               "board.eeprom (the simulated board's EEPROM). Takes about --duration seconds plus a few.")
    p.add_argument("--model", default="seed002", help="plant and design model (default seed002, the rig)")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of logging (default 20)")
    p.add_argument("--theta0", type=float, default=0.03, help="angle the pendulum is held at before the loop closes [rad]")
    p.add_argument("--push", default="8:5:0.1", metavar="AT:FORCE:DURATION",
                   help="a disturbance on the cart during the log (default 8:5:0.1, i.e. 5 N for 0.1 s at t = 8 s "
                        "of simulated time; 'none' for none)")
    p.add_argument("--out-dir", type=Path, default=Path("build/demo"), help="where to write (default build/demo)")
    p.set_defaults(handler=cmd_demo)


def _step(text: str) -> None:
    print(f"==> {text}", flush=True)


def _start_sim(model: str, link: Path, eeprom: Path, theta0: float, push: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "host", "sim", "--model", model, "--link", str(link),
           "--eeprom", str(eeprom), "--theta0", str(theta0)]
    if push != "none":
        cmd += ["--push", push]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    repo = Path(__file__).resolve().parent.parent
    proc = subprocess.Popen(cmd, cwd=repo, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    while not link.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            out = proc.stdout.read() if proc.stdout else ""
            proc.kill()
            raise RuntimeError(f"the simulated board did not start:\n{out}")
        time.sleep(0.05)
    return proc


def cmd_demo(args) -> int:
    from host.gains import design, firmware_params
    from host.link import paramfile
    from host.link.client import Client
    from host.link.plot import plot
    from host.link.session import flash, record

    out = args.out_dir
    out.mkdir(parents=True, exist_ok=True)
    link, eeprom = out / "board.pty", out / "board.eeprom"
    for stale in (link, eeprom):
        if stale.is_symlink() or stale.exists():
            stale.unlink()

    _step(f"designing the default controller for {args.model} (discrete LQR at 10 ms + Kalman observer)")
    model = load_model(args.model)
    d = design(model)
    values = firmware_params(d)
    gains_file = out / "gains.toml"
    paramfile.write(gains_file, values, [f"pendulum demo: default design for {args.model}"])
    print(f"    K = [{', '.join(f'{k:.4g}' for k in d.K[0])}]  (x, xdot, theta, thetadot; u = -K x) -> {gains_file}")

    _step("starting the simulated board (the firmware core, compiled natively, on a pty)")
    sim = _start_sim(args.model, link, eeprom, args.theta0, args.push)
    try:
        with Client(str(link)) as c:
            info = c.hello(attempts=3)
            print(f"    firmware {info.firmware_version}, protocol {info.protocol_version}, "
                  f"parameter table 0x{info.param_table_hash:04X}; state {info.state_name}, fault {info.fault_name}")
            if info.state_name == "FAULT":
                _step(f"acknowledging the boot fault {info.fault_name} (blank EEPROM: defaults loaded)")
                c.clear_fault()
            _step(f"flashing {len(values)} parameters, reading every one back, saving to EEPROM")
            rep = flash(c, values, save=True)
            print(f"    {rep['written']} parameters in {rep['frames']} frames, all identical on read-back")
            _step(f"arming: the simulated hand holds the pendulum at {args.theta0} rad until the loop closes")
            c.arm()
            deadline = time.monotonic() + 5
            while c.status().state_name != "RUNNING":
                if time.monotonic() > deadline:
                    raise UserError(f"the board did not reach RUNNING (state {c.status().state_name})")
                time.sleep(0.05)
            _step(f"logging {args.duration:g} s of telemetry at 100 Hz")
            csv = out / "run.csv"
            log = record(c, str(csv), args.duration, 1)
            status = c.status()
            _step("stopping (emergency stop: drive off, fault latched for acknowledgement)")
            c.stop()
    except BoardError as e:
        raise UserError(str(e)) from None
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
    _step("plotting")
    png = plot(csv, out / "run.png")
    stayed = status.state_name == "RUNNING"
    print()
    print(f"Summary: the default design for {args.model} held the pendulum for {log['board_seconds']:.1f} s of board "
          f"time{' through a ' + args.push.split(':')[1] + ' N push' if args.push != 'none' else ''}"
          f" ({'still RUNNING at the end' if stayed else 'state ' + status.state_name + ', fault ' + status.fault_name}). "
          f"Peak |theta| {log['peak_abs_theta']:.4f} rad ({log['peak_abs_theta'] * 57.29578:.2f} deg), "
          f"peak |x| {log['peak_abs_x']:.3f} m (rail +-0.46 m); {log['frames']} telemetry frames, "
          f"{log['dropped']} dropped, {log['corrupted']} corrupted. Log {csv}, plot {png}, design {gains_file}.")
    return 0 if stayed and log["dropped"] == 0 else 1
