"""``pendulum sim``: the simulated board on a pseudo-terminal."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from host.errors import ModelError, UserError


def _push(text: str) -> tuple[float, float, float]:
    """'AT:FORCE:DURATION' in seconds, newtons, seconds."""
    try:
        at, force, duration = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"push must be AT:FORCE:DURATION (s:N:s), got {text!r}") from None
    if at < 0 or duration <= 0:
        raise argparse.ArgumentTypeError(f"push {text!r}: AT must be >= 0 and DURATION > 0")
    return at, force, duration


def register(sub, shared) -> None:
    p = sub.add_parser(
        "sim",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="run the simulated board (the firmware's own core + a nonlinear plant) on a pty",
        description="Start a simulated board on a new pseudo-terminal and print its path. The board "
        "runs the firmware core compiled natively, so the bytes on the line are the "
        "board's bytes. Talk to it with any pendulum command: --port PATH.",
        epilog="examples:\n"
        "  pendulum sim --link /tmp/pendulum        # then: pendulum status --port /tmp/pendulum\n"
        "  pendulum sim --noise 0.06 --push 5:8:0.1 # the paper's angle noise, an 8 N push at t = 5 s\n"
        "  pendulum sim --eeprom board.eeprom       # 'save' survives a restart\n"
        "  pendulum sim --invert-direction --zero-code-offset 6   # a miswired rig: pendulum calibrate\n"
        "  pendulum sim --link /tmp/pendulum --panel   # then type: hold 0, jog+, release, where, ...\n"
        "limits: one board per process; the UART is limited to 115200 baud as on the rig.",
    )
    p.add_argument("--model", default="seed002", help="plant model: built-in name or TOML path (default seed002)")
    p.add_argument(
        "--link",
        metavar="PATH",
        help="also make PATH a symlink to the pty (stable name), removed on exit; refused when PATH "
        "links to a live board or is not a symlink, a dangling link (its board killed) is replaced",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="run as fast as the machine allows instead of in real time (same code path)",
    )
    p.add_argument("--speed", type=float, default=1.0, help="real-time factor when not lockstep (default 1)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S simulated seconds (default: until Ctrl-C)")
    p.add_argument("--theta0", type=float, default=0.02, help="initial angle [rad] (default 0.02)")
    p.add_argument("--x0", type=float, default=0.0, help="initial cart position [m] (default 0)")
    p.add_argument(
        "--no-hold",
        action="store_true",
        help="no hand: by default a 'hand' holds the pendulum at theta0 until RUNNING, as a person "
        "does on the rig while arming, and 1 s after the drive goes off (disarm, stop, a fault) "
        "puts the pendulum upright and the cart back at x0 for the next run (docs/simulator.md)",
    )
    p.add_argument(
        "--release-in-excite",
        action="store_true",
        help="the hand also lets go when an EXCITE starts (a released excitation: "
        "docs/identification.md); by default it holds the pendulum through it",
    )
    p.add_argument(
        "--noise",
        type=float,
        default=0.0,
        metavar="RAD",
        help="uniform angle noise amplitude [rad] (the paper used 0.06)",
    )
    p.add_argument(
        "--push",
        type=_push,
        action="append",
        default=[],
        metavar="AT:FORCE:DURATION",
        help="disturbance on the cart: FORCE newtons for DURATION s starting at AT s (repeatable)",
    )
    p.add_argument(
        "--actuator-gain",
        type=float,
        default=1.0,
        help="scale of the real actuator relative to the nominal 30 N full scale (default 1)",
    )
    p.add_argument(
        "--coulomb",
        type=float,
        metavar="N",
        help="cart Coulomb friction [N] (default: the model's; seed 001's rig has 2.53)",
    )
    p.add_argument(
        "--static-friction",
        type=float,
        default=0.0,
        metavar="N",
        help="cart breakaway force at rest [N] (default 0; seed 001's rig has 2.28)",
    )
    p.add_argument(
        "--vfd-tau",
        type=float,
        default=None,
        metavar="S",
        help="a VFD whose cart speed follows the command with this lag [s] (default: the model's actuator "
        "- a VFD model keeps its own tau, a force model stays a force drive)",
    )
    p.add_argument("--eeprom", type=Path, metavar="FILE", help="persist the board's EEPROM in FILE")
    p.add_argument(
        "--panel",
        action="store_true",
        help="read panel and hand commands on stdin (jog+, jog-, stop, arm, zero, release, hold RAD, "
        "let-go, cart X, where): the person at the simulated rig, e.g. for pendulum calibrate",
    )
    w = p.add_argument_group("miswiring (a rig built unlike the firmware's defaults; pendulum calibrate finds each)")
    w.add_argument(
        "--zero-code-offset",
        type=float,
        default=0.0,
        metavar="COUNTS",
        help="the angle encoder mounted COUNTS codes round: upright reads the default "
        "theta_zero_code + COUNTS (its whole window moves with it)",
    )
    w.add_argument(
        "--invert-angle", action="store_true", help="the angle encoder counts down when the pendulum tilts towards +x"
    )
    w.add_argument(
        "--invert-cart", action="store_true", help="the cart encoder counts down when the cart moves towards +x"
    )
    w.add_argument(
        "--invert-direction", action="store_true", help="the direction output high drives the cart towards -x"
    )
    w.add_argument(
        "--m-per-count",
        type=float,
        metavar="M",
        help="the rig's cart travel per quadrature count [m] (default: the model's, which the "
        "firmware's x_m_per_count assumes)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed for the noise (default 0)")
    p.set_defaults(handler=cmd_sim)


def plant_config(args):
    """The simulated rig the options describe: the model's plant, its actuator kept unless --vfd-tau is given."""
    from host.sim_plant import PlantConfig

    try:
        extra = {} if args.vfd_tau is None else {"vfd_tau": args.vfd_tau}
        cfg = PlantConfig.from_model(
            args.model, angle_noise=args.noise, seed=args.seed, static_friction=args.static_friction, **extra
        )
        if args.coulomb is not None:
            cfg.coulomb = args.coulomb
    except (ModelError, ValueError) as e:
        raise UserError(str(e)) from None
    cfg.actuator_full_scale *= args.actuator_gain
    return miswired(cfg, args)


def miswired(cfg, args):
    """``cfg`` wired as the miswiring options (sim's and calibrate --simulate's) say; a bad one is a UserError."""
    try:
        cfg.miswire(
            zero_code_offset=args.zero_code_offset,
            theta_invert=args.invert_angle,
            x_invert=args.invert_cart,
            dir_invert=args.invert_direction,
            x_m_per_count=args.m_per_count,
        )
    except ValueError as e:
        raise UserError(str(e)) from None
    return cfg


def cmd_sim(args) -> int:
    from host.sim_plant import SimBoard, serve_pty

    cfg = plant_config(args)
    board = SimBoard(
        cfg,
        theta0=args.theta0,
        x0=args.x0,
        hold=not args.no_hold,
        eeprom_path=args.eeprom,
        release_in_excite=args.release_in_excite,
    )
    for at, force, duration in args.push:
        board.push(force, duration, at_s=at)
    if args.panel:
        from host.cli.sim_panel import Panel

        Panel(board).feed(sys.stdin)

    def ready(path: str) -> None:
        where = f"{path}" + (f" (linked as {args.link})" if args.link else "")
        print(
            f"simulated board on {where}; model {args.model}; "
            f"{'lockstep' if args.lockstep else f'real time x{args.speed:g}'}; Ctrl-C to stop",
            flush=True,
        )

    def terminate(signum, frame):  # a supervisor's SIGTERM ends the run like Ctrl-C: link removed
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminate)
    try:
        serve_pty(
            board,
            realtime=not args.lockstep,
            link=args.link,
            duration_s=args.duration,
            on_ready=ready,
            speed=args.speed,
        )
    except KeyboardInterrupt:
        pass
    except OSError as e:
        raise UserError(str(e)) from None
    snap = board.snapshot()
    from host.sim_plant import FAULT_NAMES, STATE_NAMES

    print(
        f"stopped after {board.time_s:.2f} simulated s: state {STATE_NAMES.get(snap.state)}, "
        f"fault {FAULT_NAMES.get(snap.fault)}",
        file=sys.stderr,
    )
    return 0
