"""`pendulum commission --simulate` on every rig of the test suite's family, and the table issue 20 asks for.

    python -m benchmarks.commission_family [--rigs vfd_quick,long_6m] [--dir DIR]

For each rig in tests/rigs/ (its model file is its truth), the command a user runs, unattended, with the flags
tests/test_commission.py gives that rig; then one row: the identified effective length L and the drive (an
acceleration per full scale for a force drive, the full speed and tau for a VFD) against the truth, the rig
time the experiments took (board seconds), the first closed loop's peaks after its settling (|theta|, |x|), the
procedure's verdict, and what the shipped default design does on that rig: refused at ARM (the firmware's
design_id gate) and, accepted by force, a release from rest at 0.005 rad for 20 s on the simulated board.
Figures, not assertions: tests/test_commission.py checks the targets.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import tempfile
import tomllib
from pathlib import Path

from host import bench
from host.link import protocol as pr
from host.link.lockstep import LockstepLink
from host.model.catalog import load_model
from host.sim_plant import FAULT_NAMES, TICK_S, PlantConfig, SimBoard

RIGS = Path(__file__).resolve().parent.parent / "tests" / "rigs"
FAMILY = tomllib.loads((RIGS / "family.toml").read_text())  # name -> the flags its user gives


def default_design_outcome(rig: Path, theta0: float = 0.005, seconds: float = 20.0) -> str:
    """The shipped gains on this rig, accepted by force: where a release from rest at theta0 ends."""
    cfg = PlantConfig.from_model(str(rig))
    refused = SimBoard(cfg, theta0=theta0, hold=True)
    link = LockstepLink(refused)
    refused.tick()
    link.ok(pr.ClearFault())
    link.ok(pr.ZeroCart())
    gate = "refused at ARM" if isinstance(link.command(pr.Arm()), pr.Nack) else "ARM accepted"
    board = SimBoard(cfg, theta0=theta0, hold=True, design_accepted=True)
    link = LockstepLink(board)
    board.tick()
    link.ok(pr.ClearFault())
    link.set_params({"x_m_per_count": cfg.x_m_per_count, "theta_rad_per_count": cfg.theta_rad_per_count})
    link.zero_and_run()
    t0, peak = board.time_s, 0.0
    for _ in range(int(round(seconds / TICK_S))):
        board.tick()
        peak = max(peak, abs(board.plant.state[2]))
        if board.state_name() != "RUNNING":
            snap = board.snapshot()
            fault = FAULT_NAMES.get(snap.fault, str(snap.fault))
            return f"{gate}; forced: falls after {board.time_s - t0:.2f} s ({board.state_name()} {fault})"
    return f"{gate}; forced: holds {seconds:g} s, peak |theta| {peak:.4f} rad"


def drive_figures(model) -> tuple[str, float]:
    a = model.actuator
    if a["kind"] == "vfd":
        return "full speed / tau", a["full_scale"]
    return "full scale / (M + m) [m/s^2]", a["full_scale"] / (model.params["M"] + model.params["m"])


def row(name: str, work: Path) -> str:
    rig = RIGS / f"{name}.toml"
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        rc = bench.main(
            ["commission", "--simulate", "--model", str(rig), "--dir", str(work / name), "--json"] + FAMILY[name]
        )
    rep = json.loads(out.getvalue())
    truth, got = load_model(str(rig)), load_model(rep["identify"]["model"])
    L_t, L_g = truth.effective_length(), got.effective_length()
    if truth.actuator["kind"] == "vfd":
        drive = (
            f"v {got.actuator['full_scale']:.3f} / {truth.actuator['full_scale']:.3f} m/s, "
            f"tau {got.actuator['tau']:.4f} / {truth.actuator['tau']:.4f} s"
        )
    else:
        _, a_t = drive_figures(truth)
        _, a_g = drive_figures(got)
        drive = f"a {a_g:.2f} / {a_t:.2f} m/s^2 ({100 * (a_g / a_t - 1):+.1f} %)"
    run = rep.get("first_run", {})
    verdict = rep.get("validate", {}).get("verdict", "?") if rc == 0 else f"exit {rc}"
    peaks = f"{run.get('peak_theta', math.nan):.4f} rad / {run.get('peak_x', math.nan):.3f} m"
    return (
        f"| {name} | {L_g:.4f} / {L_t:.4f} m ({100 * (L_g / L_t - 1):+.2f} %) | {drive} | "
        f"{rep.get('rig_seconds', math.nan):.1f} s | {peaks} | {verdict} | {default_design_outcome(rig)} |"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rigs", default=",".join(FAMILY), help="comma-separated rig names (tests/rigs/NAME.toml)")
    ap.add_argument("--dir", type=Path, help="where the commissioning directories go (default: a temporary one)")
    args = ap.parse_args(argv)
    print(
        "| rig | L identified / true | drive identified / true | rig time | first run after settling: "
        "peak abs(theta) / abs(x) | verdict | the shipped default design |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        work = args.dir or Path(tmp)
        for name in args.rigs.split(","):
            print(row(name, work), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
