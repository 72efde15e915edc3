/* host_side.h - a minimal "host" for the C tests: packs host frames with the generated
 * encoders (system id 255) and parses the firmware's TX stream with the generated parser. */
#ifndef RATFW_HOST_SIDE_H
#define RATFW_HOST_SIDE_H

#include <string.h>

#include "ratfw/ratfw.h"
#include "rat_hil/mavlink.h"

#define HOST_SYSID 255u
#define HOST_COMPID 190u
#define HOST_MAX_MSGS 512

typedef struct host {
    mavlink_status_t tx_status;
    mavlink_message_t tx_msg;
    uint8_t frame[MAVLINK_MAX_PACKET_LEN];
    uint16_t frame_len;
    mavlink_message_t rx_work;
    mavlink_status_t rx_status;
    mavlink_message_t msgs[HOST_MAX_MSGS]; /* frames received from the firmware */
    int n_msgs;
    int rx_bad;
} host_t;

static void host_init(host_t *h)
{
    memset(h, 0, sizeof *h);
    h->rx_status.parse_state = MAVLINK_PARSE_STATE_IDLE;
}

/* Serialise h->tx_msg into h->frame and optionally deliver it to the firmware. */
static uint16_t host_finish(host_t *h, ratfw_t *fw)
{
    h->frame_len = mavlink_msg_to_send_buffer(h->frame, &h->tx_msg);
    if (fw != NULL) {
        ratfw_rx(fw, h->frame, h->frame_len);
    }
    return h->frame_len;
}

#define HOST_IDS(h) HOST_SYSID, HOST_COMPID, &(h)->tx_status, &(h)->tx_msg

static uint16_t host_hello(host_t *h, ratfw_t *fw, uint16_t version, uint32_t nonce)
{
    mavlink_msg_rat_hello_pack_status(HOST_IDS(h), nonce, version);
    return host_finish(h, fw);
}

static uint16_t host_heartbeat(host_t *h, ratfw_t *fw)
{
    mavlink_msg_rat_heartbeat_pack_status(HOST_IDS(h), 0u, 0u, RAT_NODE_HOST, 0u);
    return host_finish(h, fw);
}

static uint16_t host_command_param(host_t *h, ratfw_t *fw, uint8_t cmd, uint32_t param)
{
    mavlink_msg_rat_command_pack_status(HOST_IDS(h), cmd, param);
    return host_finish(h, fw);
}

static uint16_t host_command(host_t *h, ratfw_t *fw, uint8_t cmd)
{
    return host_command_param(h, fw, cmd, 0u);
}

static uint16_t host_action(host_t *h, ratfw_t *fw, uint32_t id, const float a[8])
{
    mavlink_msg_rat_action_pack_status(HOST_IDS(h), id, a);
    return host_finish(h, fw);
}

static uint16_t host_config_slew(host_t *h, ratfw_t *fw, uint16_t wd, uint8_t n_step,
                                 uint8_t obs, uint8_t lockstep, uint8_t telemetry, uint8_t hil,
                                 uint16_t arm_slew_us)
{
    mavlink_msg_rat_config_set_pack_status(HOST_IDS(h), wd, n_step, obs, lockstep, telemetry,
                                           hil, arm_slew_us);
    return host_finish(h, fw);
}

static uint16_t host_config(host_t *h, ratfw_t *fw, uint16_t wd, uint8_t n_step, uint8_t obs,
                            uint8_t lockstep, uint8_t telemetry, uint8_t hil)
{
    return host_config_slew(h, fw, wd, n_step, obs, lockstep, telemetry, hil, 0u);
}

/* Collect every frame the firmware queued. */
static void host_drain(host_t *h, ratfw_t *fw)
{
    uint8_t buf[97];
    size_t n, i;
    while ((n = ratfw_tx_pop(fw, buf, sizeof buf)) > 0u) {
        for (i = 0u; i < n; ++i) {
            mavlink_message_t m;
            uint8_t r = mavlink_frame_char_buffer(&h->rx_work, &h->rx_status, buf[i], &m, NULL);
            if (r == MAVLINK_FRAMING_OK) {
                if (h->n_msgs < HOST_MAX_MSGS) {
                    h->msgs[h->n_msgs++] = m;
                }
            } else if (r != MAVLINK_FRAMING_INCOMPLETE) {
                h->rx_bad++;
            }
        }
    }
}

/* Last received message with this id, or NULL. */
static const mavlink_message_t *host_last(const host_t *h, uint32_t msgid)
{
    int i;
    for (i = h->n_msgs - 1; i >= 0; --i) {
        if (h->msgs[i].msgid == msgid) {
            return &h->msgs[i];
        }
    }
    return NULL;
}

static int host_count(const host_t *h, uint32_t msgid)
{
    int i, n = 0;
    for (i = 0; i < h->n_msgs; ++i) {
        n += h->msgs[i].msgid == msgid;
    }
    return n;
}

static void host_clear(host_t *h)
{
    h->n_msgs = 0;
}

#endif /* RATFW_HOST_SIDE_H */
