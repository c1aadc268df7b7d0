"""The simulated board: the firmware's own core driving a nonlinear cart-pendulum.

What runs is the firmware core compiled natively (:mod:`host.firmware.corelib`), so every byte on the
simulated serial line, every fault and every DAC code is what the board's code produces. Around
it this module simulates what the board is wired to:

* the **plant**: the nonlinear cart-pendulum of the model file (seed 002's equations with viscous
  cart friction ``b``, pivot friction ``c``, Coulomb friction ``coulomb`` and optional static
  friction), integrated with fixed-step RK4 (``substeps`` per 10 ms tick) between ticks, the
  DAC output held constant over the tick (zero-order hold); end stops on the rail (±``x_max``)
  and on the pendulum (±``theta_max``) stop the motion inelastically;
* the **actuator**: DAC code → force ``code / 4095 · actuator_full_scale`` (saturating at the
  DAC), direction pin → sign, drive-enable → on/off; optionally the rig's VFD instead
  (``vfd_tau``): cart speed follows the commanded speed ``code / 4095 · vfd_full_speed`` with a
  first-order lag;
* the **sensors**: the Gray code the absolute encoder outputs (quantised, clipped to its
  window), the quadrature edges of the cart encoder fed one by one to the firmware's ISR entry,
  the rail-end limit switches, optional uniform angle noise;
* the **UART**: 115200 baud 8N1 carries at most 115.2 bytes per 10 ms; the board's output is
  drained at that rate, so telemetry that would not fit on the real line does not fit here either;
* an optional **hand** that holds the pendulum at ``hold_theta`` until the controller is RUNNING,
  as a person holds the real one up while arming, and after a run (the drive off for ``HAND_DELAY_S``)
  puts the pendulum upright and the cart back at ``x0`` and holds it again for the next ARM.

:class:`SimBoard` is the in-process API (lockstep: one :meth:`SimBoard.tick` is 10 ms of
simulated time). :func:`serve_pty` puts a board on a pseudo-terminal, in real time or as fast as
the machine allows, through the same code path. ``pendulum sim`` is the command line.
"""

from __future__ import annotations

import errno
import functools
import math
import os
import random
import select
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path

from host.firmware import corelib
from host.firmware.defs import DAC_MAX_CODE, TICK_S, codes, params_by_name, serial_baud
from host.model.catalog import load_model
from host.model.dynamics import (
    cart_friction,
    cart_pendulum_accel,
    drive_force,
    pendulum_accel_given_cart,
    rk4_step,
    vfd_cart_accel,
)
from host.model.plant import DEFAULT_LIMITS, Model
from host.model import plant_kernel

UART_BYTES_PER_TICK = serial_baud() / 10 * TICK_S  # 8N1: 10 bit times per byte


def _firmware_default(name: str):
    """The rig's sensor facts default to the firmware's own calibration (param_table.def)."""
    return field(default_factory=lambda: params_by_name()[name].default)


@dataclass
class PlantConfig:
    """Everything about the simulated rig that is not the firmware. The physics comes from a model
    file (:meth:`from_model`); the sensors default to what the firmware is calibrated for."""

    M: float  # cart mass [kg]
    m: float  # pendulum mass [kg]
    l: float  # pivot to centre of mass [m]
    I: float  # pendulum inertia about its centre of mass [kg m^2]
    b: float  # cart viscous friction [kg/s]
    g: float  # [m/s^2]
    c: float = 0.0  # pivot viscous friction [N m s/rad]
    coulomb: float = 0.0  # cart Coulomb friction [N]
    static_friction: float = 0.0  # cart breakaway force at rest [N] (0 = none)
    x_max: float = DEFAULT_LIMITS["x_max"]  # rail end stops [m]
    theta_max: float = DEFAULT_LIMITS["theta_max"]  # pendulum mechanical stops [rad]
    limit_switch_at: float = 0.45  # |x| where the rail-end switches close [m]
    actuator_full_scale: float = _firmware_default("u_full_scale")  # force at DAC code 4095 [N]
    vfd_tau: float = 0.0  # > 0: VFD speed mode with this lag [s]
    vfd_full_speed: float = 1.0  # cart speed at DAC code 4095 in VFD mode [m/s]
    vfd_accel_max: float = 0.0  # VFD mode: the drive's ramp, largest |cart acceleration| [m/s^2] (0 = none)
    actuator_deadband: float = 0.0  # force mode: the drive's dead zone [N] (delivers sign(u)(|u| - deadband))
    x_m_per_count: float = _firmware_default("x_m_per_count")
    theta_rad_per_count: float = _firmware_default("theta_rad_per_count")
    theta_zero_code: float = _firmware_default("theta_zero_code")
    gray_min_code: int = field(default_factory=lambda: int(params_by_name()["gray_min_code"].default))
    gray_max_code: int = field(default_factory=lambda: int(params_by_name()["gray_max_code"].default))
    # Miswiring, as a rig can be built (what `pendulum calibrate` must find): the angle encoder counting
    # down towards +x, the cart encoder counting down towards +x, the direction output driving towards -x
    # when high. theta_zero_code and x_m_per_count above are the rig's too, the firmware's by default.
    theta_invert: bool = False
    x_invert: bool = False
    dir_invert: bool = False
    angle_noise: float = 0.0  # uniform noise amplitude on the sensed angle [rad]
    # The step's computation delay [s]: the drive holds the previous tick's output this long after each sample,
    # and the board reports it to the core as its step's duration (last_step_us), as the sketch does. 0 (the
    # default): the output is immediate. The board's own is about 0.001 s (docs/avr.md). With
    # step_delay_reported False the core is told 0 (a platform that does not measure its step).
    step_delay_s: float = 0.0
    step_delay_reported: bool = True
    substeps: int = 4
    seed: int = 0

    @classmethod
    def from_model(cls, model: Model | str, **overrides) -> "PlantConfig":
        if isinstance(model, str):
            model = load_model(model)
        if model.kind != "cart_pendulum":
            raise ValueError(f"model {model.name!r} is {model.kind}: the simulator needs physical parameters")
        p, a = model.params, model.actuator
        vfd = a["kind"] == "vfd"
        cfg = cls(
            M=p["M"],
            m=p["m"],
            l=p["l"],
            I=p["I"],
            b=p["b"],
            g=p["g"],
            c=p.get("c", 0.0),
            coulomb=p.get("coulomb", 0.0),
            actuator_full_scale=a["full_scale"] if not vfd else params_by_name()["u_full_scale"].default,
            actuator_deadband=a.get("deadband", 0.0),
            vfd_tau=a["tau"] if vfd else 0.0,
            vfd_full_speed=a["full_scale"] if vfd else 1.0,
            vfd_accel_max=a.get("accel_max", 0.0),
            x_max=model.limits["x_max"],
            theta_max=model.limits["theta_max"],
            x_m_per_count=model.sensors["x_m_per_count"],
            theta_rad_per_count=model.sensors["theta_rad_per_count"],
        )
        cfg.limit_switch_at = cfg.x_max - 0.01
        for k, v in overrides.items():
            if not hasattr(cfg, k):
                raise ValueError(f"unknown plant option {k!r}")
            setattr(cfg, k, v)
        return cfg

    def is_table_one(self) -> bool:
        """The physics of seed 002's Table I (the rig the shipped gains were designed for): masses, lengths,
        inertia, frictions, gravity and the drive as its model file has them."""
        ref = _table_one()
        return all(getattr(self, k) == getattr(ref, k) for k in _TABLE_ONE_FIELDS)

    def miswire(
        self,
        zero_code_offset: float = 0.0,
        theta_invert: bool = False,
        x_invert: bool = False,
        dir_invert: bool = False,
        x_m_per_count: float | None = None,
    ) -> "PlantConfig":
        """Builds the rig differently from what the firmware's defaults assume (``pendulum sim`` options):
        the angle encoder mounted ``zero_code_offset`` counts round (its whole window moves with it),
        the angle or cart encoder counting the other way, the direction output driving towards -x when
        high, another cart travel per count. Returns self."""
        if zero_code_offset:
            shift = round(zero_code_offset)
            self.theta_zero_code += float(zero_code_offset)
            self.gray_min_code = max(0, min(255, self.gray_min_code + shift))
            self.gray_max_code = max(0, min(255, self.gray_max_code + shift))
            if not self.gray_min_code <= self.theta_zero_code <= self.gray_max_code:
                raise ValueError(
                    f"zero-code offset {zero_code_offset:g}: upright would be code "
                    f"{self.theta_zero_code:g}, outside the 8-bit encoder's 0..255"
                )
        self.theta_invert = bool(theta_invert)
        self.x_invert = bool(x_invert)
        self.dir_invert = bool(dir_invert)
        if x_m_per_count is not None:
            if not x_m_per_count > 0:
                raise ValueError(f"metres per count must be positive, got {x_m_per_count:g}")
            self.x_m_per_count = float(x_m_per_count)
        return self


_TABLE_ONE_FIELDS = (
    "M",
    "m",
    "l",
    "I",
    "b",
    "g",
    "c",
    "coulomb",
    "static_friction",
    "actuator_full_scale",
    "actuator_deadband",
    "vfd_tau",
    "vfd_accel_max",
)


@functools.lru_cache(maxsize=1)
def _table_one() -> PlantConfig:
    return PlantConfig.from_model("seed002")


class Plant:
    """The cart-pendulum's nonlinear dynamics; state (x, xdot, theta, thetadot)."""

    def __init__(self, cfg: PlantConfig, state=(0.0, 0.0, 0.0, 0.0)):
        self.cfg = cfg
        self.state = [float(v) for v in state]
        self.hold_theta: float | None = None
        self.end_stop_impacts: list[float] = []  # |xdot| [m/s] each time the cart ran into an end stop
        self._stepper: plant_kernel.ForceStepper | None = None
        self._stepper_key: tuple | None = None

    def _accel(self, xd: float, th: float, thd: float, drive: float) -> tuple[float, float]:
        c = self.cfg
        if c.vfd_tau > 0.0:  # the drive imposes the cart acceleration; only theta is free
            xdd = drive  # in VFD mode the drive carries the commanded acceleration
            return xdd, pendulum_accel_given_cart(c.m, c.l, c.I, c.g, c.c, th, thd, xdd)
        return cart_pendulum_accel(c.M, c.m, c.l, c.I, c.g, c.c, th, thd, drive - self._cart_friction(xd))

    def _deriv(self, s: list[float], drive: float) -> list[float]:
        _, xd, th, thd = s
        if self.cfg.vfd_tau > 0.0:
            drive = vfd_cart_accel(drive, xd, self.cfg.vfd_tau, self.cfg.vfd_accel_max)
        if self.hold_theta is not None:
            # the hand holds the pendulum still: the cart carries it as a rigid load
            if self.cfg.vfd_tau > 0.0:
                return [xd, drive, 0.0, 0.0]
            return [xd, (drive - self._cart_friction(xd)) / (self.cfg.M + self.cfg.m), 0.0, 0.0]
        xdd, thdd = self._accel(xd, th, thd, drive)
        return [xd, xdd, thd, thdd]

    def _cart_friction(self, xd: float) -> float:
        return cart_friction(self.cfg.b, self.cfg.coulomb, xd)

    def step(self, dt: float, drive: float) -> None:
        """Advances dt with `drive` (force [N], or commanded speed [m/s] in VFD mode) held."""
        c = self.cfg
        if self.hold_theta is not None:
            self.state[2], self.state[3] = self.hold_theta, 0.0
            if (
                drive == 0.0
                and self.state[1] == 0.0
                and abs(self.state[0]) < c.x_max
                and abs(self.hold_theta) < c.theta_max
            ):
                # held, at rest, nothing drives it, inside both stops: every derivative is 0 and RK4 with the
                # end stops leaves the state as it is
                return
        if (
            c.static_friction > 0.0
            and c.vfd_tau <= 0.0
            and abs(self.state[1]) < 1e-4
            and abs(drive) <= c.static_friction
        ):
            self.state[1] = 0.0  # stuck: the cart does not break away, the pendulum still moves
            stuck = True
        else:
            stuck = False
        h = dt / c.substeps
        fast = c.vfd_tau <= 0.0 and self.hold_theta is None
        if fast and not stuck:
            stepper = self._compiled_stepper()
            if stepper is not None:  # the same steps and end stops as the loop below, compiled
                self.state, impacts = stepper.step(self.state, h, drive)
                self.end_stop_impacts.extend(impacts)
                return
        for _ in range(c.substeps):
            s = self.state
            self.state = self._rk4_force(s, h, drive) if fast else rk4_step(lambda z: self._deriv(z, drive), s, h)
            if stuck:
                self.state[0], self.state[1] = s[0], 0.0
            self._end_stops()

    def _compiled_stepper(self) -> plant_kernel.ForceStepper | None:
        """host.model.plant_kernel for this plant's present parameters (a config may be changed in place)."""
        c = self.cfg
        key = (c.M, c.m, c.l, c.I, c.g, c.c, c.b, c.coulomb, c.x_max, c.theta_max, c.substeps)
        if key != self._stepper_key:
            stepper = plant_kernel.ForceStepper(*key)
            self._stepper = stepper if stepper.available else None
            self._stepper_key = key
        return self._stepper

    def _rk4_force(self, s: list[float], h: float, force: float) -> list[float]:
        """rk4_step of _deriv for a force drive with the pendulum free, unrolled: the same operations in the
        same order (so bit for bit the same state; tests/test_sim_plant.py checks it), at a third of the
        calls, for the simulated board's hot loop (8 of these per 10 ms tick)."""
        c = self.cfg
        M, m, l, I, g, cv, b, coulomb = c.M, c.m, c.l, c.I, c.g, c.c, c.b, c.coulomb
        a11 = M + m
        ml = m * l
        a22 = I + ml * l
        mg = m * g
        sin, cos = math.sin, math.cos

        def acc(xd: float, th: float, thd: float) -> tuple[float, float]:
            if xd == 0.0:
                fr = 0.0
            else:
                fr = b * xd + (coulomb if xd > 0.0 else -coulomb)
            sn, co = sin(th), cos(th)
            a12 = ml * co
            r1 = (force - fr) + ml * sn * thd * thd
            r2 = mg * l * sn - cv * thd
            det = a11 * a22 - a12 * a12
            return (r1 * a22 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det

        x0, v0, t0, w0 = s
        hh = 0.5 * h
        a1, b1 = acc(v0, t0, w0)  # k1 = (v0, a1, w0, b1)
        v1, t1, w1 = v0 + hh * a1, t0 + hh * w0, w0 + hh * b1  # x's stages are not needed: dx/dt = v
        a2, b2 = acc(v1, t1, w1)  # k2 = (v1, a2, w1, b2)
        v2, t2, w2 = v0 + hh * a2, t0 + hh * w1, w0 + hh * b2
        a3, b3 = acc(v2, t2, w2)  # k3 = (v2, a3, w2, b3)
        v3, t3, w3 = v0 + h * a3, t0 + h * w2, w0 + h * b3
        a4, b4 = acc(v3, t3, w3)  # k4 = (v3, a4, w3, b4)
        h6 = h / 6.0
        return [
            x0 + h6 * (v0 + 2.0 * v1 + 2.0 * v2 + v3),
            v0 + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            t0 + h6 * (w0 + 2.0 * w1 + 2.0 * w2 + w3),
            w0 + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
        ]

    def _end_stops(self) -> None:
        c, s = self.cfg, self.state
        if abs(s[0]) >= c.x_max:
            s[0] = math.copysign(c.x_max, s[0])
            if s[1] * s[0] > 0:
                self.end_stop_impacts.append(abs(s[1]))
                s[1] = 0.0
        if abs(s[2]) >= c.theta_max:
            s[2] = math.copysign(c.theta_max, s[2])
            if s[3] * s[2] > 0:
                s[3] = 0.0

    def energy(self) -> float:
        """Mechanical energy [J] (kinetic + potential, pivot height reference)."""
        c = self.cfg
        _, xd, th, thd = self.state
        kinetic = (
            0.5 * (c.M + c.m) * xd * xd + c.m * c.l * xd * thd * math.cos(th) + 0.5 * (c.I + c.m * c.l**2) * thd * thd
        )
        return kinetic + c.m * c.g * c.l * math.cos(th)


def accept_shipped_design(core) -> None:
    """design_id := 1 on a freshly booted core whose gains are still the shipped ones (design_id 0): a SET_PARAM
    frame on its serial line, its ACK taken off the line at once (the core answers within core_rx), so no
    client sees it; STATUS's rx_ok counts it."""
    from host.link import protocol as P

    pid = P.param("design_id").id
    core.rx(P.encode(P.GetParam(pid), 0))
    seq, reply = P.decode(core.tx())
    if isinstance(reply, P.ParamValue) and reply.value == 0:
        core.rx(P.encode(P.SetParam.from_values([(pid, 1)]), 0))
        core.tx()


def gray_from_code(code: int) -> int:
    """The Gray code an absolute encoder outputs for position `code`."""
    return code ^ (code >> 1)


@dataclass
class Push:
    force: float
    remaining_s: float


@dataclass
class SimBoard:
    """A simulated board: the firmware core, the plant, and the wiring between them."""

    plant_cfg: PlantConfig = field(default_factory=lambda: PlantConfig.from_model("seed002"))
    theta0: float = 0.02
    x0: float = 0.0
    hold: bool = True  # hold the pendulum at theta0 until RUNNING
    release_in_excite: bool = False  # the hand also lets go when an EXCITE starts (a "released" excitation)
    eeprom_path: Path | None = None
    boot_flags: int = 0
    # The shipped gains are the design for seed 002's Table I rig; the firmware refuses ARM on them
    # (design_id 0) until a design is flashed. A simulated Table I rig is the rig they were designed for, so by
    # default its board boots with them accepted (design_id 1, as if its operator had said so); any other plant
    # boots as a real new rig does, refusing ARM until a design for it is flashed. True/False forces either.
    design_accepted: bool | None = None

    def __post_init__(self) -> None:
        self.core = corelib.CoreLib()
        self.rng = random.Random(self.plant_cfg.seed)
        self.plant = Plant(self.plant_cfg, (self.x0, 0.0, self.theta0, 0.0))
        self.plant.hold_theta = self.theta0 if self.hold else None
        self.switches = 0
        self.pushes: list[Push] = []
        self.scheduled: list[tuple[float, float, float]] = []
        self.ticks = 0
        self._uart_credit = 0.0
        self._outbox = bytearray()
        self._eeprom_seen: bytes | None = None
        self.released = not self.hold
        self._idle_ticks = 0  # ticks the drive has been off since a run (the hand's timer)
        self.hand_resets = 0  # times the hand put the pendulum and the cart back
        self.last_snapshot: corelib.CoreSnapshot | None = None  # the core's, taken in the last tick after its step
        self.boot()

    # -- power
    def boot(self) -> None:
        """Power-on: EEPROM from the file if any, the core's init, outputs safe."""
        if self.eeprom_path and Path(self.eeprom_path).exists():
            image = Path(self.eeprom_path).read_bytes()
            if len(image) == corelib.EEPROM_SIZE:
                self.core.load_eeprom(image)
        self.outputs = self.core.safe_outputs()
        self.core.init(self.boot_flags)
        if self._accepts_shipped_design():
            accept_shipped_design(self.core)
        self._count_origin = self._cart_count()
        self.core.quad_reset(self._count_origin)
        self._eeprom_seen = self.core.eeprom()

    def _accepts_shipped_design(self) -> bool:
        if self.design_accepted is not None:
            return self.design_accepted
        return self.plant_cfg.is_table_one()

    # -- wiring
    def _cart_count(self) -> int:
        x = -self.plant.state[0] if self.plant_cfg.x_invert else self.plant.state[0]
        return math.floor(x / self.plant_cfg.x_m_per_count)

    def gray_port(self) -> int:
        c = self.plant_cfg
        theta = self.plant.state[2]
        if c.angle_noise > 0.0:
            theta += self.rng.uniform(-c.angle_noise, c.angle_noise)
        if c.theta_invert:
            theta = -theta
        # code c covers [c - zero - 1/2, c - zero + 1/2) counts around upright
        code = math.floor(theta / c.theta_rad_per_count + c.theta_zero_code + 0.5)
        code = max(c.gray_min_code, min(c.gray_max_code, code))  # the encoder's mechanical window
        return gray_from_code(code & 0xFF)

    def limit_switches(self) -> int:
        x = self.plant.state[0]
        bits = 0
        if x <= -self.plant_cfg.limit_switch_at:
            bits |= corelib.IN_LIMIT_NEG
        if x >= self.plant_cfg.limit_switch_at:
            bits |= corelib.IN_LIMIT_POS
        return bits

    def drive(self) -> float:
        """What the actuator delivers for the current outputs: force [N] (or speed in VFD mode)."""
        o, c = self.outputs, self.plant_cfg
        if not o.drive_enable:
            return 0.0
        full = c.vfd_full_speed if c.vfd_tau > 0 else c.actuator_full_scale
        magnitude = o.dac_code / DAC_MAX_CODE * full
        if c.vfd_tau <= 0:
            magnitude = drive_force(magnitude, c.actuator_deadband)
        towards_pos = bool(o.direction) != c.dir_invert
        return magnitude if towards_pos else -magnitude

    # -- host side
    def write(self, data: bytes) -> None:
        """Bytes from the host arrive at the board's UART."""
        if data:
            self.core.rx(bytes(data))
            self._persist_eeprom()

    def read(self) -> bytes:
        """Bytes the board's UART has sent since the last read."""
        out = bytes(self._outbox)
        self._outbox.clear()
        return out

    def push(self, force: float, duration_s: float, at_s: float | None = None) -> None:
        """A disturbance force on the cart [N] for duration_s, starting now or at simulated time at_s."""
        if at_s is None or at_s <= self.time_s:
            self.pushes.append(Push(force, duration_s))
        else:
            self.scheduled.append((at_s, force, duration_s))
            self.scheduled.sort()

    def set_pendulum(self, theta: float, thetadot: float = 0.0) -> None:
        self.plant.state[2], self.plant.state[3] = theta, thetadot

    # -- time
    def tick(self) -> corelib.CoreOutputs:
        """10 ms: sample sensors, run the firmware's step, hold its outputs over the interval."""
        # the UART's credit for this tick (it sends at most what the line carries in 10 ms, out of the core's queue)
        self._uart_credit = min(self._uart_credit + UART_BYTES_PER_TICK, 4 * UART_BYTES_PER_TICK)
        delay = min(max(self.plant_cfg.step_delay_s, 0.0), TICK_S)
        held = self.drive() if delay > 0 else 0.0  # the previous tick's output, still on the drive
        self.outputs, self.last_snapshot, sent = self.core.tick_moved(
            self._cart_count(),
            self.gray_port(),
            self.switches | self.limit_switches(),
            int(self._uart_credit),
            last_step_us=int(round(delay * 1e6)) if self.plant_cfg.step_delay_reported else 0,
        )
        self._uart(sent)
        state = self.last_snapshot.state
        if self.plant.hold_theta is not None:
            if state in RELEASE_STATES or (self.release_in_excite and state == STATE_EXCITE):
                # the loop closed, or a fall test (or a released excitation) began: the hand lets go
                self.plant.hold_theta = None
                self.released = True
        elif self.hold:
            self._hand_after(state)
        while self.scheduled and self.scheduled[0][0] <= self.time_s + 1e-9:
            _, force, duration = self.scheduled.pop(0)
            self.pushes.append(Push(force, duration))
        disturbance = 0.0
        for p in self.pushes:
            disturbance += p.force
            p.remaining_s -= TICK_S
        self.pushes = [p for p in self.pushes if p.remaining_s > 1e-9]
        drive = self.drive()
        if disturbance and self.plant_cfg.vfd_tau <= 0:
            drive += disturbance
            held += disturbance
        if delay > 0:
            self.plant.step(delay, held)
            self.plant.step(TICK_S - delay, drive)
        else:
            self.plant.step(TICK_S, drive)
        self.ticks += 1
        return self.outputs

    def _hand_after(self, state: int) -> None:
        """The hand after a run: once the drive has been off (IDLE or FAULT: a DISARM, a STOP, a fault) for
        HAND_DELAY_S, put the pendulum upright at theta0 and the cart back at x0, and hold it for the next
        ARM, as a person at the rig does; so `pendulum clear` is not refused by a limit switch the fallen
        cart rests on, and a session goes on without restarting the simulator."""
        if state in DRIVE_STATES:
            self._idle_ticks = 0
            return
        self._idle_ticks += 1
        if self._idle_ticks * TICK_S >= HAND_DELAY_S:
            self.plant.state = [self.x0, 0.0, self.theta0, 0.0]
            self.plant.hold_theta = self.theta0
            self.released = False
            self.hand_resets += 1
            self._idle_ticks = 0

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / TICK_S))):
            self.tick()

    def _uart(self, data: bytes) -> None:
        """The bytes the UART sent this tick (up to its credit): an idle line does not bank more than a tick's."""
        self._uart_credit -= len(data)
        self._outbox += data
        if not data:
            self._uart_credit = min(self._uart_credit, UART_BYTES_PER_TICK)

    def _persist_eeprom(self) -> None:
        if not self.eeprom_path:
            return
        image = self.core.eeprom()
        if image != self._eeprom_seen:
            tmp = Path(str(self.eeprom_path) + ".tmp")
            tmp.write_bytes(image)
            tmp.replace(self.eeprom_path)
            self._eeprom_seen = image

    # -- observation
    @property
    def time_s(self) -> float:
        return self.ticks * TICK_S

    def snapshot(self) -> corelib.CoreSnapshot:
        return self.core.snapshot()

    def state_name(self) -> str:
        return STATE_NAMES.get(self.core.snapshot().state, "?")


STATE_NAMES = {code: name for name, code in codes("STATE").items()}
FAULT_NAMES = {code: name for name, code in codes("FAULT").items()}
STATE_RUNNING = codes("STATE")["RUNNING"]
RELEASE_STATES = {code for name, code in codes("STATE").items() if name in ("RUNNING", "FALL")}
STATE_EXCITE = codes("STATE").get("EXCITE", -1)
# states in which the firmware may drive the cart (the hand keeps off): ARMED, RUNNING, HOMING, and the
# identification experiments (EXCITE, FALL)
DRIVE_STATES = {
    code for name, code in codes("STATE").items() if name in ("ARMED", "RUNNING", "HOMING", "EXCITE", "FALL")
}
HAND_DELAY_S = 1.0  # the hand puts the pendulum back this long after the drive went off


def serve_pty(
    board: SimBoard,
    realtime: bool = True,
    link: str | None = None,
    duration_s: float | None = None,
    on_ready=None,
    speed: float = 1.0,
) -> None:
    """Serves `board` on a new pseudo-terminal until interrupted (or for duration_s simulated seconds).

    The slave side is put in raw mode and kept open here, so clients may come and go. Writes to a
    full pty are dropped, as a UART with nobody listening loses its bytes."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    path = os.ttyname(slave)
    if link:
        try:
            claim_link(link)
            os.symlink(path, link)
        except OSError as e:
            os.close(master)
            os.close(slave)
            raise OSError(f"cannot create link {link}: {e.strerror or e}") from None
    if on_ready:
        on_ready(path)
    period = TICK_S / speed if realtime else 0.0
    next_tick = time.monotonic()
    end_tick = None if duration_s is None else board.ticks + int(round(duration_s / TICK_S))
    try:
        while end_tick is None or board.ticks < end_tick:
            if realtime:
                delay = next_tick - time.monotonic()
                if delay > 0:
                    select.select([master], [], [], delay)
                    if time.monotonic() < next_tick:
                        _pump_in(master, board)
                        continue
                elif delay < -0.5:  # fell far behind (machine busy): do not try to catch up in a burst
                    next_tick = time.monotonic()
            _pump_in(master, board)
            board.tick()
            out = board.read()
            if out:
                try:
                    os.write(master, out)
                except OSError as e:
                    if e.errno not in (errno.EAGAIN, errno.EIO):
                        raise
            next_tick += period
    finally:
        os.close(master)
        os.close(slave)
        if link and os.path.islink(link) and os.readlink(link) == path:  # ours still: remove it
            os.unlink(link)


def claim_link(link: str) -> None:
    """Makes ``link`` free for a new board's symlink: a dangling link (its board gone) is removed; a link to
    a live pty (another board is serving it) or anything that is not a symlink is refused (OSError)."""
    if os.path.islink(link):
        if os.path.exists(link):  # the pty it names exists: its board is running
            raise OSError(
                errno.EEXIST,
                f"it points at a live board ({os.readlink(link)}); stop that one "
                "(Ctrl-C in its terminal) or choose another --link",
            )
        os.unlink(link)  # dangling: left by a board that was killed
    elif os.path.exists(link):
        raise OSError(errno.EEXIST, "it exists and is not a link; choose another --link")


def _pump_in(master: int, board: SimBoard) -> None:
    while True:
        try:
            data = os.read(master, 4096)
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EIO):
                return
            raise
        if not data:
            return
        board.write(data)
