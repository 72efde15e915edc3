/* The generated policy against onnxruntime's actions (policy_vectors.h from
 * `rat-hil export ... --c DIR --vectors N`; a policy with history gets its history rows). */
#include <stdio.h>

#include "policy.h"
#include "policy_vectors.h"

int main(void)
{
    float out[RATFW_POLICY_N_OUT];
    float worst = 0.0f;
    int k, i;
    for (k = 0; k < RATFW_POLICY_N_VECTORS; ++k) {
#ifdef RATFW_POLICY_HISTORY_LEN
        ratfw_policy_run(k_ratfw_policy_vec_in[k], k_ratfw_policy_vec_hist[k], out);
#else
        ratfw_policy_run(k_ratfw_policy_vec_in[k], out);
#endif
        for (i = 0; i < RATFW_POLICY_N_OUT; ++i) {
            float d = out[i] - k_ratfw_policy_vec_out[k][i];
            d = d < 0.0f ? -d : d;
            worst = d > worst ? d : worst;
        }
    }
    printf("policy vectors: %d, max abs diff %.3g\n", RATFW_POLICY_N_VECTORS, (double)worst);
    return worst <= 1e-5f ? 0 : 1;
}
