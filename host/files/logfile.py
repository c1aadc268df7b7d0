"""Telemetry logs: CSV with commented metadata (``pendulum log`` writes, ``pendulum plot`` reads).

    t_s,tick,seq,state,state_name,fault,fault_name,flags,flag_names,...
    # pendulum telemetry log
    # start_time: 2025-01-01T12:00:00+00:00
    # firmware_version: 0.1.0
    # ...
    # param k_x = -3.1623
    # ...
    0.00,1234,17,2,RUNNING,0,NONE,7,direction|drive_enabled|sensor_ok,...
    # end: frames=2000 dropped=0 corrupted=0 board_seconds=19.99 wall_seconds=20.0 complete=True

The column names are the first line (so ``np.genfromtxt(f, names=True, delimiter=",", comments="#")``
and ``pd.read_csv(f, comment="#")`` both read the file as it is); every other line starting with '#' is a
comment: meta lines ``# key: value``, parameter lines ``# param NAME = VALUE``, event lines ``# event {json}``
between the rows (:meth:`LogWriter.event`: a command any client sent, a refusal, a change of the board's state
or fault; :func:`read` returns them as ``meta["events"]``), the footer ``# end: ...``.
The columns are :data:`COLUMNS`. ``state``, ``fault`` and ``flags`` are the protocol's codes, and next to
them ``state_name``, ``fault_name`` and ``flag_names`` (set flags joined by '|') say the same in words.
``theta_raw`` and ``x_raw`` are the sensors converted with the logged calibration parameters (the Gray
code through theta_zero_code, theta_rad_per_count, theta_invert; the count times x_m_per_count,
x_invert), next to the firmware's estimates ``theta`` and ``x``.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from host.errors import LogFileError
from host.firmware.defs import TICK_S
from host.link import protocol as P

COLUMNS = (
    "t_s",
    "tick",
    "seq",
    "state",
    "state_name",
    "fault",
    "fault_name",
    "flags",
    "flag_names",
    "gray_raw",
    "gray_code",
    "theta_raw",
    "quad_count",
    "x_raw",
    "x",
    "xdot",
    "theta",
    "thetadot",
    "u",
    "dac_code",
    "step_us",
    "overruns",
    "quad_illegal",
    "rx_errors",
)
TEXT_COLUMNS = ("state_name", "fault_name", "flag_names")  # words; every other column is a number


def gray_to_binary(g: int) -> int:
    b = g
    b ^= b >> 4
    b ^= b >> 2
    b ^= b >> 1
    return b


def raw_angle(gray_raw: int, params: dict) -> float:
    code = gray_to_binary(gray_raw)
    th = (code - params.get("theta_zero_code", math.nan)) * params.get("theta_rad_per_count", math.nan)
    return -th if params.get("theta_invert") else th


def raw_position(quad_count: int, params: dict) -> float:
    x = quad_count * params.get("x_m_per_count", math.nan)
    return -x if params.get("x_invert") else x


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.9g}"
    return str(v)


class LogWriter:
    """Writes the header at construction, one row per telemetry frame, flushed as it goes."""

    def __init__(self, path: str | Path, meta: dict, params: dict):
        self.path = Path(path)
        self.params = dict(params)
        try:
            self._f = open(self.path, "w", newline="")
        except OSError as e:
            raise LogFileError(f"{self.path}: cannot write: {e.strerror}") from None
        self._w = csv.writer(self._f, lineterminator="\n")
        self._w.writerow(COLUMNS)
        self._f.write("# pendulum telemetry log\n")
        for k, v in meta.items():
            self._f.write(f"# {k}: {v}\n")
        self._f.write(
            "# codes: state "
            + " ".join(f"{c}={n}" for c, n in sorted(P.STATE_NAME.items()))
            + "; fault "
            + " ".join(f"{c}={n}" for c, n in sorted(P.FAULT_NAME.items()))
            + "; flags (bit) "
            + " ".join(f"{i}={n}" for i, n in enumerate(P.FLAG_NAMES))
            + "\n"
        )
        for name, v in params.items():
            self._f.write(f"# param {name} = {_fmt(v)}\n")
        self._f.flush()
        self._t0: int | None = None
        self.rows = 0
        self.events = 0

    def write(self, t: P.Telemetry, seq: int | str | None = "") -> None:
        if self._t0 is None:
            self._t0 = t.tick
        row = (
            round((t.tick - self._t0) * TICK_S, 4),
            t.tick,
            seq,
            t.state,
            t.state_name,
            t.fault,
            t.fault_name,
            t.flags,
            "|".join(P.flag_names(t.flags)) or "-",
            t.gray_raw,
            gray_to_binary(t.gray_raw),
            raw_angle(t.gray_raw, self.params),
            t.quad_count,
            raw_position(t.quad_count, self.params),
            t.x,
            t.xdot,
            t.theta,
            t.thetadot,
            t.u,
            t.dac_code,
            t.step_us,
            t.overruns,
            t.quad_illegal,
            t.rx_errors,
        )
        self._w.writerow([_fmt(v) for v in row])
        self._f.flush()
        self.rows += 1

    def event(self, ev: dict) -> None:
        """One event line, ``# event {json}``: ``tick`` (the board's), ``t_s`` (from the log's first frame when
        it is known), ``kind`` (``command``, ``refused``, ``state``, ``link``, ``note``), ``source`` (who sent
        the command, or ``board``) and ``text``, plus what the kind carries (``changes`` of a SET_PARAM:
        name -> [old, new])."""
        import json

        ev = dict(ev)
        ev.pop("wall", None)
        tick = ev.get("tick")
        if tick is not None and self._t0 is not None:
            ev["t_s"] = round((tick - self._t0) * TICK_S, 4)
        self._f.write("# event " + json.dumps(ev, separators=(",", ":")) + "\n")
        self._f.flush()
        self.events += 1

    def close(self, footer: dict | None = None) -> None:
        if self._f.closed:
            return
        if footer:
            self._f.write("# end: " + " ".join(f"{k}={v}" for k, v in footer.items()) + "\n")
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _value(text: str):
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read(path: str | Path):
    """(meta, params, columns): meta and params as dicts, columns name -> numpy array (floats; strings for
    :data:`TEXT_COLUMNS`). Reads logs with the column names first and with them after the comments."""
    import numpy as np

    try:
        text = Path(path).read_text()
    except OSError as e:
        raise LogFileError(
            f"{path}: cannot read: {e.strerror}; give a log that pendulum log, run or excite wrote (--out)"
        ) from None
    except UnicodeDecodeError as e:
        raise LogFileError(
            f"{path}: not a text file (byte 0x{e.object[e.start]:02x} at offset {e.start}), so not a pendulum log; "
            "give a log that pendulum log, run or excite wrote (--out)"
        ) from None
    meta: dict = {}
    params: dict = {}
    body = []
    for line in text.splitlines():
        if line.startswith("#"):
            s = line[1:].strip()
            if s.startswith("event "):
                import json

                try:
                    meta.setdefault("events", []).append(json.loads(s[6:]))
                except ValueError:
                    pass
            elif s.startswith("param ") and "=" in s:
                name, v = s[6:].split("=", 1)
                params[name.strip()] = _value(v)
            elif s.startswith("end:"):
                for kv in s[4:].split():
                    if "=" in kv:
                        k, v = kv.split("=", 1)
                        meta["end_" + k] = _value(v)
            elif ":" in s:
                k, v = s.split(":", 1)
                meta[k.strip()] = v.strip()
        elif line.strip():
            body.append(line)
    if not body:
        raise LogFileError(f"{path}: no CSV header line (is this a pendulum log?)")
    rows = list(csv.reader(io.StringIO("\n".join(body))))
    header, data = rows[0], rows[1:]
    missing = {"t_s", "theta", "x", "u"} - set(header)
    if missing:
        raise LogFileError(f"{path}: columns {sorted(missing)} missing")
    cols = {}
    for i, name in enumerate(header):
        if name in TEXT_COLUMNS:
            cols[name] = np.array([r[i] for r in data if len(r) == len(header)], dtype=str)
            continue
        try:
            cols[name] = np.array([float(r[i]) if r[i] != "" else math.nan for r in data if len(r) == len(header)])
        except ValueError:
            raise LogFileError(f"{path}: column {name} is not numeric") from None
    return meta, params, cols
