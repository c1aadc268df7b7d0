"""Safety fixes of issue 11 on the real AVR binary (processor in the loop, simulated time only).

2a: SAVE_PARAMS blocks the main loop for the EEPROM writes, which pil_harness times as the chip
does (3.3 ms per byte written). A save is refused while the drive is enabled (here: a panel jog),
so a limit switch still ends the jog at the next tick (a braking stop, then the drive off).
2i: replies are never dropped in favour of telemetry."""

from __future__ import annotations

import pil
import pytest

proto = pil.proto  # the same codec pil.py decodes with
TICK = pil.TICK_CYCLES
MS = pil.F_CPU // 1000

pytestmark = pytest.mark.slow


def _idle(rig: pil.PilRig) -> None:
    rig.run(0.03)
    info = rig.request(proto.Hello())
    if info.state == proto.STATE["FAULT"]:
        rig.command(proto.ClearFault())


def test_save_refused_while_jogging_and_the_limit_switch_still_stops(rig):
    _idle(rig)
    rig.switches = pil.CORE_IN["BTN_JOG_POS"]
    rig.run(0.05)
    assert rig.board.levels.get("enable") == 1, "the panel jog drives the cart"
    reply = rig.request(proto.SaveParams())
    assert isinstance(reply, proto.Nack) and reply.error == proto.ERR["BUSY"], reply
    assert rig.board.levels.get("enable") == 1, "the refused save left the jog alone"
    speed = rig.plant.state[1]
    assert speed > 0.02, "the jog moves the cart towards +x"
    event = rig.board.cycle
    rig.switches |= pil.CORE_IN["LIMIT_POS"]
    rig.run(0.5)
    step = next(s for s in rig.board.steps if s[0] >= event)
    assert step[0] - event <= TICK
    # the jog's own switch ends it with a controlled stop (docs/protocol.md "Jog", "Stopping"): the first tick
    # after the switch no longer pushes towards it (direction low: a braking force, or none) ...
    dirs = [c for name, c, lv in rig.board.pin_log if name == "direction" and lv == 0 and c >= event]
    assert dirs and dirs[0] - event <= TICK + MS, "the push towards the switch ends in the first tick"
    # ... and the drive goes off once the cart is at rest: v / brake_decel (3.84 m/s^2, the default) plus the
    # rest ticks and one tick of latency, far sooner than the cart would coast to rest
    offs = [c for name, c, lv in rig.board.pin_log if name == "enable" and lv == 0 and c >= event]
    assert offs, "the drive is switched off after the braking stop"
    braking_cycles = (speed / 3.84329 + 0.05) * pil.F_CPU
    assert offs[0] - event <= braking_cycles + 2 * TICK
    status = rig.request(proto.GetStatus())
    assert status.state == proto.STATE["IDLE"], status.fault_name  # the jog's end is no fault


def test_save_in_idle_takes_chip_time_with_the_drive_off(rig):
    _idle(rig)
    before = rig.request(proto.GetStatus())
    sent = rig.board.cycle
    assert isinstance(rig.request(proto.SaveParams(), timeout_ms=pil.SAVE_TIMEOUT_MS), proto.Ack)
    after = rig.request(proto.GetStatus())
    # the loop was blocked for longer than a tick (chip-like EEPROM times), and the drive stayed off
    assert after.overruns > before.overruns
    assert not [1 for name, c, lv in rig.board.pin_log if name == "enable" and lv == 1 and c >= sent]


def test_pipelined_status_with_telemetry_all_answered(board):
    """2i, as the review saw it: telemetry at 100 Hz, six GET_STATUS sent back to back."""
    board.set_gray(pil.gray_from_code(153))
    board.run_ms(30)
    board.request(proto.TelemetryCfg(1))
    board.run_ms(50)
    board.frames.clear()
    seqs = []
    data = b""
    for _ in range(6):
        board.seq = (board.seq + 1) & 0xFF
        seqs.append(board.seq)
        data += proto.encode(proto.GetStatus(), board.seq)
    board.uart_send(data)
    board.run_ms(100)
    replies = [f for f in board.frames if f.type == proto.MSG["STATUS"]]
    assert [f.seq for f in replies] == seqs
    assert board.decoder.stats.errors == 0


def test_arm_refused_until_homed_then_home_references_the_cart(avr_build):
    """2b on the real binary: the rig boots with the cart 0.1 m off the centre (the board's x is
    then off by 0.1 m); ARM is refused with NOT_REFERENCED; HOME finds the -x switch, sets x from
    home_switch_x and stops at the centre."""
    with pil.PilRig(theta0=0.03, x0=0.1) as rig:
        _idle(rig)
        reply = rig.request(proto.Arm())
        assert isinstance(reply, proto.Nack) and reply.error == proto.ERR["NOT_REFERENCED"]
        rig.set_params({"home_speed": 0.3, "design_id": 1})  # design_id: the shipped gains are Table I's
        rig.command(proto.TelemetryCfg(10))
        rig.command(proto.Home())
        lowest = rig.plant.state[0]
        for _ in range(1500):  # 15 s of simulated time at most
            rig.run(0.01)
            lowest = min(lowest, rig.plant.state[0])
            tlm = [proto.parse(f) for f in rig.board.frames if f.type == proto.MSG["TELEMETRY"]]
            if tlm and tlm[-1].state != proto.STATE["HOMING"] and rig.time_s > 0.5:
                break
        status = rig.request(proto.GetStatus())
        assert status.state == proto.STATE["IDLE"], status.fault_name
        assert "referenced" in proto.flag_names(status.flags)
        assert lowest <= -0.45
        rig.run(0.2)
        last = [proto.parse(f) for f in rig.board.frames if f.type == proto.MSG["TELEMETRY"]][-1]
        assert abs(rig.plant.state[0]) < 0.005
        assert abs(last.x - rig.plant.state[0]) < 0.001
        assert isinstance(rig.request(proto.Arm()), proto.Ack)


MCUSR, UCSR0B = 0x54, 0xC1  # data-space addresses (ATmega2560 datasheet, register summary)


def _boot_after(registers: dict) -> "proto.HelloInfo":
    with pil.PilBoard() as b:
        for addr, value in registers.items():
            b._cmd(f"poke {addr:#x} {value:02x}")
        b.set_gray(pil.gray_from_code(153))
        b.run_ms(50)
        return b.request(proto.Hello())


def test_a_watchdog_reset_through_the_stock_bootloader_is_reported(avr_build):
    """2h: the stk500v2 bootloader clears MCUSR; after a watchdog reset it jumps to the application
    before touching UART0 (UCSR0B still 0), after any other reset it leaves UART0 on (RXEN0|TXEN0).
    The registers the bootloader leaves are poked before the first instruction of the image."""
    after_watchdog = _boot_after({MCUSR: 0x00, UCSR0B: 0x00})
    assert after_watchdog.watchdog_reset and after_watchdog.state == proto.STATE["FAULT"]
    after_dtr = _boot_after({MCUSR: 0x00, UCSR0B: 0x18})
    assert not after_dtr.watchdog_reset
    power_on = _boot_after({})  # no bootloader: simavr's power-on MCUSR
    assert not power_on.watchdog_reset


def test_fault_lamp_is_not_on_the_bootloaders_led_pin(board):
    """2g: the FAULT lamp is on pin 6 (PH3), not pin 13 (PB7), which the bootloader blinks."""
    assert board.pins.outputs["lamp_fault"] == "H3"
    board._cmd("watch led13 B7")
    board.set_gray(pil.gray_from_code(153))
    board.run_ms(30)
    board.request(proto.Stop())
    board.run_ms(30)
    assert board.levels.get("lamp_fault") == 1
    assert board.levels.get("led13", 0) == 0
