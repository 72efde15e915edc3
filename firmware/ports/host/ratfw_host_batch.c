/* ratfw_host_batch.c - host-port loops over the core's own functions, for the batched
 * training envs (rat_hil/training/batch.py): one ctypes call for many estimators or servos
 * instead of one per tick or per servo.  No arithmetic of their own, so every result is the
 * single call's bit for bit (tests/test_batch.py). */
#include "ratfw_host.h"

void ratfw_host_est_step_batch(ratfw_est_t *const *est, uint32_t n, uint32_t k,
                               const float *acc, const float *gyro, const uint8_t *contacts,
                               const float *angles, ratfw_est_out_t *out)
{
    for (uint32_t i = 0u; i < n; i++) {
        const float *angle = angles + (size_t)i * RATFW_N_SERVOS;
        for (uint32_t t = 0u; t < k; t++) {
            const size_t row = (size_t)i * k + t;
            const uint8_t *c = contacts + row * RATFW_N_FEET;
            const uint8_t bits = (uint8_t)((c[0] != 0u ? 1u : 0u) | (c[1] != 0u ? 2u : 0u) |
                                           (c[2] != 0u ? 4u : 0u) | (c[3] != 0u ? 8u : 0u));
            ratfw_est_step(est[i], acc + row * 3u, gyro + row * 3u, bits, angle, out + row);
        }
    }
}

void ratfw_host_servo_map_batch(const ratfw_servo_cal_t *cal, uint32_t n, const float *actions,
                                float *angles)
{
    for (uint32_t i = 0u; i < n; i++) {
        uint16_t pulse_us = 0u;
        (void)ratfw_servo_map(cal, actions[i], &angles[i], &pulse_us);
    }
}
