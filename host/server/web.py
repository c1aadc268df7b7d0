"""The dashboard: an aiohttp application on the port owner (a page, a websocket of telemetry, a JSON API).

Routes (all but the page's static files need the token that ``pendulum serve`` prints, as a ``token`` query
parameter, the ``pendulum_token`` cookie the page sets, or an ``X-Pendulum-Token`` header; a POST must carry
JSON and, when the browser sends an Origin, come from this server's own origin):

    GET  /                         the page (``/?token=...`` once; the cookie keeps it)
    GET  /ws                       websocket: {"type": "hello"|"tel"|"event"|"summary"|"params", ...}
    GET  /api/state                the owner's summary, the parameters with their table entries
    GET  /api/events               the events kept (the last 5000)
    POST /api/command              {"cmd": "stop"|"arm"|"disarm"|"clear"}
    POST /api/param                {"name": NAME, "value": NUMBER}: SET_PARAM then GET_PARAM (the read-back)
    POST /api/log/start|stop       {"name": optional file name}; the log goes to the server's log folder
    GET  /api/logs                 the logs there; /api/logs/NAME the CSV; /api/logs/NAME/plot.png its plot

docs/dashboard.md is the user's guide.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import re
import sys
from pathlib import Path

from aiohttp import WSMsgType, web

from host.errors import BoardError, LogFileError
from host.firmware import defs as fd
from host.link import protocol as P
from host.server.owner import DASHBOARD_HEARTBEAT_MS, PortOwner, Subscriber
from host.server.recording import ServerLog, safe_name

STATIC = Path(__file__).resolve().parent / "static"
TOKEN_COOKIE = "pendulum_token"
MAX_BODY = 16 * 1024
SEND_PERIOD_S = 0.02  # telemetry batches to a browser (a frame waits at most this long)
COMMANDS = {"stop": P.Stop, "arm": P.Arm, "disarm": P.Disarm, "clear": P.ClearFault}
OWNER_KEY: web.AppKey = web.AppKey("owner", PortOwner)
CONF_KEY: web.AppKey = web.AppKey("conf", dict)


def _token_ok(request: web.Request) -> bool:
    token = request.app[CONF_KEY]["token"]
    given = (
        request.headers.get("X-Pendulum-Token") or request.query.get("token") or request.cookies.get(TOKEN_COOKIE) or ""
    )
    return hmac.compare_digest(given.encode(), token.encode())


def _same_origin(request: web.Request) -> bool:
    origin = request.headers.get("Origin")
    return origin is None or origin == f"{request.scheme}://{request.host}"


@web.middleware
async def guard(request: web.Request, handler):
    path = request.path
    if path.startswith("/static/") or path == "/favicon.ico":
        return await handler(request)
    if not _token_ok(request):
        if path == "/":
            return web.Response(
                status=403,
                content_type="text/plain",
                text="pendulum dashboard: open the address `pendulum serve` printed (it carries the "
                "token), e.g. http://127.0.0.1:8765/?token=...\n",
            )
        return web.json_response(
            {"ok": False, "error": "missing or wrong token: use the address pendulum serve printed"}, status=403
        )
    if request.method == "POST":
        if not _same_origin(request):
            return web.json_response(
                {"ok": False, "error": "refused: the request comes from another origin"}, status=403
            )
        if request.content_type != "application/json":
            return web.json_response({"ok": False, "error": "send JSON (Content-Type: application/json)"}, status=415)
    if path == "/ws" and not _same_origin(request):
        return web.json_response({"ok": False, "error": "refused: another origin"}, status=403)
    return await handler(request)


async def _json_body(request: web.Request) -> dict:
    try:
        body = await request.json()
    except (ValueError, UnicodeDecodeError):
        raise web.HTTPBadRequest(
            text=json.dumps({"ok": False, "error": "the body is not JSON"}), content_type="application/json"
        ) from None
    if not isinstance(body, dict):
        raise web.HTTPBadRequest(
            text=json.dumps({"ok": False, "error": "the body must be a JSON object"}), content_type="application/json"
        )
    return body


def _bad(text: str, status: int = 400) -> web.Response:
    return web.json_response({"ok": False, "error": text}, status=status)


async def page(request: web.Request) -> web.StreamResponse:
    resp = web.FileResponse(STATIC / "index.html")
    if request.query.get("token"):
        resp.set_cookie(TOKEN_COOKIE, request.query["token"], httponly=True, samesite="Strict")
    return resp


def param_table() -> list[dict]:
    return [
        {
            "id": p.id,
            "name": p.name,
            "type": p.type,
            "min": p.min,
            "max": p.max,
            "unit": p.unit,
            "live": p.live,
            "description": p.description,
        }
        for p in fd.load_params()
    ]


def _finite(v):
    return v if not (isinstance(v, float) and not math.isfinite(v)) else None


async def state(request: web.Request) -> web.Response:
    owner = request.app[OWNER_KEY]
    return web.json_response(
        {
            "ok": True,
            **owner.summary(),
            "params": {k: _finite(v) for k, v in owner.params.items()},
            "table": param_table(),
            "log": _log_info(request),
        }
    )


def _refusal(reply: P.Nack) -> str:
    """A NACK in words: the error, why, and for a parameter its range."""
    why = re.sub(r"\s*\(detail = [^)]*\)", "", P.ERR_DESCRIPTION.get(reply.error, reply.error_name))
    p = reply.param
    if p is not None and reply.error_name == "OUT_OF_RANGE":
        why += f": {p.name} takes {p.min:g} .. {p.max:g}" + (f" {p.unit}" if p.unit not in ("", "-") else "")
    elif p is not None:
        why += f" ({p.name})"
    return f"{reply.error_name}: {why}"


async def events(request: web.Request) -> web.Response:
    return web.json_response({"ok": True, "events": list(request.app[OWNER_KEY].events)})


async def command(request: web.Request) -> web.Response:
    owner = request.app[OWNER_KEY]
    body = await _json_body(request)
    cmd = body.get("cmd")
    if cmd not in COMMANDS:
        return _bad(f"unknown command {cmd!r}; one of {', '.join(COMMANDS)}")
    try:
        if cmd == "arm" and owner.heartbeat_ms == 0:
            # a run armed from a browser is kept alive by the server while a dashboard is connected
            await owner.request(P.Heartbeat(DASHBOARD_HEARTBEAT_MS), source="dashboard")
        reply = await owner.request(COMMANDS[cmd](), source="dashboard")
    except BoardError as e:
        return _bad(str(e), 503)
    if isinstance(reply, P.Nack):
        if cmd == "arm" and owner.heartbeat_owner == "dashboard":
            await owner.request(P.Heartbeat(0), source="server")
        return web.json_response(
            {"ok": False, "error": f"{cmd.upper()} refused", "reason": _refusal(reply), "nack": reply.error_name}
        )
    return web.json_response({"ok": True, "cmd": cmd})


async def set_param(request: web.Request) -> web.Response:
    owner = request.app[OWNER_KEY]
    body = await _json_body(request)
    name, value = body.get("name"), body.get("value")
    table = fd.params_by_name()
    if not isinstance(name, str) or name not in table:
        return _bad(f"unknown parameter {name!r}")
    p = table[name]
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            return _bad(f"{name}: {value!r} is not a number")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return _bad(f"{name}: the value must be a finite number")
    if p.is_integer and float(value) != int(value):
        return _bad(f"{name} is an integer ({p.type})")
    try:
        reply = await owner.request(P.SetParam.from_values([(p.id, value)]), source="dashboard")
        if isinstance(reply, P.Nack):
            return web.json_response(
                {
                    "ok": False,
                    "name": name,
                    "error": "refused",
                    "reason": _refusal(reply),
                    "nack": reply.error_name,
                    "value": _finite(owner.params.get(name)),
                }
            )
        back = await owner.request(P.GetParam(p.id), source="server", quiet=True)
    except BoardError as e:
        return _bad(str(e), 503)
    got = back.value if isinstance(back, P.ParamValue) else None
    if got is not None:
        owner.params[name] = got
    return web.json_response({"ok": True, "name": name, "value": _finite(got)})


def _log_info(request: web.Request) -> dict:
    conf = request.app[CONF_KEY]
    cur = conf.get("log")
    return {"recording": cur.path.name if cur else None, "last": conf.get("last_log")}


async def log_start(request: web.Request) -> web.Response:
    conf, owner = request.app[CONF_KEY], request.app[OWNER_KEY]
    body = await _json_body(request)
    if conf.get("log"):
        return _bad(f"already recording {conf['log'].path.name}; stop it first", 409)
    if not owner.connected:
        return _bad("the board is not connected", 503)
    try:
        conf["log"] = ServerLog(owner, conf["log_dir"], body.get("name"))
    except (OSError, LogFileError) as e:
        return _bad(f"cannot start the log: {e}", 500)
    return web.json_response({"ok": True, "name": conf["log"].path.name})


async def log_stop(request: web.Request) -> web.Response:
    conf = request.app[CONF_KEY]
    cur = conf.pop("log", None)
    if cur is None:
        return _bad("no log is recording", 409)
    rep = cur.stop()
    conf["last_log"] = rep["name"]
    return web.json_response({"ok": True, **rep})


async def logs(request: web.Request) -> web.Response:
    d: Path = request.app[CONF_KEY]["log_dir"]
    files = sorted(d.glob("*.csv"), key=lambda p: p.stat().st_mtime, reverse=True) if d.is_dir() else []
    return web.json_response({"ok": True, "logs": [{"name": p.name, "bytes": p.stat().st_size} for p in files]})


def _log_path(request: web.Request) -> Path:
    d: Path = request.app[CONF_KEY]["log_dir"]
    name = request.match_info["name"]
    path = d / name
    if safe_name(name) != name or not path.is_file():
        # the API's answers are JSON, a refusal's too (aiohttp's own 404 is plain text)
        raise web.HTTPNotFound(
            text=json.dumps({"ok": False, "error": f"no log {name!r} in the server's log folder (GET /api/logs)"}),
            content_type="application/json",
        )
    return path


async def log_file(request: web.Request) -> web.StreamResponse:
    path = _log_path(request)
    return web.FileResponse(path, headers={"Content-Disposition": f'attachment; filename="{path.name}"'})


async def log_plot(request: web.Request) -> web.StreamResponse:
    path = _log_path(request)
    png = path.with_suffix(".png")
    if not png.exists() or png.stat().st_mtime < path.stat().st_mtime:
        # `pendulum plot` in a process of its own: matplotlib in a thread of this one holds the interpreter lock
        # for seconds, and this process's loop owns the port and beats a dashboard run's heartbeat (a stalled
        # beat is a FAULT HEARTBEAT on a simulated board at --speed 4 on a loaded machine)
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "host",
            "plot",
            str(path),
            "--out",
            str(png),
            stdout=asyncio.subprocess.DEVNULL,
            stderr=asyncio.subprocess.PIPE,
        )
        _, err = await proc.communicate()
        if proc.returncode != 0:
            lines = err.decode(errors="replace").strip().splitlines()
            said = lines[-1].removeprefix("pendulum plot: error: ") if lines else f"exit {proc.returncode}"
            return _bad(f"the log's plot failed: {said}", 422)
    return web.FileResponse(png)


async def websocket(request: web.Request) -> web.WebSocketResponse:
    owner = request.app[OWNER_KEY]
    ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=MAX_BODY)
    await ws.prepare(request)
    rows: list = []
    events: list = []

    def on_tel(wall: float, t: P.Telemetry) -> None:
        rows.append([t.tick, round(wall * 1000.0, 1), t.x, t.xdot, t.theta, t.thetadot, t.u, t.state, t.fault, t.flags])

    def on_event(ev: dict) -> None:
        events.append(ev)

    sub = Subscriber(on_telemetry=on_tel, on_event=on_event, name="dashboard")
    owner.subscribers.append(sub)
    owner.dashboards += 1
    await ws.send_json(
        {
            "type": "hello",
            "table": param_table(),
            "params": {k: _finite(v) for k, v in owner.params.items()},
            "summary": owner.summary(),
            "events": list(owner.events)[-50:],
            "states": P.STATE_NAME,
            "faults": P.FAULT_NAME,
            "flags": list(P.FLAG_NAMES),
            "log": _log_info(request),
        }
    )

    async def sender() -> None:
        next_summary = 0.0
        loop = asyncio.get_running_loop()
        while not ws.closed:
            await asyncio.sleep(SEND_PERIOD_S)
            if rows:
                batch = rows[:]
                rows.clear()
                await ws.send_str(json.dumps({"type": "tel", "rows": batch}, allow_nan=True))
            while events:
                await ws.send_json({"type": "event", "event": events.pop(0)})
            if loop.time() >= next_summary:
                next_summary = loop.time() + 0.5
                await ws.send_json(
                    {
                        "type": "summary",
                        "summary": owner.summary(),
                        "log": _log_info(request),
                        "params": {k: _finite(v) for k, v in owner.params.items()},
                    }
                )

    task = asyncio.create_task(sender())
    try:
        async for msg in ws:
            if msg.type == WSMsgType.ERROR:
                break
    finally:
        task.cancel()
        owner.dashboards -= 1
        if sub in owner.subscribers:
            owner.subscribers.remove(sub)
    return ws


async def no_icon(request: web.Request) -> web.Response:
    return web.Response(status=204)


def make_app(owner: PortOwner, token: str, log_dir: Path) -> web.Application:
    """The dashboard's application for ``owner``; ``token`` guards it, logs go to ``log_dir``."""
    app = web.Application(middlewares=[guard], client_max_size=MAX_BODY)
    app[OWNER_KEY] = owner
    app[CONF_KEY] = {"token": token, "log_dir": Path(log_dir)}
    app.router.add_routes(
        [
            web.get("/", page),
            web.get("/favicon.ico", no_icon),
            web.get("/ws", websocket),
            web.get("/api/state", state),
            web.get("/api/events", events),
            web.post("/api/command", command),
            web.post("/api/param", set_param),
            web.post("/api/log/start", log_start),
            web.post("/api/log/stop", log_stop),
            web.get("/api/logs", logs),
            web.get("/api/logs/{name}", log_file),
            web.get("/api/logs/{name}/plot.png", log_plot),
        ]
    )
    app.router.add_static("/static/", STATIC)
    return app
