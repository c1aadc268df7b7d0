"""host/link/client.py against the firmware core (CoreLib) ticking in a thread behind a real pty
(and a socket:// link): replies matched by seq among telemetry, NACKs and timeouts as
exceptions, parameter upload all-or-nothing, telemetry loss and corruption counted."""

from __future__ import annotations

import os
import tty

import pytest

from host.link import client as C
from host.firmware import defs as fd
from host.link import protocol as P
from inproc_board import InProcBoard
from waiting import wait_board_ticks


@pytest.fixture
def cl(board):
    c = C.Client(board.path, timeout=2.0)
    c.connect()
    yield c
    c.close()


def defaults():
    """The board's values after boot: the table's defaults, design_id 1 (the test board accepts the shipped
    design, tests/inproc_board.py)."""
    d = {p.name: (int(p.default) if p.is_integer else P.f32(p.default)) for p in fd.load_params()}
    d["design_id"] = 1
    return d


class FrameFilter:
    """Board-side line damage: drops (or corrupts) every n-th frame the board sends."""

    def __init__(self, every: int, corrupt: bool = False, only_type: int | None = None):
        self.every, self.corrupt, self.only_type = every, corrupt, only_type
        self.buf = b""
        self.n = 0
        self.hits = 0

    def __call__(self, data: bytes) -> bytes:
        self.buf += data
        *frames, self.buf = self.buf.split(b"\x00")
        out = bytearray()
        for f in frames:
            try:
                mtype = P.decode_frame(f).type
            except P.ProtocolError:
                mtype = None
            if self.only_type is None or mtype == self.only_type:
                self.n += 1
                if self.n % self.every == 0:
                    self.hits += 1
                    if not self.corrupt:
                        continue
                    f = f[:3] + bytes([f[3] ^ 0x10 or 1]) + f[4:]
            out += f + b"\x00"
        return bytes(out)


def test_hello_and_status(cl):
    info = cl.info
    assert info.protocol_version == P.PROTOCOL_VERSION and info.param_table_hash == fd.table_hash()
    assert info.params_defaulted  # blank EEPROM: defaults and FAULT PARAMS_INVALID at boot
    st = cl.status()
    assert st.state_name == "FAULT" and st.fault_name == "PARAMS_INVALID"
    cl.clear_fault()
    assert cl.status().state_name == "IDLE"


# Real time: the socket:// transport is tested; a board behind a socket ticks on its own clock.
def test_socket_url_transport():
    with InProcBoard(transport="socket") as b:
        with C.Client(b.url, timeout=2.0) as c:
            assert c.connect().param_table_hash == fd.table_hash()
            assert c.get_param("capture_ticks") == int(P.param("capture_ticks").default)


def test_mismatch_refused_with_clear_message():
    info = P.HelloInfo(P.PROTOCOL_VERSION, 0, 1, 0, fd.table_hash() ^ 0x1234, len(fd.load_params()), 0, 0, 0)
    with pytest.raises(C.ProtocolMismatch, match="parameter table"):
        C.check_compatible(info)
    info = P.HelloInfo(P.PROTOCOL_VERSION + 1, 0, 1, 0, fd.table_hash(), len(fd.load_params()), 0, 0, 0)
    with pytest.raises(C.ProtocolMismatch, match=f"protocol version {P.PROTOCOL_VERSION + 1}"):
        C.check_compatible(info)
    C.check_compatible(P.HelloInfo(P.PROTOCOL_VERSION, 0, 1, 0, fd.table_hash(), len(fd.load_params()), 0, 0, 0))


def test_timeouts_never_hang():
    with C.Client("loop://", timeout=0.2) as c:  # our own bytes come back: no board
        with pytest.raises(C.BoardTimeout):
            c.hello()
        with pytest.raises(TimeoutError):  # BoardTimeout is a TimeoutError
            c.status()
    master, slave = os.openpty()  # a pty nobody serves
    try:
        tty.setraw(slave)
        with C.Client(os.ttyname(slave), timeout=0.2) as c:
            with pytest.raises(C.BoardTimeout, match="HELLO"):
                c.connect(attempts=2)
    finally:
        os.close(master)
        os.close(slave)


def test_cannot_open_is_a_board_error(tmp_path):
    with pytest.raises(C.BoardError, match="cannot open"):
        C.Client(str(tmp_path / "nope"), timeout=0.2)


def test_get_set_params_roundtrip(cl):
    cl.clear_fault()
    new = {"k_x": -4.25, "k_theta": -180.125, "capture_ticks": 33, "estimator": 0}
    assert cl.set_params(new) == 1
    got = cl.get_params(new)
    assert got == {k: P.f32(v) if fd.params_by_name()[k].type == "F32" else v for k, v in new.items()}
    assert isinstance(got["capture_ticks"], int)
    cl.restore_defaults()  # the table's defaults, design_id 0 included: not a design
    assert cl.get_params() == {**defaults(), "design_id": 0}


def test_nack_maps_to_named_exceptions(cl):
    with pytest.raises(C.NackError) as e:
        cl.set_params({"u_max": 501.0})
    assert e.value.error == "OUT_OF_RANGE" and e.value.param == "u_max" and e.value.cmd == "SET_PARAM"
    assert "u_max" in str(e.value) and "OUT_OF_RANGE" in str(e.value)
    with pytest.raises(C.NackError) as e:
        cl.set_params({"k_x": float("nan")})
    assert e.value.error == "NOT_A_NUMBER" and e.value.param == "k_x"
    with pytest.raises(C.NackError) as e:
        cl._expect(P.GetParam(250), P.ParamValue)
    assert e.value.error == "UNKNOWN_PARAM" and e.value.detail == 250
    with pytest.raises(C.NackError) as e:  # cross-parameter rule
        cl.set_params({"u_max": 40.0})
    assert e.value.error == "PARAMS_INVALID" and e.value.param == "u_max"
    cl.set_params({"u_max": 40.0, "u_full_scale": 40.0})  # together in one frame: accepted
    cl.clear_fault()
    with pytest.raises(C.NackError) as e:
        cl.clear_fault()
    assert e.value.error == "WRONG_STATE" and e.value.param is None
    with pytest.raises(C.NackError) as e:  # not referenced since boot
        cl.arm()
    assert e.value.error == "NOT_REFERENCED" and "ZERO_CART" in str(e.value) and "HOME" in str(e.value)
    cl.zero_cart()  # the simulated cart starts at the centre
    cl.arm()
    with pytest.raises(C.NackError) as e:
        cl.save()
    assert e.value.error == "BUSY"
    with pytest.raises(C.NackError) as e:
        cl.set_params({"estimator": 0})  # not LIVE
    assert e.value.error == "BUSY" and e.value.param == "estimator"
    cl.set_params({"k_x": -3.0})  # LIVE: fine while ARMED/RUNNING
    cl.disarm()
    cl.save()


def test_plan_frames_keeps_related_together():
    values = {p.name: p.default for p in fd.load_params()}
    frames = C.plan_frames(values)
    assert all(1 <= len(f) <= P.MAX_PAIRS for f in frames)
    assert sorted(pid for f in frames for pid, _ in f) == sorted(p.id for p in fd.load_params())
    assert len(frames) <= -(-len(values) // P.MAX_PAIRS) + 1
    for group in C.RELATED_PARAMS:
        ids = {P.param(n).id for n in group}
        assert sum(1 for f in frames if ids & {pid for pid, _ in f}) == 1, group


def test_multi_frame_upload_is_all_or_nothing(cl):
    cl.clear_fault()
    values = {p.name: (p.max if p.is_integer else P.f32((p.min + p.max) / 2)) for p in fd.load_params()}
    values.update(
        {
            "gray_min_code": 77,
            "gray_max_code": 228,
            "theta_zero_code": 152.5,
            "u_max": 30.0,
            "u_full_scale": 30.0,
            "capture_window": 0.05,
            "angle_limit": 0.3,
        }
    )
    values["capture_ticks"] = 5000  # out of range, in the last frame
    assert len(C.plan_frames(values)) > 1
    with pytest.raises(C.NackError) as e:
        cl.set_params(values)
    assert e.value.param == "capture_ticks" and "rolled back" in str(e.value)
    assert cl.get_params() == defaults()  # nothing applied


def test_replies_matched_by_seq_among_telemetry(cl):
    cl.clear_fault()
    cl.telemetry(1)
    cl.send(P.GetStatus())  # a reply nobody waits for
    for _ in range(20):
        assert cl.get_param("capture_ticks") == 20
        assert isinstance(cl.status(), P.Status)
    frames = list(cl.telemetry_frames(count=30))
    assert len(frames) == 30 and all(isinstance(t, P.Telemetry) for t in frames)
    assert cl.stale_replies >= 1
    assert cl.last_stats.dropped == 0 and cl.last_stats.corrupted == 0
    ticks = [t.tick for t in frames]
    assert all(b - a == 1 for a, b in zip(ticks, ticks[1:]))
    cl.telemetry(0)


# Real time: the client on a real serial device (pyserial on a pty) is tested; that board ticks on its own clock.
def test_telemetry_counts_dropped_frames(board, cl):
    cl.clear_fault()
    flt = FrameFilter(every=7, only_type=P.MSG["TELEMETRY"])
    board.mangle = flt
    cl.telemetry(1)
    stats = C.TelemetryStats()
    frames = list(cl.telemetry_frames(count=60, stats=stats))
    cl.telemetry(0)
    ticks = [t.tick for t in frames]
    missing = sum(b - a - 1 for a, b in zip(ticks, ticks[1:]))
    assert missing > 0 and stats.dropped == missing
    assert stats.corrupted == 0


# Real time: the client on a real serial device (pyserial on a pty) is tested; that board ticks on its own clock.
def test_telemetry_counts_corruption_and_resyncs(board, cl):
    cl.clear_fault()
    board.mangle = FrameFilter(every=5, corrupt=True, only_type=P.MSG["TELEMETRY"])
    cl.telemetry(2)
    stats = C.TelemetryStats()
    frames = list(cl.telemetry_frames(count=40, stats=stats))
    assert len(frames) == 40
    assert stats.corrupted > 0 and stats.dropped >= stats.corrupted - 1
    board.mangle = None
    assert cl.status().state_name == "IDLE"  # the link still works
    cl.telemetry(0)


def test_garbage_from_host_counted_and_telemetry_resumes(cl):
    cl.clear_fault()
    st0 = cl.status()
    cl.write_raw(b"\x11\x22\x33\x00" + bytes(range(1, 200)) + b"\x00" + b"\x05\x01\x02\x00")
    cl.telemetry(1)
    frames = list(cl.telemetry_frames(count=10))
    st1 = cl.status()
    assert st1.rx_errors - st0.rx_errors == 3
    assert st1.rx_overflows - st0.rx_overflows == 1
    assert frames[-1].rx_errors == st1.rx_errors
    cl.telemetry(0)


# Real time: the heartbeat is a wall-clock contract (the host's keep-alive against the board's timeout).
def test_heartbeat_keepalive_and_fault(board, cl):
    cl.clear_fault()
    cl.heartbeat(200)
    cl.telemetry(5)
    cl.zero_cart()
    cl.arm()
    # the iterator sends heartbeats, so no HEARTBEAT fault while we read
    frames = list(cl.telemetry_frames(duration=0.8))
    assert frames and all(t.fault_name != "HEARTBEAT" for t in frames)
    assert cl.status().state_name in ("ARMED", "RUNNING")
    # silence: the board latches FAULT HEARTBEAT (wait on the board's own clock, not ours)
    wait_board_ticks(board, 40, "40 ticks of the board with the host silent")
    st = cl.status()
    assert st.state_name == "FAULT" and st.fault_name == "HEARTBEAT"
    cl.heartbeat(0)
    cl.telemetry(0)


def test_stop_latches_fault(cl):
    cl.clear_fault()
    cl.zero_cart()
    cl.arm()
    cl.stop()
    st = cl.status()
    assert st.state_name == "FAULT" and st.fault_name == "STOP_REQUESTED"
    with pytest.raises(C.NackError) as e:
        cl.arm()
    assert e.value.error == "WRONG_STATE"


def test_port_autodetect(monkeypatch):
    from serial.tools.list_ports_common import ListPortInfo

    def port(dev, vid, pid):
        p = ListPortInfo(dev, skip_link_detection=True)
        p.vid, p.pid = vid, pid
        return p

    ports = [port("/dev/ttyS0", None, None), port("/dev/ttyACM3", 0x2341, 0x0042)]
    monkeypatch.setattr(C.serial.tools.list_ports, "comports", lambda: ports)
    assert C.resolve_port(None) == "/dev/ttyACM3"
    assert C.resolve_port("/dev/pts/7") == "/dev/pts/7"
    ports.append(port("/dev/ttyUSB0", 0x1A86, 0x7523))
    with pytest.raises(C.BoardNotFound, match="several"):
        C.resolve_port(None)
    ports[:] = [port("/dev/ttyS0", None, None)]
    with pytest.raises(C.BoardNotFound, match="--port"):
        C.resolve_port(None)


def test_reset_delay_only_for_usb_devices():
    assert C._resets_on_open("/dev/ttyACM0") and C._resets_on_open("COM4")
    assert not C._resets_on_open("socket://localhost:1") and not C._resets_on_open("/dev/pts/3")


# Real time: the client's wait for a booting board is a wall-clock delay.
def test_waits_out_a_bootloader_only_when_the_board_is_silent():
    import threading

    b = InProcBoard()
    timer = threading.Timer(0.4, b.start)  # the board "boots" 0.4 s after the port opened
    try:
        with C.Client(b.path, timeout=0.5) as c:
            c._boot_wait = 1.0  # what a USB device gets (C.RESET_DELAY)
            timer.start()
            assert c.connect().param_table_hash == fd.table_hash()
            c._boot_wait = 1.0  # a board that answers at once: no wait
            c.hello()
            assert c._boot_wait == 0
    finally:
        timer.cancel()
        timer.join()
        b.close()
