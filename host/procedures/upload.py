"""Upload the firmware image to the Mega with avrdude, through its stock stk500v2 bootloader.

    from host.procedures.upload import upload
    result = upload("/dev/ttyACM0")                 # build/avr/firmware.hex, built first
    result = upload("/dev/ttyACM0", hex_file="my.hex")

One function behind ``make flash PORT=...`` and ``pendulum upload --port ...``:

1. builds the image with ``tools/avr/build.py`` (Debian's avr-gcc; no PlatformIO registry) unless a
   hex file is given;
2. asks the board over the protocol (HELLO, then GET_STATUS) and refuses (:class:`BoardRefused`)
   in every state in which the firmware may move the cart (ARMED, RUNNING, HOMING, EXCITE, FALL: the
   firmware's ``sup_motion_state``, read by :func:`host.firmware.defs.motion_states`) or while its drive
   is enabled (a jog from the panel): uploading resets the chip, which would drop the pendulum or stop
   the cart wherever it is. Opening the port may itself reset the board (the Mega's DTR line): the
   first open after plugging in, or after a program that dropped DTR, does; the host client clears
   HUPCL so that its own later opens do not (docs/avr.md). A board that does not answer the protocol (a blank chip,
   other firmware, a board whose bootloader took the question after the port's open reset it) cannot
   be running this firmware's loop, so the upload goes ahead and says so;
3. runs ``avrdude -c wiring -p m2560 -b 115200 -D -P PORT -U flash:w:FILE:i`` (the Mega's
   bootloader speaks stk500v2; ``-D`` because that bootloader refuses a chip erase and erases each
   page as it writes it), which writes, reads back and verifies the flash.

avrdude's own DTR pulse resets the board into its bootloader. Every error is one line
(:class:`UploadError` or the client's :class:`BoardError` family) saying what to do next.
"""

from __future__ import annotations

import contextlib

import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from host.errors import BoardError, BoardRefused, BoardTimeout

ROOT = Path(__file__).resolve().parents[2]
BUILD_PY = ROOT / "tools" / "avr" / "build.py"
DEFAULT_HEX = ROOT / "build" / "avr" / "firmware.hex"
BOOTLOADER_BAUD = 115200
AVRDUDE_ARGS = ("-c", "wiring", "-p", "m2560", "-b", str(BOOTLOADER_BAUD), "-D")
PROBE_TIMEOUT = 1.0  # per HELLO; a board running this firmware answers within milliseconds
# "may reset the board": on a Mega whose port was last closed with DTR dropped, the open itself resets it
PORT_RESET_NOTE = (
    "opening the serial port can reset the board by itself (the Mega's DTR line): "
    "stop or disarm it before any program opens the port"
)


class UploadError(BoardError):
    """The image could not be built or avrdude failed."""


@dataclass
class UploadResult:
    port: str
    hex_file: Path
    board: str  # what the probe found, one line
    bytes_written: int | None  # from avrdude's report
    bytes_verified: int | None
    seconds: float  # avrdude's run
    command: list[str] = field(default_factory=list)
    output: str = ""  # avrdude's messages


def build_image(log: Callable[[str], None] = print) -> Path:
    """tools/avr/build.py -> build/avr/firmware.hex (also holds the image to its flash/RAM budget)."""
    if not BUILD_PY.is_file():  # an installed package: the AVR build is the repository's
        raise UploadError(
            "building the AVR image needs a checkout of the repository (tools/avr/build.py); "
            "outside one, upload a built image: pendulum upload --hex FILE"
        )
    r = subprocess.run([sys.executable, str(BUILD_PY)], cwd=ROOT, capture_output=True, text=True)
    if r.returncode:
        tail = (r.stderr.strip() or r.stdout.strip()).splitlines()[-1:] or ["(no output)"]
        raise UploadError(f"the AVR build failed ({tail[0]}); run `python3 tools/avr/build.py` to see why")
    for line in r.stdout.splitlines():
        if line.startswith(("flash ", "RAM ")):
            log(line)
    return DEFAULT_HEX


def probe(port: str, baud: int = 115200, timeout: float = PROBE_TIMEOUT, attempts: int = 2):
    """(HelloInfo, Status) from the board, or None when it does not answer the protocol.

    Raises BoardError when the port cannot be opened (missing, busy)."""
    from host.link.client import Client
    from host.link import protocol as P

    with Client(port, baud=baud, timeout=timeout) as c:
        try:
            info = c.hello(check=False, attempts=attempts)
        except BoardTimeout:
            return None
        try:
            status = c.status()
        except BoardError:  # no answer, or a NACK from firmware that lacks it
            status = None
        return info, status if isinstance(status, P.Status) else None


def check_safe_to_reset(port: str, found) -> str:
    """One line describing the board; BoardRefused in a motion state (defs.motion_states(): ARMED, RUNNING,
    HOMING, EXCITE, FALL) or while its drive is on."""
    from host.firmware import defs as fd
    from host.link import protocol as P

    if found is None:
        return f"{port}: no answer to HELLO (a blank chip or other firmware?): uploading anyway"
    info, status = found
    state = P.STATE_NAME.get(info.state, str(info.state))
    drive_on = bool(status and status.flags & (1 << fd.codes("FLAG")["DRIVE_ENABLED"]))
    if state in fd.motion_states():
        raise BoardRefused(
            f"{port}: the board is {state} (it may be moving the cart); uploading resets it, "
            "which drops the pendulum and cuts the drive wherever the cart is: disarm it "
            "(pendulum disarm) or stop it (pendulum stop, or the panel's STOP), then upload "
            f"again; note: {PORT_RESET_NOTE}"
        )
    if drive_on:
        raise BoardRefused(
            f"{port}: the board's drive is enabled (a jog from the panel?); release the jog "
            "button or stop it (pendulum stop), then upload again"
        )
    return f"{port}: firmware {info.firmware_version}, protocol {info.protocol_version}, state {state}: uploading"


_WRITTEN = re.compile(r"(\d+) bytes of flash written")
_VERIFIED = re.compile(r"(\d+) bytes of flash verified")


def parse_avrdude(text: str) -> tuple[int | None, int | None]:
    """(bytes written, bytes verified) from avrdude's report (None where it says nothing)."""
    w = _WRITTEN.findall(text)
    v = _VERIFIED.findall(text)
    return (int(w[-1]) if w else None, int(v[-1]) if v else None)


def _avrdude_failure(text: str, port: str, rc: int) -> str:
    lines = [ln.strip() for ln in text.splitlines() if "error" in ln.lower() and "TIOCM" not in ln]
    why = lines[-1] if lines else f"exit status {rc}"
    if "not in sync" in text or "timeout" in text.lower():
        hint = (
            "the bootloader did not answer: check the port, close other programs using it (serial "
            "monitor, pendulum monitor), press RESET just before uploading if auto-reset is disabled"
        )
    elif "mismatch" in text.lower():
        hint = "flash verification failed: upload again; if it persists the chip or its bootloader is damaged"
    else:
        hint = "see avrdude's messages above"
    return f"avrdude failed on {port} ({why}); {hint}"


@contextlib.contextmanager
def _borrowed_from_server(port: str, log: Callable[[str], None]):
    """While avrdude runs: a `pendulum serve` that owns ``port`` lets go of it, and takes it back after."""
    from host.link.server_port import ControlConnection, find_server

    rec = find_server(port)
    if rec is None:
        yield
        return
    ctl = ControlConnection(rec, timeout=15.0)
    r = ctl.request("release")
    if not r.get("ok"):
        raise UploadError(
            f"the pendulum serve (pid {rec['pid']}) that owns {port} did not let go of it: "
            f"{r.get('error')}; stop it, then upload"
        )
    log(f"{port}: borrowed from pendulum serve (pid {rec['pid']}) for the upload")
    try:
        yield
    finally:
        r = ctl.request("acquire")
        note = "" if r.get("ok") else f" (it could not reopen it: {r.get('error')}; it retries)"
        log(f"{port}: given back to pendulum serve{note}")
        ctl.close()


def upload(
    port: str | None,
    hex_file: str | Path | None = None,
    baud: int = 115200,
    check: bool = True,
    avrdude: str = "avrdude",
    log: Callable[[str], None] = print,
    echo: bool = True,
) -> UploadResult:
    """Build (unless hex_file), probe the board (unless check is False), upload and verify with avrdude.

    port None: the single Mega plugged in (by USB id). log gets the one-line progress messages; with
    echo, avrdude's own output is copied to stderr as it runs."""
    from host.link.client import resolve_port

    port = resolve_port(port)
    exe = shutil.which(avrdude)
    if not exe:
        raise UploadError(f"{avrdude} not found: apt-get install -y avrdude (tools/provision/setup.sh does it)")
    if hex_file is None:
        hex_file = build_image(log)
    hex_file = Path(hex_file)
    if not hex_file.is_file():
        raise UploadError(f"{hex_file}: no such file (build it with `python3 tools/avr/build.py`)")
    if hex_file.suffix.lower() not in (".hex", ".ihex", ".ihx"):
        raise UploadError(f"{hex_file}: expected an Intel hex file (.hex), such as build/avr/firmware.hex")

    board = "not asked (check disabled)"
    if check:
        board = check_safe_to_reset(port, probe(port, baud))
        log(board)

    cmd = [exe, *AVRDUDE_ARGS, "-P", port, "-U", f"flash:w:{hex_file}:i"]
    t0 = time.monotonic()
    with _borrowed_from_server(port, log):
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
        chunks = []
        assert proc.stdout is not None
        for line in proc.stdout:
            chunks.append(line)
            if echo:
                sys.stderr.write(line)
                sys.stderr.flush()
        rc = proc.wait()
    seconds = time.monotonic() - t0
    text = "".join(chunks)
    written, verified = parse_avrdude(text)
    if rc != 0 or verified is None:
        raise UploadError(_avrdude_failure(text, port, rc))
    log(f"{port}: {written} bytes of flash written and {verified} verified in {seconds:.1f} s ({hex_file.name})")
    return UploadResult(port, hex_file, board, written, verified, seconds, cmd, text)
