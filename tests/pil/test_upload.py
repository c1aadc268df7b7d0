"""Upload end to end (issue 11, item 1): real avrdude over a pty to simavr running the Mega's stock
stk500v2 bootloader from the boot section, writing and verifying the application image built by
tools/avr/build.py; the simulated chip then resets into that application, which answers HELLO with
the parameter-table hash the host computes from param_table.def.

tools/avr/pil/boot_harness.c paces the simulation to the wall clock (avrdude's timeouts and the
bootloader's ~0.8 s wait after reset are wall-clock facts), so this takes real time: ~15 s here."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "avr" / "pil"))

import boot  # noqa: E402

from host.firmware import defs as fd  # noqa: E402
from host.link import protocol as P  # noqa: E402
from host.link.client import Client  # noqa: E402
from host.procedures.upload import DEFAULT_HEX, upload  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def _upload_tools():
    """`make setup` installs both (Debian's avrdude and arduino-core-avr): missing is a broken set-up, which fails
    here rather than skipping the one test of the real upload path."""
    assert shutil.which("avrdude"), "avrdude missing: run make setup (apt-get install -y avrdude)"
    assert boot.BOOTLOADER.exists(), (
        f"arduino-core-avr's stk500v2 bootloader missing ({boot.BOOTLOADER}): run make setup"
    )


def image_bytes(hex_file: Path, tmp: Path) -> bytes:
    """The flash image from address 0, by binutils (independent of avrdude and simavr)."""
    out = tmp / "image.bin"
    subprocess.run(["avr-objcopy", "-I", "ihex", "-O", "binary", str(hex_file), str(out)], check=True)
    return out.read_bytes()


# Real time: avrdude's timeouts and the bootloader's wait after reset are wall-clock facts (boot_harness paces simavr).
def test_avrdude_writes_and_verifies_through_the_stock_bootloader_then_the_app_answers(avr_build, tmp_path):
    link = tmp_path / "mega"
    image = image_bytes(DEFAULT_HEX, tmp_path)
    messages: list[str] = []
    with boot.SimMega(link) as mega:
        # a blank Mega: the bootloader times out into erased flash and runs through it into itself
        mega.wait_for("blank", timeout=5)
        r = upload(str(link), hex_file=DEFAULT_HEX, log=messages.append, echo=False)
        assert "no answer to HELLO" in r.board  # a blank chip is flashable
        assert r.bytes_written == r.bytes_verified == len(image)
        assert "-D" in r.command and "wiring" in r.command and "m2560" in r.command

        # independent truth: the simulated chip's flash holds the image, the rest erased
        flash = mega.dump(tmp_path / "flash.bin")
        assert flash[: len(image)] == image
        assert flash[len(image) :].count(0xFF) == len(flash) - len(image)

        # avrdude opened the port (reset, as the Mega's DTR does), and after its last command the
        # bootloader jumped into the uploaded application
        mega.drain()
        last_reset = max(i for i, ev in enumerate(mega.events) if ev[0] == "reset")
        mega.wait_for("app", after=last_reset)

        # opening the port again resets the chip; the bootloader waits, gets nothing, starts the app
        before = len(mega.events)
        with Client(str(link), reset_delay=2.0) as c:
            info = c.hello(check=False, attempts=2)
        mega.drain()
        after = [(kind, rest) for kind, _, rest in mega.events[before:]]
        assert ("reset", "open") in after
        assert ("app", "") in after[after.index(("reset", "open")) :]
    assert info.protocol_version == P.PROTOCOL_VERSION
    assert info.param_table_hash == fd.table_hash()
    assert info.param_count == len(fd.load_params())
    assert not info.watchdog_reset
