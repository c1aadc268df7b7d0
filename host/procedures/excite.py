"""Run one identification experiment on the board and log it (``pendulum excite``).

The board runs the experiment (EXCITE: a step, a chirp or a PRBS on the drive; FALL: the drive off while the
pendulum falls, docs/protocol.md), so its timing is the board's; this module sends the request, logs every
tick's telemetry from just before the start until a little after the board is back in IDLE (or FAULT), and
writes the experiment's settings into the log's header (``experiment_signal``, ``experiment_amplitude``, ...).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

from host.errors import BoardError, BoardRefused
from host.firmware import defs as fd
from host.link import protocol as P
from host.link.client import Client, NackError, TelemetryStats

SIGNALS = ("step", "chirp", "prbs", "fall")  # the EXCITE payload's signal codes 0..3, in order
FIELDS = {1: "signal", 2: "amplitude", 3: "duration", 4: "f_start", 5: "f_end"}  # NACK detail of EXCITE
EXPERIMENT_STATES = ("EXCITE", "FALL")
AFTER_S = 0.3  # logged after the experiment ends


def excite_message(signal: str, amplitude: float, duration: float, f_start: float = 0.0, f_end: float = 0.0):
    if signal not in SIGNALS:
        raise ValueError(f"signal must be one of {', '.join(SIGNALS)}, got {signal!r}")
    return P.Excite(SIGNALS.index(signal), float(amplitude), float(duration), float(f_start), float(f_end))


def refusal(
    e: NackError, signal: str, amplitude: float, duration: float, f_start: float, f_end: float, params: dict
) -> str:
    """An EXCITE NACK as one sentence with the limit that was broken and what to do."""
    field = FIELDS.get(e.detail, "")
    if e.error == "OUT_OF_RANGE":
        why = {
            "amplitude": (
                f"amplitude {amplitude:g} must be 0 for a fall test"
                if signal == "fall"
                else f"amplitude {amplitude:g} must be nonzero and within u_max = {params.get('u_max', float('nan')):g}"
            ),
            "duration": f"duration {duration:g} s must be in (0, 30] s",
            "f_start": (
                f"f_start {f_start:g} must be in (0, 10] Hz"
                if signal == "chirp"
                else f"the bit rate {f_start:g} must be in [1/duration, 50] bit/s (at least one "
                "bit within the experiment)"
            ),
            "f_end": f"f_end {f_end:g} must be in [f_start, 10] Hz",
            "signal": "unknown signal",
        }.get(field, "a value is out of range")
        return f"EXCITE refused: {why}"
    if e.error == "NOT_A_NUMBER":
        return f"EXCITE refused: {field or 'a value'} is not a finite number"
    return ""


def run(
    c: Client,
    out: str,
    signal: str,
    amplitude: float = 0.0,
    duration: float = 5.0,
    f_start: float = 0.0,
    f_end: float = 0.0,
    on_frame: Callable[[P.Telemetry], None] | None = None,
) -> dict:
    """Request the experiment, log it to ``out`` and return a summary.

    Raises
    ------
    BoardRefused
        The board refused (its reason, in words: not IDLE, cart not referenced, a limit broken).
    BoardError
        The link failed; the log is kept, closed with ``complete=False``.

    The log is written beside ``out`` and takes its name only once the board has accepted the experiment: a
    refused request leaves an existing file of that name as it was.
    """
    from host.files.logfile import LogWriter
    from host.procedures.session import board_header, explain_refusal

    msg = excite_message(signal, amplitude, duration, f_start, f_end)
    params = c.get_params()
    meta = {
        **board_header(c),
        "telemetry_decimation": 1,
        "tick_s": fd.TICK_S,
        "experiment_signal": signal,
        "experiment_amplitude": amplitude,
        "experiment_duration_s": duration,
        "experiment_f_start": f_start,
        "experiment_f_end": f_end,
        "state_order": "x, xdot, theta, thetadot (SI); u = -K x",
    }
    st = c.status()
    if st.heartbeat_timeout_ms:
        c.heartbeat_ms = st.heartbeat_timeout_ms
    stats = TelemetryStats()
    c.telemetry(1)
    partial = Path(f"{out}.partial")
    w = LogWriter(partial, meta, params)
    complete, seen, after, end_state, end_fault = False, 0, 0, "", ""
    accepted = False
    try:
        try:
            c.command(msg, context="EXCITE")
        except NackError as e:
            text = refusal(e, signal, amplitude, duration, f_start, f_end, params) or explain_refusal(c, e)
            raise BoardRefused(text) from None
        accepted = True
        limit = int((duration + 5.0) / fd.TICK_S)  # the board ends it; this only guards a silent board
        for t in c.telemetry_frames(stats=stats):
            w.write(t, c.last_telemetry_seq)
            if on_frame is not None:
                on_frame(t)
            if t.state_name in EXPERIMENT_STATES:
                seen += 1
            elif t.state_name == "BRAKING":
                pass  # the experiment's controlled stop: logged, the end is where it ends
            elif seen:
                end_state, end_fault = t.state_name, t.fault_name
                after += 1
                if after * fd.TICK_S >= AFTER_S:
                    break
            if stats.received > limit:
                break
        complete = seen > 0 and bool(end_state)
    finally:
        try:
            c.telemetry(0)
        except BoardError:
            pass
        w.close(
            {
                "frames": stats.received,
                "dropped": stats.dropped,
                "corrupted": stats.corrupted,
                "board_seconds": round(((stats.last_tick or 0) - (stats.first_tick or 0)) * fd.TICK_S, 3),
                "complete": complete,
            }
        )
        if accepted:
            os.replace(partial, out)
        else:
            partial.unlink(missing_ok=True)
    return {
        "out": str(out),
        "signal": signal,
        "frames": stats.received,
        "dropped": stats.dropped,
        "experiment_s": round(seen * fd.TICK_S, 3),
        "ended_in": end_state,
        "fault": end_fault,
        "complete": complete,
    }
