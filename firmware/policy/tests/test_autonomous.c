/* The on-board loop against the host loop: feed the recorded cluster states to
 * ratfw_auto_step() and compare its state s_t and next action with rat_hil's. */
#include <stdio.h>

#include "autonomous_vectors.h"
#include "ratfw_autonomous.h"

static float absf(float x)
{
    return x < 0.0f ? -x : x;
}

int main(void)
{
    ratfw_auto_t a;
    ratfw_cluster_state_t cs;
    float next[RATFW_AUTO_N_ACTION];
    float worst_state = 0.0f, worst_action = 0.0f, worst_reward = 0.0f;
    int k, i, falls = 0;
    for (k = 0; k < RATFW_AV_N; ++k) {
        unsigned flags;
        if (k_av_reset[k]) {
            ratfw_auto_reset(&a);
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
    }
    printf("autonomous: %d clusters, max abs diff state %.3g (reward %.3g), action %.3g; "
           "%d fall flags\n",
           RATFW_AV_N, (double)worst_state, (double)worst_reward, (double)worst_action, falls);
    return (worst_state <= 1e-5f && worst_action <= 1e-5f) ? 0 : 1;
}
