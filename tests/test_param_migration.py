"""Calibration survives a firmware update (issue 11 item 3), seen from the host: an EEPROM image of
protocol version 1 (golden bytes from firmware 0.1.0, firmware/test/test_core/golden_store_v1.h)
in the simulated board's EEPROM; the firmware core migrates it at boot, and the host decodes what
HELLO_INFO reports about it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from host.firmware import defs as fd
from host.firmware.corelib import EEPROM_SIZE, CoreLib
from host.link import protocol as P
from host.sim_plant import gray_from_code

GOLDEN_H = Path(__file__).resolve().parents[1] / "firmware" / "test" / "test_core" / "golden_store_v1.h"


def golden_v1() -> bytes:
    body = GOLDEN_H.read_text().split("{", 1)[1].split("}", 1)[0]
    return bytes(int(h, 16) for h in re.findall(r"0x([0-9A-Fa-f]{2})", body))


def ask(core: CoreLib, msg: P.Message) -> P.Message:
    core.rx(P.encode(msg, 9))
    frames = P.StreamDecoder().feed(core.tx())
    assert len(frames) == 1
    return P.parse(frames[0])


@pytest.fixture
def migrated_core():
    c = CoreLib()
    image = golden_v1()
    assert len(image) == 7 + 4 * 49 + 2
    c.load_eeprom(image + b"\xff" * (EEPROM_SIZE - len(image)))
    c.init()
    c.tick(gray_from_code(152))
    return c


def test_hello_reports_the_migration(migrated_core):
    info = ask(migrated_core, P.Hello())
    assert isinstance(info, P.HelloInfo)
    assert info.params_migrated and not info.params_defaulted
    n = len(fd.load_params())
    # the image's capture_window 0.05 breaks capture_window <= capture_reach (new, default 0.0462): it gives way
    assert (info.kept, info.dropped, info.defaulted) == (48, 1, n - 48)
    assert info.state == P.STATE["IDLE"] and info.fault == P.FAULT["NONE"]
    assert "48 kept" in info.params_summary()


def test_the_calibration_is_kept(migrated_core):
    # the values firmware 0.1.0 saved into the golden image (listed in golden_store_v1.h's writer)
    expect = {
        "k_x": -55.5,
        "k_theta": -1200.25,
        "u_max": 25.0,
        "dir_invert": 1,
        "jog_dac_code": 750,
        "gray_min_code": 70,
        "gray_max_code": 230,
        "theta_zero_code": 149.5,
        "theta_invert": 1,
        "cart_soft_limit": pytest.approx(0.38),
        "capture_ticks": 30,
        "x_m_per_count": pytest.approx(4.5e-5),
    }
    by_name = fd.params_by_name()
    for name, value in expect.items():
        assert ask(migrated_core, P.GetParam(by_name[name].id)).value == value, name


def test_save_then_reboot_is_this_tables_image(migrated_core):
    assert isinstance(ask(migrated_core, P.SaveParams()), P.Ack)
    image = migrated_core.eeprom()
    migrated_core.init()
    migrated_core.load_eeprom(image)
    migrated_core.init()
    info = ask(migrated_core, P.Hello())
    n = len(fd.load_params())
    assert not info.params_migrated and not info.params_defaulted
    assert (info.kept, info.dropped, info.defaulted) == (n, 0, 0)


def test_golden_hello_info_frame_decodes_the_counts():
    rows = {r[0]: r for r in __import__("tests.test_protocol", fromlist=["GOLDEN_ROWS"]).GOLDEN_ROWS}
    _, h = P.decode(rows["hello_info"][4])
    assert (h.protocol_version, h.kept, h.dropped, h.defaulted) == (2, 49, 1, 3)
    assert h.params_migrated and h.firmware_version == "0.2.0"
