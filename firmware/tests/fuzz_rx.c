/* fuzz_rx.c - seeded mutation fuzzer of the receive path (runs under ctest, ASan/UBSan).
 *
 *   fuzz_rx [iterations] [seed]
 *
 * Each input: the configuration byte pair, then 1..8 valid frames of random host (and some
 * firmware) messages with random field values (including NaN/inf), then 0..6 mutations
 * (bit flips, random bytes, inserted garbage and start bytes, deletions, duplications,
 * truncation, splices of frames).  See fuzz_common.h for the invariants.
 */
#include <stdint.h>
#include <time.h>

#include "fuzz_common.h"

static uint64_t rng_state;

static uint32_t rnd(void)
{
    /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (uint32_t)((rng_state * 2685821657736338717ull) >> 32);
}

static uint32_t rnd_below(uint32_t n)
{
    return n == 0u ? 0u : rnd() % n;
}

static float rnd_float(void)
{
    switch (rnd_below(16u)) {
    case 0:
        return NAN;
    case 1:
        return INFINITY;
    case 2:
        return -INFINITY;
    case 3:
        return 1e30f;
    default:
        return ((float)rnd_below(20001u) - 10000.0f) / 5000.0f;
    }
}

static mavlink_status_t gen_status;

/* One valid frame of a random message into buf; returns its length. */
static uint16_t random_frame(uint8_t *buf)
{
    mavlink_message_t m;
    float f[8];
    float g[4], h[4], q[4], ff[4];
    uint8_t sys = (uint8_t)(rnd_below(8u) == 0u ? 1u : 255u);
    unsigned i;
    for (i = 0u; i < 8u; ++i) {
        f[i] = rnd_float();
    }
    for (i = 0u; i < 4u; ++i) {
        g[i] = rnd_float();
        h[i] = rnd_float();
        q[i] = rnd_float();
        ff[i] = rnd_float();
    }
    gen_status.current_tx_seq = (uint8_t)(rnd_below(10u) == 0u ? rnd() : gen_status.current_tx_seq);
    switch (rnd_below(14u)) {
    case 0:
        mavlink_msg_rat_heartbeat_pack_status(sys, 1u, &gen_status, &m, rnd(), (uint16_t)rnd(),
                                              (uint8_t)rnd(), (uint8_t)rnd());
        break;
    case 1:
        mavlink_msg_rat_hello_pack_status(sys, 1u, &gen_status, &m, rnd(),
                                          (uint16_t)(rnd_below(4u) == 0u ? rnd() : 1u));
        break;
    case 2:
    case 3:
        mavlink_msg_rat_command_pack_status(sys, 1u, &gen_status, &m, (uint8_t)rnd_below(12u),
                                            rnd_below(2u) ? 0u : rnd());
        break;
    case 4:
        mavlink_msg_rat_config_set_pack_status(sys, 1u, &gen_status, &m,
                                               (uint16_t)rnd_below(100u),
                                               (uint8_t)rnd_below(20u), (uint8_t)rnd_below(3u),
                                               (uint8_t)rnd_below(3u), (uint8_t)rnd_below(3u),
                                               (uint8_t)rnd_below(3u),
                                               (uint16_t)(rnd_below(2u) ? 0u : rnd_below(200u)));
        break;
    case 5:
    case 6:
    case 7:
        if (rnd_below(2u)) {
            for (i = 0u; i < 8u; ++i) {
                f[i] = ((float)rnd_below(2001u) - 1000.0f) / 900.0f;
            }
        }
        mavlink_msg_rat_action_pack_status(sys, 1u, &gen_status, &m, rnd(), f);
        break;
    case 8:
        mavlink_msg_rat_hil_sensor_pack_status(sys, 1u, &gen_status, &m, rnd(), g, h, f, q, ff,
                                               (uint8_t)rnd());
        break;
    case 9:
        mavlink_msg_rat_calib_get_pack_status(sys, 1u, &gen_status, &m,
                                              (uint8_t)(rnd_below(2u) ? 255u : rnd_below(12u)));
        break;
    case 10:
        mavlink_msg_rat_calib_set_pack_status(
            sys, 1u, &gen_status, &m, 1000.0f + (float)rnd_below(1000u), f[0] * 400.0f,
            -(float)rnd_below(3u), (float)rnd_below(3u), (uint16_t)(300u + rnd_below(1500u)),
            (uint16_t)(1500u + rnd_below(1500u)), (uint8_t)rnd_below(10u),
            (int8_t)(rnd_below(3u) - 1u));
        break;
    case 11: {
        mavlink_rat_cluster_state_t cs;
        memset(&cs, 0, sizeof cs);
        cs.cluster_id = rnd();
        cs.vel[0] = f[0];
        mavlink_msg_rat_cluster_state_encode_status(sys, 1u, &gen_status, &m, &cs);
        break;
    }
    case 12: {
        mavlink_rat_statustext_t t;
        memset(&t, 'x', sizeof t);
        mavlink_msg_rat_statustext_encode_status(sys, 1u, &gen_status, &m, &t);
        break;
    }
    default: {
        mavlink_rat_tick_telemetry_t t;
        memset(&t, 0xA5, sizeof t);
        mavlink_msg_rat_tick_telemetry_encode_status(sys, 1u, &gen_status, &m, &t);
        break;
    }
    }
    return mavlink_msg_to_send_buffer(buf, &m);
}

#define INPUT_MAX 4096u

static size_t mutate(uint8_t *d, size_t n)
{
    unsigned k, muts = rnd_below(7u);
    for (k = 0u; k < muts; ++k) {
        size_t at = n == 0u ? 0u : rnd_below((uint32_t)n);
        switch (rnd_below(9u)) {
        case 0: /* bit flip */
            if (n > 0u) {
                d[at] ^= (uint8_t)(1u << rnd_below(8u));
            }
            break;
        case 1: /* random byte */
            if (n > 0u) {
                d[at] = (uint8_t)rnd();
            }
            break;
        case 2: { /* insert garbage */
            size_t len = 1u + rnd_below(64u), i;
            if (n + len <= INPUT_MAX) {
                memmove(&d[at + len], &d[at], n - at);
                for (i = 0u; i < len; ++i) {
                    d[at + i] = (uint8_t)(rnd_below(4u) == 0u ? 0xFDu : rnd());
                }
                n += len;
            }
            break;
        }
        case 3: { /* insert a start byte + fake length */
            if (n + 2u <= INPUT_MAX) {
                memmove(&d[at + 2u], &d[at], n - at);
                d[at] = rnd_below(2u) ? 0xFDu : 0xFEu;
                d[at + 1u] = (uint8_t)rnd();
                n += 2u;
            }
            break;
        }
        case 4: { /* delete a range */
            size_t len = 1u + rnd_below(32u);
            if (at + len > n) {
                len = n - at;
            }
            memmove(&d[at], &d[at + len], n - at - len);
            n -= len;
            break;
        }
        case 5: { /* duplicate a range */
            size_t len = 1u + rnd_below(64u);
            if (at + len > n) {
                len = n - at;
            }
            if (n + len <= INPUT_MAX) {
                memmove(&d[at + len], &d[at], n - at);
                n += len;
            }
            break;
        }
        case 6: /* truncate */
            n = at;
            break;
        case 7: { /* splice another frame into the middle */
            uint8_t f[MAVLINK_MAX_PACKET_LEN];
            uint16_t len = random_frame(f);
            if (n + len <= INPUT_MAX) {
                memmove(&d[at + len], &d[at], n - at);
                memcpy(&d[at], f, len);
                n += len;
            }
            break;
        }
        default: /* pure garbage input */
            if (rnd_below(8u) == 0u) {
                size_t i;
                n = rnd_below(600u);
                for (i = 0u; i < n; ++i) {
                    d[i] = (uint8_t)rnd();
                }
            }
            break;
        }
    }
    return n;
}

static fuzz_ctx_t ctx;
static uint8_t input[INPUT_MAX + MAVLINK_MAX_PACKET_LEN];

int main(int argc, char **argv)
{
    unsigned long long iters = 100000ull, it;
    unsigned long long seed = 1ull;
    fuzz_stats_t st;
    clock_t t0;
    double secs;
    if (argc > 1) {
        iters = strtoull(argv[1], NULL, 10);
    }
    if (argc > 2) {
        seed = strtoull(argv[2], NULL, 10);
    }
    rng_state = seed * 0x9E3779B97F4A7C15ull + 1ull;
    memset(&st, 0, sizeof st);
    memset(&gen_status, 0, sizeof gen_status);
    t0 = clock();
    for (it = 0ull; it < iters; ++it) {
        size_t n = 0u;
        unsigned frames = 1u + rnd_below(8u), k;
        input[n++] = (uint8_t)rnd();
        input[n++] = (uint8_t)rnd();
        for (k = 0u; k < frames && n + MAVLINK_MAX_PACKET_LEN <= INPUT_MAX; ++k) {
            n += random_frame(&input[n]);
        }
        n = mutate(input, n);
        fuzz_one(&ctx, input, n, &st);
    }
    secs = (double)(clock() - t0) / CLOCKS_PER_SEC;
    printf("fuzz_rx: seed %llu, %llu inputs, %llu bytes, %llu valid frames accepted, "
           "%llu parser errors, %llu clusters, %llu TX bytes re-parsed, %llu flush bytes, "
           "%.1f s (%.0f inputs/s); all invariants held\n",
           seed, st.inputs, st.bytes, st.frames, st.rx_errors, st.clusters, st.tx_bytes,
           st.flush_bytes, secs, secs > 0.0 ? (double)st.inputs / secs : 0.0);
    return 0;
}
