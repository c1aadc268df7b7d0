"""Starting and stopping a port owner: the board's port, the Unix socket, the dashboard, the record."""

from __future__ import annotations

import asyncio
import os
import secrets
import signal
from pathlib import Path
from typing import Callable

from aiohttp import web

from host.link import server_port
from host.server.owner import PortOwner
from host.server.web import make_app

DEFAULT_HTTP_PORT = 8765


async def serve(
    url: str | None,
    baud: int,
    host: str = "127.0.0.1",
    http_port: int = DEFAULT_HTTP_PORT,
    log_dir: str | Path = "pendulum-logs",
    token: str | None = None,
    on_ready: Callable[[dict], None] | None = None,
    stop: asyncio.Event | None = None,
) -> None:
    """Owns ``url`` until ``stop`` is set (or SIGINT/SIGTERM): opens the board, listens on the Unix socket
    (command-line clients) and on ``host:http_port`` (the dashboard; 0 picks a free port), writes the record
    that lets commands find it, and calls ``on_ready(record)``."""
    if server_port.find_server(url) is not None and url is not None:
        raise OSError(f"{url} is already owned by a running pendulum serve")
    owner = PortOwner(url, baud)
    await owner.start()
    token = token or secrets.token_urlsafe(18)
    sock = server_port.socket_path()
    if sock.exists():
        sock.unlink()
    unix = await asyncio.start_unix_server(owner.serve_client, path=str(sock))
    os.chmod(sock, 0o600)
    runner = web.AppRunner(make_app(owner, token, Path(log_dir).resolve()), access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, host, http_port)
    try:
        await site.start()
    except OSError as e:
        unix.close()
        owner.close()
        raise OSError(
            f"cannot listen on {host}:{http_port} ({e.strerror}); choose another --http-port (0 picks a free one)"
        ) from None
    listening = getattr(site._server, "sockets", None)  # aiohttp's asyncio.Server: the bound port
    bound = listening[0].getsockname()[1] if listening else http_port
    shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
    rec = {
        "pid": os.getpid(),
        "port": owner.url,
        "keys": sorted(server_port.port_keys(owner.url)),
        "socket": str(sock),
        "http": f"http://{shown}:{bound}/",
        "token": token,
        "url": f"http://{shown}:{bound}/?token={token}",
        "log_dir": str(Path(log_dir).resolve()),
    }
    record = server_port.write_record(rec)
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):
            pass
    try:
        if on_ready:
            on_ready(rec)
        await stop.wait()
    finally:
        for p in (record, sock):
            try:
                p.unlink()
            except OSError:
                pass
        unix.close()
        await runner.cleanup()
        owner.close()
