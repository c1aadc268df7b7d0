"""``pendulum sim --panel``: the simulated rig's panel and hand, driven by lines on the simulator's stdin.

So that a person (or a script) can do at the simulated rig what ``pendulum calibrate`` and the
commissioning steps ask for, from outside the simulator process:

    jog+ | jog-        hold that jog button (until release)
    stop               hold the STOP button (until release)
    arm | zero         press that button once (100 ms)
    release            let go of every button
    hold RAD           the hand holds the pendulum at RAD (0 = upright, > 0 towards +x)
    let-go             the hand lets go of the pendulum
    cart X             push the cart by hand to X metres (true position, 0 = the rail's middle) and stop it
    where              print the true state: "where x=... xdot=... theta=... state=..."

Commands act at the next tick of the simulated board (they are applied in its own loop). Unknown
commands are answered with one line on stderr and ignored.
"""

from __future__ import annotations

import queue
import sys
import threading

from host.firmware import corelib

BUTTONS = {
    "jog+": corelib.IN_BTN_JOG_POS,
    "jog-": corelib.IN_BTN_JOG_NEG,
    "stop": corelib.IN_BTN_STOP,
    "arm": corelib.IN_BTN_ARM,
    "zero": corelib.IN_BTN_ZERO,
}
MOMENTARY = {"arm", "zero"}
PRESS_TICKS = 10


class Panel:
    def __init__(self, board, out=None, err=None) -> None:
        self.board = board
        self.out = out or sys.stdout
        self.err = err or sys.stderr
        self.commands: queue.Queue[str] = queue.Queue()
        self._momentary: dict[int, int] = {}  # button bit -> ticks left
        self._tick = board.tick
        board.tick = self.tick  # serve_pty calls board.tick(): act inside its loop

    def feed(self, stream) -> threading.Thread:
        """Reads commands from stream (a thread) until it ends."""

        def reader():
            for line in stream:
                if line.strip():
                    self.commands.put(line.strip())

        t = threading.Thread(target=reader, name="sim-panel", daemon=True)
        t.start()
        return t

    def tick(self):
        while True:
            try:
                self.apply(self.commands.get_nowait())
            except queue.Empty:
                break
        for bit in list(self._momentary):
            self._momentary[bit] -= 1
            if self._momentary[bit] <= 0:
                del self._momentary[bit]
                self.board.switches &= ~bit
        return self._tick()

    def apply(self, line: str) -> None:
        b = self.board
        words = line.split()
        cmd, arg = words[0].lower(), words[1:]
        try:
            if cmd in BUTTONS and not arg:
                b.switches |= BUTTONS[cmd]
                if cmd in MOMENTARY:
                    self._momentary[BUTTONS[cmd]] = PRESS_TICKS
            elif cmd == "release" and not arg:
                b.switches = 0
                self._momentary.clear()
            elif cmd == "hold" and len(arg) == 1:
                theta = float(arg[0])
                b.plant.hold_theta = theta
                b.plant.state[2], b.plant.state[3] = theta, 0.0
            elif cmd == "let-go" and not arg:
                b.plant.hold_theta = None
            elif cmd == "cart" and len(arg) == 1:
                b.plant.state[0], b.plant.state[1] = float(arg[0]), 0.0
            elif cmd == "where" and not arg:
                x, xd, th, _ = b.plant.state
                print(f"where x={x:.5f} xdot={xd:.4f} theta={th:.5f} state={b.state_name()}", file=self.out, flush=True)
            else:
                raise ValueError
        except ValueError:
            print(
                f"panel: unknown command {line!r} (jog+, jog-, stop, arm, zero, release, hold RAD, let-go, "
                "cart X, where)",
                file=self.err,
                flush=True,
            )
