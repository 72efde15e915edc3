/*
 * ratfw_cluster.h - incremental time-cluster filter (paper section 4.2, eq. 5).
 *
 * The C twin of rat_hil/core/cluster.py.  float32 arithmetic in exactly this order, per component,
 * for tick k = 1..N of a cluster (m starts at 0):
 *
 *     w_old = (float)(k - 1) / (float)k;  w_new = 1.0f / (float)k;  m = w_old * m + w_new * x;
 *
 * The core is compiled with -ffp-contract=off so that no multiply-add is fused.
 * Contacts: per-foot OR over the cluster's ticks.  n_air: at the close of each cluster,
 * n_air += 1 if the cluster's contact bits are all zero, else n_air = 0.
 * Observation mode "last": values and contacts of the last tick replace means and OR.
 *
 * No I/O, no allocation, caller-owned state.
 */
#ifndef RATFW_CLUSTER_H
#define RATFW_CLUSTER_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define RATFW_N_FEET 4u
#define RATFW_FEET_MASK 0x0Fu

/** Observation modes (values equal RAT_OBS_MODE of the dialect). */
/** ESTIMATED clusters like MEAN; the firmware feeds it the estimator's values (ratfw.h). */
enum ratfw_obs_mode { RATFW_OBS_MEAN = 0, RATFW_OBS_LAST = 1, RATFW_OBS_ESTIMATED = 2 };

/** The product of one time cluster. */
typedef struct ratfw_cluster_state {
    uint32_t cluster_id; /**< id of the action the cluster executed */
    uint32_t tick;       /**< firmware tick counter after the cluster's last tick */
    float vel[3];        /**< m/s, mean (or last) */
    float gyro[3];       /**< rad/s, mean (or last) */
    float quat[4];       /**< (w, x, y, z), mean (or last), not renormalised */
    uint16_t flags;      /**< RATFW_FLAG_* */
    uint16_t n_air;      /**< consecutive clusters with no contact, this one included */
    uint8_t contacts;    /**< bit k = foot k (FL, FR, RL, RR), OR (or last) */
    uint8_t n_ticks;     /**< ticks that went into the cluster */
} ratfw_cluster_state_t;

/** Filter state. */
typedef struct ratfw_cluster {
    float vel[3];
    float gyro[3];
    float quat[4];
    uint32_t k;       /**< ticks added to the open cluster */
    uint16_t n_air;   /**< persists across clusters */
    uint8_t contacts; /**< OR (or last) of the open cluster */
    uint8_t obs_mode; /**< enum ratfw_obs_mode */
} ratfw_cluster_t;

/** Initialise: empty cluster, n_air = 0.  obs_mode other than LAST means MEAN. */
void ratfw_cluster_init(ratfw_cluster_t *c, uint8_t obs_mode);
/** Start a new episode: drop the open cluster and n_air (same as init, keeps the mode). */
void ratfw_cluster_reset(ratfw_cluster_t *c);
/** Drop the open cluster but keep n_air. */
void ratfw_cluster_begin(ratfw_cluster_t *c);
/** Feed one tick.  Arrays: vel[3], gyro[3], quat[4]; contacts bit k = foot k. */
void ratfw_cluster_add(ratfw_cluster_t *c, const float vel[3], const float gyro[3],
                       const float quat[4], uint8_t contacts);
/**
 * Close the open cluster: update n_air, fill *out (out->tick is left 0), begin a new
 * cluster.  Returns 0, or -1 if no tick was added (nothing changes then).
 */
int ratfw_cluster_close(ratfw_cluster_t *c, uint32_t cluster_id, uint16_t flags,
                        ratfw_cluster_state_t *out);

#ifdef __cplusplus
}
#endif
#endif /* RATFW_CLUSTER_H */
