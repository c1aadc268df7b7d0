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
                    f"{n} = {vals[n]:g}" + ("" if n in values else " (board's value)") for n in others)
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
        Allow the upload while ARMED or RUNNING; then every value must be a LIVE parameter.

    Returns
    -------
    dict
        ``port``, ``written``, ``frames``, ``verified``, ``saved``, ``changed`` (name -> [before, after]).

    Nothing changes when the board refuses any value (the client rolls back what earlier frames applied).
    """
    table = fd.params_by_name()
    st = c.status()
    if st.state_name in ("ARMED", "RUNNING"):
        if not live:
            raise BoardRefused(f"the board is {st.state_name}: disarm it first (pendulum disarm), or upload "
                               "LIVE parameters only with --live")
        not_live = [n for n in values if n in table and not table[n].live]
        if not_live:
            raise BoardRefused(f"the board is {st.state_name} and {', '.join(not_live)} "
                               f"{'is' if len(not_live) == 1 else 'are'} not LIVE (changeable while running): "
                               "disarm first (pendulum disarm)")
        if save:
            raise BoardRefused(f"the board is {st.state_name}: saving to EEPROM stops the loop; disarm first, "
                               "then pendulum flash --save")
    before = c.get_params(values)
    try:
        frames = c.set_params(values, rollback=True, before=before)
    except NackError as e:
        raise BoardRefused(refusal_reason(e, values, before, c)) from None
    after = c.get_params(values)
    bad = [n for n in values if not same_value(table[n], values[n], after[n])]
    if bad:
        raise BoardError("read-back differs for " + ", ".join(f"{n} (sent {values[n]!r}, board has {after[n]!r})"
                                                               for n in bad))
    if save:
        c.save()
    changed = {n: [before[n], after[n]] for n in values if not same_value(table[n], before[n], after[n])}
    return {"port": c.url, "written": len(values), "frames": frames, "verified": True, "saved": save,
            "changed": changed}


def record(c: Client, out: str, duration: float, decimation: int = 1,
           on_frame: Callable[[P.Telemetry, TelemetryStats, float], None] | None = None) -> dict:
    """Log telemetry for ``duration`` seconds to the CSV ``out``; return the summary.

    ``on_frame(frame, stats, elapsed_s)`` is called for every frame (progress display).  The log's footer
    records the frames received, dropped and corrupted and the board time covered; a log cut short (the
    board gone, Ctrl-C) is closed with ``complete = false`` and the exception propagates.
    """
    from host.link.logfile import LogWriter
    tick_s = fd.TICK_S
    params = c.get_params()
    st = c.status()
    if st.heartbeat_timeout_ms:
        c.heartbeat_ms = st.heartbeat_timeout_ms    # keep the board's heartbeat fed while we log
    info = c.info
    meta = {"start_time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "port": c.url, "firmware_version": info.firmware_version, "protocol_version": info.protocol_version,
            "param_table_hash": f"0x{info.param_table_hash:04X}", "param_count": info.param_count,
            "boot_flags": info.boot_flags, "state_at_start": st.state_name, "fault_at_start": st.fault_name,
            "telemetry_decimation": decimation, "tick_s": tick_s, "planned_duration_s": duration,
            "state_order": "x, xdot, theta, thetadot (SI); u = -K x",
            "gains_K": ", ".join(f"{params[k]:.7g}" for k in ("k_x", "k_xdot", "k_theta", "k_thetadot"))}
    stats = TelemetryStats()
    peak_theta = peak_x = 0.0
    w = LogWriter(out, meta, params)
    complete = False
    try:
        c.telemetry(decimation)
        t0 = time.monotonic()
        for t in c.telemetry_frames(duration=duration, stats=stats):
            w.write(t, c.last_telemetry_seq)
            peak_theta = max(peak_theta, abs(t.theta))
            peak_x = max(peak_x, abs(t.x))
            if on_frame is not None:
                on_frame(t, stats, time.monotonic() - t0)
        complete = True
    finally:
        try:
            c.telemetry(0)
        except BoardError:
            pass
        ticks = (stats.last_tick - stats.first_tick) if stats.received else 0
        w.close({"frames": stats.received, "dropped": stats.dropped, "corrupted": stats.corrupted,
                 "board_seconds": round(ticks * tick_s, 3), "complete": complete})
    return {"out": str(out), "frames": stats.received, "dropped": stats.dropped, "corrupted": stats.corrupted,
            "duration_s": duration, "board_seconds": round(ticks * tick_s, 3), "peak_abs_theta": peak_theta,
            "peak_abs_x": peak_x, "firmware_version": info.firmware_version, "complete": complete}
