/* sim_hw.cpp - simulated hardware around the firmware core, for the simulated board only.
 * The encoder emulation produces the pin levels a real quadrature encoder would and hands
 * them, edge by edge, to the firmware's own ISR entry (core_quad_edge). */
#include <stdint.h>

#include <string.h>

#include "core.h"
#include "core_internal.h"

extern "C" {

/* Forward (+x) sequence per firmware/src/encoder.cpp: 00 -> 01 -> 11 -> 10. */
static const uint8_t quad_sequence[4] = {0u, 1u, 3u, 2u};

static int32_t sim_count;

/* The state index of a count: the pin levels repeat every four counts. */
static uint8_t levels_of(int32_t count) { return quad_sequence[(uint32_t)count & 3u]; }

void sim_quad_reset(int32_t count) {
    sim_count = count;
    core_quad_edge(levels_of(count)); /* the decoder learns the pins' starting levels */
}

/* Moves the simulated encoder to `target`, one edge per count, as the ISR would see it.
 * skip_every > 0 drops every skip_every-th edge (a decoder missing edges at speed). */
uint32_t sim_quad_move(int32_t target, uint32_t skip_every) {
    uint32_t edges = 0;
    while (sim_count != target) {
        sim_count += sim_count < target ? 1 : -1;
        edges++;
        if (skip_every && edges % skip_every == 0) continue;
        core_quad_edge(levels_of(sim_count));
    }
    return edges;
}

int32_t sim_quad_position(void) { return sim_count; }

/* The observer's time-varying start (kalman_start.h) as the next RUNNING step finds it: the latest gain computed
 * (8 floats, obs_l00's order) into `gain`; returns how many gains are computed (0: none). For tests that check
 * the firmware's recursion against an independent one; the simulated board's facility only. */
uint16_t sim_kalman_start_gain(float *gain) {
    const kfs_t *k = &core_ctx.kfs;
    if (k->ready) memcpy(gain, k->gain[(k->ready - 1u) & 1u], 8 * sizeof(float));
    return k->ready;
}

/* One simulated tick's calls into the core as one (the simulated board's hot path: one call from Python where
 * there were four): the encoder's edges to `target`, the step, the state after it, then up to tx_max bytes of
 * the UART's output. The same calls in the same order as host/firmware/corelib.py's quad_move, tick, snapshot
 * and tx; returns the number of bytes written to tx. */
uint16_t sim_tick(int32_t target, const core_inputs_t *in, core_outputs_t *out, core_snapshot_t *snap, uint8_t *tx,
                  uint16_t tx_max) {
    sim_quad_move(target, 0u);
    core_tick(in, out);
    core_background();
    core_get_snapshot(snap);
    return tx_max ? core_tx_read(tx, tx_max) : 0u;
}

uint32_t sim_core_sizeof_inputs(void) { return sizeof(core_inputs_t); }
uint32_t sim_core_sizeof_outputs(void) { return sizeof(core_outputs_t); }
uint32_t sim_core_sizeof_snapshot(void) { return sizeof(core_snapshot_t); }
}
