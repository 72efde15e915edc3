/* ratfw_estimator.c - attitude and body-velocity estimator (see ratfw_estimator.h).
 * Operation for operation the equations of rat_hil/estimation/reference.py. */
#define RATFW_EST_LEG_POLY_TABLE /* the generated leg table is this file's */
#include "ratfw/ratfw_estimator.h"

#include <math.h>
#include <string.h>


#define NX RATFW_EST_NX

static float clampf(float v, float lo, float hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}

static void cross3(const float a[3], const float b[3], float out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static float norm3(const float a[3])
{
    return sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
}

/* Rotation matrix (trunk -> world) of a unit quaternion (w, x, y, z). */
static void quat_matrix(const float q[4], float r[3][3])
{
    const float w = q[0], x = q[1], y = q[2], z = q[3];
    r[0][0] = 1.0f - 2.0f * (y * y + z * z);
    r[0][1] = 2.0f * (x * y - w * z);
    r[0][2] = 2.0f * (x * z + w * y);
    r[1][0] = 2.0f * (x * y + w * z);
    r[1][1] = 1.0f - 2.0f * (x * x + z * z);
    r[1][2] = 2.0f * (y * z - w * x);
    r[2][0] = 2.0f * (x * z - w * y);
    r[2][1] = 2.0f * (y * z + w * x);
    r[2][2] = 1.0f - 2.0f * (x * x + y * y);
}

/* Shortest rotation taking the measured up direction to world +z (zero yaw). */
static void quat_from_gravity(const float acc[3], float q[4])
{
    float n = norm3(acc), ax, ay, az, m;
    q[0] = 1.0f;
    q[1] = q[2] = q[3] = 0.0f;
    if (!(n >= 1e-6f)) {
        return;
    }
    ax = acc[0] / n;
    ay = acc[1] / n;
    az = acc[2] / n;
    if (az < -0.999f) {
        q[0] = 0.0f;
        q[1] = 1.0f;
        return;
    }
    q[0] = 1.0f + az;
    q[1] = ay;
    q[2] = -ax;
    q[3] = 0.0f;
    m = sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    q[0] /= m;
    q[1] /= m;
    q[2] /= m;
}

/* Foot tips (trunk frame) of the servo set points: the leg table's cubic polynomials in
   (hip, reel). */
static void foot_tips(const ratfw_est_legs_t *t, const float s[RATFW_N_SERVOS],
                      float feet[RATFW_N_FEET][3])
{
    uint32_t leg, axis, i;
    for (leg = 0u; leg < RATFW_N_FEET; ++leg) {
        const float h = s[2u * leg], r = s[2u * leg + 1u];
        float b[RATFW_EST_LEG_TERMS];
        b[0] = 1.0f;
        b[1] = h;
        b[2] = r;
        b[3] = h * h;
        b[4] = h * r;
        b[5] = r * r;
        b[6] = h * h * h;
        b[7] = h * h * r;
        b[8] = h * r * r;
        b[9] = r * r * r;
        for (axis = 0u; axis < 3u; ++axis) {
            float acc = 0.0f;
            for (i = 0u; i < RATFW_EST_LEG_TERMS; ++i) {
                acc += t->poly[leg][axis][i] * b[i];
            }
            feet[leg][axis] = acc;
        }
    }
}

/* The last tick's foot tips from the modelled joints (after a reset: the neutral pose). */
static void legs_of(ratfw_est_t *e)
{
    foot_tips(&e->legs, e->joint, e->feet);
}

void ratfw_est_legs_default(ratfw_est_legs_t *legs)
{
    memcpy(legs->poly, ratfw_est_leg_poly, sizeof legs->poly);
}

int ratfw_est_legs_valid(const ratfw_est_legs_t *legs)
{
    uint32_t leg, axis, i;
    if (legs == NULL) {
        return 0;
    }
    for (leg = 0u; leg < RATFW_N_FEET; ++leg) {
        for (axis = 0u; axis < 3u; ++axis) {
            for (i = 0u; i < RATFW_EST_LEG_TERMS; ++i) {
                if (!(fabsf(legs->poly[leg][axis][i]) <= RATFW_EST_LEG_COEF_MAX)) {
                    return 0; /* also NaN and inf */
                }
            }
        }
    }
    return 1;
}

/* FNV-1a 32 step over one float32, little-endian (the hashes the host recomputes) */
static uint32_t fnv1a_f32(uint32_t h, float v)
{
    uint32_t u;
    uint8_t b[4];
    memcpy(&u, &v, sizeof u);
    b[0] = (uint8_t)(u & 0xFFu);
    b[1] = (uint8_t)((u >> 8) & 0xFFu);
    b[2] = (uint8_t)((u >> 16) & 0xFFu);
    b[3] = (uint8_t)((u >> 24) & 0xFFu);
    return ratfw_fnv1a(h, b, 4u);
}

uint32_t ratfw_est_legs_hash(const ratfw_est_legs_t *legs)
{
    uint32_t h = RATFW_FNV1A_BASIS, leg, axis, i;
    for (leg = 0u; leg < RATFW_N_FEET; ++leg) {
        for (axis = 0u; axis < 3u; ++axis) {
            for (i = 0u; i < RATFW_EST_LEG_TERMS; ++i) {
                h = fnv1a_f32(h, legs->poly[leg][axis][i]);
            }
        }
    }
    return h;
}

int ratfw_est_set_legs(ratfw_est_t *e, const ratfw_est_legs_t *legs)
{
    if (!ratfw_est_legs_valid(legs)) {
        return -1;
    }
    e->legs = *legs;
    legs_of(e); /* the last tick's tips with the new table: no velocity from the change */
    return 0;
}

int ratfw_est_set_leg_row(ratfw_est_t *e, uint32_t row, const float coef[RATFW_EST_LEG_TERMS])
{
    uint32_t i;
    if (row >= RATFW_EST_LEG_ROWS || coef == NULL) {
        return -1;
    }
    for (i = 0u; i < RATFW_EST_LEG_TERMS; ++i) { /* the bounds of ratfw_est_legs_valid */
        if (!(fabsf(coef[i]) <= RATFW_EST_LEG_COEF_MAX)) {
            return -1;
        }
    }
    memcpy(e->legs.poly[row / 3u][row % 3u], coef, sizeof e->legs.poly[0][0]);
    legs_of(e);
    return 0;
}

void ratfw_est_set_legs_default(ratfw_est_t *e)
{
    ratfw_est_legs_default(&e->legs);
    legs_of(e);
}

void ratfw_est_servo_model_default(ratfw_est_servo_model_t *model)
{
    model->speed_rad_s = RATFW_EST_SERVO_SPEED;
    model->joint_tau_s = RATFW_EST_JOINT_TAU;
    model->latency_ticks = (uint8_t)RATFW_EST_SERVO_LATENCY_TICKS;
}

void ratfw_est_init(ratfw_est_t *e, float tick_hz)
{
    memset(e, 0, sizeof *e);
    e->dt = (tick_hz > 0.0f) ? 1.0f / tick_hz : 1.0f / 60.0f;
    e->lin_acc_comp = RATFW_EST_LIN_ACC_COMP;
    ratfw_est_servo_model_default(&e->servo_model);
    ratfw_est_legs_default(&e->legs);
    ratfw_est_reset(e);
}

int ratfw_est_set_lin_acc_comp(ratfw_est_t *e, float share)
{
    if (!(share >= 0.0f && share <= RATFW_EST_LIN_ACC_COMP_MAX)) {
        return -1; /* also NaN */
    }
    e->lin_acc_comp = share;
    return 0;
}

uint8_t ratfw_est_servo_model_check(const ratfw_est_servo_model_t *model)
{
    uint8_t bad = 0u;
    if (model == NULL) {
        return (uint8_t)(RATFW_EST_SERVO_BAD_SPEED | RATFW_EST_SERVO_BAD_TAU |
                         RATFW_EST_SERVO_BAD_LATENCY);
    }
    /* written so that a NaN fails each comparison */
    if (!(model->speed_rad_s > 0.0f && model->speed_rad_s <= RATFW_EST_SERVO_SPEED_MAX)) {
        bad |= (uint8_t)RATFW_EST_SERVO_BAD_SPEED;
    }
    if (!(model->joint_tau_s >= 0.0f && model->joint_tau_s <= RATFW_EST_JOINT_TAU_MAX)) {
        bad |= (uint8_t)RATFW_EST_SERVO_BAD_TAU;
    }
    if (model->latency_ticks > RATFW_EST_LATENCY_MAX) {
        bad |= (uint8_t)RATFW_EST_SERVO_BAD_LATENCY;
    }
    return bad;
}

uint32_t ratfw_est_servo_model_hash(const ratfw_est_servo_model_t *model)
{
    uint32_t h = fnv1a_f32(RATFW_FNV1A_BASIS, model->speed_rad_s);
    h = fnv1a_f32(h, model->joint_tau_s);
    return ratfw_fnv1a(h, &model->latency_ticks, 1u);
}

int ratfw_est_set_servo_model(ratfw_est_t *e, const ratfw_est_servo_model_t *model)
{
    if (ratfw_est_servo_model_check(model) != 0u) {
        return -1;
    }
    e->servo_model = *model;
    e->n_hist = 0u; /* the history of another latency is not this model's */
    return 0;
}

void ratfw_est_reset(ratfw_est_t *e)
{
    const float dt = e->dt;
    const ratfw_est_servo_model_t model = e->servo_model;
    const ratfw_est_legs_t table = e->legs;
    const float lin_acc_comp = e->lin_acc_comp;
    uint32_t i;
    memset(e, 0, sizeof *e);
    e->dt = dt;
    e->servo_model = model;
    e->legs = table;
    e->lin_acc_comp = lin_acc_comp;
    e->q[0] = 1.0f;
    for (i = 0u; i < 3u; ++i) {
        e->P[i][i] = RATFW_EST_P0_VEL * RATFW_EST_P0_VEL;
        e->P[i + 3u][i + 3u] = RATFW_EST_P0_ACC_BIAS * RATFW_EST_P0_ACC_BIAS;
    }
}

void ratfw_est_rearm(ratfw_est_t *e)
{
    uint32_t i, j;
    float n;
    const float w = e->q[0], x = e->q[1], y = e->q[2], z = e->q[3];
    if (e->k < RATFW_EST_INIT_TICKS) {
        return; /* still initialising from gravity: zero yaw, velocity 0 */
    }
    /* q = twist about world z (the heading) * swing with no z component (the zero-yaw
       convention of quat_from_gravity): keep the swing */
    n = sqrtf(w * w + z * z);
    if (n >= 1e-6f) {
        e->q[0] = n;
        e->q[1] = (w * x + z * y) / n;
        e->q[2] = (w * y - z * x) / n;
        e->q[3] = 0.0f;
    } /* else upside down on a horizontal axis: the heading is undefined, kept */
    for (i = 0u; i < 3u; ++i) { /* velocity 0 (the robot stands at an arm), biases kept */
        e->x[i] = 0.0f;
        for (j = 0u; j < NX; ++j) {
            e->P[i][j] = 0.0f;
            e->P[j][i] = 0.0f;
        }
        e->P[i][i] = RATFW_EST_P0_VEL * RATFW_EST_P0_VEL;
    }
    e->lin_acc[0] = e->lin_acc[1] = e->lin_acc[2] = 0.0f; /* no acceleration from the restart */
    e->n_hist = 0u;
    e->legs_restart = 1u;
}

/* The command the servos act on this tick: the one latency_ticks ago, or the first since
   the reset while there are fewer; then this tick's joins the history. */
static const float *servo_command(ratfw_est_t *e, const float angle[RATFW_N_SERVOS],
                                  float acting[RATFW_N_SERVOS])
{
    const uint8_t lat = e->servo_model.latency_ticks;
    uint32_t j;
    if (lat == 0u) {
        return angle;
    }
    if (e->n_hist == 0u) {
        memcpy(acting, angle, sizeof(float) * RATFW_N_SERVOS);
    } else {
        memcpy(acting, e->cmd_hist[(e->n_hist < lat ? e->n_hist : lat) - 1u],
               sizeof(float) * RATFW_N_SERVOS);
    }
    for (j = RATFW_EST_LATENCY_MAX - 1u; j > 0u; --j) {
        memcpy(e->cmd_hist[j], e->cmd_hist[j - 1u], sizeof e->cmd_hist[j]);
    }
    memcpy(e->cmd_hist[0], angle, sizeof e->cmd_hist[0]);
    if (e->n_hist < RATFW_EST_LATENCY_MAX) {
        e->n_hist++;
    }
    return acting;
}

static void output(const ratfw_est_t *e, const float gyro[3], ratfw_est_out_t *out)
{
    float r[3][3];
    uint32_t i;
    quat_matrix(e->q, r);
    for (i = 0u; i < 3u; ++i) { /* R^T v */
        out->vel[i] = r[0][i] * e->x[0] + r[1][i] * e->x[1] + r[2][i] * e->x[2];
        out->gyro[i] = gyro[i] - e->gyro_bias[i];
    }
    memcpy(out->quat, e->q, sizeof out->quat);
}

/* c = a * b (NX x NX) */
static void matmul(float a[NX][NX], float b[NX][NX], float c[NX][NX])
{
    uint32_t i, j, k;
    for (i = 0u; i < NX; ++i) {
        for (j = 0u; j < NX; ++j) {
            float s = 0.0f;
            for (k = 0u; k < NX; ++k) {
                s += a[i][k] * b[k][j];
            }
            c[i][j] = s;
        }
    }
}

/* c = a * b^T (NX x NX) */
static void matmul_t(float a[NX][NX], float b[NX][NX], float c[NX][NX])
{
    uint32_t i, j, k;
    for (i = 0u; i < NX; ++i) {
        for (j = 0u; j < NX; ++j) {
            float s = 0.0f;
            for (k = 0u; k < NX; ++k) {
                s += a[i][k] * b[j][k];
            }
            c[i][j] = s;
        }
    }
}

/* Kalman predict: x = F x + B u, P = F P F^T + Q (F = [[I, -R dt], [0, I]]). */
static void kf_predict(ratfw_est_t *e, float r[3][3], const float u[3])
{
    float f[NX][NX], t[NX][NX], x[NX];
    const float dt = e->dt;
    uint32_t i, j;
    memset(f, 0, sizeof f);
    for (i = 0u; i < NX; ++i) {
        f[i][i] = 1.0f;
    }
    for (i = 0u; i < 3u; ++i) {
        for (j = 0u; j < 3u; ++j) {
            f[i][j + 3u] = -r[i][j] * dt;
        }
    }
    for (i = 0u; i < NX; ++i) {
        float s = 0.0f;
        for (j = 0u; j < NX; ++j) {
            s += f[i][j] * e->x[j];
        }
        x[i] = s;
    }
    for (i = 0u; i < 3u; ++i) {
        x[i] += dt * u[i];
    }
    memcpy(e->x, x, sizeof x);
    matmul(f, e->P, t);
    matmul_t(t, f, e->P);
    for (i = 0u; i < 3u; ++i) {
        e->P[i][i] += RATFW_EST_Q_VEL * dt;
        e->P[i + 3u][i + 3u] += RATFW_EST_Q_ACC_BIAS * dt;
    }
}

/* Kalman update with a velocity measurement z (world frame), H = [I 0], R = rz I, in the
   Joseph form (filterpy's KalmanFilter.update). */
static void kf_update(ratfw_est_t *e, const float z[3], float rz)
{
    float s[3][3], si[3][3], k[NX][3], a[NX][NX], t[NX][NX], y[3], det;
    uint32_t i, j, m;
    for (i = 0u; i < 3u; ++i) {
        for (j = 0u; j < 3u; ++j) {
            s[i][j] = e->P[i][j];
        }
        s[i][i] += rz;
    }
    /* inverse of the 3x3 innovation covariance by its adjugate */
    si[0][0] = s[1][1] * s[2][2] - s[1][2] * s[2][1];
    si[0][1] = s[0][2] * s[2][1] - s[0][1] * s[2][2];
    si[0][2] = s[0][1] * s[1][2] - s[0][2] * s[1][1];
    si[1][0] = s[1][2] * s[2][0] - s[1][0] * s[2][2];
    si[1][1] = s[0][0] * s[2][2] - s[0][2] * s[2][0];
    si[1][2] = s[0][2] * s[1][0] - s[0][0] * s[1][2];
    si[2][0] = s[1][0] * s[2][1] - s[1][1] * s[2][0];
    si[2][1] = s[0][1] * s[2][0] - s[0][0] * s[2][1];
    si[2][2] = s[0][0] * s[1][1] - s[0][1] * s[1][0];
    det = s[0][0] * si[0][0] + s[0][1] * si[1][0] + s[0][2] * si[2][0];
    if (!(det > 0.0f) || !isfinite(det)) {
        return; /* not positive definite: skip the correction */
    }
    for (i = 0u; i < 3u; ++i) {
        for (j = 0u; j < 3u; ++j) {
            si[i][j] /= det;
        }
    }
    for (i = 0u; i < NX; ++i) { /* K = P H^T S^-1 */
        for (j = 0u; j < 3u; ++j) {
            float acc = 0.0f;
            for (m = 0u; m < 3u; ++m) {
                acc += e->P[i][m] * si[m][j];
            }
            k[i][j] = acc;
        }
    }
    for (i = 0u; i < 3u; ++i) {
        y[i] = z[i] - e->x[i];
    }
    for (i = 0u; i < NX; ++i) {
        e->x[i] += k[i][0] * y[0] + k[i][1] * y[1] + k[i][2] * y[2];
    }
    for (i = 0u; i < NX; ++i) { /* A = I - K H */
        for (j = 0u; j < NX; ++j) {
            a[i][j] = (i == j ? 1.0f : 0.0f) - (j < 3u ? k[i][j] : 0.0f);
        }
    }
    matmul(a, e->P, t);
    matmul_t(t, a, e->P);
    for (i = 0u; i < NX; ++i) { /* + K R K^T */
        for (j = 0u; j < NX; ++j) {
            e->P[i][j] += rz * (k[i][0] * k[j][0] + k[i][1] * k[j][1] + k[i][2] * k[j][2]);
        }
    }
}

void ratfw_est_step(ratfw_est_t *e, const float acc[3], const float gyro[3], uint8_t contacts,
                    const float angle[RATFW_N_SERVOS], ratfw_est_out_t *out)
{
    const float dt = e->dt;
    float feet[RATFW_N_FEET][3], feet_dot[RATFW_N_FEET][3];
    float up[3], err[3], omega[3], wc[3], dq[4], r[3][3], u[3];
    float qn, step, alpha, acting[RATFW_N_SERVOS], v_prev[3];
    uint32_t i, leg, n;
    const float w = e->q[0], x = e->q[1], y = e->q[2], z = e->q[3];
    const float *cmd = servo_command(e, angle, acting); /* what the servos act on now */

    if (e->k < RATFW_EST_INIT_TICKS) { /* 0. the reset cluster: attitude from gravity */
        float mean[3];
        e->k += 1u;
        for (i = 0u; i < 3u; ++i) {
            e->acc_sum[i] += acc[i];
            mean[i] = e->acc_sum[i] / (float)e->k;
        }
        quat_from_gravity(mean, e->q);
        memcpy(e->servo, cmd, sizeof e->servo);
        memcpy(e->joint, cmd, sizeof e->joint);
        legs_of(e);
        e->prev_contacts = contacts;
        output(e, gyro, out);
        return;
    }
    if (e->legs_restart) { /* an episode's start (rearm): the leg odometry from here */
        e->legs_restart = 0u;
        memcpy(e->servo, cmd, sizeof e->servo);
        memcpy(e->joint, cmd, sizeof e->joint);
        legs_of(e);
        e->prev_contacts = contacts;
    }
    if (e->k < 0xFFFFFFFFu) {
        e->k += 1u;
    }
    /* 1. servo set points, foot tips and their velocities in the trunk frame */
    step = e->servo_model.speed_rad_s * dt;
    alpha = dt / (e->servo_model.joint_tau_s + dt);
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        e->servo[i] = e->servo[i] + clampf(cmd[i] - e->servo[i], -step, step);
        e->joint[i] = e->joint[i] + alpha * (e->servo[i] - e->joint[i]);
    }
    foot_tips(&e->legs, e->joint, feet);
    for (leg = 0u; leg < RATFW_N_FEET; ++leg) {
        for (i = 0u; i < 3u; ++i) {
            feet_dot[leg][i] = (feet[leg][i] - e->feet[leg][i]) / dt;
        }
    }
    memcpy(e->feet, feet, sizeof e->feet);

    /* 2. attitude: Mahony */
    up[0] = 2.0f * (x * z - w * y);
    up[1] = 2.0f * (y * z + w * x);
    up[2] = w * w - x * x - y * y + z * z;
    { /* the specific force itself, not its direction: its world-frame mean over a gait
         cycle is g, so the low-passed error stays unbiased (docs/estimation.md) */
        float an[3];
        if (e->lin_acc_comp > 0.0f) { /* the filter's own linear acceleration taken out */
            quat_matrix(e->q, r);
            for (i = 0u; i < 3u; ++i) {
                const float body =
                    r[0][i] * e->lin_acc[0] + r[1][i] * e->lin_acc[1] + r[2][i] * e->lin_acc[2];
                an[i] = (acc[i] - e->lin_acc_comp * body) / RATFW_EST_GRAVITY;
            }
        } else {
            for (i = 0u; i < 3u; ++i) {
                an[i] = acc[i] / RATFW_EST_GRAVITY;
            }
        }
        cross3(an, up, err);
        for (i = 0u; i < 3u; ++i) {
            e->gyro_bias[i] = e->gyro_bias[i] - RATFW_EST_MAHONY_KI * dt * err[i];
        }
    }
    for (i = 0u; i < 3u; ++i) {
        omega[i] = gyro[i] - e->gyro_bias[i];
        wc[i] = omega[i] + RATFW_EST_MAHONY_KP * err[i];
    }
    dq[0] = 0.5f * dt * (-x * wc[0] - y * wc[1] - z * wc[2]);
    dq[1] = 0.5f * dt * (w * wc[0] + y * wc[2] - z * wc[1]);
    dq[2] = 0.5f * dt * (w * wc[1] - x * wc[2] + z * wc[0]);
    dq[3] = 0.5f * dt * (w * wc[2] + x * wc[1] - y * wc[0]);
    for (i = 0u; i < 4u; ++i) {
        e->q[i] = e->q[i] + dq[i];
    }
    qn = sqrtf(e->q[0] * e->q[0] + e->q[1] * e->q[1] + e->q[2] * e->q[2] + e->q[3] * e->q[3]);
    for (i = 0u; i < 4u; ++i) {
        e->q[i] /= qn;
    }
    quat_matrix(e->q, r);

    /* 3. velocity: predict with the rotated accelerometer */
    for (i = 0u; i < 3u; ++i) {
        u[i] = r[i][0] * acc[0] + r[i][1] * acc[1] + r[i][2] * acc[2];
    }
    u[2] -= RATFW_EST_GRAVITY;
    memcpy(v_prev, e->x, sizeof v_prev);
    kf_predict(e, r, u);

    /* 4. stance feet: v_trunk = -(r_dot + omega x r), mean over the feet in contact */
    n = 0u;
    {
        const uint8_t stance = (uint8_t)(contacts & e->prev_contacts);
        float vb[3] = {0.0f, 0.0f, 0.0f}, zw[3], c[3];
        for (leg = 0u; leg < RATFW_N_FEET; ++leg) {
            if ((stance >> leg) & 1u) {
                cross3(omega, feet[leg], c);
                for (i = 0u; i < 3u; ++i) {
                    vb[i] += -(feet_dot[leg][i] + c[i]);
                }
                n++;
            }
        }
        if (n > 0u) {
            const float nf = (float)n;
            for (i = 0u; i < 3u; ++i) {
                vb[i] /= nf;
            }
            for (i = 0u; i < 3u; ++i) {
                zw[i] = r[i][0] * vb[0] + r[i][1] * vb[1] + r[i][2] * vb[2];
            }
            kf_update(e, zw, RATFW_EST_R_LEG * RATFW_EST_R_LEG / nf);
        }
        e->prev_contacts = contacts;
    }
    for (i = 0u; i < 3u; ++i) { /* the velocity's change over this tick, for the next one */
        e->lin_acc[i] = (e->x[i] - v_prev[i]) / dt;
    }
    output(e, gyro, out);
}

void ratfw_est_biases(const ratfw_est_t *e, float acc_bias[3], float gyro_bias[3])
{
    uint32_t i;
    for (i = 0u; i < 3u; ++i) {
        acc_bias[i] = e->x[i + 3u];
        gyro_bias[i] = e->gyro_bias[i];
    }
}
