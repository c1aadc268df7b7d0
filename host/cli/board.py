"""The board subcommands of ``pendulum``: hello, status, flash, arm, disarm, stop, clear, zero,
log, plot, monitor.  :func:`register` adds them to the command line's subparsers.

Every command talks through :class:`host.link.client.Client` (sessions in :mod:`host.procedures.session`); a
board problem (no answer, a NACK, a protocol mismatch, no port) is a :class:`host.errors.BoardError`, which
the command line prints as one line with exit code 2.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time

from host.firmware import defs as fd
from host.link import protocol as P
from host.errors import BoardError, BoardRefused, PendulumError, UserError
from host.procedures import session
from host.link.client import NackError, TelemetryStats
from host.cli.common import open_board, writable

EXIT_GAPS = 1  # pendulum log: the log was written but frames were dropped or corrupted
# the TELEMETRY flags monitor shows: the limit switches, the sensors and the drive (the rest are in status)
MONITOR_FLAGS = ("limit_neg", "limit_pos", "sensor_ok", "drive_enabled", "u_saturated", "referenced")


def _user_error(text: str) -> UserError:
    return UserError(text)


def _board_command(fn):
    """Turns a bad value the client rejects (ValueError, OverflowError) into one line (UserError)."""

    @functools.wraps(fn)
    def wrapper(args):
        try:
            return fn(args)
        except PendulumError:
            raise
        except (ValueError, OverflowError) as e:
            raise _user_error(str(e)) from None

    return wrapper


_open = open_board


def _out(args, obj: dict, text: str | list[str]) -> None:
    if args.json:
        print(json.dumps(obj))
    else:
        print(text if isinstance(text, str) else "\n".join(text))


# ---- hello / status --------------------------------------------------------------------------------
def hello_dict(info: P.HelloInfo, url: str) -> dict:
    return {
        "port": url,
        "protocol_version": info.protocol_version,
        "firmware_version": info.firmware_version,
        "param_table_hash": f"0x{info.param_table_hash:04X}",
        "host_param_table_hash": f"0x{fd.table_hash():04X}",
        "param_count": info.param_count,
        "params_defaulted": info.params_defaulted,
        "params_migrated": info.params_migrated,
        "params_kept": info.kept,
        "params_dropped": info.dropped,
        "params_set_to_default": info.defaulted,
        "params": info.params_summary(),
        "watchdog_reset": info.watchdog_reset,
        "state": info.state_name,
        "fault": info.fault_name,
        "compatible": info.protocol_version == P.PROTOCOL_VERSION and info.param_table_hash == fd.table_hash(),
    }


@_board_command
def cmd_hello(args) -> int:
    with _open(args, check=False) as c:
        d = hello_dict(c.info, c.url)
    text = [
        f"board on {d['port']}: firmware {d['firmware_version']}, protocol {d['protocol_version']} "
        f"(host {P.PROTOCOL_VERSION})",
        f"parameter table {d['param_table_hash']} ({d['param_count']} parameters; "
        f"host {d['host_param_table_hash']})"
        + ("" if d["compatible"] else "  -- MISMATCH: this host refuses to work with the board"),
        f"parameters: {d['params']}",
        f"state {d['state']}, fault {d['fault']}"
        + (", parameters defaulted at boot" if d["params_defaulted"] else "")
        + (", previous run ended in a watchdog reset" if d["watchdog_reset"] else ""),
    ]
    _out(args, d, text)
    return 0 if d["compatible"] else 2


def status_dict(s: P.Status) -> dict:
    d = {f: getattr(s, f) for f in s.__dataclass_fields__}
    d.update(
        state=s.state_name,
        fault=s.fault_name,
        faults_since_clear=P.fault_mask_names(s.fault_mask),
        flag_names=P.flag_names(s.flags),
        uptime_s=round(s.tick * fd.TICK_S, 2),
    )
    return d


@_board_command
def cmd_status(args) -> int:
    with _open(args) as c:
        s = c.status()
        d = status_dict(s)
        d["firmware_version"] = c.info.firmware_version
        d["port"] = c.url
    rows = [
        ("state", d["state"]),
        (
            "fault",
            d["fault"] + (f" (since clear: {', '.join(d['faults_since_clear'])})" if d["faults_since_clear"] else ""),
        ),
        ("flags", ", ".join(d["flag_names"]) or "-"),
        ("uptime", f"{d['uptime_s']} s ({s.tick} ticks)"),
        ("heartbeat", f"{s.heartbeat_timeout_ms} ms" if s.heartbeat_timeout_ms else "off"),
        ("telemetry", f"every {s.telemetry_decimation} ticks" if s.telemetry_decimation else "off"),
        ("cart count", s.quad_count),
        ("step time", f"{s.step_us} us (max {s.step_us_max} us), overruns {s.overruns}"),
        (
            "rx",
            f"ok {s.rx_ok}, crc {s.rx_crc_errors}, cobs {s.rx_cobs_errors}, overflow {s.rx_overflows}, "
            f"short {s.rx_too_short}",
        ),
        ("tx", f"nacks {s.nacks_sent}, dropped {s.tx_dropped}"),
        ("quad illegal", s.quad_illegal),
    ]
    _out(args, d, [f"board on {d['port']} (firmware {d['firmware_version']})"] + [f"  {k:<13} {v}" for k, v in rows])
    return 0


# ---- flash -------------------------------------------------------------------------------------------
@_board_command
def cmd_flash(args) -> int:
    from host.files import paramfile

    values = paramfile.read(args.params)
    if not values:
        raise _user_error(f"{args.params}: no parameters")
    with _open(args) as c:
        rep = session.flash(c, values, save=args.save, live=args.live)
    rep["file"] = args.params
    text = [
        f"flashed {rep['written']} parameters from {args.params} to {rep['port']} in {rep['frames']} frame(s); "
        f"all read back identical; {len(rep['changed'])} changed"
        + (
            f"; {len(rep['skipped_same'])} not LIVE and equal to the board's, not sent (board {rep['state']})"
            if rep.get("skipped_same")
            else ""
        )
    ]
    if args.verbose:
        text += [f"  {n}: {a!r} -> {b!r}" for n, (a, b) in rep["changed"].items()]
    text.append("saved to EEPROM" if rep["saved"] else "not saved: RAM only until power-off (add --save)")
    _out(args, rep, text)
    return 0


# ---- arm / disarm / stop / clear / zero ------------------------------------------------------------------
_ACTIONS = {
    "arm": ("arm", "IDLE -> ARMED: the loop closes once the pendulum is held upright in the capture window"),
    "disarm": ("disarm", "ARMED/RUNNING -> IDLE, drive off"),
    "stop": ("stop", "emergency stop: drive off, FAULT STOP_REQUESTED (pendulum clear to acknowledge)"),
    "clear": ("clear_fault", "clear a latched fault (FAULT -> IDLE)"),
    "zero": (
        "zero_cart",
        "the cart's current position becomes x = 0 and is referenced (IDLE/FAULT): with the cart at the centre",
    ),
    "home": (
        "home",
        "reference the cart: slowly to the -x limit switch, back off, x from the switch "
        "(home_switch_x), to x = 0; waits until done (ARM needs a referenced cart)",
    ),
}


_ARM_DESCRIPTION = """\
IDLE -> ARMED: the loop closes (RUNNING) once the pendulum is held upright in the capture window.
This command arms and exits; nothing supervises the run unless a heartbeat is set. With --heartbeat MS
the board latches FAULT HEARTBEAT (drive off) when no host sends a valid frame for MS, so the next
command must start within MS: pendulum log and pendulum monitor keep the heartbeat fed while they run,
and the board faults within MS after they end. For one process that arms, watches, logs and always
disarms, use pendulum run."""
_ARM_EPILOG = """\
examples:
  pendulum arm --port /tmp/pendulum                       # unsupervised (heartbeat as it is, off after boot)
  pendulum arm --port /tmp/pendulum --heartbeat 2000 && pendulum log --port /tmp/pendulum --duration 20 --out run.csv
  pendulum run --port /tmp/pendulum --heartbeat 500 --out run.csv   # the supervised session"""


def _action(name):
    method = _ACTIONS[name][0]

    @_board_command
    def cmd(args) -> int:
        with _open(args) as c:
            try:
                if getattr(args, "heartbeat", None):  # arm --heartbeat MS: supervised from now on
                    from host.procedures.supervise import check_heartbeat

                    c.heartbeat(check_heartbeat(args.heartbeat))
                getattr(c, method)()
            except NackError as e:
                raise BoardRefused(session.explain_refusal(c, e)) from None
            s = c.status()
        d = {
            "command": name,
            "ok": True,
            "state": s.state_name,
            "fault": s.fault_name,
            "heartbeat_ms": s.heartbeat_timeout_ms,
        }
        text = f"{name}: ok; state {s.state_name}" + (f", fault {s.fault_name}" if s.fault else "")
        if name == "arm" and s.heartbeat_timeout_ms:
            # a heartbeat set earlier still holds: silence now faults the board (pendulum run keeps it fed)
            text += (
                f"; heartbeat {s.heartbeat_timeout_ms} ms is active: the board faults HEARTBEAT unless a "
                "command keeps talking (pendulum run, log or monitor)"
            )
        _out(args, d, text)
        return 0

    return cmd


# ---- log ------------------------------------------------------------------------------------------------------
class _Bar:
    """A one-line progress bar on stderr (only when stderr is a terminal, or forced)."""

    def __init__(self, total: float, enabled: bool):
        self.total, self.enabled, self._last = total, enabled, 0.0

    def update(self, done: float, extra: str = "", force: bool = False) -> None:
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < 0.2):
            return
        self._last = now
        frac = min(1.0, done / self.total) if self.total else 1.0
        n = int(frac * 30)
        sys.stderr.write(f"\r[{'#' * n}{'.' * (30 - n)}] {done:6.1f}/{self.total:g} s {extra}   ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            self.enabled = False
            sys.stderr.write("\n")
            sys.stderr.flush()


@_board_command
def cmd_log(args) -> int:
    if args.duration <= 0:
        raise _user_error("--duration must be positive")
    if not 1 <= args.decimation <= 255:
        raise _user_error("--decimation must be 1..255")
    writable(args.out)
    bar = _Bar(args.duration, not args.no_progress and sys.stderr.isatty() and not args.json)
    seen: list[TelemetryStats] = []

    def progress(t, stats, elapsed):
        if not seen:
            seen.append(stats)
        bar.update(elapsed, f"{stats.received} frames, dropped {stats.dropped}, state {t.state_name}")

    with _open(args) as c:
        try:
            rep = session.record(c, args.out, args.duration, args.decimation, on_frame=progress)
        except (BoardError, KeyboardInterrupt) as e:
            bar.close()
            st = seen[0] if seen else TelemetryStats()
            secs = st.ticks * fd.TICK_S
            why = "interrupted" if isinstance(e, KeyboardInterrupt) else str(e)
            msg = (
                f"log cut short ({why}); kept {args.out}: {st.received} frames over {secs:.2f} s of board "
                f"time of the {args.duration:g} s planned, marked complete=False in its last line"
            )
            if isinstance(e, KeyboardInterrupt):
                print(f"pendulum log: {msg}; {_still_doing(c)}", file=sys.stderr)
                return 130
            raise BoardError(msg) from None
        finally:
            bar.close()
    _out(
        args,
        rep,
        f"wrote {rep['out']}: {rep['frames']} frames over {rep['board_seconds']} s of board time, "
        f"dropped {rep['dropped']}, corrupted {rep['corrupted']}; peak |theta| "
        f"{rep['peak_abs_theta']:.4f} rad, peak |x| {rep['peak_abs_x']:.3f} m",
    )
    if rep["faults"]:
        first = rep["faults"][0]
        raise BoardRefused(
            f"the board latched FAULT {first['fault']} during the log, at t = {first['t_s']:.2f} s "
            f"({_fault_words(first['fault'])}); the drive is off and the log {rep['out']} is complete: "
            "remove the cause, then pendulum clear"
        )
    if rep["dropped"] or rep["corrupted"]:
        print(
            f"pendulum log: {rep['out']} has gaps: {rep['dropped']} frames dropped, {rep['corrupted']} corrupted "
            f"(exit {EXIT_GAPS}); is another program using the port, or the decimation too low for the link?",
            file=sys.stderr,
        )
        return EXIT_GAPS
    return 0


def _fault_words(name: str) -> str:
    return session.plain({c.name: c.description for c in fd.load_protocol()[1]["FAULT"]}.get(name, name))


def _still_doing(c) -> str:
    """What the board does now, in words, after the host let go of it (Ctrl-C on a log)."""
    try:
        st = c.status()
    except BoardError:
        return "the board's state is unknown (no answer)"
    if st.state_name in fd.motion_states() or st.state_name == "BRAKING":
        return (
            f"the board is still {st.state_name} (this command only watched it): pendulum stop or pendulum "
            "disarm ends it"
        )
    return f"the board is {st.state_name}" + (f" {st.fault_name}" if st.fault else "")


# ---- plot ------------------------------------------------------------------------------------------------------
@_board_command
def cmd_plot(args) -> int:
    from host.files.plot import plot
    from pathlib import Path

    out = plot(args.csv, writable(args.out or Path(args.csv).with_suffix(".png"), "--out" if args.out else "plot"))
    _out(args, {"csv": args.csv, "out": str(out)}, f"wrote {out}")
    return 0


# ---- monitor -------------------------------------------------------------------------------------------------------
@_board_command
def cmd_monitor(args) -> int:
    if not 1 <= args.decimation <= 255:
        raise _user_error("--decimation must be 1..255")
    if args.duration is not None and args.duration <= 0:
        raise _user_error("--duration must be positive")
    live = _LivePlot() if args.plot else None  # refuses first when there is no display
    tty = sys.stdout.isatty()
    with _open(args) as c:
        st = c.status()
        if st.heartbeat_timeout_ms:
            c.heartbeat_ms = st.heartbeat_timeout_ms
        window = float(c.get_param("capture_window"))
        c.telemetry(args.decimation)
        stats = TelemetryStats()
        last_print = 0.0
        line = ""
        width = 0
        try:
            for t in c.telemetry_frames(duration=args.duration, stats=stats):
                now = time.monotonic()
                if live:
                    live.add(t)
                if tty and now - last_print < 0.1:  # a terminal: redraw one line 10 times a second
                    continue
                last_print = now
                rate = stats.rate_hz
                flags = P.flag_names(t.flags)
                shown = [f for f in flags if f in MONITOR_FLAGS]
                outside = abs(t.theta) - window
                line = (
                    f"{t.state_name:<7} theta {t.theta:+8.4f} rad  thetadot {t.thetadot:+7.3f} rad/s  "
                    f"x {t.x:+7.3f} m  xdot {t.xdot:+6.3f} m/s  u {t.u:+7.2f}  fault {t.fault_name:<14} "
                    + (f"window {'in' if outside <= 0 else f'+{outside:.4f} rad'}  " if t.state_name == "ARMED" else "")
                    + f"flags {'|'.join(shown) or '-'}  "
                    + (f"{rate:5.1f} Hz" if rate == rate else "  —  Hz")
                    + f"  dropped {stats.dropped}  corrupt {stats.corrupted}  step {t.step_us} us"
                )
                if args.json:
                    print(
                        json.dumps(
                            {
                                "tick": t.tick,
                                "state": t.state_name,
                                "theta": t.theta,
                                "thetadot": t.thetadot,
                                "x": t.x,
                                "xdot": t.xdot,
                                "u": t.u,
                                "fault": t.fault_name,
                                "flags": flags,
                                "capture_window_distance": round(outside, 5) if t.state_name == "ARMED" else None,
                                "rate_hz": round(rate, 2) if rate == rate else None,
                                "dropped": stats.dropped,
                            }
                        ),
                        flush=True,
                    )
                elif tty:
                    sys.stdout.write("\r" + line.ljust(width))
                    width = len(line)
                    sys.stdout.flush()
                else:  # a file or a pipe: one line per frame
                    print(f"{t.tick * fd.TICK_S:9.2f} s  " + line, flush=True)
                if live:
                    live.draw()
        except KeyboardInterrupt:
            pass
        finally:
            try:
                c.telemetry(0)
            except BoardError:
                pass
    if not args.json:
        if tty:
            print()
        print(f"{stats.received} frames, dropped {stats.dropped}, corrupted {stats.corrupted}")
    return 0


class _LivePlot:
    def __init__(self, window: int = 500):
        import collections
        import os
        import matplotlib

        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise UserError(
                "--plot needs a display (DISPLAY is not set; over ssh use -X); without one, record "
                "with pendulum log --out run.csv and draw it with pendulum plot run.csv"
            )
        import matplotlib.pyplot as plt

        if matplotlib.get_backend().lower() in ("agg", "pdf", "ps", "svg", "cairo", "template"):
            raise UserError(
                f"--plot needs an interactive matplotlib backend (this one is "
                f"{matplotlib.get_backend()}); use pendulum log, then pendulum plot"
            )
        self.plt = plt
        plt.ion()
        self.fig, self.axes = plt.subplots(3, 1, sharex=True)
        self.data: collections.deque[tuple[float, float, float, float]] = collections.deque(maxlen=window)
        self.lines = [ax.plot([], [])[0] for ax in self.axes]
        for ax, lab in zip(self.axes, ("theta [rad]", "x [m]", "u [N]")):
            ax.set_ylabel(lab)

    def add(self, t: P.Telemetry) -> None:
        self.data.append((t.tick * fd.TICK_S, t.theta, t.x, t.u))

    def draw(self) -> None:
        if not self.data:
            return
        cols = list(zip(*self.data))
        for i, (line, ax) in enumerate(zip(self.lines, self.axes)):
            line.set_data(cols[0], cols[i + 1])
            ax.relim()
            ax.autoscale_view()
        self.plt.pause(0.001)


# ---- registration --------------------------------------------------------------------------------------------------
def _common(p) -> None:
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for each reply (default 1)")


def register(sub, shared) -> None:
    """Adds the board subcommands to the command line's subparsers (shared: --port, --baud, --json, -v)."""
    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser("hello", parents=[shared], help="identify the board (versions, parameter-table hash)")
    _common(p)
    p.set_defaults(handler=cmd_hello)

    p = sub.add_parser("status", parents=[shared], help="the board's supervisor state and counters")
    _common(p)
    p.set_defaults(handler=cmd_status)

    p = sub.add_parser(
        "flash",
        parents=[shared],
        formatter_class=fmt,
        help="upload a parameter file to the board and read it back",
        description="Upload a parameter file (pendulum gains --out FILE), read back every value "
        "and compare it bit for bit. Refused while ARMED or RUNNING unless --live. If "
        "the board refuses any value, nothing is applied and the parameter is named.\n\n"
        "--live: also while ARMED/RUNNING (tuning while it balances). Only LIVE "
        "parameters change then (pendulum params marks them); a non-LIVE one in the "
        "file that equals the board's value is not sent (so the file of a new design "
        "with the same observer goes through), one that differs refuses the whole "
        "file. --save is IDLE only.",
        epilog="examples:\n  pendulum gains --out rig.toml && pendulum flash --port /tmp/pendulum "
        "rig.toml --save\n"
        "  pendulum gains --q 20,1,10,1 --r 0.01 --out new.toml && "
        "pendulum flash --port /tmp/pendulum --live new.toml",
    )
    p.add_argument("params", metavar="PARAMS.toml", help="parameter file (name = value lines)")
    p.add_argument("--save", action="store_true", help="also write the parameters to EEPROM (IDLE only)")
    p.add_argument(
        "--live", action="store_true", help="allow the upload while ARMED/RUNNING: LIVE parameters only (see above)"
    )
    _common(p)
    p.set_defaults(handler=cmd_flash)

    for name, (_, text) in _ACTIONS.items():
        if name == "arm":
            p = sub.add_parser(
                name, parents=[shared], help=text, formatter_class=fmt, description=_ARM_DESCRIPTION, epilog=_ARM_EPILOG
            )
            p.add_argument(
                "--heartbeat",
                type=int,
                metavar="MS",
                help="first set the board's heartbeat timeout [ms] (50..65535): with no valid frame "
                "from a host for MS while ARMED/RUNNING the board latches FAULT HEARTBEAT "
                "(default: the board's current setting, off after boot)",
            )
        else:
            p = sub.add_parser(name, parents=[shared], help=text)
        _common(p)
        p.set_defaults(handler=_action(name))

    p = sub.add_parser(
        "log",
        parents=[shared],
        formatter_class=fmt,
        help="record telemetry to CSV",
        description="Record TELEMETRY frames to a CSV whose commented header records the firmware "
        "and protocol versions, the parameter-table hash, every parameter value (gains "
        "included) and the start time. Rows are flushed as they arrive; the dropped-frame "
        "count is reported at the end (and written as the last comment line). A log cut "
        "short (board gone, Ctrl-C) is kept, its last line says complete=False.",
        epilog="example:\n  pendulum log --port /tmp/pendulum --duration 20 --out run.csv\n"
        "load it:  pandas.read_csv('run.csv', comment='#')  or\n"
        "          numpy.genfromtxt('run.csv', names=True, delimiter=',', comments='#', "
        "dtype=None, encoding='utf-8')\n"
        f"exit status: 0 complete and gap-free; {EXIT_GAPS} written but frames were dropped or "
        "corrupted;\n  2 error (no board, port busy, unwritable --out, log cut short: file "
        "kept) or the board latched a fault during the log (named; file complete);\n  130 "
        "Ctrl-C (file kept; says whether the board is still running)\n"
        "through a running `pendulum serve` on the same port, the log also records every "
        "command\n  any client sent and every state change as '# event {json}' lines "
        "(docs/dashboard.md)",
    )
    p.add_argument(
        "--duration",
        type=float,
        required=True,
        metavar="S",
        help="seconds of board time to record (the board's tick: under pendulum sim --speed 2 that "
        "is half as many wall seconds)",
    )
    p.add_argument("--out", required=True, metavar="CSV", help="output file")
    p.add_argument(
        "--decimation", type=int, default=1, metavar="N", help="one frame every N ticks (default 1 = 100 Hz)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    _common(p)
    p.set_defaults(handler=cmd_log)

    p = sub.add_parser(
        "plot",
        parents=[shared],
        help="plot a telemetry CSV (theta, x, u) to PNG",
        description="theta, x and u against time, each with its raw sensor value; the limits "
        "the firmware enforces (angle_limit, cart_soft_limit, u_max, from the log's "
        "parameters) as labelled dashed lines; RUNNING shaded green, FAULT red "
        "(labelled with the fault); a log cut short says so in the title.",
    )
    p.add_argument("csv", metavar="run.csv")
    p.add_argument("--out", metavar="PNG", help="output image (default: the CSV's name with .png)")
    p.set_defaults(handler=cmd_plot)

    p = sub.add_parser(
        "monitor",
        parents=[shared],
        help="live view of telemetry (Ctrl-C to stop)",
        description="Live telemetry: on a terminal one line redrawn 10 times a second; into a file "
        "or a pipe one line per frame (board time first); with --json one JSON object "
        "per line. Each shows state, theta, thetadot, x, xdot, u, fault, the limit-switch, "
        "sensor, drive, saturation and reference flags, while ARMED how far |theta| is "
        "outside capture_window (the release catches inside it), and the frame rate in "
        "frames per second of board time (— until two frames came). --plot needs a "
        "display. A browser view with a strip chart: pendulum serve.",
    )
    p.add_argument(
        "--decimation", type=int, default=5, metavar="N", help="one frame every N ticks, 1..255 (default 5 = 20 Hz)"
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--plot", action="store_true", help="also a live matplotlib plot")
    _common(p)
    p.set_defaults(handler=cmd_monitor)
