/* Safety fixes of issue 11 that the native core can show: SAVE_PARAMS only with the drive off
 * and the outputs made safe before the EEPROM writes block the loop (2a). */
#include "core_rig.h"

using namespace rig;

namespace {

class Safety : public Core {};

TEST_F(Safety, SaveRefusedWhileJogging) {
    r.in.switches = CORE_IN_BTN_JOG_POS;
    r.tick();
    ASSERT_EQ(r.out.drive_enable, 1) << "panel jog in IDLE drives the cart";
    const uint32_t writes = hal_native_eeprom_writes();
    r.nack(MSG_SAVE_PARAMS, {}, ERR_BUSY, 0);
    EXPECT_EQ(hal_native_eeprom_writes(), writes) << "nothing written";
    /* the jog goes on, and the limit switch still stops it in the next tick */
    r.tick();
    EXPECT_EQ(r.out.drive_enable, 1);
    r.in.switches = CORE_IN_BTN_JOG_POS | CORE_IN_LIMIT_POS;
    r.tick();
    r.expect_drive_off("limit switch closed while jogging");
}

TEST_F(Safety, SaveAcceptedOnceTheJogEnds) {
    r.in.switches = CORE_IN_BTN_JOG_NEG;
    r.tick();
    ASSERT_EQ(r.out.drive_enable, 1);
    r.in.switches = 0;
    r.tick();
    ASSERT_EQ(r.out.drive_enable, 0);
    r.set_f(PID_u_max, 20.0f);
    const uint32_t calls = hal_native_drive_safe_calls(), writes = hal_native_eeprom_writes();
    r.ack(MSG_SAVE_PARAMS);
    EXPECT_EQ(hal_native_drive_safe_calls(), calls + 1) << "outputs made safe for the save";
    EXPECT_EQ(hal_native_drive_safe_at_write(), writes) << "... before the first EEPROM byte";
    EXPECT_GT(hal_native_eeprom_writes(), writes);
}

TEST_F(Safety, SaveRefusedWhileArmedOrRunning) {
    r.set_u(PID_capture_ticks, 1);
    r.ack(MSG_ZERO_CART);
    r.tick();
    r.ack(MSG_ARM);
    const uint32_t calls = hal_native_drive_safe_calls();
    r.nack(MSG_SAVE_PARAMS, {}, ERR_BUSY, 0);
    r.tick(2);
    ASSERT_EQ(r.state(), STATE_RUNNING);
    r.nack(MSG_SAVE_PARAMS, {}, ERR_BUSY, 0);
    EXPECT_EQ(hal_native_drive_safe_calls(), calls) << "a refused save does not touch the outputs";
}

} // namespace

/* 2d: an illegal quadrature transition (both channels changed: at least one edge missed) while
 * ARMED or RUNNING latches FAULT ENCODER in that tick; x and the soft limits are no longer known. */
namespace {

class EncoderFault : public Core {
protected:
    void illegal_edge() {
        r.phase = (r.phase + 2) & 3;
        core_quad_edge(QUAD_FWD[r.phase]);
    }
};

TEST_F(EncoderFault, IllegalTransitionWhileRunningLatchesAFault) {
    r.set_u(PID_capture_ticks, 1);
    r.ack(MSG_ZERO_CART);
    r.tick();
    run();
    r.move(40);
    r.tick();
    ASSERT_EQ(r.state(), STATE_RUNNING);
    const uint16_t before = r.snapshot().quad_illegal;
    illegal_edge();
    r.tick();
    EXPECT_EQ(r.state(), STATE_FAULT);
    EXPECT_EQ(r.fault(), FAULT_ENCODER);
    EXPECT_EQ(r.snapshot().quad_illegal, before + 1);
    r.expect_drive_off("tick of the missed edge");
}

TEST_F(EncoderFault, IllegalTransitionWhileArmedLatchesAFault) {
    r.ack(MSG_ZERO_CART);
    r.set_code(200); /* outside the capture window: stays ARMED */
    r.tick();
    r.ack(MSG_ARM);
    r.tick();
    ASSERT_EQ(r.state(), STATE_ARMED);
    illegal_edge();
    r.tick();
    EXPECT_EQ(r.fault(), FAULT_ENCODER);
}

TEST_F(EncoderFault, IllegalTransitionInIdleIsCountedOnly) {
    illegal_edge();
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_EQ(r.snapshot().quad_illegal, 1);
    /* an old event does not fault a later arming */
    r.ack(MSG_ZERO_CART);
    r.set_code(200);
    r.tick();
    r.ack(MSG_ARM);
    r.tick(3);
    EXPECT_EQ(r.state(), STATE_ARMED);
}

} // namespace

/* 2i: a reply is never dropped in favour of telemetry; NACKs are counted when sent. */
namespace {

class Replies : public Core {};

TEST_F(Replies, PipelinedStatusWithTelemetryAllAnswered) {
    r.ack(MSG_TELEMETRY_CFG, {1});
    r.tick(10); /* the host reads nothing for 100 ms: telemetry fills the buffer */
    const uint16_t dropped_before = r.snapshot().tx_dropped;
    EXPECT_GT(dropped_before, 0);
    bytes burst;
    for (uint8_t i = 0; i < 6; i++) {
        bytes f = tu::ref_frame(MSG_GET_STATUS, (uint8_t)(0x60 + i), {});
        burst.insert(burst.end(), f.begin(), f.end());
    }
    r.send_raw(burst); /* six pipelined requests in one piece */
    std::vector<rframe> rep = r.drain();
    ASSERT_EQ(rep.size(), 6u);
    for (uint8_t i = 0; i < 6; i++) {
        EXPECT_EQ(rep[i].type, MSG_STATUS);
        EXPECT_EQ(rep[i].seq, 0x60 + i);
    }
    EXPECT_EQ(r.bad_pieces, 0);
    EXPECT_EQ(r.snapshot().tx_dropped, dropped_before) << "no frame dropped to answer";
    /* telemetry goes on afterwards; what was dropped is telemetry only: its seq shows the gaps */
    for (int i = 0; i < 5; i++) {
        r.tick();
        r.drain();
    }
    uint32_t gaps = 0;
    for (size_t i = 1; i < r.telemetry.size(); i++) gaps += (uint8_t)(r.telemetry[i].seq - r.telemetry[i - 1].seq) - 1u;
    EXPECT_EQ(gaps + (uint8_t)r.telemetry[0].seq, r.snapshot().tx_dropped) << "tx_dropped = telemetry frames missing";
}

TEST_F(Replies, LineTooSlowForAllTelemetryButEveryReplyArrives) {
    /* 115200 baud carries 115 bytes per 10 ms tick; the host asks two STATUS (2 x 44 bytes) per
     * tick with telemetry at 100 Hz (48 bytes): more than the line carries, so telemetry gives way */
    r.ack(MSG_TELEMETRY_CFG, {1});
    uint8_t seq = 0;
    bytes line;
    for (int t = 0; t < 50; t++) {
        for (int k = 0; k < 2; k++) r.send(MSG_GET_STATUS, {}, seq++);
        r.tick();
        uint8_t buf[115];
        const uint16_t n = core_tx_read(buf, sizeof buf);
        line.insert(line.end(), buf, buf + n);
    }
    bytes rest = r.read_tx();
    line.insert(line.end(), rest.begin(), rest.end());
    r.tick(); /* one more telemetry frame, so a drop at the end shows as a gap too */
    rest = r.read_tx();
    line.insert(line.end(), rest.begin(), rest.end());
    int bad = 0;
    std::vector<rframe> frames = tu::ref_parse(line, &bad);
    EXPECT_EQ(bad, 0);
    std::vector<uint8_t> reply_seqs;
    std::vector<uint8_t> tlm_seqs;
    for (auto &f : frames) {
        if (f.type == MSG_STATUS) reply_seqs.push_back(f.seq);
        if (f.type == MSG_TELEMETRY) tlm_seqs.push_back(f.seq);
    }
    ASSERT_EQ(reply_seqs.size(), 100u) << "every request answered";
    for (size_t i = 0; i < reply_seqs.size(); i++) EXPECT_EQ(reply_seqs[i], i);
    ASSERT_FALSE(tlm_seqs.empty());
    uint32_t gaps = 0;
    for (size_t i = 1; i < tlm_seqs.size(); i++) gaps += (uint8_t)(tlm_seqs[i] - tlm_seqs[i - 1]) - 1u;
    EXPECT_GT(gaps, 0u) << "telemetry gave way";
    EXPECT_EQ(r.snapshot().tx_dropped, gaps + tlm_seqs.front()) << "tx_dropped counts the telemetry frames missing";
}

TEST_F(Replies, NacksCountedWhenSent) {
    /* 80 frames of an unknown type (480 bytes) before the host reads: some are lost in the hold */
    for (int i = 0; i < 80; i++) r.send(0x7E, {}, (uint8_t)i);
    std::vector<rframe> rep = r.drain();
    size_t nacks = 0;
    for (auto &f : rep) nacks += f.type == MSG_NACK;
    EXPECT_GT(nacks, 0u);
    EXPECT_LT(nacks, 80u);
    EXPECT_GE(r.snapshot().rx_overflows, 1) << "the lost bytes are counted";
    EXPECT_EQ(r.snapshot().nacks_sent, nacks) << "one count per NACK on the line";
    EXPECT_EQ(r.snapshot().tx_dropped, 0);
}

} // namespace

/* 2c: the cart count the step uses is the one sampled at the tick instant (core_sample_isr, from the
 * tick timer's interrupt), not the count when the (possibly delayed) step starts. */
namespace {

class Sampling : public Core {};

TEST_F(Sampling, TheStepUsesTheCountSampledAtTheTickInstant) {
    r.move(100);
    core_sample_isr(); /* the tick instant */
    r.move(40);        /* edges while a frame delays the step */
    r.tick();
    EXPECT_EQ(r.snapshot().quad_count, 100);
    /* no sample this time (as on the native and simulated boards): the count at the step */
    r.tick();
    EXPECT_EQ(r.snapshot().quad_count, 140);
    /* a sample is used once */
    core_sample_isr();
    r.move(-10);
    r.tick();
    EXPECT_EQ(r.snapshot().quad_count, 140);
    r.tick();
    EXPECT_EQ(r.snapshot().quad_count, 130);
}

} // namespace
