"""One home for every frame layout (issue 21 item 2): protocol_defs.def's LAYOUT/FIELD lines.

The four places that carry a payload's fields -- the firmware's packers (protocol.cpp through
protocol_layout.h), the host codec (host/link/protocol.py), the fuzz model (firmware/fuzz/fuzz_core.cpp)
and the tables of docs/protocol.md -- are held to the lines by host.gen_docs.check_layouts. It agrees
today, and each planted disagreement (a copy of one file with one field altered) is reported. Then the
bytes: the firmware core's HELLO_INFO against a frame computed here by hand, and a golden STATUS frame's
fields read at hand-counted offsets.
"""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import pytest

from host import gen_docs
from host.firmware import defs as fd
from host.link import protocol as P

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "firmware" / "test" / "golden_frames.txt"


def _plant(tmp_path: Path, original: Path, old: str, new: str) -> Path:
    """A copy of `original` in tmp_path with the one occurrence of `old` replaced by `new`."""
    text = original.read_text()
    assert text.count(old) == 1, f"{original.name}: {old!r} occurs {text.count(old)} times"
    copy = tmp_path / original.name
    copy.write_text(text.replace(old, new))
    return copy


def test_every_place_agrees_with_the_field_list():
    assert gen_docs.check_layouts() == []


def test_a_changed_field_in_the_def_is_caught(tmp_path):
    # dac_code widened in a copy of the .def: the codec and the docs (still the real list's) disagree with it
    defs = _plant(
        tmp_path, fd.PROTOCOL_DEFS_PATH, "FIELD(TELEMETRY, dac_code,     u16,", "FIELD(TELEMETRY, dac_code,     u32,"
    )
    problems = gen_docs.check_layouts(defs=defs)
    assert any(p.startswith("codec") and "TELEMETRY" in p for p in problems), problems
    assert any(p.startswith("docs") and "layout_TELEMETRY" in p for p in problems), problems


def test_an_added_field_in_the_def_is_caught(tmp_path):
    defs = _plant(
        tmp_path,
        fd.PROTOCOL_DEFS_PATH,
        "END_LAYOUT(STATUS)",
        'FIELD(STATUS, spare, u8, "", "a new field")\nEND_LAYOUT(STATUS)',
    )
    problems = gen_docs.check_layouts(defs=defs)
    assert any(p.startswith("firmware") and "spare" in p for p in problems), problems
    assert any(p.startswith("codec") and "STATUS" in p for p in problems), problems


def test_a_field_the_firmware_does_not_fill_is_caught(tmp_path):
    cpp = _plant(tmp_path, fd.FIRMWARE_SRC / "protocol.cpp", "    v.rx_errors = rx_error_total();\n", "")
    problems = gen_docs.check_layouts(firmware=[cpp, fd.FIRMWARE_SRC / "excite.cpp"])
    assert any(p.startswith("firmware") and "TELEMETRY" in p and "rx_errors" in p for p in problems), problems


def test_a_hand_written_packer_in_the_firmware_is_caught(tmp_path):
    cpp = _plant(
        tmp_path,
        fd.FIRMWARE_SRC / "protocol.cpp",
        "uint8_t payload[PAYLOAD_STATUS];",
        "uint8_t payload[38];\n    put_u8(payload, 0);",
    )
    problems = gen_docs.check_layouts(firmware=[cpp, fd.FIRMWARE_SRC / "excite.cpp"])
    assert any("literal length" in p for p in problems), problems
    assert any("put_u8" in p for p in problems), problems


def test_a_renamed_field_in_the_codec_is_caught(tmp_path):
    codec = _plant(
        tmp_path,
        gen_docs.CODEC,
        "    quad_illegal: int\n    rx_errors: int\n",
        "    quad_illegal: int\n    rx_error_sum: int\n",
    )
    problems = gen_docs.check_layouts(codec=codec)
    assert any(p.startswith("codec") and "rx_error_sum" in p for p in problems), problems


def test_a_hand_written_format_in_the_codec_is_caught(tmp_path):
    codec = _plant(tmp_path, gen_docs.CODEC, '@_msg("ACK")', '@_msg("ACK", "<H")')
    problems = gen_docs.check_layouts(codec=codec)
    assert any(p.startswith("codec") and "hand-written struct format" in p for p in problems), problems


def test_a_field_the_fuzz_model_reads_that_is_gone_is_caught(tmp_path):
    fuzz = _plant(
        tmp_path, gen_docs.FUZZ_MODEL, "OFF(t_dac_code, TELEMETRY, dac_code);", "OFF(t_dac_code, TELEMETRY, dac);"
    )
    problems = gen_docs.check_layouts(fuzz=fuzz)
    assert any(p.startswith("fuzz") and "TELEMETRY.dac" in p for p in problems), problems


def test_a_length_of_the_fuzz_models_own_is_caught(tmp_path):
    fuzz = _plant(tmp_path, gen_docs.FUZZ_MODEL, "(int)len == O.e_len", "len == 17")
    problems = gen_docs.check_layouts(fuzz=fuzz)
    assert any(p.startswith("fuzz") and "len == 17" in p for p in problems), problems


def test_a_changed_row_in_the_docs_is_caught(tmp_path):
    docs = _plant(tmp_path, gen_docs.DOC, "| 29 | dac_code | u16 |", "| 29 | dac_code | u32 |")
    problems = gen_docs.check_layouts(docs=docs)
    assert any(p.startswith("docs") and "layout_TELEMETRY" in p for p in problems), problems


def test_the_checker_reads_the_real_files_by_default(tmp_path):
    # copies of all four, unaltered, agree as the originals do: the planted tests differ by their one change
    copies = {}
    for name, path in (
        ("codec", gen_docs.CODEC),
        ("fuzz", gen_docs.FUZZ_MODEL),
        ("docs", gen_docs.DOC),
        ("defs", fd.PROTOCOL_DEFS_PATH),
    ):
        copies[name] = tmp_path / path.name
        shutil.copy(path, copies[name])
    assert gen_docs.check_layouts(**copies) == []


# ---- the bytes -------------------------------------------------------------------------------------------
def test_the_firmware_packs_hello_info_as_computed_by_hand():
    from host.firmware.corelib import CoreLib

    core = CoreLib()
    core.init()
    core.tx()
    core.rx(P.encode(P.Hello(), 7))
    frames = P.StreamDecoder().feed(core.tx())
    assert len(frames) == 1 and frames[0].type == 0x81 and frames[0].seq == 7
    v = fd.core_defines()
    n = len(fd.load_params())
    table_hash = fd.table_hash()
    # blank EEPROM at boot: defaults loaded (boot flag bit 0), FAULT (3) PARAMS_INVALID (6), counts 0, 0, n
    expected = bytes(
        [
            3,
            int(v["CORE_FW_VERSION_MAJOR"]),
            int(v["CORE_FW_VERSION_MINOR"]),
            int(v["CORE_FW_VERSION_PATCH"]),
            table_hash & 0xFF,
            table_hash >> 8,
            n,
            0x01,
            3,
            6,
            0,
            0,
            n,
        ]
    )
    info = P.parse(frames[0])
    assert isinstance(info, P.HelloInfo)
    assert (info.state, info.fault, info.boot_flags) == (3, 6, 1), info
    assert frames[0].payload == expected
    assert (info.param_table_hash, info.param_count, info.kept, info.dropped, info.defaulted) == (
        table_hash,
        n,
        0,
        0,
        n,
    )


def _golden(name: str) -> bytes:
    for line in GOLDEN.read_text().splitlines():
        if line.split()[:1] == [name]:
            return bytes.fromhex(line.split()[3])
    raise AssertionError(f"no golden frame {name}")


def test_a_golden_status_decodes_at_hand_counted_offsets():
    payload = _golden("status")
    s = P.Status.from_payload(payload)
    # offsets counted by hand: state 0, fault 1, fault_mask 2, flags 4, tick 5, heartbeat 9, decimation 11,
    # rx_ok 12 ... overruns 28, step_us 30, step_us_max 32, quad_count 34 (38 bytes)
    assert len(payload) == 38
    assert (s.state, s.fault) == (payload[0], payload[1])
    assert s.fault_mask == payload[2] | payload[3] << 8
    assert s.flags == payload[4]
    assert s.tick == int.from_bytes(payload[5:9], "little")
    assert s.heartbeat_timeout_ms == int.from_bytes(payload[9:11], "little") == 500
    assert s.telemetry_decimation == payload[11]
    assert s.rx_ok == int.from_bytes(payload[12:14], "little")
    assert s.step_us_max == int.from_bytes(payload[32:34], "little")
    assert s.quad_count == int.from_bytes(payload[34:38], "little", signed=True) == -123456
    assert fd.layout("STATUS").offsets()["quad_count"] == 34


@pytest.mark.parametrize(
    "name,size",
    [
        ("HELLO_INFO", 13),
        ("TELEMETRY", 42),
        ("STATUS", 38),
        ("NACK", 3),
        ("PARAM_VALUE", 6),
        ("EXCITE", 17),
        ("SET_PARAM", 5),
    ],
)
def test_payload_sizes_counted_by_hand(name, size):
    assert fd.layout(name).size == size
    assert struct.calcsize(fd.layout(name).fmt) == size
