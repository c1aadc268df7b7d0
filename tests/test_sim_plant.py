"""The simulated board: physics against closed-form truth, wiring against the firmware's own
view of it, and the board's behaviour through its protocol. The firmware is the real core
(host.firmware.corelib), never a Python stand-in."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest

from host.firmware import defs as fd
from host.link.protocol import StreamDecoder, encode_frame
from host.sim_plant import Plant, PlantConfig, SimBoard, UART_BYTES_PER_TICK

MSG = {m.name: m.id for m in fd.load_protocol()[0]}
STATE = fd.codes("STATE")
FAULT = fd.codes("FAULT")
PARAM = fd.params_by_name()


class Host:
    """Just enough host to drive a SimBoard over its byte interface."""

    def __init__(self, board: SimBoard):
        self.board = board
        self.decoder = StreamDecoder()
        self.seq = 0
        self.frames = []

    def send(self, name: str, payload: bytes = b"") -> None:
        self.seq = (self.seq + 1) & 0xFF
        self.board.write(encode_frame(MSG[name], self.seq, payload))

    def run(self, ticks: int = 1) -> list:
        for _ in range(ticks):
            self.board.tick()
            self.frames += self.decoder.feed(self.board.read())
        return self.frames

    def command(self, name: str, payload: bytes = b"", ticks: int = 3) -> int:
        """Sends a command, returns the reply's message id (ACK or NACK)."""
        self.frames.clear()
        self.send(name, payload)
        replies = [f for f in self.run(ticks) if f.seq == self.seq and f.type != MSG["TELEMETRY"]]
        assert replies, f"no reply to {name}"
        return replies[0].type

    def set(self, **values) -> int:
        payload = b""
        for name, v in values.items():
            p = PARAM[name]
            payload += bytes([p.id]) + (struct.pack("<f", v) if p.type == "F32" else struct.pack("<I", int(v)))
        return self.command("SET_PARAM", payload)


def rig() -> PlantConfig:
    return PlantConfig.from_model("seed002")


# ---- physics -------------------------------------------------------------------------------
def test_energy_is_conserved_without_friction_or_force():
    cfg = rig()
    cfg.b = cfg.c = cfg.coulomb = 0.0
    cfg.theta_max, cfg.x_max = 10.0, 100.0  # no end stops in the way
    plant = Plant(cfg, (0.0, 0.1, 0.3, 0.0))
    e0 = plant.energy()
    for _ in range(500):
        plant.step(0.01, 0.0)
    assert abs(plant.energy() - e0) < 1e-7 * abs(e0) + 1e-9


def test_a_held_pendulum_moves_as_a_rigid_load_and_rests_without_a_force():
    """Held by the hand, the pendulum rides on the cart as a rigid load: at rest with no force nothing moves (the
    step's shortcut), and a force F from rest moves the cart F/(M+m) t^2 / 2 (Newton; no friction here)."""
    cfg = rig()
    cfg.b = cfg.coulomb = 0.0
    plant = Plant(cfg, (0.01, 0.0, 0.02, 0.0))
    plant.hold_theta = 0.02
    for _ in range(100):
        plant.step(0.01, 0.0)
    assert plant.state == [0.01, 0.0, 0.02, 0.0]
    force = 3.0
    for _ in range(100):
        plant.step(0.01, force)
    a = force / (cfg.M + cfg.m)
    assert plant.state[0] - 0.01 == pytest.approx(0.5 * a * 1.0**2, rel=1e-9)
    assert plant.state[1] == pytest.approx(a * 1.0, rel=1e-9) and plant.state[2:] == [0.02, 0.0]


def test_small_angle_fall_grows_at_the_linearised_pole():
    # Table I linearised: lambda^2 = m g l (M+m) / ((M+m)(I+m l^2) - (m l)^2); brief: +-1.336 1/s
    cfg = rig()
    M, m, l, I, g = cfg.M, cfg.m, cfg.l, cfg.I, cfg.g
    lam = math.sqrt(m * g * l * (M + m) / ((M + m) * (I + m * l * l) - (m * l) ** 2))
    assert lam == pytest.approx(1.336, abs=1e-3)
    cfg.b = 0.0
    theta0 = 1e-5
    plant = Plant(cfg, (0.0, 0.0, theta0, 0.0))
    for _ in range(200):
        plant.step(0.01, 0.0)
    # released at rest: theta(t) = theta0 cosh(lambda t), t = 2 s
    assert plant.state[2] == pytest.approx(theta0 * math.cosh(2 * lam), rel=1e-3)


def test_cart_under_constant_force_with_viscous_friction_reaches_f_over_b():
    cfg = rig()
    cfg.m = 1e-9  # a bare cart
    plant = Plant(cfg, (0.0, 0.0, 0.0, 0.0))
    plant.hold_theta = 0.0
    force, t = 0.03, 5.0
    for _ in range(int(t / 0.01)):
        plant.step(0.01, force)
    tau = cfg.M / cfg.b
    assert plant.state[1] == pytest.approx(force / cfg.b * (1 - math.exp(-t / tau)), rel=1e-4)


def test_end_stops_hold_cart_and_pendulum():
    # no force: the cart runs into the +x stop, gravity keeps the pendulum on its +theta stop
    plant = Plant(rig(), (0.45, 2.0, 0.34, 1.0))
    for _ in range(20):
        plant.step(0.01, 0.0)
    x, xd, th, thd = plant.state
    assert x == pytest.approx(0.46, abs=1e-4) and abs(xd) < 1e-2
    assert th == pytest.approx(0.354) and thd == 0.0  # the pendulum rests on its stop


# ---- wiring: what the firmware sees ----------------------------------------------------------
@pytest.mark.parametrize("theta", [-0.3, -0.1234, -0.004, 0.0, 0.0021, 0.05, 0.2, 0.35])
def test_firmware_reads_the_angle_within_half_a_count(theta):
    board = SimBoard(rig(), theta0=theta, hold=True)
    board.tick()
    snap = board.snapshot()
    assert snap.sensor_ok
    assert abs(snap.theta - theta) <= 0.0046927 / 2 + 1e-6


@pytest.mark.parametrize("x", [-0.4, -0.01, 0.0, 0.000049, 0.123, 0.44])
def test_firmware_counts_the_cart_position_within_one_count(x):
    board = SimBoard(rig(), x0=0.0, hold=True)
    board.tick()
    board.plant.state[0] = x  # the cart is moved by hand; edges reach the firmware's ISR
    board.tick()
    assert abs(board.snapshot().quad_count * 5.0e-5 - x) <= 5.0e-5
    assert board.snapshot().quad_illegal == 0


# ---- the board through its protocol -----------------------------------------------------------
def armed_board(**kw) -> tuple[SimBoard, Host]:
    board = SimBoard(rig(), **kw)
    host = Host(board)
    host.run(1)
    assert board.snapshot().fault == FAULT["PARAMS_INVALID"]  # blank EEPROM at first boot
    assert host.command("CLEAR_FAULT") == MSG["ACK"]
    assert host.command("ZERO_CART") == MSG["ACK"]  # the simulated cart starts at the centre
    assert host.command("ARM") == MSG["ACK"]
    return board, host


def test_default_controller_holds_the_pendulum_for_20_seconds():
    board, host = armed_board(theta0=0.02)
    host.run(2000)
    snap = board.snapshot()
    assert snap.state == STATE["RUNNING"], snap.fault
    x, _, th, _ = board.plant.state
    assert abs(th) < 0.05 and abs(x) < 0.3


def test_limit_switch_latches_a_fault_and_the_cart_is_braked_to_rest_then_the_drive_off():
    board, host = armed_board(theta0=0.0)
    host.run(100)
    assert board.snapshot().state == STATE["RUNNING"]
    board.plant.state[0] = 0.455  # past the switch at 0.45 m
    board.plant.state[1] = 0.3  # moving outwards at 0.3 m/s
    board.tick()
    board.tick()
    snap = board.snapshot()
    assert snap.fault in (FAULT["LIMIT_SWITCH"], FAULT["CART_LIMIT"])
    assert snap.state == STATE["BRAKING"], "a controlled stop: the cart is known"
    x_fault = board.plant.state[0]
    for _ in range(100):
        out = board.tick()
        if board.snapshot().state != STATE["BRAKING"]:
            break
    assert board.snapshot().state == STATE["FAULT"]
    assert out.dac_code == 0 and out.drive_enable == 0
    # physics: 0.3 m/s braked at brake_decel (3.84 m/s^2) stops within 0.3^2 / 7.69 = 12 mm, plus lag
    assert abs(board.plant.state[1]) < 0.02 and board.plant.state[0] - x_fault < 0.02


def test_a_push_beyond_recovery_ends_in_a_latched_fault_with_the_drive_off():
    board, host = armed_board(theta0=0.0)
    host.run(100)
    board.push(200.0, 0.3)
    host.run(300)
    snap = board.snapshot()
    assert snap.state == STATE["FAULT"]
    assert snap.fault in (FAULT["ANGLE_LIMIT"], FAULT["CART_LIMIT"], FAULT["LIMIT_SWITCH"])
    assert board.outputs.dac_code == 0 and board.outputs.drive_enable == 0


def test_uart_carries_at_most_115200_baud():
    board, host = armed_board(theta0=0.0)
    assert host.command("TELEMETRY_CFG", b"\x01") == MSG["ACK"]
    total = 0
    for _ in range(100):
        board.tick()
        chunk = board.read()
        total += len(chunk)
        host.frames += host.decoder.feed(chunk)
    assert total <= 100 * UART_BYTES_PER_TICK + 4 * UART_BYTES_PER_TICK
    telemetry = [f for f in host.frames if f.type == MSG["TELEMETRY"]]
    assert len(telemetry) >= 95 and host.decoder.stats.errors == 0


def test_saved_parameters_survive_a_restart_and_a_corrupt_file_gives_defaults(tmp_path):
    path = tmp_path / "board.eeprom"
    board = SimBoard(rig(), eeprom_path=path)
    host = Host(board)
    host.run(1)
    assert host.set(capture_ticks=33) == MSG["ACK"]
    assert host.command("SAVE_PARAMS") == MSG["ACK"]
    assert path.exists() and path.stat().st_size == 4096

    again = SimBoard(rig(), eeprom_path=path)
    again.tick()
    assert again.snapshot().fault == FAULT["NONE"] and not again.snapshot().params_defaulted

    image = bytearray(path.read_bytes())
    for i in range(0, 1024):  # both slots
        image[i] ^= 0x5A
    path.write_bytes(bytes(image))
    corrupt = SimBoard(rig(), eeprom_path=path)
    corrupt.tick()
    assert corrupt.snapshot().fault == FAULT["PARAMS_INVALID"] and corrupt.snapshot().params_defaulted


def test_two_boards_in_one_process_are_independent():
    a = SimBoard(rig(), theta0=0.1)
    b = SimBoard(rig(), theta0=-0.1)
    a.tick()
    b.tick()
    assert a.snapshot().theta > 0 > b.snapshot().theta


def test_the_unrolled_force_step_is_the_generic_rk4_bit_for_bit():
    """Plant._rk4_force (the simulated board's hot loop) against host.model.dynamics.rk4_step of the same
    derivative: equal to the last bit on random states, forces and frictions, the cart at rest included."""
    import random
    from host.model.dynamics import rk4_step
    from host.sim_plant import Plant, PlantConfig

    rng = random.Random(7)
    for model in ("seed002", "seed000"):
        cfg = PlantConfig.from_model(model)
        for trial in range(3000):
            cfg.coulomb = rng.choice([0.0, 0.5, 3.0])
            cfg.c = rng.choice([0.0, 0.002])
            s = [
                rng.uniform(-0.4, 0.4),
                rng.choice([0.0, rng.uniform(-1.0, 1.0)]),
                rng.uniform(-0.3, 0.3),
                rng.uniform(-2.0, 2.0),
            ]
            u, h = rng.uniform(-40.0, 40.0), rng.choice([0.00125, 0.0025])
            p = Plant(cfg, s)
            assert p._rk4_force(list(s), h, u) == rk4_step(lambda z: p._deriv(z, u), list(s), h)


def test_the_compiled_plant_step_is_the_python_step_bit_for_bit():
    """Plant.step's compiled kernel (host/model/csrc/plant_kernel.c) against the same Plant stepping in Python
    (_rk4_force, checked above against the generic RK4, and _end_stops): the same state to the last bit and the
    same end-stop impacts, on random states and forces, frictions, a cart at rest and carts driven into the end
    stops. The test machine has a C compiler: the kernel must be the compiled one, not the fallback."""
    import random
    from host.model import plant_kernel
    from host.sim_plant import Plant, PlantConfig

    assert plant_kernel.compiled(), "the compiled plant kernel did not build (stderr says why)"
    rng = random.Random(8)
    impacts = 0
    for model in ("seed002", "seed000"):
        cfg = PlantConfig.from_model(model)
        for trial in range(2000):
            cfg.coulomb = rng.choice([0.0, 0.5, 3.0])
            cfg.c = rng.choice([0.0, 0.002])
            s = [
                rng.choice([rng.uniform(-0.4, 0.4), rng.choice([-1, 1]) * (cfg.x_max - rng.uniform(0.0, 0.01))]),
                rng.choice([0.0, rng.uniform(-1.5, 1.5)]),
                rng.choice([rng.uniform(-0.3, 0.3), rng.choice([-1, 1]) * (cfg.theta_max - 0.001)]),
                rng.uniform(-2.0, 2.0),
            ]
            u = rng.uniform(-40.0, 40.0)
            fast, slow = Plant(cfg, s), Plant(cfg, s)
            slow._stepper_key = (cfg.M, cfg.m, cfg.l, cfg.I, cfg.g, cfg.c, cfg.b, cfg.coulomb)
            slow._stepper_key += (cfg.x_max, cfg.theta_max, cfg.substeps)  # the present key, no kernel: Python
            fast.step(0.01, u)
            slow.step(0.01, u)
            assert fast._stepper is not None and slow._stepper is None
            assert fast.state == slow.state and fast.end_stop_impacts == slow.end_stop_impacts
            impacts += len(fast.end_stop_impacts)
    assert impacts > 100  # the end stops were exercised


def test_arm_is_refused_on_the_shipped_gains_of_a_rig_they_were_not_made_for():
    """issue 20: the firmware refuses ARM while design_id is 0 (the shipped gains, Table I's pendulum); the
    simulated Table I rig boots with them accepted, any other rig as a real new one, refusing; a design written
    by `pendulum gains` (its design_id nonzero) lifts the refusal; the host says what to do."""
    from host.gains import design, firmware_params
    from host.link.client import Client, NackError
    from host.procedures.session import explain_refusal
    from host.simulation.person import LockstepPort
    from host.model.catalog import load_model
    from host.sim_plant import PlantConfig, SimBoard

    rig = Path(__file__).resolve().parent / "rigs" / "short_deadband.toml"
    for model, refused in (("seed002", False), (str(rig), True)):
        board = SimBoard(PlantConfig.from_model(model), theta0=0.0)
        board.tick()
        c = Client(port=LockstepPort(board))
        c.connect()
        c.clear_fault()
        c.zero_cart()
        if not refused:
            c.arm()
            assert c.status().state_name == "ARMED"
            continue
        with pytest.raises(NackError) as e:
            c.arm()
        assert e.value.error == "NOT_DESIGNED"
        words = explain_refusal(c, e.value)
        assert "pendulum commission" in words and "design_id=1" in words
        values = firmware_params(design(load_model(str(rig)), simulate=False))
        assert values["design_id"] != 0
        c.set_params(values)
        c.arm()
        assert c.status().state_name == "ARMED"
