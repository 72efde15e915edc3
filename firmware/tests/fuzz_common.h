/* fuzz_common.h - one fuzz case of the receive path, shared by the seeded mutation driver
 * (fuzz_rx.c, run by ctest) and the libFuzzer target (fuzz_libfuzzer.c).
 *
 * The input configures the firmware (first byte), then is fed to ratfw_rx() in chunks whose
 * sizes come from the input itself, with ticks, sensor samples (some non-finite) and TX
 * draining in between.  Invariants checked (abort() on violation, so both drivers and the
 * sanitizers report it):
 *   - every byte the firmware sends parses as valid MAVLink frames (TX stays framed);
 *   - state, TX fill, parser buffers stay in range; servo pulses are 0 or within limits;
 *   - resynchronisation: after the input, once the parser is idle again (fed zeros), a
 *     valid frame is always received.
 */
#ifndef RATFW_FUZZ_COMMON_H
#define RATFW_FUZZ_COMMON_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ratfw/ratfw.h"
#include "rat_hil/mavlink.h"

typedef struct fuzz_stats {
    unsigned long long inputs;
    unsigned long long bytes;
    unsigned long long frames;
    unsigned long long rx_errors;
    unsigned long long tx_bytes;
    unsigned long long clusters;
    unsigned long long flush_bytes;
} fuzz_stats_t;

typedef struct fuzz_ctx {
    ratfw_t fw;
    mavlink_message_t host_work;
    mavlink_status_t host_status;
    mavlink_message_t host_msg;
    uint8_t tx[512];
} fuzz_ctx_t;

#define FUZZ_FAIL(why)                                                                       \
    do {                                                                                     \
        fprintf(stderr, "fuzz invariant violated: %s (%s:%d)\n", why, __FILE__, __LINE__);   \
        abort();                                                                             \
    } while (0)

static void fuzz_drain(fuzz_ctx_t *c, fuzz_stats_t *st)
{
    size_t n, i;
    if (ratfw_tx_pending(&c->fw) > RATFW_TX_RING_SIZE) {
        FUZZ_FAIL("tx ring overfilled");
    }
    while ((n = ratfw_tx_pop(&c->fw, c->tx, sizeof c->tx)) > 0u) {
        st->tx_bytes += n;
        for (i = 0u; i < n; ++i) {
            uint8_t r = mavlink_frame_char_buffer(&c->host_work, &c->host_status, c->tx[i],
                                                  &c->host_msg, NULL);
            if (r == MAVLINK_FRAMING_BAD_CRC || r == MAVLINK_FRAMING_BAD_SIGNATURE) {
                FUZZ_FAIL("firmware sent a bad frame");
            }
            if (r == MAVLINK_FRAMING_INCOMPLETE &&
                c->host_status.parse_state <= MAVLINK_PARSE_STATE_IDLE && c->tx[i] != 0xFDu) {
                FUZZ_FAIL("firmware sent bytes outside a frame");
            }
        }
    }
}

static void fuzz_check_out(const fuzz_ctx_t *c, const ratfw_servo_out_t *o)
{
    unsigned i;
    if (c->fw.state > (uint8_t)RATFW_STATE_FAULT) {
        FUZZ_FAIL("state out of range");
    }
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        const ratfw_servo_cal_t *cal = ratfw_calibration(&c->fw, (uint8_t)i);
        if (o->pulse_us[i] != 0u && (o->pulse_us[i] < cal->min_us || o->pulse_us[i] > cal->max_us)) {
            FUZZ_FAIL("pulse outside the servo limits");
        }
        if (!o->enabled && o->pulse_us[i] != 0u) {
            FUZZ_FAIL("pulse while disabled");
        }
    }
}

static uint16_t fuzz_marker(uint8_t *buf, uint8_t seq)
{
    mavlink_status_t st;
    mavlink_message_t msg;
    memset(&st, 0, sizeof st);
    st.current_tx_seq = seq;
    mavlink_msg_rat_heartbeat_pack_status(255u, 190u, &st, &msg, 0x5EEDu, 0u, RAT_NODE_HOST, 0u);
    return mavlink_msg_to_send_buffer(buf, &msg);
}

static void fuzz_one(fuzz_ctx_t *c, const uint8_t *data, size_t size, fuzz_stats_t *st)
{
    ratfw_config_t cfg;
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s;
    size_t pos = 0u;
    uint8_t marker[MAVLINK_MAX_PACKET_LEN];
    uint16_t marker_len;
    unsigned guard;
    size_t got;

    ratfw_config_default(&cfg);
    if (size > 0u) {
        uint8_t b = data[0];
        cfg.lockstep = (uint8_t)(b & 1u);
        cfg.telemetry = (uint8_t)((b >> 1) & 1u);
        cfg.hil = (uint8_t)((b >> 2) & 1u);
        cfg.n_step = (uint8_t)(1u + ((b >> 3) & 0x0Fu));
        cfg.obs_mode = (uint8_t)((b >> 7) & 1u);
        cfg.watchdog_ticks = (uint16_t)(((b >> 3) & 3u) == 0u ? 0u : 40u);
    }
    ratfw_init(&c->fw, &cfg);
    memset(&c->host_status, 0, sizeof c->host_status);
    c->host_status.parse_state = MAVLINK_PARSE_STATE_IDLE;
    if (size > 1u && (data[1] & 3u) != 0u) {
        ratfw_hello(&c->fw, RATFW_PROTOCOL_VERSION);
        ratfw_command(&c->fw, RATFW_CMD_ARM);
    }
    memset(&s, 0, sizeof s);
    s.quat[0] = 1.0f;

    while (pos < size) {
        size_t chunk = 1u + (size_t)(data[pos] % 97u);
        if (chunk > size - pos) {
            chunk = size - pos;
        }
        got = ratfw_rx(&c->fw, &data[pos], chunk);
        st->frames += got;
        if (c->fw.link.mavlink.requeue_len != 0u || c->fw.link.mavlink.cand_len > RATFW_LINK_FRAME_MAX) {
            FUZZ_FAIL("parser buffers out of range");
        }
        pos += chunk;
        /* a tick after each chunk; the sample comes from the data, sometimes non-finite */
        s.vel[0] = (float)(data[pos - 1u]) / 64.0f - 2.0f;
        s.gyro[2] = (data[pos - 1u] == 0xFFu) ? NAN : s.vel[0];
        s.contacts = (uint8_t)(data[pos - 1u] & 0x0Fu);
        if (ratfw_step(&c->fw, &s, &out) == RATFW_STEP_CLUSTER_DONE) {
            st->clusters++;
        }
        fuzz_check_out(c, &out);
        (void)ratfw_step_hil(&c->fw, &out);
        fuzz_check_out(c, &out);
        fuzz_drain(c, st);
    }
    st->rx_errors += ratfw_counters(&c->fw)->rx_errors;

    /* resynchronisation: zeros until the parser is idle, then a frame must get through */
    for (guard = 0u; guard < 4u * RATFW_LINK_FRAME_MAX; ++guard) {
        static const uint8_t zero = 0u;
        if (c->fw.link.mavlink.rx_status.parse_state <= MAVLINK_PARSE_STATE_IDLE &&
            c->fw.link.mavlink.requeue_len == 0u) {
            break;
        }
        st->frames += ratfw_rx(&c->fw, &zero, 1u);
        st->flush_bytes++;
    }
    if (guard == 4u * RATFW_LINK_FRAME_MAX) {
        FUZZ_FAIL("parser did not return to idle");
    }
    marker_len = fuzz_marker(marker, (uint8_t)size);
    got = ratfw_rx(&c->fw, marker, marker_len);
    if (got != 1u) {
        FUZZ_FAIL("valid frame after garbage not received");
    }
    st->frames += got;
    fuzz_drain(c, st);
    st->inputs++;
    st->bytes += size;
}

#endif /* RATFW_FUZZ_COMMON_H */
