"""Finding a running port owner (``pendulum serve``) and talking to the board through it.

A server that owns a board's port writes a record into the run directory (:func:`run_dir`): its pid, the
port it owns (as given and resolved), the path of its Unix socket, its dashboard's address and token. A
command that is asked for that port (:func:`find_server`) connects to the socket instead of opening the
port, so every board command works unchanged whether the port is free or owned.

The socket speaks two dialects, chosen by the first line a client sends:

``MUX``
    The board's own frames, both ways (docs/protocol.md). The server gives each command frame a seq of
    its own on the board's line and the reply its client's seq back; telemetry comes at the rate this
    client asked for (TELEMETRY_CFG is answered by the server for this client alone) with a seq counting
    this client's frames, so the client cannot tell the server from the board.
``CTL``
    JSON lines: ``{"op": "info"}``, ``{"op": "events"}`` (then one ``{"event": {...}}`` line per event),
    ``{"op": "release"}`` / ``{"op": "acquire"}`` (the port handed to ``pendulum upload`` and taken back),
    ``{"op": "note", "source": ..., "text": ...}``.

The socket is made in a directory only its user may enter (mode 0700), so only that user's programs reach
it; a web page cannot speak to a Unix socket. See docs/dashboard.md.
"""

from __future__ import annotations

import json
import os
import select
import socket
import tempfile
import time
from pathlib import Path

import serial

RUN_DIR_ENV = "PENDULUM_RUN_DIR"


def run_dir() -> Path:
    """Where servers leave their records and sockets: ``$PENDULUM_RUN_DIR``, else
    ``$XDG_RUNTIME_DIR/pendulum``, else ``<tmp>/pendulum-<uid>``; made with mode 0700."""
    env = os.environ.get(RUN_DIR_ENV)
    if env:
        d = Path(env)
    elif os.environ.get("XDG_RUNTIME_DIR"):
        d = Path(os.environ["XDG_RUNTIME_DIR"]) / "pendulum"
    else:
        uid = os.getuid() if hasattr(os, "getuid") else "user"
        d = Path(tempfile.gettempdir()) / f"pendulum-{uid}"
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    return d


def port_keys(url: str) -> set[str]:
    """The names one port goes by: a URL as written; a path as given (absolute) and resolved (a pty's
    symlink and its /dev/pts node are the same port)."""
    if "://" in url:
        return {url}
    return {os.path.abspath(url), os.path.realpath(url)}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def servers() -> list[dict]:
    """The records of the servers running now (records of dead ones are removed)."""
    out = []
    for f in sorted(run_dir().glob("server-*.json")):
        try:
            rec = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if not _alive(int(rec.get("pid", -1))) or not Path(rec.get("socket", "")).exists():
            try:
                f.unlink()
            except OSError:
                pass
            continue
        rec["record"] = str(f)
        out.append(rec)
    return out


def find_server(url: str | None) -> dict | None:
    """The record of the server that owns ``url``; with no url, the only server running (None when there
    are none or several)."""
    running = servers()
    if url is None:
        return running[0] if len(running) == 1 else None
    keys = port_keys(url)
    for rec in running:
        if keys & set(rec.get("keys", [])):
            return rec
    return None


def write_record(rec: dict) -> Path:
    """Writes this process's server record (mode 0600); returns its path."""
    path = run_dir() / f"server-{os.getpid()}.json"
    tmp = path.with_suffix(".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(rec, f)
    os.replace(tmp, path)
    return path


def socket_path() -> Path:
    return run_dir() / f"server-{os.getpid()}.sock"


class ServerPort:
    """The pyserial calls :class:`host.link.client.Client` makes, on a MUX connection to a server."""

    def __init__(self, rec: dict):
        self.name = rec.get("port", "server")
        self.server = rec
        self.timeout: float | None = 0.05
        self._buf = bytearray()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._sock.connect(rec["socket"])
            self._sock.sendall(b"MUX\n")
        except OSError as e:
            self._sock.close()
            raise serial.SerialException(
                f"cannot reach the server (pid {rec.get('pid')}) that owns {self.name}: {e.strerror}"
            ) from None
        self.is_open = True

    def _fill(self, wait: float | None) -> None:
        r, _, _ = select.select([self._sock], [], [], wait)
        if not r:
            return
        data = self._sock.recv(65536)
        if not data:
            raise serial.SerialException(f"the server that owns {self.name} has gone (pid {self.server.get('pid')})")
        self._buf += data

    @property
    def in_waiting(self) -> int:
        self._fill(0)
        return len(self._buf)

    def read(self, n: int = 1) -> bytes:
        if not self._buf:
            self._fill(self.timeout)
        out = bytes(self._buf[:n])
        del self._buf[:n]
        return out

    def write(self, data: bytes) -> int:
        try:
            self._sock.sendall(data)
        except OSError as e:
            raise serial.SerialException(f"the server that owns {self.name} has gone: {e.strerror}") from None
        return len(data)

    def flush(self) -> None:
        pass

    def reset_input_buffer(self) -> None:
        self._buf.clear()
        while True:
            r, _, _ = select.select([self._sock], [], [], 0)
            if not r or not self._sock.recv(65536):
                return

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            self._sock.close()


class ControlConnection:
    """A CTL connection: JSON requests and replies, and the event stream."""

    def __init__(self, rec: dict, timeout: float = 15.0):
        self.rec = rec
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.settimeout(timeout)
        self._sock.connect(rec["socket"])
        self._sock.sendall(b"CTL\n")
        self._buf = b""

    def request(self, op: str, **fields) -> dict:
        self._sock.sendall((json.dumps({"op": op, **fields}) + "\n").encode())
        line = self._line(None)
        if line is None:
            raise OSError("the server closed the connection")
        return json.loads(line)

    def _line(self, wait: float | None) -> str | None:
        while b"\n" not in self._buf:
            if wait is not None:
                r, _, _ = select.select([self._sock], [], [], wait)
                if not r:
                    return None
            data = self._sock.recv(65536)
            if not data:
                return None
            self._buf += data
        line, self._buf = self._buf.split(b"\n", 1)
        return line.decode()

    def events(self, wait: float = 0.0) -> list[dict]:
        """The events that arrived so far (after ``request("events")``), without blocking longer than wait."""
        out: list[dict] = []
        deadline = time.monotonic() + wait
        while True:
            line = self._line(max(0.0, deadline - time.monotonic()))
            if line is None:
                return out
            msg = json.loads(line)
            if "event" in msg:
                out.append(msg["event"])

    def close(self) -> None:
        self._sock.close()
