"""``pendulum calibrate``: the guided calibration's prompts and report (the procedure: host.procedures.calibrate)."""

from __future__ import annotations

import argparse
import json
import sys
import time

from host.cli.common import open_board, writable
from host.errors import BoardRefused, UserError
from host.procedures import calibrate as cal
from host.files import paramfile
from host.link.client import Client, NackError

DESCRIPTION = """\
Walk through the rig's calibration with prompts, measuring what the board's raw sensors say (the Gray
code, the cart count, the limit switches) rather than trusting its present parameters:

  1. the angle zero: hold the pendulum upright; the code is averaged over a second (theta_zero_code, to
     a fraction of a count when it flickers; the Gray window moves with it);
  2. the angle sign: tilt the pendulum towards +x (theta_invert);
  3. the drive direction and the cart encoder's sign: hold jog +x on the panel for a moment and say
     whether the cart moved towards +x (dir_invert, x_invert);
  4. the travel: jog to the -x end, then to the +x end; the counts between the switches' trip points and
     their distance (--switch-distance, or asked; or --measure-distance: a distance you measure) give
     x_m_per_count, and half the distance less --soft-margin gives cart_soft_limit;
  5. put the cart in the middle between the switches (shown live): it is zeroed there.

The board must be IDLE (pendulum clear first) with the motor able to move the cart and the pendulum
in your hand. The results go to --out (a parameter file for pendulum flash) and onto the board (RAM);
--save also writes them to the board's EEPROM. A step the host can see ends by itself; the others wait
for Enter. Ctrl-C or a failed step puts the board's parameters back as they were."""

EPILOG = """\
examples:
  pendulum calibrate --port /dev/ttyACM0 --switch-distance 0.90 --out rig-cal.toml --save
  pendulum calibrate --port /dev/ttyACM0 --measure-distance --out rig-cal.toml
  printf '\\n\\ny\\n' | pendulum calibrate ...      # answers from stdin (one line per prompt)
  pendulum calibrate --simulate --invert-direction --zero-code-offset 6 --out sim-cal.toml   # no rig
limits: the zero is as good as the person's "upright" (use a spirit level); the switch trip points are
taken at 100 Hz while jogging (half a tick of travel each); theta_rad_per_count (the encoder's
resolution) and the gains are not calibrated here. docs/commissioning.md has the whole path."""


def register(sub, shared) -> None:
    p = sub.add_parser(
        "calibrate",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="guided calibration: angle zero and sign, drive direction, cart sign, metres per count, soft limit",
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    p.add_argument(
        "--out", default="calibration.toml", metavar="FILE", help="parameter file to write (default calibration.toml)"
    )
    p.add_argument("--save", action="store_true", help="also save the parameters in the board's EEPROM")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--switch-distance",
        type=float,
        metavar="M",
        help="distance between the two limit switches' trip points [m] (default: asked)",
    )
    g.add_argument(
        "--measure-distance",
        action="store_true",
        help="instead, jog at least 30 cm and enter the distance you measured on the rail",
    )
    p.add_argument(
        "--soft-margin",
        type=float,
        default=0.05,
        metavar="M",
        help="cart_soft_limit = half the switch distance less this [m] (default 0.05)",
    )
    p.add_argument(
        "--centre-tolerance",
        type=float,
        default=5.0,
        metavar="MM",
        help="how close to the middle the cart must be when it is zeroed [mm] (default 5)",
    )
    p.add_argument(
        "--step-timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="give up a watched step after S seconds of board time (default 60)",
    )
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for each reply (default 1)")
    s = p.add_argument_group(
        "no rig at hand: --simulate runs the procedure on a simulated rig (the firmware's own "
        "core, lockstep) with a simulated person who does what each prompt asks; the "
        "miswiring options build that rig as pendulum sim does, and afterwards the loop is "
        "armed for 5 s to show it holds"
    )
    s.add_argument("--simulate", action="store_true", help="a simulated rig and person instead of --port")
    s.add_argument(
        "--model", default="seed002", help="(--simulate) the rig's plant model: name or TOML file (default seed002)"
    )
    s.add_argument(
        "--zero-code-offset",
        type=float,
        default=0.0,
        metavar="COUNTS",
        help="(--simulate) the angle encoder mounted COUNTS codes round",
    )
    s.add_argument("--invert-angle", action="store_true", help="(--simulate) the angle encoder counts the other way")
    s.add_argument("--invert-cart", action="store_true", help="(--simulate) the cart encoder counts the other way")
    s.add_argument("--invert-direction", action="store_true", help="(--simulate) the direction output reversed")
    s.add_argument("--m-per-count", type=float, metavar="M", help="(--simulate) the rig's cart travel per count [m]")
    p.set_defaults(handler=cmd_calibrate)


class TerminalOperator:
    """The person at the terminal: prompts on stdout, answers on stdin (a pipe works: one line each)."""

    def __init__(self, args):
        # with --json the prompts go to stderr, so stdout carries the one JSON object only
        self.out = sys.stderr if getattr(args, "json", False) else sys.stdout
        self.tty = self.out.isatty()
        self.step = 0
        self._last = 0.0
        self._width = 0

    def _say(self, key: str, text: str) -> None:
        self._end_progress()
        self.step += 1
        print(f"\n[{self.step}] {text}", file=self.out, flush=True)

    def _line(self, prompt: str) -> str:
        self._end_progress()
        self.out.write(prompt)
        self.out.flush()
        try:
            return input()
        except EOFError:
            raise UserError("no answer: stdin closed (give one line per prompt when piping answers)") from None

    def _end_progress(self) -> None:
        if self._width:
            print(file=self.out, flush=True)
            self._width = 0

    def instruct(self, key: str, text: str) -> None:
        self._say(key, text)
        self._line("    press Enter when done ")

    def show(self, key: str, text: str) -> None:
        self._say(key, text)

    def progress(self, key: str, text: str) -> None:
        now = time.monotonic()
        if not self.tty or now - self._last < 0.1:
            return
        self._last = now
        self.out.write("\r    " + text.ljust(self._width))
        self._width = len(text)
        self.out.flush()

    def ask_yes_no(self, key: str, text: str) -> bool:
        self._say(key, text)
        while True:
            a = self._line("    [y/n] ").strip().lower()
            if a in ("y", "yes"):
                return True
            if a in ("n", "no"):
                return False
            print("    answer y or n", file=self.out)

    def ask_number(self, key: str, text: str) -> float:
        self._say(key, text)
        while True:
            a = self._line("    > ").strip()
            try:
                v = float(a)
                if v > 0:
                    return v
            except ValueError:
                pass
            print("    a positive number, please (metres)", file=self.out)


class _Narrated:
    """--simulate: the prompts as a person would read them, and what the simulated person does."""

    def __init__(self, person, terminal: "TerminalOperator"):
        self.person, self.t = person, terminal
        person.narrate = lambda text: print(f"    (simulated person {text})", file=terminal.out, flush=True)

    def instruct(self, key, text):
        self.t.show(key, text)
        self.person.instruct(key, text)

    def show(self, key, text):
        self.t.show(key, text)
        self.person.show(key, text)

    def progress(self, key, text):
        pass

    def ask_yes_no(self, key, text):
        self.t.show(key, text)
        return self.person.ask_yes_no(key, text)

    def ask_number(self, key, text):
        self.t.show(key, text)
        return self.person.ask_number(key, text)


def _simulated(args):
    """A simulated rig (miswired as asked), its client and the simulated person; the first boot acknowledged."""
    from host.cli.sim import miswired
    from host.errors import ModelError
    from host.sim_plant import PlantConfig, SimBoard
    from host.simulation.person import LockstepPort, SimPerson

    try:
        cfg = PlantConfig.from_model(args.model, angle_noise=params_default("theta_rad_per_count"), seed=1)
    except (ModelError, ValueError) as e:
        raise UserError(str(e)) from None
    cfg = miswired(cfg, args)
    board = SimBoard(cfg, theta0=0.0, hold=True)
    board.tick()
    c = Client(port=LockstepPort(board), timeout=args.timeout)
    c.connect()
    if c.status().state_name == "FAULT":
        c.clear_fault()  # a blank EEPROM's PARAMS_INVALID, as a person acknowledges it
    return board, c, SimPerson(board)


def params_default(name: str) -> float:
    from host.firmware.defs import params_by_name

    return params_by_name()[name].default


def _loop_holds(board, c, seconds: float = 5.0) -> str:
    """--simulate: arm with the pendulum held at 0.02 rad and watch; one line on how it went. Not on a rig whose
    board has no design for it (design_id 0: the shipped gains are Table I's; the firmware refuses ARM)."""
    if int(c.get_param("design_id")) == 0:
        return (
            "the loop was not tried: the board's gains are the shipped design (Table I's pendulum), not one for "
            "this rig (pendulum commission, or pendulum identify and pendulum gains, makes one)"
        )
    board.plant.hold_theta = board.plant.state[2] = 0.02
    c.arm()
    c.telemetry(1)
    running, last = 0, None
    for t in c.telemetry_frames(count=int(seconds * 100) + 100, idle_timeout=5):
        last = t
        if t.state_name == "FAULT":
            break
        running += t.state_name == "RUNNING"
    c.telemetry(0)
    if last is not None and last.state_name == "RUNNING":
        c.disarm()
        return f"the loop held: {running / 100:.1f} s RUNNING, |x| {abs(board.plant.state[0]):.3f} m at the end"
    return f"the loop did NOT hold: FAULT {last.fault_name if last else '?'} after {running / 100:.1f} s RUNNING"


_client = open_board


def cmd_calibrate(args) -> int:
    writable(args.out)
    if args.switch_distance is not None and not args.switch_distance > 0:
        raise UserError("--switch-distance must be positive [m]")
    if args.soft_margin < 0 or args.centre_tolerance <= 0 or args.step_timeout <= 0:
        raise UserError("--soft-margin must be >= 0, --centre-tolerance and --step-timeout positive")
    terminal = TerminalOperator(args)
    op: TerminalOperator | _Narrated = terminal
    board = None
    if args.simulate:
        board, c, person = _simulated(args)
        op = _Narrated(person, terminal)
    else:
        c = _client(args)
    with c:
        res = cal.Calibration(
            c,
            op,
            switch_distance=args.switch_distance,
            measure_distance=args.measure_distance,
            soft_margin=args.soft_margin,
            centre_tolerance=args.centre_tolerance / 1000.0,
            step_timeout=args.step_timeout,
        ).run()
        paramfile.write(args.out, res.values, cal.parameter_file_header(res, c.url))
        if args.save:
            try:
                c.save()
            except NackError as e:
                raise BoardRefused(
                    f"the calibration is in {args.out} and on the board (RAM), but the board refused "
                    f"to save it: {e}; release the jog buttons and run pendulum flash {args.out} "
                    "--save"
                ) from None
        held = _loop_holds(board, c) if board is not None else None
    changed = res.changed()
    d = {
        "out": args.out,
        "saved": bool(args.save),
        "values": res.values,
        "before": res.before,
        "changed": {n: list(v) for n, v in changed.items()},
        "measurements": res.measurements,
        "notes": res.notes,
    }
    if held is not None:
        d["simulated"] = {"loop": held}
    if args.json:
        print(json.dumps(d))
        return 0
    print("\ncalibration:")
    for n, v in res.values.items():
        mark = f"   (was {res.before[n]:g})" if n in changed else "   (unchanged)"
        print(f"  {n:<16} {v:g}{mark}")
    m = res.measurements
    print(
        f"  angle zero measured over {m['zero_frames']} frames: sd {m['zero_code_sd']:.2f} counts, "
        f"+-{m['zero_code_resolution']:.2f} count; switches {m['switch_counts']:.0f} counts apart"
    )
    for note in res.notes:
        print(f"  note: {note}")
    print(
        f"wrote {args.out}; on the board (RAM) and the cart zeroed in the middle; "
        + ("saved to EEPROM" if args.save else "not saved: add --save, or pendulum flash " + args.out + " --save")
    )
    if held is not None:
        print(f"simulated rig: {held}")
    return 0
