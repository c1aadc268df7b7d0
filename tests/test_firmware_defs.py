"""host.firmware.defs against hand-read rows of the firmware tables and a hand-built hash."""

import re
import struct

import pytest

from host.firmware import defs as fd


def test_row_count_matches_param_lines():
    text = fd.PARAM_TABLE_PATH.read_text()
    n = len(re.findall(r"^PARAM\(", text, flags=re.M))
    assert len(fd.load_params()) == n > 0


@pytest.mark.parametrize(
    "name, pid, typ, default, lo, hi, unit, live",
    [
        # read by hand from firmware/src/param_table.def (default None: a designed value that may change)
        ("k_x", 1, "F32", None, -100000.0, 100000.0, "N/m", True),
        ("estimator", 5, "U8", 1.0, 0.0, 1.0, "-", False),
        ("obs_l31", 37, "F32", None, -1000.0, 1000.0, "-", False),
        ("jog_dac_code", 44, "U16", 600.0, 0.0, 4095.0, "code", False),
        ("theta_rad_per_count", 53, "F32", 0.0046927, 1.0e-5, 0.1, "rad", False),
        ("x_m_per_count", 60, "F32", 5.0e-5, 1.0e-7, 1.0e-2, "m", False),
        ("capture_ticks", 73, "U16", 20.0, 1.0, 1000.0, "tick", True),
        ("catch_wide_theta", 119, "F32", 1.0, 0.0, 1.0, "rad", True),
        ("drive_kind", 90, "U8", 0.0, 0.0, 1.0, "-", False),
        ("brake_max_ticks", 93, "U16", 150.0, 10.0, 1000.0, "tick", False),
        ("rail_switch_x", 94, "F32", 0.45, 0.02, 1.0, "m", False),
        ("soft_limit_margin", 95, "F32", 0.02, 0.0, 0.2, "m", False),
    ],
)
def test_hand_read_rows(name, pid, typ, default, lo, hi, unit, live):
    p = fd.params_by_name()[name]
    assert (p.id, p.type, p.unit, p.live) == (pid, typ, unit, live)
    assert default is None or p.default == pytest.approx(default)
    assert p.min == pytest.approx(lo) and p.max == pytest.approx(hi)


def test_new_off_flag_read_from_the_table():
    """Hand-read: catch_wide_theta and design_id are marked NEW_OFF (``LIVE | NEW_OFF``: a board whose saved
    image predates them keeps the wide catch off and arms on its saved gains); every other row is not."""
    flagged = sorted(p.name for p in fd.load_params() if p.new_off)
    assert flagged == ["catch_wide_theta", "design_id"]
    assert fd.params_by_name()["catch_wide_theta"].live and fd.params_by_name()["design_id"].live


def test_stop_categories_hand_read():
    """Read by hand from protocol_defs.def's STOP_CATEGORY lines: every fault has one; the drive is cut at
    once only where braking is impossible or would push the wrong way."""
    cats = fd.stop_categories()
    assert set(cats) == set(fd.codes("FAULT")) - {"NONE"}
    cut = {name for name, (cat, _) in cats.items() if cat == 0}
    assert cut == {"PARAMS_INVALID", "WATCHDOG_RESET", "ENCODER", "BRAKING", "DIRECTION", "STALL"}


def test_a_rule_sum_is_checked_in_float32_as_the_firmware_does():
    rule = next(r for r in fd.load_rules() if r.plus)
    assert (rule.lhs, rule.plus, rule.rhs) == ("cart_soft_limit", "soft_limit_margin", "rail_switch_x")
    # 0.43 + 0.02 rounds above 0.45 in float32 (0.45000002 > 0.44999999): refused, as on the board
    assert not rule.holds({"cart_soft_limit": 0.43, "soft_limit_margin": 0.02, "rail_switch_x": 0.45})
    assert rule.holds({"cart_soft_limit": 0.4299, "soft_limit_margin": 0.02, "rail_switch_x": 0.45})


def test_observer_params_present():
    names = fd.params_by_name()
    for i in range(4):
        assert f"obs_b{i}" in names
        for j in range(4):
            assert f"obs_a{i}{j}" in names
        for j in range(2):
            assert f"obs_l{i}{j}" in names


def test_protocol_tables_hand_read():
    msgs = fd.messages_by_name()
    assert msgs["HELLO"].id == 0x01 and msgs["HELLO"].direction == "H2B"
    assert msgs["NACK"].id == 0x83 and msgs["NACK"].direction == "B2H"
    assert msgs["STATUS"].id == 0x86
    assert fd.codes("ERR")["OUT_OF_RANGE"] == 4
    assert fd.codes("ERR")["PARAMS_INVALID"] == 11
    assert fd.codes("STATE") == {
        "IDLE": 0,
        "ARMED": 1,
        "RUNNING": 2,
        "FAULT": 3,
        "HOMING": 4,
        "EXCITE": 5,
        "FALL": 6,
        "BRAKING": 7,
    }
    assert fd.codes("FAULT")["BRAKING"] == 13 and fd.codes("FAULT")["STALL"] == 16
    assert msgs["EXCITE"].id == 0x0F and msgs["EXCITE"].direction == "H2B"
    assert msgs["HOME"].id == 0x0E and msgs["HOME"].direction == "H2B"
    assert fd.codes("ERR")["NOT_REFERENCED"] == 12 and fd.codes("FAULT")["HOMING"] == 12
    assert fd.codes("FAULT")["WATCHDOG_RESET"] == 9 and fd.codes("FAULT")["NONE"] == 0


def _crc_bitwise(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def test_crc_variant_check_value():
    # CRC-16/CCITT-FALSE check value from the CRC catalogue
    assert fd.crc16_ccitt_false(b"123456789") == 0x29B1 == _crc_bitwise(b"123456789")


SYNTH = """
/* a comment PARAM( not a row */
PARAM(  1, k_x,   F32,  -3.1623f, -100000.0f, 100000.0f, "N/m", LIVE, "gain")
PARAM(  5, mode,  U8,       1.0f,       0.0f,      1.0f, "-",   0,    "a flag, with comma")
PARAM( 60, q,     F32,   5.0e-5f,    1.0e-7f,    1.0e-2f, "m",  0,    "tiny")
PARAM( 73, ticks, U16,     20.0f,       1.0f,   1000.0f, "tick", LIVE, "count")
"""


def test_synthetic_table_parse_and_hash():
    rows = fd.parse_param_table(SYNTH)
    assert [r.name for r in rows] == ["k_x", "mode", "q", "ticks"]
    assert rows[1].description == "a flag, with comma"
    assert rows[2].default == 5.0e-5
    # hand-built byte string: id, type, name, NUL, default/min/max as <f
    expect = (
        b"\x01\x02k_x\x00"
        + struct.pack("<f", -3.1623)
        + struct.pack("<f", -100000.0)
        + struct.pack("<f", 100000.0)
        + b"\x05\x00mode\x00"
        + struct.pack("<fff", 1.0, 0.0, 1.0)
        + b"\x3c\x02q\x00"
        + struct.pack("<fff", 5.0e-5, 1.0e-7, 1.0e-2)
        + b"\x49\x01ticks\x00"
        + struct.pack("<fff", 20.0, 1.0, 1000.0)
    )
    assert fd.param_table_bytes(rows) == expect
    assert fd.param_table_hash(rows) == _crc_bitwise(expect)


def test_malformed_row_rejected():
    with pytest.raises(fd.FirmwareDefsError, match="line 1"):
        fd.parse_param_table('PARAM(1, k_x, F64, 0.0f, 0.0f, 1.0f, "-", 0, "bad type")')


def test_real_table_hash_is_stable_function_of_rows():
    assert fd.table_hash() == _crc_bitwise(fd.param_table_bytes(fd.load_params()))


def test_firmware_defaults_are_the_recommended_design():
    """The firmware's default gains and observer are `pendulum gains` for seed002."""
    from host.gains import design, firmware_params
    from host.model.catalog import load_model

    want = firmware_params(design(load_model("seed002"), simulate=False))
    table = fd.params_by_name()
    for name, v in want.items():
        if name == "design_id":
            continue
        assert table[name].default == pytest.approx(v, rel=2e-6, abs=1e-12), name
    assert want["catch_wide_theta"] == 1.0, "the wide catch is off unless a sweep enabled it (issue 19)"
    # but the shipped set is not a design for the rig at hand: its id is 0, and the firmware refuses ARM on it
    # until a design (whose id is never 0) is flashed (issue 20: it falls on pendulums shorter than ~2 m)
    assert table["design_id"].default == 0 and want["design_id"] != 0


def test_the_dac_full_scale_code_is_read_from_the_firmware():
    """dac_word.h's DAC_MAX_CODE, the 12-bit MCP4921's largest code (its datasheet: 4095), is the host's one
    home for it (identify's saturation check, the simulated actuator)."""
    from host.firmware import defs
    from host.identify import experiments
    from host import sim_plant

    assert defs.DAC_MAX_CODE == 2**12 - 1
    assert experiments.DAC_FULL == defs.DAC_MAX_CODE and sim_plant.DAC_MAX_CODE == defs.DAC_MAX_CODE


def test_a_description_reads_as_the_compiler_reads_its_string():
    """A C string's escapes are the compiler's, not text: `\\"Stopping\\"` in param_table.def is "Stopping" on
    the board's side, so `pendulum params` and docs/protocol.md must not print the backslashes."""
    row = 'PARAM(1, k_x, F32, 0.0f, 0.0f, 1.0f, "m", 0, "see \\"Stopping\\" and a \\\\ back-slash")'
    assert fd.parse_param_table(row)[0].description == 'see "Stopping" and a \\ back-slash'
    assert '\\"' not in fd.params_by_name()["cart_soft_limit"].description
