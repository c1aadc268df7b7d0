#!/usr/bin/env python3
"""Generate firmware/test/golden_frames.txt: golden vectors of the link layer.

Independent of the firmware: COBS from the PyPI `cobs` package (pip install cobs),
CRC-16/CCITT-FALSE from the standard library (binascii.crc_hqx(data, 0xFFFF)).
Frame (docs/protocol.md):  raw = type u8 | seq u8 | payload | crc16 LE over type..payload
                           wire = COBS(raw) | 0x00

Usage:  python3 tools/gen_golden_frames.py            # rewrite the file
        python3 tools/gen_golden_frames.py --check    # exit 1 when the file is stale
"""

import binascii
import math
import os
import struct
import sys

from cobs import cobs

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "firmware", "test", "golden_frames.txt")

# Message ids (firmware/src/protocol_defs.def), repeated here on purpose: the vectors are
# a second, independent statement of the contract.
HELLO, GET_PARAM, SET_PARAM, SAVE_PARAMS, RESTORE_DEFAULTS = 0x01, 0x02, 0x03, 0x04, 0x05
ARM, DISARM, STOP, CLEAR_FAULT, ZERO_CART = 0x06, 0x07, 0x08, 0x09, 0x0A
HEARTBEAT, TELEMETRY_CFG, GET_STATUS = 0x0B, 0x0C, 0x0D
HELLO_INFO, ACK, NACK, PARAM_VALUE, TELEMETRY, STATUS = 0x81, 0x82, 0x83, 0x84, 0x85, 0x86


def f32(v):
    return struct.pack("<f", v)


def pair(pid, raw4):
    return bytes([pid]) + raw4


def frame(mtype, seq, payload):
    raw = bytes([mtype, seq]) + payload
    crc = binascii.crc_hqx(raw, 0xFFFF)
    raw += struct.pack("<H", crc)
    return cobs.encode(raw) + b"\x00"


def telemetry():
    # offsets as in docs/protocol.md, 42 bytes
    p = struct.pack(
        "<IBi5fHBBBHHHH",
        123456,  # tick
        0xC3,  # gray_raw
        -4321,  # quad_count
        -0.21605,
        -0.125,
        0.0117317,
        0.5,
        6.25,  # x, xdot, theta, thetadot, u
        853,  # dac_code
        2,  # state RUNNING
        0,  # fault
        0b00000111,  # flags: direction, drive enabled, sensor ok
        812,  # step_us
        1,  # overruns
        3,  # quad_illegal
        0,  # rx_errors
    )
    assert len(p) == 42
    return p


def status():
    p = struct.pack(
        "<BBHBIHBHHHHHHHHHHHi",
        3,  # state FAULT
        8,  # fault STOP_REQUESTED
        (1 << 7) | (1 << 4),  # fault_mask: STOP_REQUESTED and OVERRUN
        0b00000100,  # flags: sensor ok
        1000,  # tick
        500,  # heartbeat_timeout_ms
        10,  # telemetry_decimation
        42,
        1,
        2,
        0,
        3,  # rx_ok, rx_crc_errors, rx_cobs_errors, rx_overflows, rx_too_short
        4,
        0,  # nacks_sent, tx_dropped
        7,
        1,  # quad_illegal, overruns
        812,
        1900,  # step_us, step_us_max
        -123456,  # quad_count
    )
    assert len(p) == 38
    return p


def hello_info():
    # protocol 2, fw 0.2.0, table hash 0x1234, 52 params, boot_flags 4 (params migrated),
    # state IDLE, fault NONE; migration: 49 kept, 1 dropped, 3 defaulted
    return struct.pack("<BBBBHBBBBBBB", 2, 0, 2, 0, 0x1234, 52, 0x04, 0, 0, 49, 1, 3)


VECTORS = [
    # name, type, seq, payload
    ("hello", HELLO, 0x00, b""),
    ("hello_seq_ff", HELLO, 0xFF, b""),
    ("get_param_3", GET_PARAM, 0x01, bytes([3])),
    ("get_param_0", GET_PARAM, 0x02, bytes([0])),
    ("set_param_k_x", SET_PARAM, 0x03, pair(1, f32(-3.5))),
    ("set_param_u8_estimator_0", SET_PARAM, 0x04, pair(5, struct.pack("<I", 0))),
    ("set_param_u16_capture_ticks", SET_PARAM, 0x05, pair(73, struct.pack("<I", 20))),
    (
        "set_param_gains",
        SET_PARAM,
        0x06,
        pair(1, f32(-3.1623)) + pair(2, f32(-8.6452)) + pair(3, f32(-193.9)) + pair(4, f32(-64.79)),
    ),
    ("set_param_12_pairs", SET_PARAM, 0x07, b"".join(pair(10 + i, f32(0.5 * i - 1.0)) for i in range(12))),
    ("set_param_nan", SET_PARAM, 0x08, pair(1, struct.pack("<I", 0x7FC00000))),
    ("save_params", SAVE_PARAMS, 0x09, b""),
    ("restore_defaults", RESTORE_DEFAULTS, 0x0A, b""),
    ("arm", ARM, 0x0B, b""),
    ("disarm", DISARM, 0x0C, b""),
    ("stop", STOP, 0x0D, b""),
    ("clear_fault", CLEAR_FAULT, 0x0E, b""),
    ("zero_cart", ZERO_CART, 0x0F, b""),
    ("heartbeat_500ms", HEARTBEAT, 0x10, struct.pack("<H", 500)),
    ("heartbeat_off", HEARTBEAT, 0x11, struct.pack("<H", 0)),
    ("telemetry_cfg_1", TELEMETRY_CFG, 0x12, bytes([1])),
    ("telemetry_cfg_off", TELEMETRY_CFG, 0x13, bytes([0])),
    ("get_status", GET_STATUS, 0x14, b""),
    ("hello_info", HELLO_INFO, 0x00, hello_info()),
    ("ack_set_param", ACK, 0x03, bytes([SET_PARAM])),
    ("nack_set_param_out_of_range", NACK, 0x08, bytes([SET_PARAM, 4, 40])),
    ("nack_unknown_message", NACK, 0x20, bytes([0x7F, 1, 0])),
    ("param_value_k_theta", PARAM_VALUE, 0x01, bytes([3, 2]) + f32(-193.9)),
    ("param_value_gray_min", PARAM_VALUE, 0x02, bytes([50, 0]) + struct.pack("<I", 77)),
    ("telemetry", TELEMETRY, 0x2A, telemetry()),
    ("status", STATUS, 0x14, status()),
    # payload edge cases
    ("zeros_payload_8", SET_PARAM, 0x00, bytes(8)),  # seq 0 too: many zeros
    ("zero_type_seq", 0x00, 0x00, b""),  # type 0 (unknown) still frames
    ("payload_64_nonzero", TELEMETRY, 0x40, bytes(range(1, 65))),
    ("payload_64_zeros", TELEMETRY, 0x41, bytes(64)),
    ("payload_64_mixed", STATUS, 0x42, bytes((i * 37) & 0xFF for i in range(64))),
    ("payload_ff", PARAM_VALUE, 0xFF, b"\xff" * 6),
    ("set_param_inf", SET_PARAM, 0x43, pair(40, f32(math.inf))),
]


def render():
    lines = [
        "# golden_frames.txt - link-layer golden vectors (generated by tools/gen_golden_frames.py;",
        "# do not edit by hand). Truth: PyPI `cobs` + binascii.crc_hqx(data, 0xFFFF).",
        "#",
        "# One vector per line, five whitespace-separated fields:",
        "#   name  type_hex  seq_hex  payload_hex  framed_hex",
        "# type_hex, seq_hex: one byte, two hex digits.  payload_hex: the payload bytes as",
        "# lowercase hex without separators, or '-' for an empty payload.  framed_hex: the",
        "# complete bytes on the wire, COBS(type|seq|payload|crc16 LE) followed by the 0x00",
        "# delimiter.  Lines starting with '#' and blank lines are ignored.",
        "# CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) over type|seq|payload.",
        "# Note: a 0xFF COBS block needs 254 non-zero bytes in a row, more than the largest raw",
        "# frame (68 bytes) holds, so no frame can contain one; the COBS unit tests cover it.",
        "",
    ]
    for name, mtype, seq, payload in VECTORS:
        assert len(payload) <= 64, name
        wire = frame(mtype, seq, payload)
        lines.append("%s %02x %02x %s %s" % (name, mtype, seq, payload.hex() or "-", wire.hex()))
    return "\n".join(lines) + "\n"


def main():
    text = render()
    if "--check" in sys.argv:
        with open(OUT) as fh:
            if fh.read() != text:
                print("golden_frames.txt is stale: run tools/gen_golden_frames.py", file=sys.stderr)
                return 1
        return 0
    with open(OUT, "w") as fh:
        fh.write(text)
    print("wrote %s (%d vectors)" % (os.path.normpath(OUT), len(VECTORS)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
