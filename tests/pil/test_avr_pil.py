"""The real AVR binary, processor in the loop (issue 5): build budget, protocol over the simulated
UART, closed loop against host.sim_plant's model, faults within one tick, quadrature at speed.

Simulated time only (simavr's cycle counter), so every run is deterministic."""

from __future__ import annotations

import pil
import pytest

from host.firmware import defs as fd
from host import gains
from host.model import catalog
from host.link import protocol as proto

TICK = pil.TICK_CYCLES
MS = pil.F_CPU // 1000


def test_build_within_budget(avr_build):
    assert avr_build["flash"] <= 32 * 1024
    assert avr_build["ram"] <= 2 * 1024
    assert "firmware/src/main.cpp" in avr_build["sources"]
    assert "firmware/src/hal/hal_avr.cpp" in avr_build["sources"]
    assert "firmware/src/hal/hal_native.cpp" not in avr_build["sources"]


def test_boot_is_safe_and_hello_answers(board):
    board.set_gray(pil.gray_from_code(153))
    board.run_ms(50)  # boot (core_init computes the table hash, ~10 ms) and a few ticks
    # outputs driven safe before anything else: enable and direction low first, then DAC code 0
    first = {}
    for name, cycle, level in board.pin_log:
        first.setdefault(name, (cycle, level))
    assert first["enable"][1] == 0 and first["direction"][1] == 0
    assert board.dac_words and board.dac_words[0][1] == 0x3000
    assert first["enable"][0] < board.dac_words[0][0]
    # the 100 Hz tick: control steps 10 ms apart (before any command adds work to the loop)
    rises = [r for r, _, _ in board.steps]
    assert len(rises) >= 2
    assert all(abs((b - a) - TICK) < MS // 10 for a, b in zip(rises, rises[1:]))
    info = board.request(proto.Hello())
    assert isinstance(info, proto.HelloInfo)
    assert info.protocol_version == proto.PROTOCOL_VERSION
    assert info.param_table_hash == fd.table_hash()
    assert info.param_count == len(fd.load_params())
    assert info.params_defaulted  # simavr's EEPROM starts erased
    assert not info.watchdog_reset


def test_eeprom_save_survives_in_the_image(board):
    board.set_gray(pil.gray_from_code(153))
    board.run_ms(30)
    assert isinstance(board.request(proto.SetParam.from_values({"u_max": 20.0})), proto.Ack)
    assert isinstance(board.request(proto.SaveParams(), timeout_ms=2000), proto.Ack)
    assert isinstance(board.request(proto.RestoreDefaults()), proto.Ack)
    value = board.request(proto.GetParam(proto.param("u_max").id))
    assert value.value == pytest.approx(30.0)


def _running(rig: pil.PilRig) -> None:
    rig.run(0.03)
    info = rig.request(proto.Hello())
    if info.state == proto.STATE["FAULT"]:
        rig.command(proto.ClearFault())
    rig.command(proto.ZeroCart())  # the rig's cart starts at the centre: referenced there
    rig.set_params({"design_id": 1})  # Table I's rig: the shipped gains were designed for it
    rig.command(proto.Arm())
    for _ in range(100):
        rig.run(0.01)
        if rig.released:
            break
    assert rig.released, "the firmware never reached RUNNING"
    rig.run(0.1)
    assert rig.board.levels.get("enable") == 1


def test_closed_loop_10_s_on_the_real_binary(rig):
    rig.run(0.03)
    info = rig.request(proto.Hello())
    design = gains.design(catalog.load_model("seed002"))
    rig.set_params(gains.firmware_params(design))  # gains over the simulated UART
    if info.state == proto.STATE["FAULT"]:
        rig.command(proto.ClearFault())
    rig.command(proto.TelemetryCfg(1))
    rig.command(proto.ZeroCart())
    rig.command(proto.Arm())
    before = rig.request(proto.GetStatus())
    rig.board.frames.clear()
    worst = {"theta": 0.0, "x": 0.0}

    def watch(r):
        if r.released:
            worst["theta"] = max(worst["theta"], abs(r.plant.state[2]))
            worst["x"] = max(worst["x"], abs(r.plant.state[0]))

    rig.run(10.0, every=watch)
    frames = list(rig.board.frames)
    telemetry = [proto.parse(f) for f in frames if f.type == proto.MSG["TELEMETRY"]]
    status = rig.request(proto.GetStatus())
    assert status.state == proto.STATE["RUNNING"], status.fault_name
    assert worst["theta"] < 0.1 and worst["x"] < 0.40
    assert len(telemetry) >= 995
    assert pil.telemetry_gaps(frames) == 0  # zero frames dropped
    assert rig.board.decoder.stats.errors == 0
    assert status.tx_dropped == 0 and status.overruns == before.overruns
    running = [t for t in telemetry if t.state == proto.STATE["RUNNING"]]
    assert running and max(abs(t.theta) for t in running) < 0.1
    assert all(t.step_us < 2000 for t in telemetry)


def _assert_fault_within_one_tick(rig: pil.PilRig, event_cycle: int, fault: str) -> None:
    """The fault latches on the first control step after the event; the cart is then braked to rest and the
    drive switched off (docs/protocol.md "Stopping": a category-1 stop; at once when the cart stands still)."""
    rig.run(0.03)
    step = next(s for s in rig.board.steps if s[0] >= event_cycle)
    assert step[0] - event_cycle <= TICK
    status = rig.request(proto.GetStatus())
    assert status.fault == proto.FAULT[fault], status.fault_name
    assert status.state in (proto.STATE["BRAKING"], proto.STATE["FAULT"])
    rig.run(1.6)  # brake_max_ticks 150 at the most
    status = rig.request(proto.GetStatus())
    assert status.state == proto.STATE["FAULT"]
    assert status.fault == proto.FAULT[fault], status.fault_name
    last_word = rig.board.dac_words[-1][1]
    enable = [lv for name, c, lv in rig.board.pin_log if name == "enable"]
    assert last_word & 0x0FFF == 0, f"DAC word {last_word:#06x} after the stop"
    assert enable and enable[-1] == 0


def test_fault_sensor_out_of_window(rig):
    _running(rig)
    event = rig.board.cycle
    rig.sensor_override = pil.gray_from_code(50)  # below gray_min_code 77
    _assert_fault_within_one_tick(rig, event, "SENSOR")


def test_fault_limit_switch(rig):
    _running(rig)
    event = rig.board.cycle
    rig.switches = pil.CORE_IN["LIMIT_POS"]
    _assert_fault_within_one_tick(rig, event, "LIMIT_SWITCH")


def test_fault_host_silence_with_heartbeat(rig):
    """Host silence for the timeout latches HEARTBEAT (within the timeout plus a tick: the supervisor's
    counter, tests/pil/test_heartbeat_pil.py and benchmarks/heartbeat_kill time it); the cart is braked."""
    _running(rig)
    rig.command(proto.Heartbeat(100))
    rig.run(0.09)  # the host says nothing more
    assert rig.request(proto.GetStatus()).state == proto.STATE["RUNNING"]
    event = rig.board.cycle
    rig.run(0.2)
    status = rig.request(proto.GetStatus())
    assert status.fault == proto.FAULT["HEARTBEAT"]
    assert rig.board.steps[-1][0] > event
    rig.run(1.6)
    status = rig.request(proto.GetStatus())
    assert status.state == proto.STATE["FAULT"] and status.fault == proto.FAULT["HEARTBEAT"]
    enable = [lv for name, c, lv in rig.board.pin_log if name == "enable"]
    assert rig.board.dac_words[-1][1] & 0x0FFF == 0 and enable and enable[-1] == 0


def test_hello_while_running_does_not_overrun(rig):
    _running(rig)
    assert isinstance(rig.request(proto.Hello()), proto.HelloInfo)
    rig.run(0.05)
    status = rig.request(proto.GetStatus())
    assert status.state == proto.STATE["RUNNING"], status.fault_name


def _idle_board(board):
    board.set_gray(pil.gray_from_code(153))
    board.run_ms(30)
    info = board.request(proto.Hello())
    if info.state == proto.STATE["FAULT"]:
        board.request(proto.ClearFault())
    board.request(proto.TelemetryCfg(1))  # UART interrupts competing


def _burst(board, edges: int, interval: int):
    st0 = board.request(proto.GetStatus())
    here = board.run(1).quad_count
    board.quad_to(here + edges, interval)
    board.run(abs(edges) * interval + TICK)
    st1 = board.request(proto.GetStatus())
    return st1.quad_count - st0.quad_count, st1.quad_illegal - st0.quad_illegal


def test_quadrature_exact_up_to_64k_edges_per_second(board):
    """tools/avr/cycles.py measured exact counts up to 72.7k edges/s (220 cycles per edge) and a
    lost edge at 80k: one INT4/INT5 ISR (150 cycles) plus the longest competing interrupt."""
    _idle_board(board)
    for interval in (1600, 400, 250):  # 10k, 40k, 64k edges/s
        for edges in (2000, -2000):
            moved, illegal = _burst(board, edges, interval)
            assert (moved, illegal) == (edges, 0), f"{interval} cycles/edge"


def test_quadrature_too_fast_and_illegal_are_counted(board):
    _idle_board(board)
    moved, illegal = _burst(board, 2000, 60)  # 267k edges/s: beyond the ISR
    assert illegal > 0 and moved != 2000
    st0 = board.request(proto.GetStatus())
    here = board.run(1).quad_count
    board.quad_to(here, 1)  # on the sequence: state 00 for count 0 mod 4
    board.run(MS)
    board.quad(pil_state_for(here) ^ 3)  # both channels at once
    board.run(MS)
    st1 = board.request(proto.GetStatus())
    assert st1.quad_illegal == st0.quad_illegal + 1
    assert st1.quad_count == st0.quad_count


def pil_state_for(count: int) -> int:
    return (0, 1, 3, 2)[count & 3]
