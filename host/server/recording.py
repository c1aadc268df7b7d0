"""Logs the port owner records itself (the dashboard's start / stop / download), in ``pendulum log``'s form."""

from __future__ import annotations

import datetime as _dt
import re
from pathlib import Path

from host.firmware import defs as fd
from host.link import protocol as P
from host.files.logfile import LogWriter
from host.server.owner import PortOwner, Subscriber


def safe_name(name: str) -> str:
    """A log file name from a user's text: letters, digits, '-', '_' and '.'; '.csv' appended."""
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "log"
    return stem[:80] + ("" if stem.endswith(".csv") else ".csv")


class ServerLog:
    """Every telemetry frame and event from now until :meth:`stop`, to ``directory/name``."""

    def __init__(self, owner: PortOwner, directory: Path, name: str | None = None):
        directory.mkdir(parents=True, exist_ok=True)
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        self.path = directory / safe_name(name or f"dashboard-{stamp}")
        info = owner.info
        meta = {
            "start_time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "port": owner.url,
            "recorded_by": "pendulum serve (dashboard)",
            "firmware_version": info.firmware_version if info else "?",
            "protocol_version": info.protocol_version if info else "?",
            "param_table_hash": f"0x{info.param_table_hash:04X}" if info else "?",
            "telemetry_decimation": 1,
            "tick_s": fd.TICK_S,
            "state_order": "x, xdot, theta, thetadot (SI); u = -K x",
        }
        self.owner = owner
        self.writer = LogWriter(self.path, meta, dict(owner.params))
        self.first_tick: int | None = None
        self.last_tick: int | None = None
        self.dropped = 0
        self._sub = Subscriber(on_telemetry=self._frame, on_event=self._event, name=f"log {self.path.name}")
        owner.subscribers.append(self._sub)

    def _frame(self, wall: float, t: P.Telemetry) -> None:
        if self.last_tick is not None and t.tick - self.last_tick > 1:
            self.dropped += t.tick - self.last_tick - 1
        if self.first_tick is None:
            self.first_tick = t.tick
        self.last_tick = t.tick
        self.writer.write(t, t.tick & 0xFF)

    def _event(self, ev: dict) -> None:
        if self.first_tick is not None:
            self.writer.event(ev)

    def stop(self) -> dict:
        if self._sub in self.owner.subscribers:
            self.owner.subscribers.remove(self._sub)
        ticks = 0 if self.first_tick is None or self.last_tick is None else self.last_tick - self.first_tick
        footer = {
            "frames": self.writer.rows,
            "dropped": self.dropped,
            "corrupted": 0,
            "board_seconds": round(ticks * fd.TICK_S, 3),
            "events": self.writer.events,
            "complete": True,
        }
        self.writer.close(footer)
        return {"path": str(self.path), "name": self.path.name, **footer}
