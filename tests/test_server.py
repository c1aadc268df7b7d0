"""The port owner (`pendulum serve`, host/server/): clients through it, its events, its web API's refusals.

# Real time: the server is a process holding a real port (a pty), so the board behind it ticks on the wall
# clock (tests/inproc_board.py); the replies and frames checked here do not depend on how fast it ticks.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
import urllib.error
import urllib.request

import pytest

from host.link import protocol as P
from host.link.client import Client
from host.link.server_port import ControlConnection, find_server
from host.server.run import serve
from inproc_board import InProcBoard

TOKEN = "test-token"


@contextlib.contextmanager
def server_on(path: str):
    """A server owning ``path`` in a thread of this process, until the block ends: its record."""
    ready: dict = {}
    loop = asyncio.new_event_loop()
    stop = asyncio.Event()

    def main():
        asyncio.set_event_loop(loop)
        loop.run_until_complete(serve(path, 115200, http_port=0, token=TOKEN, on_ready=ready.update, stop=stop))

    th = threading.Thread(target=main, daemon=True)
    th.start()
    deadline = time.monotonic() + 20
    while not ready and time.monotonic() < deadline and th.is_alive():
        time.sleep(0.05)
    assert ready, "the server did not come up"
    try:
        yield ready
    finally:
        loop.call_soon_threadsafe(stop.set)
        th.join(10)


@pytest.fixture
def served():
    """An in-process board behind a pty and a server owning that pty: (board, record)."""
    with InProcBoard() as board, server_on(board.path) as ready:
        yield board, ready


def test_a_command_for_the_owned_port_goes_through_the_server(served):
    board, rec = served
    assert find_server(board.path)["pid"] == rec["pid"]
    with Client(board.path) as c:
        assert c.server is not None
        info = c.hello()
        assert info.protocol_version == P.PROTOCOL_VERSION
        assert c.status().state_name in ("IDLE", "FAULT")


def test_two_clients_at_once_each_get_their_replies_and_their_telemetry_rate(served):
    board, _ = served
    with Client(board.path) as logger, Client(board.path) as other:
        logger.hello()
        other.hello()
        logger.telemetry(2)  # every other tick, for this client only
        seqs, ticks = [], []
        for t in logger.telemetry_frames(count=20):
            seqs.append(logger.last_telemetry_seq)
            ticks.append(t.tick)
            if len(ticks) == 5:  # the other client works in between
                assert other.status().telemetry_decimation == 0  # it asked for none
                assert other.get_param("k_x") == pytest.approx(logger.get_param("k_x"))
        assert all((b - a) == 2 for a, b in zip(ticks, ticks[1:]))
        assert all(((b - a) & 0xFF) == 1 for a, b in zip(seqs, seqs[1:]))  # no gap the client would count
        assert logger.last_stats.dropped == 0
        assert logger.status().telemetry_decimation == 2


def test_every_client_sees_the_commands_of_the_others_as_events(served):
    board, rec = served
    ctl = ControlConnection(rec)
    assert ctl.request("events")["ok"]
    with Client(board.path) as c:
        c.hello()
        before = c.get_param("k_x")
        c.set_params({"k_x": -50.0})
        with pytest.raises(Exception):
            c.set_params({"u_max": 1e6})  # refused: out of range
    evs = ctl.events(wait=1.0)
    ctl.close()
    sets = [e for e in evs if e["kind"] == "command" and e["command"] == "SET_PARAM"]
    assert sets and sets[0]["changes"]["k_x"] == [pytest.approx(before), -50.0]
    assert "pendulum" in sets[0]["source"] or "pid" in sets[0]["source"]
    refused = [e for e in evs if e["kind"] == "refused"]
    assert refused and refused[0]["error"] == "OUT_OF_RANGE"


def _http(rec, path, body=None, token=TOKEN, headers=None, raw=None):
    url = rec["http"].rstrip("/") + path
    data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
    req = urllib.request.Request(url, data=data, method="POST" if data is not None else "GET")
    if data is not None:
        req.add_header("Content-Type", "application/json")
    if token:
        req.add_header("X-Pendulum-Token", token)
    for k, v in (headers or {}).items():
        req.add_header(k, v)
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read() or b"{}")
    except urllib.error.HTTPError as e:
        text = e.read()
        try:
            return e.code, json.loads(text)
        except ValueError:
            return e.code, {"text": text.decode(errors="replace")}


def test_the_web_api_wants_the_token_and_this_origin(served):
    _, rec = served
    assert _http(rec, "/api/state", token=None)[0] == 403
    assert _http(rec, "/api/state", token="wrong")[0] == 403
    assert _http(rec, "/api/command", {"cmd": "arm"}, token=None)[0] == 403
    code, body = _http(rec, "/api/command", {"cmd": "arm"}, headers={"Origin": "http://evil.example"})
    assert code == 403 and "origin" in body["error"]
    code, body = _http(rec, "/api/state")
    assert code == 200 and body["connected"] and "k_x" in body["params"]


def test_bad_requests_get_a_clear_error_and_change_nothing(served):
    board, rec = served
    with Client(board.path) as c:
        c.hello()
        k_before = c.get_param("k_x")
        for body, words in (
            ({"name": "no_such", "value": 1}, "unknown parameter"),
            ({"name": "k_x", "value": "nan"}, "finite"),
            ({"name": "k_x", "value": [1]}, "finite"),
            ({"name": "capture_ticks", "value": 2.5}, "integer"),
            ({"cmd": "launch"}, None),
        ):
            path = "/api/command" if "cmd" in body else "/api/param"
            code, reply = _http(rec, path, body)
            assert code == 400 and not reply["ok"], reply
            if words:
                assert words in reply["error"]
        assert _http(rec, "/api/param", raw=b"{not json")[0] == 400
        assert _http(rec, "/api/param", raw=b"[" + b"1," * 20000 + b"1]")[0] == 413
        code, reply = _http(rec, "/api/param", {"name": "u_max", "value": 1e6})
        assert code == 200 and not reply["ok"] and reply["nack"] == "OUT_OF_RANGE" and "u_max takes" in reply["reason"]
        assert c.get_param("k_x") == k_before
        code, reply = _http(rec, "/api/param", {"name": "k_x", "value": -55.5})
        assert reply["ok"] and reply["value"] == pytest.approx(-55.5)
        assert c.get_param("k_x") == pytest.approx(-55.5)


@pytest.mark.slow  # ~10 s: the hung client fills its buffers at 100 Hz
def test_a_client_that_stops_reading_is_dropped_not_waited_for(served):
    board, rec = served
    import socket

    hung = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    hung.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    hung.connect(rec["socket"])
    hung.sendall(b"MUX\n" + P.encode(P.TelemetryCfg(1), 1))  # asks for 100 Hz, then never reads
    with Client(board.path) as c:
        c.hello()
        t0 = c.status().tick
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the other client keeps working all along
            st = c.status()
            info = ControlConnection(rec).request("info")
            if info["clients"] == 1:
                break
            time.sleep(0.2)
        assert info["clients"] == 1, "the hung client was never dropped"
        assert st.tick > t0
    hung.close()


def test_released_port_is_free_for_an_upload_and_taken_back(served):
    board, rec = served
    ctl = ControlConnection(rec)
    assert ctl.request("release")["ok"]
    from host.link.client import open_port

    ser = open_port(board.path)  # what avrdude would do: the port is free now
    ser.close()
    assert ctl.request("acquire")["ok"]
    with Client(board.path) as c:
        assert c.hello().protocol_version == P.PROTOCOL_VERSION
    ctl.close()


def test_a_lost_bare_pty_is_not_reopened_when_its_number_comes_back():
    """A server whose board behind /dev/pts/N went away must not take the next terminal the kernel numbers N
    (another simulated board, a shell): it would talk to it and lock it. A device or a --link path is reopened
    (tests/test_serve_e2e.py: the board coming back)."""
    from host.server.owner import comes_back

    from host.link.client import open_port

    first, gone = InProcBoard().start(), False
    try:
        with server_on(first.path) as ready:
            path = first.path
            first.close()  # the board goes away; its server stays
            gone = True
            with InProcBoard() as second:  # the lowest free number: most often the one just given up
                time.sleep(2.5)  # more than the keeper's reconnect period
                if second.path == path:
                    open_port(second.path).close()  # not taken by the first board's server
                info = ControlConnection(ready).request("info")
                assert not info["connected"] and "not reopened" in info["link"], info
    finally:
        if not gone:
            first.close()
    assert not comes_back("/dev/pts/3") and comes_back("/dev/ttyACM0") and comes_back("/tmp/pendulum")


def test_the_control_socket_answers_bad_requests_and_survives_them(served):
    import socket

    _, rec = served

    def exchange(data: bytes) -> list[dict]:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(10)
        s.connect(rec["socket"])
        s.sendall(b"CTL\n" + data)
        s.shutdown(socket.SHUT_WR)
        out = b""
        while chunk := s.recv(65536):
            out += chunk
        s.close()
        return [json.loads(line) for line in out.splitlines()]

    replies = exchange(b'{not json\n[1, 2]\n{"op": "launch"}\n')
    assert [r["ok"] for r in replies] == [False, False, False]
    assert "JSON object with an op" in replies[0]["error"] and "unknown op" in replies[2]["error"]
    replies = exchange(b"x" * 70000 + b"\n")
    assert len(replies) == 1 and "too long" in replies[0]["error"]
    assert ControlConnection(rec).request("info")["connected"]  # the server goes on
