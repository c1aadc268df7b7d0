"""A supervised run: arm with a heartbeat, log and watch telemetry, and always disarm at the end.

:func:`run` is what ``pendulum run`` does: the board gets a HEARTBEAT timeout before it is armed, and
the host keeps it fed (every frame counts as a heartbeat; the client sends HEARTBEAT every third of the
timeout) for as long as the session lasts. However the session ends -- the duration reached, Ctrl-C, the
board latching a fault, a link error -- the host sends DISARM (when the board is still ARMED/RUNNING),
turns telemetry off and puts the heartbeat back to what it was. When the host cannot do that (the
process killed with SIGKILL, the machine hanging, the USB cable pulled) the board's heartbeat fires
instead: no valid frame for the timeout latches FAULT HEARTBEAT with the drive off.
"""

from __future__ import annotations

import datetime as _dt
import time
from typing import Any, Callable

from host.errors import BoardError, BoardRefused
from host.firmware import defs as fd
from host.link import protocol as P
from host.link.client import Client, NackError, TelemetryStats

# The shortest heartbeat a host process can keep fed reliably: the client sends one every third of the
# timeout, and a loaded machine may stall a Python process for tens of milliseconds.
MIN_HEARTBEAT_MS = 50
MAX_HEARTBEAT_MS = 0xFFFF  # the firmware takes every u16 (rounded up to whole 10 ms ticks; docs/protocol.md)
DEFAULT_HEARTBEAT_MS = 500


def check_heartbeat(ms: int) -> int:
    """ms when it is a usable heartbeat timeout, else ValueError naming the range."""
    if not MIN_HEARTBEAT_MS <= int(ms) <= MAX_HEARTBEAT_MS or int(ms) != ms:
        raise ValueError(f"heartbeat timeout {ms} ms: give {MIN_HEARTBEAT_MS} .. {MAX_HEARTBEAT_MS} ms")
    return int(ms)


def arm_with_heartbeat(c: Client, heartbeat_ms: int) -> None:
    """HEARTBEAT(heartbeat_ms) then ARM: from now on host silence for heartbeat_ms latches FAULT HEARTBEAT."""
    c.heartbeat(check_heartbeat(heartbeat_ms))
    c.arm()


def _refuse_unless_idle(st: P.Status) -> None:
    if st.state_name == "FAULT":
        raise BoardRefused(f"the board is in FAULT {st.fault_name}: remove the cause, then pendulum clear")
    if st.state_name in ("ARMED", "RUNNING"):
        raise BoardRefused(
            f"the board is already {st.state_name} (armed by another command, unsupervised "
            "by this one): pendulum disarm first"
        )
    if st.state_name != "IDLE":
        raise BoardRefused(f"the board is {st.state_name}: wait until it is IDLE (pendulum status), then try again")


def run(
    c: Client,
    out: str | None,
    heartbeat_ms: int = DEFAULT_HEARTBEAT_MS,
    duration: float | None = None,
    decimation: int = 1,
    on_frame: Callable[[P.Telemetry, TelemetryStats, float], None] | None = None,
) -> dict:
    """Arm ``c``'s board under a heartbeat, log telemetry to ``out`` (CSV, or None), return a summary.

    Ends after ``duration`` seconds (None: until Ctrl-C), on Ctrl-C (KeyboardInterrupt is caught: it is the
    normal way to end a session), or when the board leaves ARMED/RUNNING by itself (a fault).  Any other
    exception (a link error) propagates after the clean-up.  The summary's ``ended`` is ``"duration"``,
    ``"interrupted"``, ``"fault"`` or ``"left_running"``; ``fault`` the board's latched reason.
    ``on_frame(frame, stats, elapsed_s)`` is called for every telemetry frame (live view).
    """
    check_heartbeat(heartbeat_ms)
    if not 1 <= decimation <= 255:
        raise ValueError("telemetry decimation is 1..255")
    st = c.status()
    _refuse_unless_idle(st)
    previous_heartbeat = st.heartbeat_timeout_ms
    writer = None
    if out is not None:
        from host.files.logfile import LogWriter

        params = c.get_params()
        info = c.info
        meta = {
            "start_time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "port": c.url,
            "session": "pendulum run",
            "heartbeat_ms": heartbeat_ms,
            "firmware_version": getattr(info, "firmware_version", "?"),
            "protocol_version": getattr(info, "protocol_version", "?"),
            "param_table_hash": f"0x{info.param_table_hash:04X}" if info else "?",
            "state_at_start": st.state_name,
            "fault_at_start": st.fault_name,
            "telemetry_decimation": decimation,
            "tick_s": fd.TICK_S,
            "planned_duration_s": duration,
            "state_order": "x, xdot, theta, thetadot (SI); u = -K x",
            "gains_K": ", ".join(f"{params[k]:.7g}" for k in ("k_x", "k_xdot", "k_theta", "k_thetadot")),
        }
        writer = LogWriter(out, meta, params)
    stats = TelemetryStats()
    rep: dict[str, Any] = {
        "port": c.url,
        "out": None if out is None else str(out),
        "heartbeat_ms": heartbeat_ms,
        "ended": None,
        "state": None,
        "fault": "NONE",
        "frames": 0,
        "dropped": 0,
        "corrupted": 0,
        "running_s": 0.0,
        "peak_abs_theta": 0.0,
        "peak_abs_x": 0.0,
        "disarmed": False,
    }
    last = None
    running_ticks = 0
    prev_tick = None
    t0 = time.monotonic()
    try:
        c.telemetry(decimation)
        try:
            arm_with_heartbeat(c, heartbeat_ms)
        except NackError as e:
            from host.procedures.session import explain_refusal

            raise BoardRefused(explain_refusal(c, e)) from None
        armed_seen = False
        for t in c.telemetry_frames(duration=duration, stats=stats):
            last = t
            if writer is not None:
                writer.write(t, c.last_telemetry_seq)
            if t.state_name == "RUNNING":
                if prev_tick is not None:
                    running_ticks += t.tick - prev_tick
                prev_tick = t.tick
                rep["peak_abs_theta"] = max(rep["peak_abs_theta"], abs(t.theta))
                rep["peak_abs_x"] = max(rep["peak_abs_x"], abs(t.x))
            else:
                prev_tick = None
            if on_frame is not None:
                on_frame(t, stats, time.monotonic() - t0)
            if t.state_name in ("ARMED", "RUNNING"):
                armed_seen = True
            elif armed_seen or t.faulted:
                rep["ended"] = "fault" if t.faulted else "left_running"
                break
        else:
            rep["ended"] = "duration"
    except KeyboardInterrupt:
        rep["ended"] = "interrupted"
    finally:
        rep["disarmed"] = _clean_up(c, previous_heartbeat)
        ticks = stats.ticks
        if writer is not None:
            writer.close(
                {
                    "frames": stats.received,
                    "dropped": stats.dropped,
                    "corrupted": stats.corrupted,
                    "board_seconds": round(ticks * fd.TICK_S, 3),
                    "ended": rep["ended"] or "error",
                    "complete": rep["ended"] is not None,
                }
            )
    try:
        final = c.status()
        rep["state"], rep["fault"] = final.state_name, final.fault_name
    except BoardError:
        if last is not None:
            rep["state"], rep["fault"] = last.state_name, last.fault_name
    rep.update(
        frames=stats.received,
        dropped=stats.dropped,
        corrupted=stats.corrupted,
        running_s=round(running_ticks * fd.TICK_S, 2),
        board_seconds=round(ticks * fd.TICK_S, 3),
    )
    return rep


def _clean_up(c: Client, previous_heartbeat: int) -> bool:
    """DISARM, telemetry off, heartbeat as before; best effort (the link may be gone). True when disarmed."""
    disarmed = False
    for step in ("disarm", "telemetry", "heartbeat"):
        try:
            if step == "disarm":
                c.disarm()  # ACK in ARMED/RUNNING/IDLE; NACK WRONG_STATE in FAULT (drive off anyway)
                disarmed = True
            elif step == "telemetry":
                c.telemetry(0)
            else:
                c.heartbeat(previous_heartbeat)
        except NackError:
            continue
        except BoardError:
            break  # the board is gone: its heartbeat takes over
    return disarmed
