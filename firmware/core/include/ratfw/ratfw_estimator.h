/*
 * ratfw_estimator.h - the robot's state estimator: attitude and body velocity from the IMU,
 * the foot contacts and the commanded servo angles (no velocimeter, no absolute heading).
 *
 * The C twin of rat_hil/estimation/reference.py (the same equations, float32 here, float64
 * with filterpy there); docs/estimation.md describes the filter, its states and noises, and
 * where it is wrong.  Per tick, before the time-cluster filter:
 *
 *   0. the first RATFW_EST_INIT_TICKS ticks after a reset (power-up, or a simulator's new
 *      episode): attitude from the mean accelerometer (zero yaw), velocity and gyro bias 0;
 *   1. servo model (the command of latency_ticks ago, slewed at the servos' speed, then the
 *      joints' first-order lag: ratfw_est_servo_model_t, the robot's) -> foot tips through
 *      the robot's leg table (ratfw_est_legs_t: cubic polynomials fitted to its tendon legs;
 *      the default is the twin's, generated into ratfw_estimator_params.h) -> foot
 *      velocities in the trunk frame;
 *   2. attitude: Mahony complementary filter with gyro-bias integral, on the specific force
 *      (not its direction, not gated: its world-frame mean over a gait cycle is g), less a
 *      share (lin_acc_comp, run time, 0 by default) of the velocity filter's own change over
 *      the last tick (ratfw_est_set_lin_acc_comp);
 *   3. velocity: linear Kalman filter, x = (v_world[3], accelerometer bias[3]), predicted with
 *      the rotated accelerometer;
 *   4. corrected with the mean stance-foot velocity of the feet in contact this tick and the
 *      last (a touch-down tick is an impact: that foot still moves).
 *
 * The firmware steps it on every tick from power-up, armed or not, so that the attitude
 * filter has converged (gyro bias included) when the robot is armed; an episode's start
 * (ratfw_est_rearm) zeroes the heading and restarts the velocity filter and leg odometry,
 * keeping the attitude and the biases.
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

/** ratfw_est_servo_model_check's bits: which value of a servo model is out of range
 *  (RAT_EST_SERVO.refused). */
#define RATFW_EST_SERVO_BAD_SPEED 1u
#define RATFW_EST_SERVO_BAD_TAU 2u
#define RATFW_EST_SERVO_BAD_LATENCY 4u

/** Rows of the leg table: one per leg (FL, FR, RL, RR) and axis (x, y, z). */
#define RATFW_EST_LEG_ROWS (RATFW_N_FEET * 3u)
/** Largest |coefficient| of a leg table the estimator takes (m/rad^n; the twin's are < 0.07:
 *  a foot a metre from the trunk is not this robot). */
#define RATFW_EST_LEG_COEF_MAX 1.0f

/**
 * The leg table: the foot tip (m, trunk frame) of leg l, axis a, as a cubic polynomial in the
 * leg's (hip, reel) angles, poly[l][a][i] the coefficient of the term
 * 1, h, r, h^2, hr, r^2, h^3, h^2 r, h r^2, r^3 (i = 0..9).  A property of the robot (its leg
 * geometry, rat_hil.sim.fit_legs): ratfw_est_init() sets the twin's (the generated
 * table of ratfw_estimator_params.h), a host uploads a robot's (RAT_EST_LEGS_SET).
 */
typedef struct ratfw_est_legs {
    float poly[RATFW_N_FEET][3][RATFW_EST_LEG_TERMS];
} ratfw_est_legs_t;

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
    ratfw_est_legs_t legs;               /**< kept by ratfw_est_reset */
    float lin_acc_comp;                  /**< kept by ratfw_est_reset */
    float lin_acc[3]; /**< world, the velocity filter's change over the last tick / dt */
    float cmd_hist[RATFW_EST_LATENCY_MAX][RATFW_N_SERVOS]; /**< [j]: the command j+1 ticks ago */
    uint8_t n_hist;                /**< commands in cmd_hist since reset (saturates) */
    float servo[RATFW_N_SERVOS];   /**< modelled servo set points, rad */
    float joint[RATFW_N_SERVOS];   /**< modelled joint angles (lagging the set points), rad */
    float feet[RATFW_N_FEET][3];   /**< foot tips of the last tick, trunk frame, m */
    float x[RATFW_EST_NX];         /**< v_world (3), accelerometer bias (3) */
    float P[RATFW_EST_NX][RATFW_EST_NX];
    uint32_t k;                    /**< ticks since reset (saturates) */
    uint8_t prev_contacts;         /**< contact bits of the last tick */
    uint8_t legs_restart;          /**< the next step restarts the leg odometry (rearm) */
} ratfw_est_t;

/** Initialise for a tick rate (Hz); then reset. */
void ratfw_est_init(ratfw_est_t *e, float tick_hz);
/** Start over as at power-up (attitude from the next ticks' gravity, yaw 0); the servo
 *  model and the leg table are kept. */
void ratfw_est_reset(ratfw_est_t *e);
/**
 * An episode's start on a robot (the first cluster after an arm): the attitude and the gyro
 * and accelerometer biases are kept (converged since power-up), the heading is zeroed (the
 * yaw of the attitude removed, the same zero-yaw convention as the reset's gravity
 * initialisation), the velocity restarts at 0 with its initial covariance and the leg
 * odometry from the next tick's command (no foot velocity across the arm).  Within the
 * reset's first RATFW_EST_INIT_TICKS ticks it changes nothing (the initialisation goes on).
 */
void ratfw_est_rearm(ratfw_est_t *e);
/** The default leg table (the generated ratfw_est_leg_poly: the twin's legs). */
void ratfw_est_legs_default(ratfw_est_legs_t *legs);
/** 1 if every coefficient is finite with |c| <= RATFW_EST_LEG_COEF_MAX, else 0. */
int ratfw_est_legs_valid(const ratfw_est_legs_t *legs);
/** FNV-1a 32 of the 120 coefficients as float32 little-endian, in the order leg, axis, term
 *  (RAT_EST_LEGS.leg_table_hash). */
uint32_t ratfw_est_legs_hash(const ratfw_est_legs_t *legs);
/**
 * Set the leg table (kept across resets).  No reset: the last tick's foot tips are
 * recomputed with the new table, so the next foot velocity is the legs' motion, not the
 * change of table.  Returns 0, or -1 (table unchanged) if ratfw_est_legs_valid refuses it.
 */
int ratfw_est_set_legs(ratfw_est_t *e, const ratfw_est_legs_t *legs);
/** One row of the table (row = 3 * leg + axis, 0..RATFW_EST_LEG_ROWS-1; the coefficients
 *  of ratfw_est_legs_t.poly[leg][axis]), as ratfw_est_set_legs.  Returns 0 or -1. */
int ratfw_est_set_leg_row(ratfw_est_t *e, uint32_t row, const float coef[RATFW_EST_LEG_TERMS]);
/** Back to the default leg table (as ratfw_est_set_legs with ratfw_est_legs_default's). */
void ratfw_est_set_legs_default(ratfw_est_t *e);
/**
 * Which values of a servo model ratfw_est_set_servo_model refuses (RATFW_EST_SERVO_BAD_*
 * bits; 0: all in range): speed finite in (0, RATFW_EST_SERVO_SPEED_MAX], tau finite in
 * [0, RATFW_EST_JOINT_TAU_MAX], latency at most RATFW_EST_LATENCY_MAX.  NULL: all bits.
 */
uint8_t ratfw_est_servo_model_check(const ratfw_est_servo_model_t *model);
/** FNV-1a 32 of speed_rad_s and joint_tau_s as float32 little-endian, then latency_ticks as
 *  one byte (RAT_EST_SERVO.servo_model_hash). */
uint32_t ratfw_est_servo_model_hash(const ratfw_est_servo_model_t *model);
/**
 * Set the servo model (kept across resets).  No reset: the estimator runs from power-up and a
 * model uploaded while disarmed must not throw its converged attitude and biases away; the
 * modelled servo and joint angles go on from where they are, the command history restarts
 * (the next commands act at once until latency_ticks of them are held).  Returns 0, or -1
 * (model unchanged) if ratfw_est_servo_model_check refuses a value.
 */
int ratfw_est_set_servo_model(ratfw_est_t *e, const ratfw_est_servo_model_t *model);
/**
 * The share (0..RATFW_EST_LIN_ACC_COMP_MAX) of the filter's own linear acceleration (its world
 * velocity's change over the last tick, rotated into the trunk frame) taken out of the
 * accelerometer before the attitude's Mahony error; kept across resets, no reset.  0 (the
 * generated RATFW_EST_LIN_ACC_COMP default) is the shipped tuning.  Returns 0, or -1
 * (unchanged) if out of range or NaN.
 */
int ratfw_est_set_lin_acc_comp(ratfw_est_t *e, float share);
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
