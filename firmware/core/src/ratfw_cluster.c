/* ratfw_cluster.c - incremental time-cluster filter (see ratfw_cluster.h). */
#include "ratfw/ratfw_cluster.h"

#include <string.h>

void ratfw_cluster_begin(ratfw_cluster_t *c)
{
    uint32_t i;
    for (i = 0u; i < 3u; ++i) {
        c->vel[i] = 0.0f;
        c->gyro[i] = 0.0f;
    }
    for (i = 0u; i < 4u; ++i) {
        c->quat[i] = 0.0f;
    }
    c->k = 0u;
    c->contacts = 0u;
}

void ratfw_cluster_init(ratfw_cluster_t *c, uint8_t obs_mode)
{
    c->obs_mode = (obs_mode == (uint8_t)RATFW_OBS_LAST) ? (uint8_t)RATFW_OBS_LAST
                                                        : (uint8_t)RATFW_OBS_MEAN;
    c->n_air = 0u;
    ratfw_cluster_begin(c);
}

void ratfw_cluster_reset(ratfw_cluster_t *c)
{
    ratfw_cluster_init(c, c->obs_mode);
}

/* m = w_old * m + w_new * x, in this order, float32 (no contraction: -ffp-contract=off). */
static void mean_update(float *m, const float *x, uint32_t n, float w_old, float w_new)
{
    uint32_t i;
    for (i = 0u; i < n; ++i) {
        float a = w_old * m[i];
        float b = w_new * x[i];
        m[i] = a + b;
    }
}

void ratfw_cluster_add(ratfw_cluster_t *c, const float vel[3], const float gyro[3],
                       const float quat[4], uint8_t contacts)
{
    contacts = (uint8_t)(contacts & RATFW_FEET_MASK);
    if (c->k < 0xFFFFFFFFu) {
        c->k += 1u;
    }
    if (c->obs_mode == (uint8_t)RATFW_OBS_LAST) {
        memcpy(c->vel, vel, sizeof c->vel);
        memcpy(c->gyro, gyro, sizeof c->gyro);
        memcpy(c->quat, quat, sizeof c->quat);
        c->contacts = contacts;
        return;
    }
    {
        const float kf = (float)c->k;
        const float w_old = (float)(c->k - 1u) / kf;
        const float w_new = 1.0f / kf;
        mean_update(c->vel, vel, 3u, w_old, w_new);
        mean_update(c->gyro, gyro, 3u, w_old, w_new);
        mean_update(c->quat, quat, 4u, w_old, w_new);
        c->contacts = (uint8_t)(c->contacts | contacts);
    }
}

int ratfw_cluster_close(ratfw_cluster_t *c, uint32_t cluster_id, uint16_t flags,
                        ratfw_cluster_state_t *out)
{
    if (c->k == 0u) {
        return -1;
    }
    if (c->contacts == 0u) {
        if (c->n_air < 0xFFFFu) {
            c->n_air = (uint16_t)(c->n_air + 1u);
        }
    } else {
        c->n_air = 0u;
    }
    out->cluster_id = cluster_id;
    out->tick = 0u;
    memcpy(out->vel, c->vel, sizeof out->vel);
    memcpy(out->gyro, c->gyro, sizeof out->gyro);
    memcpy(out->quat, c->quat, sizeof out->quat);
    out->flags = flags;
    out->n_air = c->n_air;
    out->contacts = c->contacts;
    out->n_ticks = (uint8_t)(c->k > 255u ? 255u : c->k);
    ratfw_cluster_begin(c);
    return 0;
}
