/*
 * ratfw_autonomous.c - see ratfw_autonomous.h.  Mirrors rat_hil/sim/env.py make_state() and
 * rat_hil/core/reward.py Reward.__call__() in float32.
 */
#include "ratfw_autonomous.h"

#if !defined(RATFW_POLICY_HAS_REWARD)
#error "policy.h has no reward constants: export the policy with a full contract (rat-hil export)"
#endif
#if RATFW_POLICY_N_IN != RATFW_AUTO_N_STATE || RATFW_POLICY_N_OUT != RATFW_AUTO_N_ACTION
#error "policy.h does not map the 23-entry state to 8 actions"
#endif

static int is_finite(float x)
{
    /* NaN fails x == x; +-inf gives x - x = NaN.  No libm, valid without -ffast-math. */
    return x == x && (x - x) == 0.0f;
}

static float absf(float x)
{
    return x < 0.0f ? -x : x;
}

#if RATFW_AUTO_HISTORY_LEN > 0
#if RATFW_POLICY_N_HISTORY != RATFW_AUTO_HISTORY_LEN * RATFW_AUTO_N_STATE
#error "policy.h's history input is not HISTORY_LEN states of 23"
#endif

/* rat_hil.core.history.HistoryRing: the oldest slot drops, s becomes slot 0 (or every slot at
 * an episode's first state).  A shift, not a moving index: the policy reads one array. */
static void history_push(ratfw_auto_t *a, const float s[RATFW_AUTO_N_STATE], int first)
{
    unsigned i, k;
    if (first) {
        for (k = 1; k < RATFW_AUTO_HISTORY_LEN; ++k) {
            for (i = 0; i < RATFW_AUTO_N_STATE; ++i) {
                a->history[k * RATFW_AUTO_N_STATE + i] = s[i];
            }
        }
    } else {
        for (i = RATFW_AUTO_HISTORY_LEN * RATFW_AUTO_N_STATE; i-- > RATFW_AUTO_N_STATE;) {
            a->history[i] = a->history[i - RATFW_AUTO_N_STATE];
        }
    }
    for (i = 0; i < RATFW_AUTO_N_STATE; ++i) {
        a->history[i] = s[i];
    }
}
#endif

void ratfw_auto_reset(ratfw_auto_t *a)
{
    unsigned i;
    for (i = 0; i < RATFW_AUTO_N_ACTION; ++i) {
        a->executed[i] = 0.0f;
        a->before[i] = 0.0f;
    }
    for (i = 0; i < RATFW_AUTO_N_STATE; ++i) {
        a->state[i] = 0.0f;
    }
    a->reward = 0.0f;
    a->forward_velocity = 0.0f;
    a->steps = 0;
    a->first = 1;
}

float ratfw_auto_reward(const ratfw_cluster_state_t *cs, const float executed[8],
                        const float before[8], float *forward_velocity, unsigned *flags)
{
    /* Rotation body -> world of the (not normalised) mean quaternion: with s = 2 / |q|^2 the
     * usual formula normalises without a square root (no libm).  A degenerate quaternion
     * counts as identity, as in rat_hil.core.reward.quat_to_matrix. */
    const float w = cs->quat[0], x = cs->quat[1], y = cs->quat[2], z = cs->quat[3];
    const float n2 = w * w + x * x + y * y + z * z;
    float m[3][3] = {{1.0f, 0.0f, 0.0f}, {0.0f, 1.0f, 0.0f}, {0.0f, 0.0f, 1.0f}};
    float vw[3];
    float v_fwd, r_forward, r_trap, r_energy = 0.0f;
    unsigned i, f = 0;
    if (is_finite(n2) && n2 > 1e-18f) {
        const float s = 2.0f / n2;
        m[0][0] = 1.0f - s * (y * y + z * z);
        m[0][1] = s * (x * y - w * z);
        m[0][2] = s * (x * z + w * y);
        m[1][0] = s * (x * y + w * z);
        m[1][1] = 1.0f - s * (x * x + z * z);
        m[1][2] = s * (y * z - w * x);
        m[2][0] = s * (x * z - w * y);
        m[2][1] = s * (y * z + w * x);
        m[2][2] = 1.0f - s * (x * x + y * y);
    }
    for (i = 0; i < 3; ++i) {
        vw[i] = m[i][0] * cs->vel[0] + m[i][1] * cs->vel[1] + m[i][2] * cs->vel[2];
    }
    v_fwd = vw[0] * RATFW_POLICY_U_DIR_X + vw[1] * RATFW_POLICY_U_DIR_Y +
            vw[2] * RATFW_POLICY_U_DIR_Z;
    /* eq. 8: faster than T_vel is tumbling, not walking. */
    r_forward = v_fwd < RATFW_POLICY_T_VEL ? RATFW_POLICY_W_VEL * v_fwd : -RATFW_POLICY_W_VEL;
    if (cs->n_air >= RATFW_POLICY_TRAP_CLUSTERS) {
        f |= RATFW_AUTO_TRAPPED; /* eq. 9 */
    }
    if (m[2][2] < RATFW_POLICY_FALL_COS) { /* the trunk's up axis vs world vertical */
        f |= RATFW_AUTO_FALLEN;
    }
    r_trap = (f & (RATFW_AUTO_TRAPPED | RATFW_AUTO_FALLEN)) ? -RATFW_POLICY_K_TRAP : 0.0f;
    for (i = 0; i < RATFW_AUTO_N_ACTION; ++i) {
        r_energy += absf(executed[i] - before[i]);
    }
    r_energy = -RATFW_POLICY_W_ENERGY * r_energy; /* eq. 11, as a penalty */
    if (forward_velocity != 0) {
        *forward_velocity = v_fwd;
    }
    if (flags != 0) {
        *flags = f;
    }
    return r_forward + r_trap + r_energy;
}

unsigned ratfw_auto_step(ratfw_auto_t *a, const ratfw_cluster_state_t *cs,
                         float next[RATFW_AUTO_N_ACTION])
{
    unsigned i, flags = 0;
    float r = 0.0f, v = 0.0f;
    float *s = a->state;
    if (!a->first) { /* the reset cluster has r = 0 (rat_hil.sim.env.RatEnv.reset) */
        r = ratfw_auto_reward(cs, a->executed, a->before, &v, &flags);
    }
    for (i = 0; i < RATFW_AUTO_N_ACTION; ++i) {
        s[i] = a->executed[i];
    }
    s[8] = r;
    for (i = 0; i < 3; ++i) {
        s[9 + i] = cs->vel[i];
        s[12 + i] = cs->gyro[i];
    }
    for (i = 0; i < 4; ++i) {
        s[15 + i] = cs->quat[i];
        s[19 + i] = (cs->contacts >> i) & 1u ? 1.0f : 0.0f;
    }
#if RATFW_AUTO_HISTORY_LEN > 0
    if (a->first) { /* s_0 in every slot: the ring s_0 runs on */
        history_push(a, s, 1);
    }
    ratfw_policy_run(s, a->history, next);
    history_push(a, s, 0);
#else
    ratfw_policy_run(s, next);
#endif
    for (i = 0; i < RATFW_AUTO_N_ACTION; ++i) {
        if (!is_finite(next[i])) {
            flags |= RATFW_AUTO_NAN_ACTION;
        }
    }
    if (flags & RATFW_AUTO_NAN_ACTION) {
        for (i = 0; i < RATFW_AUTO_N_ACTION; ++i) {
            next[i] = a->executed[i];
        }
    }
    for (i = 0; i < RATFW_AUTO_N_ACTION; ++i) {
        a->before[i] = a->executed[i];
        a->executed[i] = next[i];
    }
    a->reward = r;
    a->forward_velocity = v;
    a->steps++;
    a->first = 0;
    return flags;
}
