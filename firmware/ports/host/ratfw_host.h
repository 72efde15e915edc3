/* ratfw_host.h - host port of the firmware core (shared library libratfw). */
#ifndef RATFW_HOST_H
#define RATFW_HOST_H

#include <stddef.h>

#include "ratfw/ratfw.h"

#ifdef __cplusplus
extern "C" {
#endif

enum ratfw_host_type {
    RATFW_HOST_T_FW = 0,
    RATFW_HOST_T_SAMPLE = 1,
    RATFW_HOST_T_SERVO_OUT = 2,
    RATFW_HOST_T_CLUSTER_STATE = 3,
    RATFW_HOST_T_CLUSTER = 4,
    RATFW_HOST_T_SERVO_CAL = 5,
    RATFW_HOST_T_CONFIG = 6,
    RATFW_HOST_T_COUNTERS = 7,
    RATFW_HOST_T_ESTIMATOR = 8,
    RATFW_HOST_T_EST_OUT = 9,
    RATFW_HOST_T_IMU_CAL = 10, /**< ratfw_imu_cal_values_t */
    RATFW_HOST_T_EST_SERVO_MODEL = 11, /**< ratfw_est_servo_model_t */
    RATFW_HOST_T_EST_LEGS = 12          /**< ratfw_est_legs_t */
};

/** sizeof of a core type (enum ratfw_host_type), 0 for an unknown one. */
size_t ratfw_host_sizeof(int which);
/** Field `index` (declaration order) of a mirrored type: its name, and its offset in *offset;
 *  NULL past the last field or for a type without a table (RATFW_HOST_T_FW is opaque). */
const char *ratfw_host_field(int which, unsigned index, size_t *offset);
/** Transports of ratfw_host_set_link. */
enum ratfw_host_link { RATFW_HOST_LINK_MAVLINK = 0, RATFW_HOST_LINK_CAN = 1 };
/** ratfw_set_link(fw, the transport `which`): RATFW_RESULT_* (INVALID for an unknown one). */
int ratfw_host_set_link(ratfw_t *fw, int which);
/** RATFW_VERSION_U32 of the library. */
unsigned long ratfw_host_version(void);

/* ratfw_host_batch.c: loops over core calls for the batched training envs. */
/** ratfw_est_step of k ticks on each of n estimators, every estimator's ticks with its own
 *  commanded angles: acc and gyro [n][k][3], contacts [n][k][4] (nonzero: foot k on the
 *  ground, bit k of the call's contacts), angles [n][RATFW_N_SERVOS] -> out [n][k]. */
void ratfw_host_est_step_batch(ratfw_est_t *const *est, uint32_t n, uint32_t k,
                               const float *acc, const float *gyro, const uint8_t *contacts,
                               const float *angles, ratfw_est_out_t *out);
/** ratfw_servo_map of n actions with one calibration: the applied angles (rad). */
void ratfw_host_servo_map_batch(const ratfw_servo_cal_t *cal, uint32_t n, const float *actions,
                                float *angles);

#ifdef __cplusplus
}
#endif
#endif /* RATFW_HOST_H */
