/* ratfw_host.c - host-port extras of libratfw: struct sizes, so that bindings (ctypes in
 * rat_hil/firmware_lib.py) can check their mirror of the C layout before using it. */
#include "ratfw_host.h"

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
    default:
        return 0u;
    }
}

unsigned long ratfw_host_version(void)
{
    return (unsigned long)RATFW_VERSION_U32;
}
