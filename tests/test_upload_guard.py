"""pendulum upload / make flash (host.procedures.upload): the safety check before avrdude resets the board, the
avrdude command line for the Mega's stk500v2 bootloader, avrdude's report. The upload itself, through
the real bootloader on simavr, is tests/pil/test_upload.py."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest

from host.errors import BoardRefused
from host.link import protocol as P
from host.link.client import Client
from host.procedures.upload import UploadError, check_safe_to_reset, parse_avrdude, upload
from test_e2e import Sim

REPO = Path(__file__).resolve().parent.parent

# avrdude 7.1's report of a real upload (to the simulated Mega of tests/pil/test_upload.py)
AVRDUDE_TRANSCRIPT = """\
avrdude: AVR device initialized and ready to accept instructions
avrdude: device signature = 0x1e9801 (probably m2560)
avrdude: reading input file build/avr/firmware.hex for flash
         with 15414 bytes in 1 section within [0, 0x3c35]
         using 61 pages and 202 pad bytes
avrdude: writing 15414 bytes flash ...
Writing | ################################################## | 100% 1.72s
avrdude: 15414 bytes of flash written
avrdude: verifying flash memory against build/avr/firmware.hex
Reading | ################################################## | 100% 1.80s
avrdude: 15414 bytes of flash verified

avrdude done.  Thank you.
"""


def _msg(cls, **values):
    return cls(**{f.name: values.get(f.name, 0) for f in dataclasses.fields(cls)})


def _found(state: str, flags: int = 0):
    return (
        _msg(P.HelloInfo, protocol_version=P.PROTOCOL_VERSION, state=P.STATE[state]),
        _msg(P.Status, state=P.STATE[state], flags=flags),
    )


@pytest.mark.parametrize("state", ["ARMED", "RUNNING", "HOMING", "EXCITE", "FALL"])
def test_every_motion_state_is_refused_with_the_next_step(state):
    """Issue 19: HOMING, EXCITE and FALL were let through (only ARMED and RUNNING were listed), and the
    refusal did not say that opening the port can reset the board by itself."""
    with pytest.raises(BoardRefused) as e:
        check_safe_to_reset("/dev/ttyACM0", _found(state))
    text = str(e.value)
    assert state in text and "disarm" in text and "stop" in text and "\n" not in text
    assert "reset" in text and "DTR" in text


def test_the_refused_states_are_the_firmwares_motion_states():
    """host.firmware.defs.motion_states() reads sup_motion_state() of supervisor.h; every other state
    (IDLE, FAULT) goes ahead."""
    from host.firmware import defs as fd

    motion = fd.motion_states()
    assert set(motion) == {"ARMED", "RUNNING", "HOMING", "EXCITE", "FALL", "BRAKING"}
    for state in P.STATE:
        if state in motion:
            with pytest.raises(BoardRefused):
                check_safe_to_reset("/dev/ttyACM0", _found(state))
        else:
            assert state in check_safe_to_reset("/dev/ttyACM0", _found(state))


def test_upload_help_says_opening_the_port_resets_the_board():
    r = subprocess.run([sys.executable, "-m", "host", "upload", "--help"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    assert "DTR" in text and "reset the board" in text
    for state in ("ARMED", "RUNNING", "HOMING", "EXCITE", "FALL"):
        assert state in text


@pytest.mark.parametrize("state", ["IDLE", "FAULT"])
def test_idle_or_fault_goes_ahead(state):
    assert state in check_safe_to_reset("/dev/ttyACM0", _found(state))


def test_a_drive_enabled_by_a_jog_is_refused():
    bit = P.FLAG_NAMES.index("drive_enabled")
    with pytest.raises(BoardRefused, match="drive is enabled"):
        check_safe_to_reset("/dev/ttyACM0", _found("IDLE", flags=1 << bit))


def test_a_board_that_does_not_answer_is_uploaded_and_told_so():
    assert "no answer to HELLO" in check_safe_to_reset("/dev/ttyACM0", None)


def test_avrdude_report_parsed():
    assert parse_avrdude(AVRDUDE_TRANSCRIPT) == (15414, 15414)
    assert parse_avrdude("avrdude: stk500v2_ReceiveMessage(): timeout\n") == (None, None)


def test_missing_avrdude_and_hex_are_one_line_errors(tmp_path):
    with pytest.raises(UploadError, match="apt-get install -y avrdude"):
        upload("/dev/null", hex_file=tmp_path / "x.hex", avrdude="no-such-avrdude", echo=False)
    fake = _fake_avrdude(tmp_path)
    with pytest.raises(UploadError, match="no such file"):
        upload("/dev/null", hex_file=tmp_path / "missing.hex", avrdude=str(fake), echo=False)


def test_make_flash_without_port_is_one_line():
    r = subprocess.run(["make", "-s", "flash"], cwd=REPO, capture_output=True, text=True, env=dict(os.environ, PORT=""))
    assert r.returncode != 0
    assert len(r.stderr.strip().splitlines()) == 1 and "make flash PORT=/dev/ttyACM0" in r.stderr


def _fake_avrdude(tmp: Path) -> Path:
    """An avrdude that records its arguments and reports a successful upload."""
    fake = tmp / "avrdude"
    fake.write_text(
        f'#!/bin/sh\necho "$@" > {tmp / "avrdude.args"}\n'
        "echo 'avrdude: 1234 bytes of flash written'\necho 'avrdude: 1234 bytes of flash verified'\n"
    )
    fake.chmod(0o755)
    return fake


@pytest.fixture
def sim(tmp_path):
    """`pendulum sim` in its own process at real speed (tests/test_e2e.py's ``Sim``): its pty's path."""
    board = Sim(tmp_path, "--theta0", "0.02", "--speed", "1").start()
    yield board.port
    board.stop()


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
@pytest.mark.slow
def test_upload_refused_while_armed_on_the_simulated_board_then_done_once_disarmed(sim, tmp_path):
    fake = _fake_avrdude(tmp_path)
    hex_file = tmp_path / "app.hex"
    hex_file.write_text(":00000001FF\n")
    with Client(sim) as c:
        if c.hello(check=False).state == P.STATE["FAULT"]:
            c.clear_fault()  # a first boot: PARAMS_INVALID
        c.zero_cart()  # the simulated cart starts centred: referenced there
        c.arm()
    with pytest.raises(BoardRefused, match="ARMED|RUNNING"):
        upload(sim, hex_file=hex_file, avrdude=str(fake), echo=False, log=lambda s: None)
    cli = subprocess.run(
        [sys.executable, "-m", "host", "upload", "--port", sim, "--hex", str(hex_file), "--avrdude", str(fake)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert cli.returncode == 2
    assert len(cli.stderr.strip().splitlines()) == 1 and "disarm" in cli.stderr
    assert not (tmp_path / "avrdude.args").exists(), "avrdude ran although the board was armed"
    with Client(sim) as c:
        c.disarm()
    r = upload(sim, hex_file=hex_file, avrdude=str(fake), echo=False, log=lambda s: None)
    assert "state IDLE" in r.board
    assert (tmp_path / "avrdude.args").read_text().split() == [
        "-c",
        "wiring",
        "-p",
        "m2560",
        "-b",
        "115200",
        "-D",
        "-P",
        sim,
        "-U",
        f"flash:w:{hex_file}:i",
    ]
    assert (r.bytes_written, r.bytes_verified) == (1234, 1234)
