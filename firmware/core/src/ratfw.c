/*
 * ratfw.c - firmware core: lifecycle (init with a transport, link switch) and the byte path
 * (received bytes to the transport, the TX ring its frames go to).
 * The core is transport-independent: it fills the logical messages and decides which
 * received ones act; the transport in fw->link_ops (ratfw_link_api.h) makes and parses the
 * frames. Its topics are one file each (docs/architecture.md, "Firmware core files"); what
 * they share is in ratfw_internal.h.
 */
#include <string.h>

#include "ratfw_internal.h"

/* ---- lifecycle ---------------------------------------------------------------------------- */

int ratfw_init_link(ratfw_t *fw, const ratfw_config_t *cfg, const ratfw_link_ops_t *link)
{
    ratfw_config_t c;
    int result = (int)RATFW_RESULT_ACCEPTED;
    if (fw == NULL || link == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (cfg != NULL) {
        c = *cfg;
    } else {
        ratfw_config_default(&c);
    }
    if (!core_config_valid(&c)) {
        ratfw_config_default(&c);
        result = (int)RATFW_RESULT_INVALID;
    }
    memset(fw, 0, sizeof *fw);
    c.port_caps &= (uint32_t)RATFW_PORT_CAPS_MASK;
    fw->cfg = c;
    fw->boot_cfg = c;
    core_calib_default(fw);
    ratfw_cluster_init(&fw->cluster, c.obs_mode);
    ratfw_est_init(&fw->est, c.tick_hz);
    fw->last_sample.quat[0] = 1.0f;
    fw->state = (uint8_t)RATFW_STATE_DISARMED;
    fw->hb_countdown = 1u; /* first heartbeat with the first frame */
    core_outputs_off(fw);
    core_fill_out(fw, 0u);
    fw->link_ops = link;
    fw->link_ops->init(fw);
    core_draw_challenge(fw); /* the same after every boot until the port gives entropy */
    return result;
}

int ratfw_set_link(ratfw_t *fw, const ratfw_link_ops_t *link)
{
    uint64_t freshness;
    if (fw == NULL || link == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (core_armed_or_running(fw)) {
        return (int)RATFW_RESULT_DENIED;
    }
    core_end_session(fw);
    freshness = fw->link_ops->freshness(fw);
    fw->link_ops = link;
    link->init(fw);
    link->set_key(fw, freshness);
    return (int)RATFW_RESULT_ACCEPTED;
}

size_t ratfw_sizeof(void)
{
    return sizeof(ratfw_t);
}

/* ---- link --------------------------------------------------------------------------------- */

size_t ratfw_rx(ratfw_t *fw, const uint8_t *bytes, size_t n)
{
    if (fw == NULL || bytes == NULL) {
        return 0u;
    }
    return fw->link_ops->rx(fw, bytes, n);
}

size_t ratfw_tx_pending(const ratfw_t *fw)
{
    return fw == NULL ? 0u : (size_t)(fw->tx_head - fw->tx_tail);
}

int ratfw_core_tx_push(ratfw_t *fw, const uint8_t *frame, size_t len)
{
    size_t free_bytes = (size_t)RATFW_TX_RING_SIZE - ratfw_tx_pending(fw);
    size_t i;
    if (len > free_bytes) {
        fw->cnt.tx_dropped++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_TX_OVERFLOW);
        return -1;
    }
    for (i = 0u; i < len; ++i) {
        fw->tx_ring[(fw->tx_head + (uint32_t)i) & (RATFW_TX_RING_SIZE - 1u)] = frame[i];
    }
    fw->tx_head += (uint32_t)len;
    fw->cnt.tx_frames++;
    return 0;
}

size_t ratfw_tx_pop(ratfw_t *fw, uint8_t *buf, size_t cap)
{
    size_t n, i;
    if (fw == NULL || buf == NULL) {
        return 0u;
    }
    n = ratfw_tx_pending(fw);
    if (n > cap) {
        n = cap;
    }
    for (i = 0u; i < n; ++i) {
        buf[i] = fw->tx_ring[(fw->tx_tail + (uint32_t)i) & (RATFW_TX_RING_SIZE - 1u)];
    }
    fw->tx_tail += (uint32_t)n;
    return n;
}
