"""Board sessions shared by the command line and the demo: upload a parameter set with read-back
(:func:`flash`) and record telemetry to a CSV log (:func:`record`).

Both take an open :class:`host.link.client.Client` and raise :class:`host.errors.BoardError` subclasses
whose messages are one line that says what to do next.
"""

from __future__ import annotations

import datetime as _dt
import re
import struct
import time
from typing import Callable

from host.errors import BoardRefused
from host.firmware import defs as fd
from host.link import protocol as P
from host.link.client import RELATED_PARAMS, BoardError, Client, NackError, TelemetryStats


def same_value(p: fd.Param, want, got) -> bool:
    """Equal as the board stores them: integers exactly, floats as the same float32 bits."""
    if p.is_integer:
        return int(want) == int(got)
    return struct.pack("<f", float(want)) == struct.pack("<f", float(got))


def refusal_reason(e: NackError, values: dict, before: dict, client: Client) -> str:
    """A NACK on SET_PARAM as one sentence: which value, why, and what it must agree with."""
    why = re.sub(r"\s*\(detail = [^)]*\)", "", P.ERR_DESCRIPTION.get(e.nack.error, e.error))
    name = e.param or f"id {e.detail}"
    value = values.get(e.param, "?") if e.param else "?"
    if e.error == "PARAMS_INVALID" and e.param:
        for group in RELATED_PARAMS:
            if e.param in group:
                others = [n for n in group if n != e.param]
                vals = {n: values.get(n, before.get(n)) for n in others}
                missing = [n for n in others if n not in values or vals[n] is None]
                if missing:
                    vals.update(client.get_params(missing))
                why += "; it must agree with " + ", ".join(
                    f"{n} = {vals[n]:g}" + ("" if n in values else " (board's value)") for n in others
                )
    return f"the board refused parameter {name} = {value}: {e.error} ({why}); nothing was applied"


def flash(c: Client, values: dict, save: bool = False, live: bool = False) -> dict:
    """Upload ``values`` (name -> number), read every one back and compare (float32 bits).

    Parameters
    ----------
    c : Client
        An open, HELLO-checked client.
    values : dict
        Parameter name -> value.
    save : bool
        Also write the parameters to EEPROM (refused by the board while the drive is enabled).
    live : bool
        Allow the upload while ARMED or RUNNING; then every value must be a LIVE parameter, or a non-LIVE
        one equal to the board's (not sent: a file of new gains whose observer is the board's goes through).

    Returns
    -------
    dict
        ``port``, ``written``, ``frames``, ``verified``, ``saved``, ``changed`` (name -> [before, after]).

    Nothing changes when the board refuses any value (the client rolls back what earlier frames applied).
    """
    table = fd.params_by_name()
    asked = list(values)
    st = c.status()
    if st.state_name in ("ARMED", "RUNNING"):
        if not live:
            raise BoardRefused(
                f"the board is {st.state_name}: disarm it first (pendulum disarm), or upload "
                "LIVE parameters only with --live"
            )
        not_live = [n for n in values if n in table and not table[n].live]
        if not_live:  # a file from `pendulum gains --out`: its observer is most often the board's
            current = c.get_params(not_live)
            not_live = [n for n in not_live if not same_value(table[n], values[n], current[n])]
            values = {n: v for n, v in values.items() if table[n].live or n in not_live}
        if not_live:
            shown = ", ".join(not_live[:6]) + (f" and {len(not_live) - 6} more" if len(not_live) > 6 else "")
            raise BoardRefused(
                f"the board is {st.state_name} and {shown} "
                f"{'is' if len(not_live) == 1 else 'are'} not LIVE (changeable only while IDLE) "
                f"and {'differs' if len(not_live) == 1 else 'differ'} from the board's: disarm "
                "first (pendulum disarm); nothing was applied"
            )
        if save:
            raise BoardRefused(
                f"the board is {st.state_name}: saving to EEPROM stops the loop; disarm first, "
                "then pendulum flash --save"
            )
    before = c.get_params(values)
    try:
        frames = c.set_params(values, rollback=True, before=before)
    except NackError as e:
        raise BoardRefused(refusal_reason(e, values, before, c)) from None
    after = c.get_params(values)
    bad = [n for n in values if not same_value(table[n], values[n], after[n])]
    if bad:
        raise BoardError(
            "read-back differs for " + ", ".join(f"{n} (sent {values[n]!r}, board has {after[n]!r})" for n in bad)
        )
    if save:
        c.save()
    changed = {n: [before[n], after[n]] for n in values if not same_value(table[n], before[n], after[n])}
    return {
        "port": c.url,
        "written": len(values),
        "frames": frames,
        "verified": True,
        "saved": save,
        "skipped_same": [n for n in asked if n not in values],
        "state": st.state_name,
        "changed": changed,
    }


def board_header(c: Client) -> dict:
    """A log's first metadata (logs.md): when, where, and which firmware and parameter table wrote it."""
    info = c.info
    assert info is not None, "the client has not read the board's HELLO_INFO (connect() first)"
    return {
        "start_time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "port": c.url,
        "firmware_version": info.firmware_version,
        "protocol_version": info.protocol_version,
        "param_table_hash": f"0x{info.param_table_hash:04X}",
        "param_count": info.param_count,
    }


def record(
    c: Client,
    out: str,
    duration: float | None,
    decimation: int = 1,
    on_frame: Callable[[P.Telemetry, TelemetryStats, float], None] | None = None,
    frames: int | None = None,
) -> dict:
    """Log telemetry for ``duration`` seconds of board time (the board's tick; or, with ``frames``, that many
    frames) to the CSV ``out``; return the summary.

    ``on_frame(frame, stats, elapsed_s)`` is called for every frame (progress display).  The log's footer
    records the frames received, dropped and corrupted, the board time covered (``board_seconds``, first to
    last frame) and the host time spent (``wall_seconds``); a log cut short (the board gone, Ctrl-C) is kept,
    closed with ``complete=False``, and the exception propagates.
    """
    from host.files.logfile import LogWriter

    tick_s = fd.TICK_S
    params = c.get_params()
    st = c.status()
    if st.heartbeat_timeout_ms:
        c.heartbeat_ms = st.heartbeat_timeout_ms  # keep the board's heartbeat fed while we log
    meta = {
        **board_header(c),
        "boot_flags": c.info.boot_flags if c.info else None,
        "state_at_start": st.state_name,
        "fault_at_start": st.fault_name,
        "telemetry_decimation": decimation,
        "tick_s": tick_s,
        **({"planned_duration_s": duration} if duration is not None else {"planned_frames": frames}),
        "state_order": "x, xdot, theta, thetadot (SI); u = -K x",
        "gains_K": ", ".join(f"{params[k]:.7g}" for k in ("k_x", "k_xdot", "k_theta", "k_thetadot")),
    }
    stats = TelemetryStats()
    peak_theta = peak_x = 0.0
    w = LogWriter(out, meta, params)
    complete = False
    t0 = time.monotonic()
    faults: list[dict] = []  # faults the board latched while we logged
    prev: P.Telemetry | None = None
    events = _server_events(c)  # through `pendulum serve`: every client's commands, and the board's
    try:
        c.telemetry(decimation)
        t0 = time.monotonic()
        # duration is the board's time (its tick), not the host's: a simulated board at another speed logs the
        # same run, and a host that stalls does not shorten it
        for t in c.telemetry_frames(count=frames, stats=stats):
            assert stats.first_tick is not None  # set by telemetry_frames before it yields a frame
            w.write(t, c.last_telemetry_seq)
            if events is not None:
                for ev in events.events(0):
                    if ev.get("tick") is None or ev["tick"] >= stats.first_tick:
                        w.event(ev)
            elif prev is not None and (prev.state != t.state or prev.fault != t.fault):
                w.event(state_event(prev, t))
            if t.state == P.STATE["FAULT"] and prev is not None and prev.state != P.STATE["FAULT"]:
                faults.append(
                    {"fault": t.fault_name, "tick": t.tick, "t_s": round((t.tick - stats.first_tick) * tick_s, 2)}
                )
            prev = t
            peak_theta = max(peak_theta, abs(t.theta))
            peak_x = max(peak_x, abs(t.x))
            if on_frame is not None:
                on_frame(t, stats, time.monotonic() - t0)
            # the frame that completes `duration` of board ticks is the last (every frame received is written)
            if duration is not None and (t.tick - stats.first_tick + decimation) * tick_s >= duration - 1e-9:
                break
        complete = True
    finally:
        try:
            c.telemetry(0)
        except BoardError:
            pass
        ticks = stats.ticks
        wall = round(time.monotonic() - t0, 3)
        if events is not None:
            for ev in events.events(0):
                if stats.last_tick is None or ev.get("tick") is None or ev["tick"] <= stats.last_tick:
                    w.event(ev)
            events.close()
        w.close(
            {
                "frames": stats.received,
                "dropped": stats.dropped,
                "corrupted": stats.corrupted,
                "board_seconds": round(ticks * tick_s, 3),
                "wall_seconds": wall,
                "events": w.events,
                "complete": complete,
            }
        )
    return {
        "out": str(out),
        "frames": stats.received,
        "dropped": stats.dropped,
        "corrupted": stats.corrupted,
        "duration_s": duration,
        "board_seconds": round(ticks * tick_s, 3),
        "wall_seconds": wall,
        "peak_abs_theta": peak_theta,
        "peak_abs_x": peak_x,
        "firmware_version": meta["firmware_version"],
        "complete": complete,
        "events": w.events,
        "faults": faults,
        "state_at_end": prev.state_name if prev is not None else st.state_name,
        "through_server": c.server is not None,
    }


def state_event(prev: P.Telemetry, t: P.Telemetry) -> dict:
    """The event a change of state or fault between two frames makes (the form pendulum serve uses)."""

    def words(f: P.Telemetry) -> str:
        return f.state_name + (f" {f.fault_name}" if f.fault else "")

    return {
        "tick": t.tick,
        "kind": "state",
        "source": "board",
        "text": f"{words(prev)} -> {words(t)}",
        "state": t.state_name,
        "fault": t.fault_name,
    }


def _server_events(c: Client):
    """The event stream of the server ``c`` talks through (None without one)."""
    if c.server is None:
        return None
    from host.link.server_port import ControlConnection

    try:
        ctl = ControlConnection(c.server)
        ctl.request("events")
    except (OSError, ValueError) as e:
        raise BoardError(
            f"the server that owns {c.url} does not give its events ({e}); restart pendulum serve"
        ) from None
    return ctl


# ---- refusals in words -------------------------------------------------------------------------------
def _descriptions(kind: str) -> dict[str, str]:
    return {c.name: c.description for c in fd.load_protocol()[1][kind]}


def plain(description: str) -> str:
    """A protocol_defs.def description without its notes for implementers ("(detail = ...)")."""
    return re.sub(r"\s*\(detail = [^)]*\)", "", description)


def _measured(c: Client) -> P.Telemetry | None:
    """One TELEMETRY frame (outside RUNNING its x and theta are the measured ones), or None."""
    try:
        before = c.status().telemetry_decimation
        c.telemetry(1)
        try:
            return next(iter(c.telemetry_frames(count=1, idle_timeout=0.5, keepalive=False)), None)
        finally:
            c.telemetry(before)
    except BoardError:
        return None


def unsafe_causes(c: Client, st: P.Status, arming: bool) -> list[str]:
    """What makes the board answer UNSAFE, from the STATUS flags (the switches), a measured x against
    cart_soft_limit (ARM only) and, by elimination, the panel stop button."""
    flags = set(P.flag_names(st.flags))
    words = _descriptions("FLAG")
    causes = [
        f"the {words[n.upper()].replace(' closed', '')} is closed: move the cart off it (panel jog)"
        for n in ("limit_neg", "limit_pos")
        if n in flags
    ]
    if arming and not causes:
        t = _measured(c)
        limit = c.get_param("cart_soft_limit")
        if t is not None and abs(t.x) > limit:
            causes.append(
                f"the cart is at x = {t.x:+.3f} m, outside cart_soft_limit = {limit:g} m: move it back "
                "(panel jog) or make where it stands x = 0 (pendulum zero)"
            )
    if not causes:
        causes.append("the panel stop button is held: release it")
    return causes


def explain_refusal(c: Client, e: NackError) -> str:
    """A NACK of a supervisor command (ARM, CLEAR_FAULT, DISARM, ZERO_CART, ...) as one sentence: the
    board's state and fault, the cause, and the command to run next."""
    try:
        st = c.status()
    except BoardError:
        return f"{e.cmd} refused: {e.error} ({plain(P.ERR_DESCRIPTION.get(e.nack.error, '?'))})"
    state, fault = st.state_name, st.fault_name
    where = f"the board is in {state}" + (f" {fault}" if st.fault else "")
    why = plain(_descriptions("FAULT").get(fault, "")) if st.fault else ""
    head = f"{e.cmd} refused ({e.error}): {where}"
    nxt = ""
    if e.error == "WRONG_STATE":
        if state == "BRAKING":
            nxt = (
                "; the board is braking the cart to rest (a controlled stop, at most brake_max_ticks): "
                "wait a moment and try again"
            )
        elif state == "FAULT":
            nxt = f" ({why}); acknowledge it first: pendulum clear"
            if fault == "PARAMS_INVALID":
                nxt += ", then pendulum flash FILE --save to keep your parameters"
        elif state in ("ARMED", "RUNNING") and e.cmd == "ARM":
            nxt = "; it is already armed (pendulum disarm to stop)"
        elif e.cmd == "CLEAR_FAULT":
            nxt = "; there is no fault to clear"
    elif e.error == "UNSAFE":
        nxt = "; " + "; ".join(unsafe_causes(c, st, arming=e.cmd == "ARM"))
    elif e.error == "SENSOR_INVALID":
        nxt = (
            "; the angle encoder reads a code outside [gray_min_code, gray_max_code]: bring the pendulum "
            "into the encoder's range (or check its cable)"
        )
    elif e.error == "PARAMS_INVALID":
        nxt = "; the parameters break a cross-parameter rule: pendulum params --port PORT shows them"
    elif e.error == "BUSY":
        nxt = "; disarm first (pendulum disarm)"
    elif e.error == "NOT_DESIGNED":
        nxt = (
            "; the gains are the shipped design, made for seed 002's Table I pendulum (L 5.5 m), which falls on "
            "pendulums shorter than about 2 m: design for this rig first (pendulum commission; or pendulum "
            "gains --model YOUR_RIG.toml --out rig.toml, then pendulum flash rig.toml --save), or, to arm on the "
            "shipped gains on purpose, pendulum set design_id=1"
        )
    elif "REFERENC" in e.error:
        nxt = "; the cart position is not referenced since boot: put the cart at the centre and run pendulum zero" + (
            ", or let the board find it with pendulum home" if "HOME" in P.MSG else ""
        )
    else:
        nxt = f"; {plain(P.ERR_DESCRIPTION.get(e.nack.error, '?'))}"
    return head + nxt
