/* fuzz_can.c - seeded random frame records into the CAN transport (ratfw_link_can.c), under
 * the sanitizers with the host-asan preset:  fuzz_can <iterations> <seed>
 *
 * Inputs: mostly host identifiers (0x100-0x17F) with any DLC and data, runs of consecutive
 * segments (so messages complete, in and out of order), foreign, extended, error and remote
 * frames, records split across ratfw_rx calls, ticks in between, sometimes paired.
 * Invariants (abort on violation): every record the firmware sends has a firmware
 * identifier (0x200-0x2FF, standard) and DLC 1..8; the pulses are zero or within the servo's
 * limits; afterwards (once unpaired and idle) a good RAT_HELLO is answered with RAT_INFO. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ratfw/ratfw.h"

static uint32_t g_rng;

static uint32_t rnd(void)
{
    g_rng ^= g_rng << 13;
    g_rng ^= g_rng >> 17;
    g_rng ^= g_rng << 5;
    return g_rng;
}

static void fail(const char *what)
{
    fprintf(stderr, "fuzz_can: %s (seed state %u)\n", what, (unsigned)g_rng);
    abort();
}

static void rec(uint8_t *r, uint32_t id, uint8_t dlc, const uint8_t *data)
{
    r[0] = (uint8_t)id;
    r[1] = (uint8_t)(id >> 8);
    r[2] = (uint8_t)(id >> 16);
    r[3] = (uint8_t)(id >> 24);
    r[4] = dlc;
    memset(&r[5], 0, 8u);
    if (data != NULL) {
        memcpy(&r[5], data, dlc > 8u ? 8u : dlc);
    }
}

/* Drain the TX ring; returns 1 if a RAT_INFO segment 0 (0x21C) was among the records. */
static int drain(ratfw_t *fw)
{
    static uint8_t buf[RATFW_TX_RING_SIZE];
    size_t n = ratfw_tx_pop(fw, buf, sizeof buf), i;
    int info = 0;
    if (n % RATFW_CAN_RECORD_LEN != 0u) {
        fail("TX ring not whole records");
    }
    for (i = 0u; i < n; i += RATFW_CAN_RECORD_LEN) {
        uint32_t id = (uint32_t)buf[i] | ((uint32_t)buf[i + 1] << 8) |
                      ((uint32_t)buf[i + 2] << 16) | ((uint32_t)buf[i + 3] << 24);
        if (id < 0x200u || id > 0x2FFu || buf[i + 4] == 0u || buf[i + 4] > 8u) {
            fail("a sent record is not a firmware frame");
        }
        info |= id == 0x21Cu;
    }
    return info;
}

int main(int argc, char **argv)
{
    static ratfw_t fw;
    unsigned long iterations = argc > 1 ? strtoul(argv[1], NULL, 10) : 20000ul;
    unsigned long it;
    uint8_t key[RATFW_KEY_LEN];
    ratfw_sensor_sample_t s;
    ratfw_servo_out_t out;
    uint8_t r[RATFW_CAN_RECORD_LEN * 8];
    g_rng = argc > 2 ? (uint32_t)strtoul(argv[2], NULL, 10) * 2654435761u + 1u : 1u;
    memset(&s, 0, sizeof s);
    s.quat[0] = 1.0f;
    s.contacts = 0x0Fu;
    memset(key, 0x42, sizeof key);
    if (ratfw_init_link(&fw, NULL, &ratfw_link_can) != (int)RATFW_RESULT_ACCEPTED) {
        fail("init");
    }
    for (it = 0u; it < iterations; ++it) {
        uint32_t kind = rnd() % 16u, k, n = 1u, id;
        uint8_t data[8];
        for (k = 0u; k < 8u; ++k) {
            data[k] = (uint8_t)rnd();
        }
        if (kind < 3u) { /* well-formed: hello, arm, an action (random cluster id, values) */
            uint8_t m[8] = {0x11u, 0x22u, 0x33u, 0x44u, 0u, 0u, 0u, 0u};
            uint32_t which = rnd() % 4u;
            if (which == 0u) {
                m[4] = (uint8_t)RATFW_PROTOCOL_VERSION;
                m[5] = (uint8_t)(RATFW_PROTOCOL_VERSION >> 8);
                rec(r, 0x107u, 6u, m);
            } else if (which == 1u) {
                m[0] = (uint8_t)(1u + rnd() % 12u); /* a command, mostly ARM below */
                if (rnd() % 2u) {
                    m[0] = (uint8_t)RATFW_CMD_ARM;
                }
                rec(r, 0x100u, 5u, m);
            } else {
                float a = (float)(int32_t)(rnd() % 2001u - 1000u) / 1000.0f;
                uint32_t cid = rnd() % 50u;
                memcpy(&m[0], &cid, 4u);
                memcpy(&m[4], &a, 4u);
                rec(&r[0], 0x101u, 8u, m);
                memcpy(&m[0], &a, 4u);
                rec(&r[13], 0x102u, 8u, m);
                rec(&r[26], 0x103u, 8u, m);
                rec(&r[39], 0x104u, 8u, m);
                rec(&r[52], 0x105u, 4u, m);
                n = 5u;
            }
        } else if (kind < 8u) { /* a run of consecutive host segments */
            id = 0x100u + rnd() % 0x1Au;
            n = 1u + rnd() % 7u;
            for (k = 0u; k < n; ++k) {
                data[0] = (uint8_t)rnd();
                rec(&r[k * RATFW_CAN_RECORD_LEN], id + k, (uint8_t)(rnd() % 10u), data);
            }
        } else if (kind < 11u) {
            rec(r, 0x100u + rnd() % 0x80u, (uint8_t)(rnd() % 10u), data);
        } else if (kind == 11u) {
            rec(r, 0x17Fu, 8u, data); /* a RAT_AUTH with a random MAC */
        } else if (kind == 12u) {
            rec(r, rnd(), (uint8_t)(rnd() % 256u), data); /* anything, flags included */
        } else if (kind == 13u) {
            ratfw_set_signing_key(&fw, key, rnd() % 4u); /* paired */
            continue;
        } else if (kind == 14u) {
            uint8_t zero[RATFW_KEY_LEN];
            memset(zero, 0, sizeof zero);
            ratfw_set_signing_key(&fw, zero, 0u);
            continue;
        } else {
            uint32_t ticks = 1u + rnd() % 3u;
            for (k = 0u; k < ticks; ++k) {
                uint32_t i;
                (void)ratfw_step(&fw, &s, &out);
                for (i = 0u; i < RATFW_N_SERVOS; ++i) {
                    const ratfw_servo_cal_t *c = ratfw_calibration(&fw, (uint8_t)i);
                    if (out.pulse_us[i] != 0u &&
                        (out.pulse_us[i] < c->min_us || out.pulse_us[i] > c->max_us)) {
                        fail("pulse outside the servo's limits");
                    }
                }
            }
            (void)drain(&fw);
            continue;
        }
        { /* split the records at a random byte */
            size_t len = (size_t)n * RATFW_CAN_RECORD_LEN;
            size_t cut = rnd() % (len + 1u);
            (void)ratfw_rx(&fw, r, cut);
            (void)ratfw_rx(&fw, &r[cut], len - cut);
        }
        (void)drain(&fw);
    }
    { /* afterwards: unpaired, idle, a good hello opens a session and is answered */
        uint8_t zero[RATFW_KEY_LEN];
        uint8_t hello[6] = {0x11u, 0x22u, 0x33u, 0x44u, 0u, 0u};
        memset(zero, 0, sizeof zero);
        ratfw_set_signing_key(&fw, zero, 0u);
        (void)ratfw_step(&fw, &s, &out);
        (void)ratfw_step(&fw, &s, &out);
        (void)drain(&fw);
        hello[4] = (uint8_t)RATFW_PROTOCOL_VERSION;
        hello[5] = (uint8_t)(RATFW_PROTOCOL_VERSION >> 8);
        rec(r, 0x107u, 6u, hello);
        (void)ratfw_rx(&fw, r, 0u); /* a pending partial record in the buffer is unlikely */
        if (fw.link.can.rec_len != 0u) { /* finish a split record left by the inputs */
            uint8_t pad[RATFW_CAN_RECORD_LEN];
            memset(pad, 0, sizeof pad);
            (void)ratfw_rx(&fw, pad, RATFW_CAN_RECORD_LEN - fw.link.can.rec_len);
        }
        (void)ratfw_rx(&fw, r, RATFW_CAN_RECORD_LEN);
        if (!drain(&fw) || !ratfw_session_open(&fw)) {
            fail("a good hello after the inputs was not answered");
        }
    }
    {
        const ratfw_counters_t *c = ratfw_counters(&fw);
        printf("fuzz_can: %lu inputs, ok (messages %u, errors %u, foreign %u, sessions %u, "
               "actions %u, bad signatures %u)\n",
               iterations, (unsigned)c->rx_frames, (unsigned)c->rx_errors,
               (unsigned)c->rx_foreign, (unsigned)c->sessions, (unsigned)c->actions,
               (unsigned)c->rx_bad_signature);
    }
    return 0;
}
