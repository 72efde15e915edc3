/* ratfw_host.c - host-port extras of libratfw: struct sizes and field offsets, so that
 * bindings (ctypes in rat_hil/native/structs.py) can check their mirror of the C layout, field by
 * field, before using it. */
#include "ratfw_host.h"

#include <stddef.h>

typedef struct {
    const char *name;
    size_t offset;
} field_t;

/* One row per field, in declaration order; the binding checks names and offsets. */
#define FIELD(type, member) { #member, offsetof(type, member) }

static const field_t k_sample[] = {
    FIELD(ratfw_sensor_sample_t, acc),        FIELD(ratfw_sensor_sample_t, gyro),
    FIELD(ratfw_sensor_sample_t, vel),        FIELD(ratfw_sensor_sample_t, quat),
    FIELD(ratfw_sensor_sample_t, foot_force), FIELD(ratfw_sensor_sample_t, contacts),
};
static const field_t k_servo_out[] = {
    FIELD(ratfw_servo_out_t, pulse_us),   FIELD(ratfw_servo_out_t, angle_rad),
    FIELD(ratfw_servo_out_t, tick),       FIELD(ratfw_servo_out_t, cluster_id),
    FIELD(ratfw_servo_out_t, flags),      FIELD(ratfw_servo_out_t, state),
    FIELD(ratfw_servo_out_t, enabled),    FIELD(ratfw_servo_out_t, tick_in_cluster),
};
static const field_t k_cluster_state[] = {
    FIELD(ratfw_cluster_state_t, cluster_id), FIELD(ratfw_cluster_state_t, tick),
    FIELD(ratfw_cluster_state_t, vel),        FIELD(ratfw_cluster_state_t, gyro),
    FIELD(ratfw_cluster_state_t, quat),       FIELD(ratfw_cluster_state_t, flags),
    FIELD(ratfw_cluster_state_t, n_air),      FIELD(ratfw_cluster_state_t, contacts),
    FIELD(ratfw_cluster_state_t, n_ticks),
};
static const field_t k_cluster[] = {
    FIELD(ratfw_cluster_t, vel),   FIELD(ratfw_cluster_t, gyro),
    FIELD(ratfw_cluster_t, quat),  FIELD(ratfw_cluster_t, k),
    FIELD(ratfw_cluster_t, n_air), FIELD(ratfw_cluster_t, contacts),
    FIELD(ratfw_cluster_t, obs_mode),
};
static const field_t k_servo_cal[] = {
    FIELD(ratfw_servo_cal_t, centre_us), FIELD(ratfw_servo_cal_t, us_per_rad),
    FIELD(ratfw_servo_cal_t, min_rad),   FIELD(ratfw_servo_cal_t, max_rad),
    FIELD(ratfw_servo_cal_t, min_us),    FIELD(ratfw_servo_cal_t, max_us),
    FIELD(ratfw_servo_cal_t, direction),
};
static const field_t k_imu_cal[] = {
    FIELD(ratfw_imu_cal_values_t, gyro_bias), FIELD(ratfw_imu_cal_values_t, acc_offset),
    FIELD(ratfw_imu_cal_values_t, acc_scale), FIELD(ratfw_imu_cal_values_t, mounting),
};

static const field_t k_config[] = {
    FIELD(ratfw_config_t, tick_hz),        FIELD(ratfw_config_t, robot_id),
    FIELD(ratfw_config_t, port_caps),      FIELD(ratfw_config_t, watchdog_ticks),
    FIELD(ratfw_config_t, arm_slew_us),    FIELD(ratfw_config_t, n_step),
    FIELD(ratfw_config_t, obs_mode),       FIELD(ratfw_config_t, lockstep),
    FIELD(ratfw_config_t, telemetry),      FIELD(ratfw_config_t, hil),
    FIELD(ratfw_config_t, system_id),      FIELD(ratfw_config_t, component_id),
};
static const field_t k_counters[] = {
    FIELD(ratfw_counters_t, rx_frames),        FIELD(ratfw_counters_t, rx_errors),
    FIELD(ratfw_counters_t, rx_ignored),       FIELD(ratfw_counters_t, seq_skipped),
    FIELD(ratfw_counters_t, seq_repeated),     FIELD(ratfw_counters_t, actions),
    FIELD(ratfw_counters_t, actions_denied),   FIELD(ratfw_counters_t, overwritten_actions),
    FIELD(ratfw_counters_t, rejected_actions), FIELD(ratfw_counters_t, late_clusters),
    FIELD(ratfw_counters_t, clusters),         FIELD(ratfw_counters_t, invalid_samples),
    FIELD(ratfw_counters_t, tx_frames),        FIELD(ratfw_counters_t, tx_dropped),
    FIELD(ratfw_counters_t, watchdog_trips),   FIELD(ratfw_counters_t, auto_steps),
    FIELD(ratfw_counters_t, auto_nan),         FIELD(ratfw_counters_t, rx_timeouts),
    FIELD(ratfw_counters_t, repeated_actions), FIELD(ratfw_counters_t, rx_unsigned),
    FIELD(ratfw_counters_t, rx_bad_signature), FIELD(ratfw_counters_t, rx_replayed),
    FIELD(ratfw_counters_t, rx_foreign),       FIELD(ratfw_counters_t, no_session),
    FIELD(ratfw_counters_t, rate_limited),     FIELD(ratfw_counters_t, sessions),
    FIELD(ratfw_counters_t, unsigned_stops),   FIELD(ratfw_counters_t, rx_future),
};

static const field_t k_est_out[] = {
    FIELD(ratfw_est_out_t, vel),
    FIELD(ratfw_est_out_t, gyro),
    FIELD(ratfw_est_out_t, quat),
};

static const field_t k_est_servo_model[] = {
    FIELD(ratfw_est_servo_model_t, speed_rad_s),
    FIELD(ratfw_est_servo_model_t, joint_tau_s),
    FIELD(ratfw_est_servo_model_t, latency_ticks),
};

static const field_t k_est_legs[] = {
    FIELD(ratfw_est_legs_t, poly),
};

#define N_OF(a) (sizeof(a) / sizeof((a)[0]))

static const field_t *fields_of(int which, size_t *n)
{
    switch (which) {
    case RATFW_HOST_T_SAMPLE:
        *n = N_OF(k_sample);
        return k_sample;
    case RATFW_HOST_T_SERVO_OUT:
        *n = N_OF(k_servo_out);
        return k_servo_out;
    case RATFW_HOST_T_CLUSTER_STATE:
        *n = N_OF(k_cluster_state);
        return k_cluster_state;
    case RATFW_HOST_T_CLUSTER:
        *n = N_OF(k_cluster);
        return k_cluster;
    case RATFW_HOST_T_SERVO_CAL:
        *n = N_OF(k_servo_cal);
        return k_servo_cal;
    case RATFW_HOST_T_CONFIG:
        *n = N_OF(k_config);
        return k_config;
    case RATFW_HOST_T_COUNTERS:
        *n = N_OF(k_counters);
        return k_counters;
    case RATFW_HOST_T_EST_OUT:
        *n = N_OF(k_est_out);
        return k_est_out;
    case RATFW_HOST_T_IMU_CAL:
        *n = N_OF(k_imu_cal);
        return k_imu_cal;
    case RATFW_HOST_T_EST_SERVO_MODEL:
        *n = N_OF(k_est_servo_model);
        return k_est_servo_model;
    case RATFW_HOST_T_EST_LEGS:
        *n = N_OF(k_est_legs);
        return k_est_legs;
    default:
        *n = 0u;
        return NULL;
    }
}

const char *ratfw_host_field(int which, unsigned index, size_t *offset)
{
    size_t n = 0u;
    const field_t *f = fields_of(which, &n);
    if (f == NULL || index >= n) {
        return NULL;
    }
    if (offset != NULL) {
        *offset = f[index].offset;
    }
    return f[index].name;
}

size_t ratfw_host_sizeof(int which)
{
    switch (which) {
    case RATFW_HOST_T_FW:
        return sizeof(ratfw_t);
    case RATFW_HOST_T_SAMPLE:
        return sizeof(ratfw_sensor_sample_t);
    case RATFW_HOST_T_SERVO_OUT:
        return sizeof(ratfw_servo_out_t);
    case RATFW_HOST_T_CLUSTER_STATE:
        return sizeof(ratfw_cluster_state_t);
    case RATFW_HOST_T_CLUSTER:
        return sizeof(ratfw_cluster_t);
    case RATFW_HOST_T_SERVO_CAL:
        return sizeof(ratfw_servo_cal_t);
    case RATFW_HOST_T_CONFIG:
        return sizeof(ratfw_config_t);
    case RATFW_HOST_T_COUNTERS:
        return sizeof(ratfw_counters_t);
    case RATFW_HOST_T_ESTIMATOR:
        return sizeof(ratfw_est_t);
    case RATFW_HOST_T_EST_OUT:
        return sizeof(ratfw_est_out_t);
    case RATFW_HOST_T_IMU_CAL:
        return sizeof(ratfw_imu_cal_values_t);
    case RATFW_HOST_T_EST_SERVO_MODEL:
        return sizeof(ratfw_est_servo_model_t);
    case RATFW_HOST_T_EST_LEGS:
        return sizeof(ratfw_est_legs_t);
    default:
        return 0u;
    }
}

int ratfw_host_set_link(ratfw_t *fw, int which)
{
    switch (which) {
    case RATFW_HOST_LINK_MAVLINK:
        return ratfw_set_link(fw, &ratfw_link_mavlink);
    case RATFW_HOST_LINK_CAN:
        return ratfw_set_link(fw, &ratfw_link_can);
    default:
        return (int)RATFW_RESULT_INVALID;
    }
}

unsigned long ratfw_host_version(void)
{
    return (unsigned long)RATFW_VERSION_U32;
}
