"""Issue 19, item 6: SAVE_PARAMS never starves the 32 ms watchdog, whenever in the tick it arrives.

Before the fix a save read both EEPROM slots (about 22 ms on the AVR) before its first EEPROM write
kicked the watchdog, so a SAVE completing 9.8-10.0 ms after a tick (its last kick) reset the chip.
Here SAVE is sent at 100 phases of the 10 ms tick (0.1 ms apart) with both slots valid (the most
reading a save could do), and every one must be answered with ACK, without a reset, with the longest
gap between two watchdog kicks (WDR instructions, counted by pil_harness) well inside the 32 ms."""

from __future__ import annotations

import pil
import pytest

proto = pil.proto
TICK = pil.TICK_CYCLES
MS = pil.F_CPU // 1000
WATCHDOG_CYCLES = 32 * MS  # the first time-out (WDTCSR WDP0: 32 ms nominal)
GAP_LIMIT = 20 * MS  # what this test holds the firmware to: margin for the watchdog's +-10 % oscillator

pytestmark = pytest.mark.slow


def _save(board: pil.PilBoard) -> proto.Message:
    return board.request(proto.SaveParams(), timeout_ms=pil.SAVE_TIMEOUT_MS, step_ms=1.0)


def test_save_at_every_phase_of_the_tick_keeps_the_watchdog_fed(board):
    board.set_gray(pil.gray_from_code(153))
    board.run_ms(50)
    if board.request(proto.Hello()).state == proto.STATE["FAULT"]:
        board.request(proto.ClearFault())
    # both slots valid and equal: every later save rewrites only the commit byte, generation and CRC
    assert isinstance(_save(board), proto.Ack)
    assert isinstance(_save(board), proto.Ack)
    board.log_isr(pil.VECTOR["TIMER1_COMPA"])
    board.run_ms(20)
    board.watchdog_kicks(reset=True)
    worst = (0, None)
    for k in range(100):
        phase = k * TICK // 100
        board.isr_entries.clear()
        board.run_ms(11)
        last_tick = max(c for v, c in board.isr_entries if v == pil.VECTOR["TIMER1_COMPA"])
        target = last_tick + TICK + phase  # a time in the next tick period
        board.run(target - board.cycle)
        board.watchdog_kicks(reset=True)
        seq = board.send(proto.SaveParams())
        replies, resets = [], []
        for _ in range(300):
            r = board.run_ms(1)
            resets += r.resets
            replies = [f for f in board.frames if f.seq == seq and f.type != proto.MSG["TELEMETRY"]]
            if replies or resets:
                break
        board.run_ms(2)
        _, gap = board.watchdog_kicks(reset=True)
        if gap > worst[0]:
            worst = (gap, phase)
        assert not resets, f"SAVE sent {phase / MS:.1f} ms into the tick reset the chip (gap {gap} cycles)"
        assert replies and isinstance(proto.parse(replies[0]), proto.Ack), f"SAVE at {phase / MS:.1f} ms: {replies}"
        board.frames.clear()
        assert gap < GAP_LIMIT, f"SAVE at {phase / MS:.1f} ms: {gap} cycles ({gap / MS:.1f} ms) without a kick"
    print(
        f"longest watchdog gap around SAVE: {worst[0]} cycles = {worst[0] / MS:.2f} ms "
        f"(sent {worst[1] / MS:.1f} ms after a tick); the watchdog fires after {WATCHDOG_CYCLES / MS:.0f} ms"
    )
    status = board.request(proto.GetStatus())
    assert status.fault_name != "WATCHDOG_RESET"
