"""host/link/protocol.py: the golden vectors both ways, the stream decoder, and round trips
through the firmware core itself (CoreLib: the board's C++ compiled natively)."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host.firmware import defs as fd
from host.link import protocol as P

GOLDEN = Path(__file__).resolve().parent.parent / "firmware" / "test" / "golden_frames.txt"


def golden():
    rows = []
    for line in GOLDEN.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        name, t, s, pl, framed = line.split()
        rows.append((name, int(t, 16), int(s, 16), b"" if pl == "-" else bytes.fromhex(pl), bytes.fromhex(framed)))
    return rows


GOLDEN_ROWS = golden()


def test_golden_file_has_vectors():
    assert len(GOLDEN_ROWS) >= 20
    names = {r[0] for r in GOLDEN_ROWS}
    assert {"hello", "telemetry", "status", "hello_info"} <= names


@pytest.mark.parametrize("name,mtype,seq,payload,framed", GOLDEN_ROWS, ids=[r[0] for r in GOLDEN_ROWS])
def test_golden_vector_both_ways(name, mtype, seq, payload, framed):
    assert P.encode_frame(mtype, seq, payload) == framed
    assert P.decode_frame(framed) == P.Frame(mtype, seq, payload)
    # the stream decoder sees the same frame, fed whole or byte by byte
    assert P.StreamDecoder().feed(framed) == [P.Frame(mtype, seq, payload)]
    d = P.StreamDecoder()
    out = []
    for b in framed:
        out += d.feed(bytes([b]))
    assert out == [P.Frame(mtype, seq, payload)]
    # typed messages re-encode to the same bytes (where the payload is a valid message)
    try:
        msg = P.parse(P.Frame(mtype, seq, payload))
    except P.ProtocolError:
        assert name.startswith(("payload_", "zero")), f"{name} should be a valid message"
        return
    assert P.encode(msg, seq) == framed
    assert P.decode(framed) == (seq, msg)


def test_golden_typed_values():
    rows = {r[0]: r for r in GOLDEN_ROWS}
    _, t = P.decode(rows["telemetry"][4])
    assert isinstance(t, P.Telemetry) and t.tick == 123456 and t.quad_count == -4321 and t.u == 6.25
    _, s = P.decode(rows["status"][4])
    assert isinstance(s, P.Status) and s.quad_count == -123456 and s.heartbeat_timeout_ms == 500
    _, n = P.decode(rows["nack_set_param_out_of_range"][4])
    assert n.error_name == "OUT_OF_RANGE" and n.param.name == "u_max"
    assert "u_max" in n.describe()
    _, v = P.decode(rows["param_value_gray_min"][4])
    assert v.value == 77 and v.param.name == "gray_min_code"
    _, sp = P.decode(rows["set_param_nan"][4])
    assert math.isnan(sp.values()[1])


def test_crc_check_value():
    assert P.crc16(b"123456789") == 0x29B1


def test_every_message_has_a_codec():
    for m in fd.load_protocol()[0]:
        cls = P.message_class(m.id)
        assert cls.TYPE == m.id
        assert (m.direction == "H2B") == (m.id in P.COMMANDS)


def test_payload_sizes_match_docs():
    assert struct.calcsize(P.Telemetry._FMT) == 42
    assert struct.calcsize(P.Status._FMT) == 38
    assert struct.calcsize(P.HelloInfo._FMT) == 13
    assert P.MAX_ENCODED == 69


def test_value_encoding():
    assert P.value_to_raw(2, 1.5) == struct.pack("<f", 1.5)
    assert P.value_to_raw(1, 20) == b"\x14\x00\x00\x00"
    with pytest.raises(ValueError):
        P.value_to_raw(0, 1.5)
    with pytest.raises(ValueError):
        P.value_to_raw(2, 1e40)
    with pytest.raises(ValueError):
        P.encode_frame(1, 0, bytes(65))
    with pytest.raises(ValueError):
        P.SetParam(tuple((1, bytes(4)) for _ in range(13))).payload()


# ---- the stream decoder -------------------------------------------------------------------------
ALL_WIRE = b"".join(r[4] for r in GOLDEN_ROWS)
ALL_FRAMES = [P.Frame(r[1], r[2], r[3]) for r in GOLDEN_ROWS]


@given(st.lists(st.integers(0, len(ALL_WIRE)), max_size=20))
def test_stream_decoder_any_split(cuts):
    d = P.StreamDecoder()
    out, prev = [], 0
    for c in sorted(cuts) + [len(ALL_WIRE)]:
        out += d.feed(ALL_WIRE[prev:c])
        prev = c
    assert out == ALL_FRAMES
    assert d.stats.errors == 0 and d.stats.ok == len(ALL_FRAMES)


def test_stream_decoder_counts_and_resyncs():
    good = P.encode(P.Hello(), 7)
    d = P.StreamDecoder()
    corrupt = bytearray(good)
    corrupt[2] ^= 0x01  # CRC error
    truncated = good[:3] + b"\x00"  # too short / cobs
    oversize = bytes([0x55]) * 200 + b"\x00"  # overflow, then resync
    idle = b"\x00\x00\x00"  # idle line: not errors
    frames = d.feed(idle + bytes(corrupt) + truncated + oversize + good + good[:-1])
    assert frames == [P.Frame(1, 7, b"")]  # the last, unterminated frame waits
    assert d.stats.crc_errors == 1 and d.stats.overflows == 1
    assert d.stats.cobs_errors + d.stats.too_short == 1
    assert d.feed(b"\x00") == [P.Frame(1, 7, b"")]


def test_stream_decoder_never_yields_a_truncated_frame():
    wire = P.encode(P.Telemetry(1, 2, -3, 0.1, 0.2, 0.3, 0.4, 0.5, 6, 2, 0, 7, 8, 9, 10, 11), 3)
    for cut in range(1, len(wire) - 1):
        d = P.StreamDecoder()
        # the line drops the tail of one frame; the next frame is intact
        frames = d.feed(wire[:cut] + b"\x00" + wire)
        assert frames == [P.decode_frame(wire)]


@given(st.binary(max_size=300))
def test_stream_decoder_garbage_never_crashes(data):
    d = P.StreamDecoder()
    for f in d.feed(data + b"\x00"):
        assert len(f.payload) <= P.MAX_PAYLOAD


# ---- through the firmware core ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def core():
    from host.firmware.corelib import CoreLib

    c = CoreLib()
    c.init()
    return c


def exchange(core, msg: P.Message | bytes, seq: int = 1) -> list[tuple[int, P.Message]]:
    core.tx()  # drain
    core.rx(P.encode(msg, seq) if isinstance(msg, P.Message) else msg)
    d = P.StreamDecoder()
    frames = d.feed(core.tx())
    assert d.stats.errors == 0
    return [(f.seq, P.parse(f)) for f in frames]


def one(core, msg, seq=1):
    replies = exchange(core, msg, seq)
    assert len(replies) == 1, replies
    rseq, reply = replies[0]
    assert rseq == seq
    return reply


def test_core_hello_matches_this_tree(core):
    info = one(core, P.Hello(), 9)
    assert isinstance(info, P.HelloInfo)
    assert info.protocol_version == P.PROTOCOL_VERSION
    assert info.param_table_hash == fd.table_hash() == core.param_table_hash()
    assert info.param_count == len(fd.load_params())


@pytest.mark.parametrize("cls", [c for c in P.COMMANDS.values()], ids=lambda c: c.__name__)
def test_core_answers_every_command(core, cls):
    core.init()
    args = {
        P.GetParam: (1,),
        P.SetParam: (((1, P.value_to_raw(2, -1.0)),),),
        P.Heartbeat: (0,),
        P.TelemetryCfg: (0,),
        P.Excite: (3, 0.0, 1.0, 0.0, 0.0),
    }.get(cls, ())
    reply = one(core, cls(*args), 77)
    expected = {P.Hello: P.HelloInfo, P.GetParam: P.ParamValue, P.GetStatus: P.Status}.get(cls, (P.Ack, P.Nack))
    assert isinstance(reply, expected)
    if isinstance(reply, (P.Ack, P.Nack)):
        assert reply.cmd == cls.TYPE


F32_PARAMS = [p for p in fd.load_params() if p.type == "F32"]
INT_PARAMS = [p for p in fd.load_params() if p.type != "F32"]


def f32_in(p):
    return st.floats(min_value=P.f32(p.min), max_value=P.f32(p.max), width=32, allow_nan=False)


@st.composite
def valid_pair(draw):
    p = draw(st.sampled_from(list(fd.load_params())))
    if p.type == "F32":
        v = draw(f32_in(p))
    else:
        v = draw(st.integers(int(p.min), int(p.max)))
    return p, v


settings.register_profile(
    "core", max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@settings(settings.get_profile("core"))
@given(pairs=st.lists(valid_pair(), min_size=1, max_size=12, unique_by=lambda pv: pv[0].id), seq=st.integers(0, 255))
def test_core_set_then_get_same_bits(core, pairs, seq):
    core.init()
    before = {p.id: one(core, P.GetParam(p.id)).raw for p, _ in pairs}
    msg = P.SetParam.from_values([(p.id, v) for p, v in pairs])
    reply = one(core, msg, seq)
    if isinstance(reply, P.Nack):
        # only the cross-parameter rules may refuse in-range values; then nothing changed
        assert reply.error_name == "PARAMS_INVALID", reply.describe()
        for p, _ in pairs:
            assert one(core, P.GetParam(p.id)).raw == before[p.id]
        return
    assert reply == P.Ack(P.MSG["SET_PARAM"])
    for (p, v), (pid, raw) in zip(pairs, msg.pairs):
        got = one(core, P.GetParam(p.id), (seq + 1) & 0xFF)
        assert got.id == p.id and got.type == p.type_code
        assert got.raw == raw
        if p.type == "F32":
            assert got.value == P.f32(v)
        else:
            assert got.value == v


@settings(settings.get_profile("core"))
@given(p=st.sampled_from(list(fd.load_params())), data=st.data())
def test_core_rejects_out_of_range(core, p, data):
    core.init()
    if p.type == "F32":
        lo, hi = np.float32(p.min), np.float32(p.max)
        edge = st.sampled_from(
            [float(np.nextafter(hi, np.float32(np.inf))), float(np.nextafter(lo, np.float32(-np.inf)))]
        )
        v = data.draw(
            st.one_of(
                edge,
                st.floats(width=32, allow_nan=False, allow_infinity=False).filter(
                    lambda f: not (lo <= np.float32(f) <= hi)
                ),
            )
        )
        raw = P.value_to_raw(2, v)
    else:
        v = data.draw(st.integers(int(p.max) + 1, 0xFFFFFFFF))
        raw = P.value_to_raw(0, v)
    before = one(core, P.GetParam(p.id)).raw
    reply = one(core, P.SetParam(((p.id, raw),)))
    assert isinstance(reply, P.Nack) and reply.error_name == "OUT_OF_RANGE" and reply.detail == p.id
    assert reply.param == p
    assert one(core, P.GetParam(p.id)).raw == before


@pytest.mark.parametrize("bits", [0x7FC00000, 0x7F800000, 0xFF800000, 0x7F800001])
def test_core_rejects_non_finite(core, bits):
    core.init()
    reply = one(core, P.SetParam(((1, struct.pack("<I", bits)),)))
    assert reply.error_name == "NOT_A_NUMBER" and reply.param.name == "k_x"


def test_core_rejects_fractional_integer_param(core):
    core.init()
    reply = one(core, P.SetParam(((P.param("capture_ticks").id, struct.pack("<f", 20.0)),)))
    assert reply.error_name == "OUT_OF_RANGE" and reply.param.name == "capture_ticks"


@settings(settings.get_profile("core"))
@given(pid=st.integers(0, 255).filter(lambda i: i not in fd.params_by_id()))
def test_core_unknown_param(core, pid):
    core.init()
    assert one(core, P.GetParam(pid)) == P.Nack(P.MSG["GET_PARAM"], P.ERR["UNKNOWN_PARAM"], pid)
    assert one(core, P.SetParam(((pid, bytes(4)),))).error_name == "UNKNOWN_PARAM"


@settings(settings.get_profile("core"))
@given(mtype=st.integers(0, 255), payload=st.binary(max_size=64), seq=st.integers(0, 255))
def test_core_any_frame_gets_a_sane_answer(core, mtype, payload, seq):
    core.init()
    replies = exchange(core, P.encode_frame(mtype, seq, payload), seq)
    assert len(replies) == 1
    rseq, reply = replies[0]
    assert rseq == seq
    if mtype not in P.COMMANDS:
        assert reply == P.Nack(mtype, P.ERR["UNKNOWN_MESSAGE"], 0)
        return
    try:
        P.COMMANDS[mtype].from_payload(payload)
        well_formed = True
    except P.ProtocolError:
        well_formed = False
    if not well_formed:
        assert reply == P.Nack(mtype, P.ERR["BAD_LENGTH"], 0)
    else:
        assert not (isinstance(reply, P.Nack) and reply.error_name in ("BAD_LENGTH", "UNKNOWN_MESSAGE"))


@settings(settings.get_profile("core"))
@given(
    chunks=st.lists(
        st.binary(min_size=1, max_size=120).map(lambda b: b.replace(b"\x00", b"")).filter(bool), min_size=1, max_size=8
    )
)
def test_core_garbage_counted_like_the_host_counts_it(core, chunks):
    """Random garbage never crashes the core; its STATUS counters agree with StreamDecoder's."""
    core.init()
    garbage = b"\x00".join(chunks) + b"\x00"
    core.rx(garbage)
    core.tx()
    host = P.StreamDecoder()
    host.feed(garbage)
    status = one(core, P.GetStatus(), 5)
    assert status.rx_crc_errors == host.stats.crc_errors
    assert status.rx_cobs_errors == host.stats.cobs_errors
    assert status.rx_too_short == host.stats.too_short
    assert status.rx_overflows == host.stats.overflows
    assert status.rx_ok == host.stats.ok + 1  # + the GET_STATUS itself
    # and the board still works
    assert isinstance(one(core, P.Hello(), 6), P.HelloInfo)


def test_core_telemetry_matches_snapshot(core):
    core.init()
    assert one(core, P.TelemetryCfg(1)) == P.Ack(P.MSG["TELEMETRY_CFG"])
    d = P.StreamDecoder()
    seqs = []
    for _ in range(5):
        core.tick(152 ^ (152 >> 1), 0)
        frames = d.feed(core.tx())
        assert len(frames) == 1
        t = P.parse(frames[0])
        seqs.append(frames[0].seq)
        s = core.snapshot()
        assert isinstance(t, P.Telemetry)
        assert (t.tick, t.gray_raw, t.quad_count, t.state, t.fault) == (
            s.tick,
            s.gray_raw,
            s.quad_count,
            s.state,
            s.fault,
        )
        assert t.theta == pytest.approx(s.theta, abs=0) and t.u == s.u
    assert all((b - a) & 0xFF == 1 for a, b in zip(seqs, seqs[1:]))


@pytest.mark.parametrize("ms", [0, 1, 9, 10, 500, 65530])
def test_core_heartbeat_reported_in_whole_ticks(core, ms):
    core.init()
    assert isinstance(one(core, P.Heartbeat(ms)), P.Ack)
    assert one(core, P.GetStatus()).heartbeat_timeout_ms == -(-ms // 10) * 10


def test_core_heartbeat_max_reported(core):
    core.init()
    one(core, P.Heartbeat(65535))
    assert one(core, P.GetStatus()).heartbeat_timeout_ms >= 65530
