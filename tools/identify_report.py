"""The figures and the results table of docs/identification.md, from the simulated rigs of the slow target tests.

    python tools/identify_report.py            # prints the markdown table; writes docs/identification_*.png

Each rig (tests/identify_rigs.py: Table I; I about the pivot; a VFD, tau 0.1 s, 0.8 m/s; 2 N Coulomb friction)
runs the standard experiments through the firmware's EXCITE over the wire protocol, `pendulum identify` fits
them against the base model seed002, and the controller `pendulum gains` designs from the identified model runs
on the same rig, next to the shipped default design. Angle noise 0.002 rad on top of quantisation, fixed seeds.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

import identify_rigs as R  # noqa: E402
from host import bench  # noqa: E402
from host.procedures.session import record  # noqa: E402
from host.model.catalog import load_model  # noqa: E402

RIGS = {
    "table1": "Table I as printed (force)",
    "pivot": "Table I, I about the pivot (force)",
    "vfd": "VFD, tau 0.1 s, 0.8 m/s full scale",
    "coulomb": "force, 2 N Coulomb friction",
    "vfd_ramp": "VFD, tau 0.15 s, 1.2 m/s, ramp 1.5 m/s^2",
    "damped": "Table I with pivot damping 0.1 1/s",
}


def main() -> int:
    rows = []
    where = Path(tempfile.mkdtemp(prefix="identify-"))
    for name, label in RIGS.items():
        rig = R.open_rig(name)
        logs = R.standard_experiments(rig, where)
        out = where / f"{name}_id.toml"
        argv = ["identify", *logs, "--out", str(out), "--json"]
        if rig.truth.actuator_kind == "vfd":
            argv += ["--actuator", "vfd"]
        if name in ("vfd", "coulomb"):
            argv += ["--plot", str(ROOT / "docs" / f"identification_{name}.png")]
        bench.main(argv)
        model = load_model(str(out))
        truth = rig.truth
        errs = {
            "L": R.rel_error(model.effective_length(), truth.effective_length()),
            "full_scale": R.rel_error(model.actuator["full_scale"], truth.actuator["full_scale"]),
        }
        if truth.actuator_kind == "vfd":
            errs["tau"] = R.rel_error(model.actuator["tau"], truth.actuator["tau"])
            if truth.actuator["accel_max"]:
                print(f"{name}: accel_max {truth.actuator['accel_max']:g} -> {model.actuator['accel_max']:.4g}")
        if truth.params["c"]:
            print(f"{name}: c {truth.params['c']:.4g} -> {model.params['c']:.4g}")
        ident = R.closed_loop(truth, R.design_params(model))
        default = R.closed_loop(truth, R.design_params(load_model("seed002")))
        rows.append((label, rig.rig_seconds, model, truth, errs, ident, default))
        if name == "coulomb":
            _closed_loop_log(truth, R.design_params(model), where / "run.csv")
            bench.main(
                [
                    "validate",
                    str(where / "run.csv"),
                    "--model",
                    str(out),
                    "--plot",
                    str(ROOT / "docs" / "identification_validate.png"),
                ]
            )
    print(
        "| rig | rig time | L [m] true → identified | full scale true → identified | tau | identified design: "
        "peak \\|θ\\|, peak \\|x\\| | default design: peak \\|θ\\|, peak \\|x\\| |"
    )
    print("| --- | ---: | --- | --- | --- | --- | --- |")
    for label, secs, model, truth, errs, ident, default in rows:
        unit = model.u_unit
        tau = (
            f"{truth.actuator['tau']:g} → {model.actuator['tau']:.4g} s ({100 * errs['tau']:.2f} %)"
            if "tau" in errs
            else "—"
        )
        print(
            f"| {label} | {secs:.1f} s | {truth.effective_length():.4g} → {model.effective_length():.4g} "
            f"({100 * errs['L']:.2f} %) | {truth.actuator['full_scale']:g} → {model.actuator['full_scale']:.4g} "
            f"{unit} ({100 * errs['full_scale']:.2f} %) | {tau} | {ident['peak_theta']:.4f} rad, "
            f"{ident['peak_x']:.3f} m | {default['peak_theta']:.4f} rad, {default['peak_x']:.3f} m |"
        )
    return 0


def _closed_loop_log(truth, params, path: Path) -> None:
    """A 15-s closed-loop log on the rig, released at 0.03 rad (for validate)."""
    from host.link.client import Client
    from host.sim_plant import PlantConfig, SimBoard
    from lockstep_port import LockstepPort

    board = SimBoard(PlantConfig.from_model(truth, angle_noise=R.ANGLE_NOISE, seed=3), theta0=0.03)
    with Client(port=LockstepPort(board)) as c:
        c.hello()
        if c.status().state_name == "FAULT":
            c.clear_fault()
        c.zero_cart()
        c.set_params(params)
        c.arm()
        record(c, path, None, frames=1500)


if __name__ == "__main__":
    sys.exit(main())
