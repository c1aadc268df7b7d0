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
import tempfile
import time
from pathlib import Path

from host.cli.common import writable
from host.errors import BoardError, UserError
from host.firmware import IS_CHECKOUT, REPO_ROOT


def register(sub, shared) -> None:
    p = sub.add_parser(
        "demo",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="the whole story on the simulated board: design, flash, arm, log, stop, plot",
        description=__doc__.split("\n\n")[1].replace("\n", " "),
        epilog="writes into --out-dir (relative to the current directory; any directory works): gains.toml (the\n"
        "design), run.csv (the log), run.png (the plot, the push marked), board.eeprom (the simulated\n"
        "board's EEPROM). Takes about --duration seconds plus a few. The summary names the push only when\n"
        "it fell inside the log. A simulated board that does not come up within 30 s is a one-line error\n"
        "(and is stopped); the board is always stopped at the end. Exit 0 when the pendulum was still\n"
        "balanced at the end with no frame dropped, 1 otherwise, 2 on an error.",
    )
    p.add_argument("--model", default="seed002", help="plant and design model (default seed002, the rig)")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of logging (default 20)")
    p.add_argument(
        "--theta0", type=float, default=0.03, help="angle the pendulum is held at before the loop closes [rad]"
    )
    p.add_argument(
        "--push",
        default="8:5:0.1",
        metavar="AT:FORCE:DURATION",
        help="a disturbance on the cart during the log (default 8:5:0.1, i.e. 5 N for 0.1 s at t = 8 s "
        "of simulated time; 'none' for none)",
    )
    p.add_argument("--out-dir", type=Path, default=Path("build/demo"), help="where to write (default build/demo)")
    p.set_defaults(handler=cmd_demo)


def _step(text: str) -> None:
    print(f"==> {text}", flush=True)


START_TIMEOUT = 30.0  # seconds for the simulated board to come up (it may compile the core first)


def _start_sim(
    model: str, link: Path, eeprom: Path, theta0: float, push: str, timeout: float = START_TIMEOUT
) -> subprocess.Popen:
    """Starts ``pendulum sim`` and waits (at most ``timeout``) for its link; a board that does not come up
    is killed and reported in one line. Paths are made absolute, so any working directory works."""
    link, eeprom = Path(link).absolute(), Path(eeprom).absolute()
    cmd = [
        sys.executable,
        "-m",
        "host",
        "sim",
        "--model",
        model,
        "--link",
        str(link),
        "--eeprom",
        str(eeprom),
        "--theta0",
        str(theta0),
    ]
    if push != "none":
        cmd += ["--push", push]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    repo = REPO_ROOT if IS_CHECKOUT else None  # an installed package needs neither cwd nor PYTHONPATH
    if repo is not None:
        env["PYTHONPATH"] = str(repo) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    log = tempfile.TemporaryFile(mode="w+")  # never a pipe: nothing can block on reading it
    proc = subprocess.Popen(
        cmd, cwd=repo, env=env, stdout=log, stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL
    )
    deadline = time.monotonic() + timeout
    try:
        _wait_for_link(proc, link, log, cmd, deadline, timeout)
    except BaseException:  # Ctrl-C while waiting included: no board left behind
        _stop_sim(proc)
        raise
    proc.output = log  # type: ignore[attr-defined]  # the board's log file object lives as long as its process
    return proc


def _wait_for_link(proc, link: Path, log, cmd: list, deadline: float, timeout: float) -> None:
    while not link.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            why = f"exited with status {proc.returncode}" if proc.poll() is not None else f"not up after {timeout:g} s"
            _stop_sim(proc)
            log.seek(0)
            lines = [ln.strip() for ln in log.read().splitlines() if ln.strip()]
            log.close()
            raise BoardError(
                f"the simulated board did not start ({why})"
                + (f": {lines[-1]}" if lines else "")
                + f"; try it alone: pendulum {' '.join(cmd[3:])}"
            )
        time.sleep(0.05)


def _stop_sim(proc: subprocess.Popen) -> None:
    """SIGTERM (the board removes its link, as on Ctrl-C; SIGINT would be ignored by a board started from a
    background job), then kill if it does not end; never leaves it running."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    out = getattr(proc, "output", None)
    if out is not None:
        out.close()


def _push_inside(push: str, log_path: Path) -> tuple[float, float] | None:
    """(force, t in the log) of the --push when it happened inside the log, else None. The push is at AT
    seconds of simulated time, i.e. board tick AT / TICK_S since the board's boot."""
    if push == "none":
        return None
    from host.firmware.defs import TICK_S
    from host.files import logfile

    at, force, dur = (float(v) for v in push.split(":"))
    _, _, cols = logfile.read(log_path)
    ticks = cols["tick"]
    if not len(ticks):
        return None
    t_board = at / TICK_S
    if ticks[0] <= t_board and t_board + dur / TICK_S <= ticks[-1]:
        return force, (t_board - ticks[0]) * TICK_S
    return None


def cmd_demo(args) -> int:
    from host.gains import design, firmware_params
    from host.files import paramfile
    from host.link.client import Client
    from host.files.plot import plot
    from host.procedures.session import flash, record

    out = args.out_dir.absolute()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out-dir {args.out_dir}: cannot create it ({e.strerror}); choose another folder") from None
    writable(out / "run.csv", "--out-dir")
    link, eeprom = out / "board.pty", out / "board.eeprom"
    for stale in (link, eeprom):
        if stale.is_symlink() or stale.exists():
            stale.unlink()

    _step(f"designing the default controller for {args.model} (discrete LQR at 10 ms + Kalman observer)")
    from host.model.catalog import load_model  # here: the parser is built at every command's start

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
            print(
                f"    firmware {info.firmware_version}, protocol {info.protocol_version}, "
                f"parameter table 0x{info.param_table_hash:04X}; state {info.state_name}, fault {info.fault_name}"
            )
            if info.state_name == "FAULT":
                _step(f"acknowledging the boot fault {info.fault_name} (blank EEPROM: defaults loaded)")
                c.clear_fault()
            _step(f"flashing {len(values)} parameters, reading every one back, saving to EEPROM")
            rep = flash(c, values, save=True)
            print(f"    {rep['written']} parameters in {rep['frames']} frames, all identical on read-back")
            _step("referencing the cart: the simulated board's cart starts at the centre (ZERO_CART)")
            c.zero_cart()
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
    finally:
        _stop_sim(sim)
    _step("plotting")
    pushed = _push_inside(args.push, csv)
    png = plot(csv, out / "run.png", marks=[(pushed[1], f"{pushed[0]:g} N push")] if pushed else None)
    stayed = status.state_name == "RUNNING"
    print()
    print(
        f"Summary: the default design for {args.model} "
        + (
            f"held the pendulum for {log['board_seconds']:.1f} s of board time"
            if stayed
            else f"ran {log['board_seconds']:.1f} s of board time"
        )
        + (f" through a {pushed[0]:g} N push at t = {pushed[1]:.1f} s of the log" if pushed else "")
        + (" (the push fell outside the log)" if args.push != "none" and not pushed else "")
        + " ("
        + ("still RUNNING at the end" if stayed else "state " + status.state_name + ", fault " + status.fault_name)
        + "). "
        f"Peak |theta| {log['peak_abs_theta']:.4f} rad ({log['peak_abs_theta'] * 57.29578:.2f} deg), "
        f"peak |x| {log['peak_abs_x']:.3f} m (rail +-{model.limits['x_max']:g} m); {log['frames']} telemetry frames, "
        f"{log['dropped']} dropped, {log['corrupted']} corrupted. Log {csv}, plot {png}, design {gains_file}."
    )
    return 0 if stayed and log["dropped"] == 0 else 1
