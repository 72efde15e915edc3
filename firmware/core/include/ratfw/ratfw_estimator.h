/*
 * ratfw_estimator.h - the robot's state estimator: attitude and body velocity from the IMU,
 * the foot contacts and the commanded servo angles (no velocimeter, no absolute heading).
 *
 * The C twin of rat_hil/estimation/reference.py (the same equations, float32 here, float64
 * with filterpy there); docs/estimation.md describes the filter, its states and noises, and
 * where it is wrong.  Per tick, before the time-cluster filter:
 *
 *   0. the first RATFW_EST_INIT_TICKS ticks after a reset (the neutral reset cluster):
 *      attitude from the mean accelerometer (zero yaw), velocity and gyro bias 0;
 *   1. servo model (the command of latency_ticks ago, slewed at the servos' speed, then the
 *      joints' first-order lag: ratfw_est_servo_model_t, the robot's) -> foot tips through
 *      the fitted tendon-leg geometry (ratfw_estimator_params.h) -> foot velocities in the
 *      trunk frame;
 *   2. attitude: Mahony complementary filter with gyro-bias integral, on the specific force
 *      (not its direction, not gated: its world-frame mean over a gait cycle is g);
 *   3. velocity: linear Kalman filter, x = (v_world[3], accelerometer bias[3]), predicted with
 *      the rotated accelerometer;
 *   4. corrected with the mean stance-foot velocity of the feet in contact this tick and the
 *      last (a touch-down tick is an impact: that foot still moves).
 *
 * No I/O, no allocation, caller-owned state, float32 (-ffp-contract=off like the core).
 */
#ifndef RATFW_ESTIMATOR_H
#define RATFW_ESTIMATOR_H

#include <stdint.h>

#include "ratfw/ratfw_cluster.h"
#include "ratfw/ratfw_estimator_params.h"
#include "ratfw/ratfw_servo.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Ticks after a reset that initialise the attitude from the accelerometer. */
#define RATFW_EST_INIT_TICKS 5u
#define RATFW_EST_NX 6u

/**
 * The robot's servos as the leg odometry models them: hobby servos report no angle, so the
 * estimator predicts it from the commands.  A property of the robot (its servos and PWM
 * frame), not of the filter: ratfw_est_init() sets the twin's legacy servo (the generated
 * RATFW_EST_SERVO_* defaults), a port with other servos sets its own.
 */
typedef struct ratfw_est_servo_model {
    float speed_rad_s;     /**< slew of the set point, rad/s (> 0) */
    float joint_tau_s;     /**< first-order lag of the joint behind the set point, s (>= 0) */
    uint8_t latency_ticks; /**< ticks between a command and the servo acting on it */
} ratfw_est_servo_model_t;

/** What the estimator reports for one tick (the cluster filter averages it). */
typedef struct ratfw_est_out {
    float vel[3];  /**< m/s, trunk frame */
    float gyro[3]; /**< rad/s, trunk frame, minus the estimated bias */
    float quat[4]; /**< (w, x, y, z) trunk to world; yaw relative to the heading at reset */
} ratfw_est_out_t;

/** Estimator state. Caller-owned; treat the fields as private. */
typedef struct ratfw_est {
    float dt;
    float q[4];
    float gyro_bias[3];
    float acc_sum[3];
    ratfw_est_servo_model_t servo_model; /**< kept by ratfw_est_reset */
    float cmd_hist[RATFW_EST_LATENCY_MAX][RATFW_N_SERVOS]; /**< [j]: the command j+1 ticks ago */
    uint8_t n_hist;                /**< commands in cmd_hist since reset (saturates) */
    float servo[RATFW_N_SERVOS];   /**< modelled servo set points, rad */
    float joint[RATFW_N_SERVOS];   /**< modelled joint angles (lagging the set points), rad */
    float feet[RATFW_N_FEET][3];   /**< foot tips of the last tick, trunk frame, m */
    float x[RATFW_EST_NX];         /**< v_world (3), accelerometer bias (3) */
    float P[RATFW_EST_NX][RATFW_EST_NX];
    uint32_t k;                    /**< ticks since reset (saturates) */
    uint8_t prev_contacts;         /**< contact bits of the last tick */
} ratfw_est_t;

/** Initialise for a tick rate (Hz); then reset. */
void ratfw_est_init(ratfw_est_t *e, float tick_hz);
/** Start over (attitude from the next ticks' gravity, yaw 0): at every episode start. */
void ratfw_est_reset(ratfw_est_t *e);
/**
 * Set the servo model (kept across resets) and reset.  Returns 0, or -1 (model unchanged)
 * if a value is out of range: speed not finite and > 0, tau not finite and >= 0, latency
 * above RATFW_EST_LATENCY_MAX.
 */
int ratfw_est_set_servo_model(ratfw_est_t *e, const ratfw_est_servo_model_t *model);
/** The default servo model (the generated RATFW_EST_SERVO_* values). */
void ratfw_est_servo_model_default(ratfw_est_servo_model_t *model);
/**
 * One tick: acc (m/s^2) and gyro (rad/s) of the IMU driver in the trunk frame, contact bits
 * (bit k = foot k), the servo angles the firmware commands this tick (rad, action order).
 * Fills *out.
 */
void ratfw_est_step(ratfw_est_t *e, const float acc[3], const float gyro[3], uint8_t contacts,
                    const float angle[RATFW_N_SERVOS], ratfw_est_out_t *out);
/** The filter's accelerometer bias (m/s^2, 3) and gyro bias (rad/s, 3), for telemetry. */
void ratfw_est_biases(const ratfw_est_t *e, float acc_bias[3], float gyro_bias[3]);

#ifdef __cplusplus
}
#endif
#endif /* RATFW_ESTIMATOR_H */
