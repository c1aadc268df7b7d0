"""A simulated person at a simulated rig, and a lockstep serial port onto a simulated board: what the
calibration's tests and ``pendulum calibrate --simulate`` use instead of a person and a USB cable.

:class:`SimPerson` is an :class:`host.procedures.calibrate.Operator` that does what each prompt asks with the
simulated plant itself -- holds and tilts the pendulum (the simulated hand), presses the panel's jog
buttons, pushes the cart by hand -- and answers from what it sees on the rig (the plant's true state),
never from the board. :class:`LockstepPort` is a pyserial-like port onto a simulated board that advances
the board only while the host reads, so a session of many simulated seconds takes a fraction of that.

Both take the board duck-typed (``plant``, ``plant_cfg``, ``switches``, ``tick()``, ``write()``,
``read()``: a :class:`host.sim_plant.SimBoard`); this module does not import the simulator.
"""

from __future__ import annotations

from typing import Callable

from host.firmware import corelib

TILT_RAD = 0.06  # how far the person tilts the pendulum towards +x (3.4 deg)
MEASURE_MOVE_M = 0.35  # how far the person jogs for a measured distance


class SimPerson:
    """The person at the rig, acting on the simulated plant. ``narrate(text)`` hears what it does."""

    def __init__(self, board, narrate: Callable[[str], None] | None = None):
        self.b = board
        self.narrate = narrate or (lambda text: None)
        self.said: list[str] = []
        self.asked: list[str] = []
        self.x_start = 0.0
        self.mark = 0.0
        self.moved = 0.0

    @property
    def x(self) -> float:
        return self.b.plant.state[0]

    def _press(self, bits: int, what: str) -> None:
        self.b.switches = bits
        self.narrate(what)

    def _hold(self, theta: float) -> None:
        self.b.plant.hold_theta = theta
        self.b.plant.state[2], self.b.plant.state[3] = theta, 0.0

    def _cart_to_middle(self) -> None:
        self.b.plant.state[0], self.b.plant.state[1] = 0.0, 0.0

    def instruct(self, key: str, text: str) -> None:
        self.said.append(key)
        if key == "upright":
            self._hold(0.0)
            self.narrate("holds the pendulum upright (a hand's slight wobble)")
        elif key == "tilt_pos":
            self._hold(+TILT_RAD)  # towards +x: theta > 0 in the plant's own convention
            self.narrate(f"tilts it {TILT_RAD:g} rad towards the +x end and holds it")
        elif key == "jog_ready":
            self._hold(0.0)
            self._cart_to_middle()
            self.narrate("pushes the cart by hand to the middle of the rail")
        elif key == "mark":
            self.mark = self.x
            self.narrate("marks the cart's position")
        elif key == "catch":
            self._hold(0.0)
            self.narrate("catches the pendulum and holds it upright")
        elif key == "move":
            self._press(corelib.IN_BTN_JOG_NEG, "holds jog -x")
            for _ in range(3000):
                if self.mark - self.x >= MEASURE_MOVE_M:
                    break
                self.b.tick()
            self._press(0, "releases it")
            self.b.plant.state[1] = 0.0  # and stops the cart by hand to measure
            self.moved = self.mark - self.x
        self.narrate("confirms")

    def hold(self, key: str, theta: float, text: str, let_go: str) -> None:
        """pendulum commission: hold the pendulum at theta; the hand lets go when the board enters FALL or
        RUNNING (the simulated board's hand does so by itself) or, with let_go 'excite', when an EXCITE starts;
        'never' holds it throughout."""
        self.said.append(key)
        self.b.switches = 0
        self._hold(theta)
        self.b.release_in_excite = let_go == "excite"
        self.narrate(
            f"holds the pendulum at {theta:+.4f} rad" + ("" if let_go == "never" else f", to let go at {let_go}")
        )

    def show(self, key: str, text: str) -> None:
        self.said.append(key)
        if key == "jog_pos":
            self.x_start = self.x
            self._press(corelib.IN_BTN_JOG_POS, "holds jog +x")
        elif key == "release":
            self._press(0, "releases the jog button")
        elif key == "to_neg":
            self._press(corelib.IN_BTN_JOG_NEG, "holds jog -x")
        elif key == "to_pos":
            self._press(corelib.IN_BTN_JOG_POS, "holds jog +x")
        elif key == "centre_cart":
            self._cart_to_middle()
            self.narrate("pushes the cart by hand to the middle of the rail")
        elif key == "centre":
            self._press(0, "releases the jog button")
            self._cart_to_middle()
            self.narrate("pushes the cart by hand to the middle between the switches")

    def progress(self, key: str, text: str) -> None:
        pass

    def ask_yes_no(self, key: str, text: str) -> bool:
        self.asked.append(key)
        if key != "moved_pos":
            raise ValueError(f"the simulated person has no answer to {key!r}")
        yes = self.x > self.x_start
        self.narrate(f"answers {'yes' if yes else 'no'} (the cart went towards {'+x' if yes else '-x'})")
        return yes

    def ask_number(self, key: str, text: str) -> float:
        self.asked.append(key)
        if key == "switch_distance":
            v = 2 * self.b.plant_cfg.limit_switch_at
        elif key == "measured":
            v = round(self.moved, 3)  # a tape measure: to the millimetre
        else:
            raise ValueError(f"the simulated person has no answer to {key!r}")
        self.narrate(f"answers {v:g} m")
        return v


class LockstepPort:
    """A pyserial-like port onto a simulated board in lockstep: each read with nothing to return ticks the
    board (at most ``ticks_per_read`` ticks of 10 ms). ``Client(port=LockstepPort(board))``."""

    name = "lockstep://sim"

    def __init__(self, board, ticks_per_read: int = 5):
        self.board = board
        self.ticks_per_read = ticks_per_read
        self.timeout = 0.05
        self._rx = bytearray()
        self.is_open = True

    def write(self, data: bytes) -> int:
        self.board.write(bytes(data))
        return len(data)

    def flush(self) -> None:
        pass

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def read(self, n: int = 1) -> bytes:
        for _ in range(self.ticks_per_read):
            if self._rx:
                break
            self.board.tick()
            self._rx += self.board.read()
        out = bytes(self._rx[:n])
        del self._rx[:n]
        return out

    def reset_input_buffer(self) -> None:
        self._rx.clear()

    def close(self) -> None:
        self.is_open = False
