"""``pendulum commission``: the guided path from a blank board to a validated, saved design (the procedure:
host.commission.procedure)."""

from __future__ import annotations

import argparse
import json
import shutil
import sys

from host.cli.calibrate import TerminalOperator, _Narrated
from host.cli.common import open_board
from host.errors import UserError

DESCRIPTION = """\
Commission a rig in one guided command, from a blank, calibrated or half-commissioned board to a design
made for it, tried in closed loop and saved. Every step is recorded in DIR/commission.json when it
completes; run the same command again to resume after the last completed step (--redo STEP repeats a
step and everything after it). The steps:

   1. check       HELLO, the board IDLE; a VFD is told it is a speed drive (--vfd-full-scale, --brake-decel)
   2. calibrate   the guided calibration of pendulum calibrate, saved (skipped with --calibrated)
   3. first_fall  one fall from 0.01 rad, drive off: the pendulum's omega (no controller is needed)
   4. breakaway   force drive: short steps with the pendulum held until the cart moves: the breakaway
                  command and the drive's full-scale acceleration
   5. experiments falls, released chirps and the drive's chirps planned from omega and the breakaway
                  (release angles so a fall lasts 1.5 s, bands around omega, travel within 0.25 m), the
                  cart brought back to the middle before each (you jog or push it; x shown live)
   6. identify    the model from the logs (DIR/rig_id.toml); newtons only with --cart-mass
   7. design      pendulum gains for that model, with its reach sweep (DIR/gains.toml)
   8. first_run   20 s of closed loop at 0.7 of u_max and 0.6 of the soft limit
   9. validate    verdict: 20 s up, peak |theta| <= 0.005 rad and |x| <= 0.07 m after 5 s, and how well
                  the model predicts the run (horizon 1.5/omega)
  10. save        the design at its full limits flashed and saved to EEPROM

You are told what to do with your hands at each step (hold the pendulum at an angle, let it go when the
board starts a fall or when the cart moves, catch it). The loop is closed only with the gains designed
for the rig's measured omega. --simulate runs it all on a simulated board of --model with a simulated
person who follows the same prompts."""

EPILOG = """\
examples:
  pendulum commission --port /dev/ttyACM0 --dir my-rig --switch-distance 0.90
  pendulum commission --port /dev/ttyACM0 --dir my-rig --calibrated --cart-mass 6.3
  pendulum commission --port /dev/ttyACM0 --dir my-rig --actuator vfd --vfd-full-scale 1 --brake-decel 1
  pendulum commission --simulate --model seed002 --dir sim-rig        # unattended, no rig (or --model FILE.toml)
limits: a jog must move the cart (on a high-friction rig raise jog_dac_code: --jog-dac-code); the
identification's limits are docs/identification.md's; a rig whose first run
fails the targets is not saved. docs/commissioning.md has the whole path."""


def register(sub, shared) -> None:
    p = sub.add_parser(
        "commission",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="guided commissioning: calibrate, experiments planned from the rig, identify, design, "
        "a first closed-loop run, validate, save (resumable)",
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    p.add_argument(
        "--dir",
        required=True,
        metavar="DIR",
        help="where the logs, the model, the design and commission.json (the progress) go",
    )
    p.add_argument(
        "--actuator",
        choices=("force", "vfd"),
        default="force",
        help="the drive: a force drive (u in N) or a VFD in speed mode (u in m/s); default force",
    )
    p.add_argument(
        "--cart-mass",
        type=float,
        metavar="KG",
        help="the moving mass, cart and pendulum, weighed [kg]: the force drive's newtons (without it "
        "they assume the base model's; the design does not depend on it)",
    )
    p.add_argument(
        "--base", default="seed002", help="base model: what experiments cannot determine (m, l) (default seed002)"
    )
    p.add_argument(
        "--switch-distance",
        type=float,
        metavar="M",
        help="calibration: distance between the limit switches' trip points [m] (default: asked)",
    )
    p.add_argument("--calibrated", action="store_true", help="the board is calibrated already: skip step 2")
    p.add_argument(
        "--theta-rad-per-count",
        type=float,
        metavar="RAD",
        help="the angle encoder's resolution [rad per code] from its datasheet, when it is not the "
        "firmware's default (seed 002's 0.0046927); calibration does not measure it",
    )
    p.add_argument(
        "--vfd-full-scale",
        type=float,
        default=1.0,
        metavar="M/S",
        help="VFD: the drive's nominal speed at DAC code 4095 [m/s] (default 1)",
    )
    p.add_argument(
        "--brake-decel",
        type=float,
        default=1.0,
        metavar="M/S2",
        help="VFD: its deceleration ramp, no larger than its manual's [m/s^2] (default 1)",
    )
    p.add_argument(
        "--jog-dac-code",
        type=int,
        metavar="CODE",
        help="the panel jog's DAC code, when the default (600) does not move the cart (friction)",
    )
    p.add_argument("--redo", metavar="STEP", help="repeat STEP and every step after it")
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for each reply (default 1)")
    s = p.add_argument_group("no rig at hand")
    s.add_argument(
        "--simulate",
        action="store_true",
        help="a simulated board of --model (lockstep, simulated time) and a simulated person",
    )
    s.add_argument("--model", default="seed002", help="(--simulate) the rig's plant model: name or TOML file")
    s.add_argument(
        "--noise",
        type=float,
        default=0.002,
        metavar="RAD",
        help="(--simulate) uniform angle noise on the encoder [rad] (default 0.002)",
    )
    s.add_argument("--fresh", action="store_true", help="(--simulate) start DIR afresh (remove it first)")
    p.set_defaults(handler=cmd_commission)


def _simulated(args):
    from host.link.client import Client
    from host.simulation.person import LockstepPort, SimPerson
    from host.sim_plant import PlantConfig, SimBoard

    cfg = PlantConfig.from_model(args.model, angle_noise=args.noise, seed=1)
    board = SimBoard(cfg, theta0=0.0, hold=False)  # no magic hand: the simulated person does what is asked
    board.tick()
    c = Client(port=LockstepPort(board), timeout=args.timeout)
    c.connect()
    return c, SimPerson(board)


class _CommissionTerminal(TerminalOperator):
    def hold(self, key: str, theta: float, text: str, let_go: str) -> None:
        self.instruct(key, text)


class _NarratedCommission(_Narrated):
    def hold(self, key, theta, text, let_go):
        self.t.show(key, text)
        self.person.hold(key, theta, text, let_go)


def cmd_commission(args) -> int:
    from pathlib import Path

    from host.commission.procedure import STEPS, Commission, Options

    if args.cart_mass is not None and not args.cart_mass > 0:
        raise UserError("--cart-mass must be positive [kg]")
    if args.redo and args.redo not in STEPS:
        raise UserError(f"--redo: no step {args.redo!r}; the steps are {', '.join(STEPS)}")
    terminal = _CommissionTerminal(args)
    if args.simulate:
        if args.fresh and Path(args.dir).exists():
            shutil.rmtree(args.dir)
        c, person = _simulated(args)
        op: _NarratedCommission | _CommissionTerminal = _NarratedCommission(person, terminal)
        poll = 0.0
    else:
        c, op, poll = open_board(args), terminal, 0.2
    opts = Options(
        kind=args.actuator,
        base=args.base,
        cart_mass=args.cart_mass,
        switch_distance=args.switch_distance,
        calibrated=args.calibrated,
        vfd_full_scale=args.vfd_full_scale,
        brake_decel=args.brake_decel,
        poll_s=poll,
        theta_rad_per_count=args.theta_rad_per_count,
        jog_dac_code=args.jog_dac_code,
    )
    out = terminal.out

    def say(text):
        print(text, file=out, flush=True)

    with c:
        com = Commission(c, op, args.dir, opts, say=say)
        if args.redo:
            for step in STEPS[STEPS.index(args.redo) :]:
                com.state["done"].pop(step, None)
        rep = com.run()
    rep["rig_seconds"] = com.state.get("rig_seconds", 0.0)
    if args.json:
        print(json.dumps(rep, default=float))
    else:
        v = rep.get("validate", {})
        print(
            f"\ncommissioned: {args.dir} (rig time {rep['rig_seconds']:.1f} s of experiments); verdict "
            f"{v.get('verdict', '?')}; the model {rep['identify']['model']}, the design {rep['design']['gains']}, "
            + (
                f"saved on the simulated board, which ends with this command (on a board of yours: pendulum flash "
                f"--port PORT {rep['design']['gains']} --save)"
                if args.simulate
                else "saved on the board"
            ),
            file=sys.stdout,
        )
    return 0
