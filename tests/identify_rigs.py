"""Simulated rigs with parameters the identification is not told, the experiments run on them through the
firmware's EXCITE (over the wire protocol, lockstep), and the closed-loop check of a design.

Used by tests/test_identify.py (fast: bad input) and tests/test_identify_targets.py (slow: issue 12's targets).
"""

from __future__ import annotations

import math
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # benchmarks/ is not an installed package

from benchmarks.rig import BENCH_SUPERVISOR  # noqa: E402
from host.gains import design, firmware_params  # noqa: E402
from host.procedures import excite  # noqa: E402
from host.link.client import Client  # noqa: E402
from host.model.catalog import load_model  # noqa: E402
from host.model.plant import Model, model_from_dict, model_to_toml  # noqa: E402
from host.sim_plant import PlantConfig, SimBoard  # noqa: E402
from lockstep_port import LockstepPort  # noqa: E402

# docs/identification.md: before a VFD's excitations, u a speed at the drive's nominal 1 m/s full scale, the
# drive a speed drive, its braking the deceleration ramp its manual gives (1 m/s^2 here: a figure no larger
# than the drive's real one, so the predictive soft limit starts a stop early rather than late)
VFD_BEFORE_IDENTIFICATION = {"drive_kind": 1, "brake_decel": 1.0, "u_max": 1.0, "u_full_scale": 1.0}
ANGLE_NOISE = 0.002  # rad, uniform, on top of the encoder's quantisation (0.0047 rad per count)


def _seed002(**changes) -> dict:
    data = tomllib.loads(model_to_toml(load_model("seed002")))
    for section, values in changes.items():
        if section == "actuator":
            data[section] = dict(values)
        else:
            data.setdefault(section, {}).update(values)
    return data


def rig_model(name: str) -> Model:
    """The hidden truth of each rig of issue 12's targets."""
    p = load_model("seed002").params
    if name == "table1":
        data = _seed002()
    elif name == "pivot":  # Table I's I read as about the pivot: I_cm = I - m l^2
        data = _seed002(parameters={"I": p["I"] - p["m"] * p["l"] ** 2})
    elif name == "vfd":
        data = _seed002(actuator={"kind": "vfd", "full_scale": 0.8, "tau": 0.1})
        del data["limits"]["u_max"]
    elif name == "coulomb":
        data = _seed002(parameters={"coulomb": 2.0})
    elif name == "damped":  # pivot friction: zeta = c / (I + m l^2) = 0.1 1/s
        J = p["I"] + p["m"] * p["l"] ** 2
        data = _seed002(parameters={"c": 0.1 * J})
    elif name == "vfd_ramp":  # a drive whose ramp limits the acceleration to 1.5 m/s^2
        data = _seed002(actuator={"kind": "vfd", "full_scale": 1.2, "tau": 0.15, "accel_max": 1.5})
        del data["limits"]["u_max"]
    else:
        raise ValueError(name)
    data["model"]["name"] = f"hidden-{name}"
    return model_from_dict(data, name)


@dataclass
class Rig:
    name: str
    truth: Model
    board: SimBoard
    client: Client
    logs: list = field(default_factory=list)
    rig_seconds: float = 0.0

    def run(
        self, out: Path, signal: str, amplitude=0.0, duration=5.0, f_start=0.0, f_end=0.0, theta0=0.02, release=False
    ):
        """One experiment, after a person has put the cart back at the centre (a force rig's cart coasts on
        after an excitation) and holds the pendulum at theta0; with release, lets go when an EXCITE starts."""
        self.park(theta0)
        self.board.release_in_excite = release
        rep = excite.run(self.client, str(out), signal, amplitude, duration, f_start, f_end)
        self.logs.append(str(out))
        self.rig_seconds += rep["experiment_s"]
        return rep

    def park(self, theta0=0.02):
        self.board.run(0.5)
        self.board.theta0 = self.board.plant.hold_theta = theta0
        self.board.plant.state = [0.0, 0.0, theta0, 0.0]
        self.board.run(0.1)
        if self.client.status().state_name == "FAULT":
            self.client.clear_fault()


def open_rig(name: str, seed: int = 1) -> Rig:
    truth = rig_model(name)
    board = SimBoard(PlantConfig.from_model(truth, angle_noise=ANGLE_NOISE, seed=seed), theta0=0.02)
    c = Client(port=LockstepPort(board))
    c.hello()
    if c.status().state_name == "FAULT":
        c.clear_fault()
    c.zero_cart()
    return Rig(name, truth, board, c)


def standard_experiments(rig: Rig, where: Path) -> list[str]:
    """The experiments of docs/identification.md: three falls, two short chirps with the pendulum let go, then
    the drive's with it held (about 31 s of rig time)."""
    for i, th in enumerate((0.02, -0.02, 0.025)):
        rig.run(where / f"{rig.name}_fall{i + 1}.csv", "fall", theta0=th)
    vfd = rig.truth.actuator_kind == "vfd"
    if vfd:
        rig.client.set_params(VFD_BEFORE_IDENTIFICATION)
    for i, th in enumerate((0.01, -0.01)):
        rig.run(
            where / f"{rig.name}_released{i + 1}.csv",
            "chirp",
            0.4 if vfd else 15.0,
            2.5,
            0.7,
            1.5,
            theta0=th,
            release=True,
        )
    if rig.truth.actuator_kind == "vfd":
        # a VFD: u is a speed; the drive's nominal full scale (1 m/s, say from its manual) is all the user
        # knows beforehand, and the identification does not depend on it (it fits fractions of full scale)
        rig.run(where / f"{rig.name}_chirp.csv", "chirp", 0.4, 10.0, 0.3, 3.0)
        rig.run(where / f"{rig.name}_step.csv", "step", 0.25, 1.0)
    else:
        rig.run(where / f"{rig.name}_chirp.csv", "chirp", 15.0, 10.0, 1.0, 4.0)
        rig.run(where / f"{rig.name}_chirp_slow.csv", "chirp", 5.0, 8.0, 1.0, 3.0)
    return rig.logs


def closed_loop(
    truth: Model, params: dict, seed: int = 2, theta0: float = 0.01, settle_s: float = 10.0, measure_s: float = 20.0
) -> dict:
    """The docs/control.md steady-state figures of a parameter set on the rig: held at theta0, released when
    RUNNING, settle, then peak |theta| and |x| of the plant's true state over measure_s."""
    board = SimBoard(PlantConfig.from_model(truth, angle_noise=ANGLE_NOISE, seed=seed), theta0=theta0)
    with Client(port=LockstepPort(board)) as c:
        c.hello()
        if c.status().state_name == "FAULT":
            c.clear_fault()
        c.zero_cart()
        c.set_params({**params, **BENCH_SUPERVISOR})
        c.arm()
    for _ in range(300):
        board.tick()
        if board.state_name() == "RUNNING":
            break
    board.run(settle_s)
    peak_theta = peak_x = 0.0
    for _ in range(int(round(measure_s / 0.01))):
        board.tick()
        s = board.plant.state
        peak_theta, peak_x = max(peak_theta, abs(s[2])), max(peak_x, abs(s[0]))
    return {"state": board.state_name(), "peak_theta": peak_theta, "peak_x": peak_x}


def design_params(model: Model) -> dict:
    return firmware_params(design(model, simulate=False))


def rel_error(got: float, want: float) -> float:
    return abs(got - want) / abs(want) if want else math.inf
