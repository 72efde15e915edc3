/* The on-board loop against the host loop: feed the recorded cluster states to
 * ratfw_auto_step() and compare its state s_t and next action with rat_hil's.  With history:
 * its ring against the host's HistoryRing (k_av_hist), and bit for bit against the ring rule
 * applied to its own states (slot j after step t holds s_{t-j}, or the episode's s_0);
 * `--dump` prints each step's state and ring as hex floats, for HistoryRing itself to check
 * (tests/test_history_onboard.py). */
#include <stdio.h>
#include <string.h>

#include "autonomous_vectors.h"
#include "ratfw_autonomous.h"

static float absf(float x)
{
    return x < 0.0f ? -x : x;
}

#if RATFW_AUTO_HISTORY_LEN > 0
static float g_seen[RATFW_AV_N][RATFW_AUTO_N_STATE]; /* the on-board states, in order */

static void dump(const char *tag, const float *x, int n)
{
    int i;
    printf("%s", tag);
    for (i = 0; i < n; ++i) {
        printf(" %a", (double)x[i]);
    }
    printf("\n");
}

/* Slots of the ring after step k that break the rule; the largest |C - host| into *worst. */
static int check_history(const ratfw_auto_t *a, int k, int start, float *worst)
{
    int j, i, bad = 0;
    for (j = 0; j < RATFW_AUTO_HISTORY_LEN; ++j) {
        const int t = k - j < start ? start : k - j;
        for (i = 0; i < RATFW_AUTO_N_STATE; ++i) {
            const float c = a->history[j * RATFW_AUTO_N_STATE + i];
            const float d = absf(c - k_av_hist[k][j * RATFW_AUTO_N_STATE + i]);
            *worst = d > *worst ? d : *worst;
            bad += c != g_seen[t][i]; /* a copy: bit for bit (no NaN in the recorded states) */
        }
    }
    return bad;
}
#endif

int main(int argc, char **argv)
{
    ratfw_auto_t a;
    ratfw_cluster_state_t cs;
    float next[RATFW_AUTO_N_ACTION];
    float worst_state = 0.0f, worst_action = 0.0f, worst_reward = 0.0f;
    int k, i, falls = 0;
#if RATFW_AUTO_HISTORY_LEN > 0
    float worst_hist = 0.0f;
    int start = 0, ring_bad = 0;
    const int dumping = argc > 1 && strcmp(argv[1], "--dump") == 0;
#else
    (void)argc;
    (void)argv;
#endif
    for (k = 0; k < RATFW_AV_N; ++k) {
        unsigned flags;
        if (k_av_reset[k]) {
            ratfw_auto_reset(&a);
#if RATFW_AUTO_HISTORY_LEN > 0
            start = k;
#endif
        }
        for (i = 0; i < 3; ++i) {
            cs.vel[i] = k_av_vel[k][i];
            cs.gyro[i] = k_av_gyro[k][i];
        }
        for (i = 0; i < 4; ++i) {
            cs.quat[i] = k_av_quat[k][i];
        }
        cs.contacts = k_av_contacts[k];
        cs.n_air = k_av_n_air[k];
        cs.cluster_id = (uint32_t)k;
        cs.flags = 0;
        cs.n_ticks = 5;
        cs.tick = 0;
        flags = ratfw_auto_step(&a, &cs, next);
        falls += (flags & RATFW_AUTO_FALLEN) != 0;
        for (i = 0; i < RATFW_AUTO_N_STATE; ++i) {
            const float d = absf(a.state[i] - k_av_state[k][i]);
            worst_state = d > worst_state ? d : worst_state;
        }
        worst_reward = absf(a.reward - k_av_state[k][8]) > worst_reward
                           ? absf(a.reward - k_av_state[k][8])
                           : worst_reward;
        for (i = 0; i < RATFW_AUTO_N_ACTION; ++i) {
            const float d = absf(next[i] - k_av_next[k][i]);
            worst_action = d > worst_action ? d : worst_action;
        }
#if RATFW_AUTO_HISTORY_LEN > 0
        for (i = 0; i < RATFW_AUTO_N_STATE; ++i) {
            g_seen[k][i] = a.state[i];
        }
        ring_bad += check_history(&a, k, start, &worst_hist);
        if (dumping) {
            dump(k_av_reset[k] ? "reset" : "state", a.state, RATFW_AUTO_N_STATE);
            dump("ring", a.history, RATFW_AUTO_HISTORY_LEN * RATFW_AUTO_N_STATE);
        }
#endif
    }
    printf("autonomous: %d clusters, max abs diff state %.3g (reward %.3g), action %.3g; "
           "%d fall flags\n",
           RATFW_AV_N, (double)worst_state, (double)worst_reward, (double)worst_action, falls);
#if RATFW_AUTO_HISTORY_LEN > 0
    printf("autonomous: history of %d states, max abs diff to the host's ring %.3g, %d slot "
           "entries off the ring rule\n",
           RATFW_AUTO_HISTORY_LEN, (double)worst_hist, ring_bad);
    if (worst_hist > 1e-5f || ring_bad != 0) {
        return 1;
    }
#endif
    return (worst_state <= 1e-5f && worst_action <= 1e-5f) ? 0 : 1;
}
