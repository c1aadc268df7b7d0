"""``pendulum upload``: build the firmware image and upload it to the Mega (avrdude, stk500v2 bootloader).

The same function as ``make flash PORT=...`` (:func:`host.procedures.upload.upload`): builds
build/avr/firmware.hex with tools/avr/build.py (Debian's avr-gcc) unless --hex is given, asks the
board over the protocol and refuses in every state in which the firmware may move the cart (ARMED,
RUNNING, HOMING, EXCITE, FALL: host.firmware.defs.motion_states) or while the drive is on (a board that
does not answer, e.g. a blank chip, is uploaded anyway), then avrdude writes and verifies the flash.
Opening the port can reset the board by itself (DTR), so asking is not free: see the help text.
"""

from __future__ import annotations

import argparse
import json
import sys


def register(sub, shared) -> None:
    from host.firmware import defs as fd

    motion = ", ".join(fd.motion_states())
    p = sub.add_parser(
        "upload",
        parents=[shared],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help=f"build the firmware and upload it to the Mega with avrdude (refused while {motion}); "
        "opening the port can reset the board (DTR)",
        description="Build build/avr/firmware.hex with tools/avr/build.py (Debian's avr-gcc; skipped with "
        f"--hex), ask the board over the protocol and refuse while it may move the cart ({motion}) "
        "or its drive is on (a board that does not answer, e.g. a blank chip, is uploaded anyway), "
        "then write and verify the flash with avrdude through the Mega's bootloader. make flash "
        "PORT=... does the same.\n\nWARNING: opening the Mega's serial port can reset the board "
        "by itself (DTR, through the 100 nF capacitor to RESET): the first open after plugging in, "
        "or after a program that dropped DTR on close (serial monitors, avrdude), does - even to "
        "ask its state. Stop or disarm a moving board (pendulum stop / the panel's STOP) before "
        "running upload.",
        epilog="example:  pendulum upload --port /dev/ttyACM0\n"
        "avrdude: -c wiring -p m2560 -b 115200 -D (the Mega's stk500v2 bootloader; see docs/avr.md)",
    )
    p.add_argument(
        "--hex", metavar="FILE", help="upload this Intel hex file instead of building build/avr/firmware.hex"
    )
    p.add_argument(
        "--no-check",
        action="store_true",
        help="do not ask the board its state first (it is reset whatever it is doing)",
    )
    p.add_argument("--avrdude", default="avrdude", help="the avrdude executable (default: avrdude on PATH)")
    p.set_defaults(handler=cmd_upload)


def cmd_upload(args) -> int:
    from host.procedures.upload import upload

    log = (lambda s: print(s, file=sys.stderr)) if args.json else print
    r = upload(
        args.port,
        hex_file=args.hex,
        baud=args.baud,
        check=not args.no_check,
        avrdude=args.avrdude,
        log=log,
        echo=bool(args.verbose) or not args.json,
    )
    if args.json:
        print(
            json.dumps(
                {
                    "port": r.port,
                    "hex": str(r.hex_file),
                    "board": r.board,
                    "bytes_written": r.bytes_written,
                    "bytes_verified": r.bytes_verified,
                    "seconds": round(r.seconds, 2),
                }
            )
        )
    return 0
