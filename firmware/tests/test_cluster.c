/* test_cluster.c - time-cluster filter against hand-computed values. */
#include "ratfw/ratfw_cluster.h"
#include "ratfw_test.h"

/* The reference recurrence, written out separately (volatile: one rounding per op). */
static float ref_mean(const float *x, unsigned n)
{
    volatile float m = 0.0f;
    unsigned k;
    for (k = 1u; k <= n; ++k) {
        volatile float w_old = (float)(k - 1u) / (float)k;
        volatile float w_new = 1.0f / (float)k;
        volatile float a = w_old * m;
        volatile float b = w_new * x[k - 1u];
        m = a + b;
    }
    return m;
}

static void feed(ratfw_cluster_t *c, float v, uint8_t contacts)
{
    float vel[3], gyro[3], quat[4];
    vel[0] = v;
    vel[1] = -v;
    vel[2] = 0.1f * v;
    gyro[0] = 2.0f * v;
    gyro[1] = 0.0f;
    gyro[2] = v * v;
    quat[0] = 1.0f;
    quat[1] = v;
    quat[2] = 0.5f;
    quat[3] = -0.25f * v;
    ratfw_cluster_add(c, vel, gyro, quat, contacts);
}

static void test_mean_exact(void)
{
    const float xs[5] = {0.1f, 0.7f, -0.3f, 1.9f, 0.33f};
    float vel0[5], g2[5], q3[5];
    ratfw_cluster_t c;
    ratfw_cluster_state_t s;
    unsigned i;
    ratfw_cluster_init(&c, RATFW_OBS_MEAN);
    for (i = 0u; i < 5u; ++i) {
        feed(&c, xs[i], 0u);
        vel0[i] = xs[i];
        g2[i] = xs[i] * xs[i];
        q3[i] = -0.25f * xs[i];
    }
    CHECK_EQ_INT(ratfw_cluster_close(&c, 42u, 3u, &s), 0);
    CHECK_EQ_INT(s.cluster_id, 42);
    CHECK_EQ_INT(s.flags, 3);
    CHECK_EQ_INT(s.n_ticks, 5);
    CHECK_FEQ(s.vel[0], ref_mean(vel0, 5u));
    CHECK_FEQ(s.gyro[2], ref_mean(g2, 5u));
    CHECK_FEQ(s.quat[3], ref_mean(q3, 5u));
    CHECK_FEQ(s.quat[0], 1.0f);
    CHECK_FEQ(s.quat[2], 0.5f);
    CHECK_NEAR(s.vel[0], (0.1 + 0.7 - 0.3 + 1.9 + 0.33) / 5.0, 1e-6);
    /* hand values: mean of 1..4 is 2.5, exactly representable */
    {
        const float ys[4] = {1.0f, 2.0f, 3.0f, 4.0f};
        ratfw_cluster_init(&c, RATFW_OBS_MEAN);
        for (i = 0u; i < 4u; ++i) {
            feed(&c, ys[i], 1u);
        }
        CHECK_EQ_INT(ratfw_cluster_close(&c, 1u, 0u, &s), 0);
        CHECK_FEQ(s.vel[0], 2.5f);
        CHECK_FEQ(s.vel[1], -2.5f);
        CHECK_FEQ(s.gyro[0], 5.0f);
        CHECK_FEQ(s.gyro[2], 7.5f); /* (1 + 4 + 9 + 16) / 4 */
    }
}

static void test_contacts_and_n_air(void)
{
    ratfw_cluster_t c;
    ratfw_cluster_state_t s;
    int i;
    ratfw_cluster_init(&c, RATFW_OBS_MEAN);
    /* OR: one reading of foot RL in five ticks sets its bit */
    feed(&c, 0.0f, 0u);
    feed(&c, 0.0f, 0x4u);
    feed(&c, 0.0f, 0u);
    feed(&c, 0.0f, 0x1u);
    feed(&c, 0.0f, 0xF0u); /* bits above the four feet are ignored */
    ratfw_cluster_close(&c, 1u, 0u, &s);
    CHECK_EQ_INT(s.contacts, 0x5);
    CHECK_EQ_INT(s.n_air, 0);
    /* three clusters in the air */
    for (i = 0; i < 3; ++i) {
        feed(&c, 0.0f, 0u);
        feed(&c, 0.0f, 0u);
        ratfw_cluster_close(&c, (uint32_t)(2 + i), 0u, &s);
        CHECK_EQ_INT(s.contacts, 0);
        CHECK_EQ_INT(s.n_air, i + 1);
    }
    /* a contact resets it */
    feed(&c, 0.0f, 0x8u);
    ratfw_cluster_close(&c, 5u, 0u, &s);
    CHECK_EQ_INT(s.n_air, 0);
    feed(&c, 0.0f, 0u);
    ratfw_cluster_close(&c, 6u, 0u, &s);
    CHECK_EQ_INT(s.n_air, 1);
    /* reset drops n_air and the open cluster */
    feed(&c, 5.0f, 0u);
    ratfw_cluster_reset(&c);
    CHECK_EQ_INT(c.n_air, 0);
    CHECK_EQ_INT(c.k, 0);
    CHECK_EQ_INT(ratfw_cluster_close(&c, 7u, 0u, &s), -1);
    /* begin keeps n_air */
    feed(&c, 0.0f, 0u);
    ratfw_cluster_close(&c, 8u, 0u, &s);
    feed(&c, 3.0f, 1u);
    ratfw_cluster_begin(&c);
    CHECK_EQ_INT(c.n_air, 1);
    CHECK_EQ_INT(c.contacts, 0);
}

static void test_last_mode(void)
{
    ratfw_cluster_t c;
    ratfw_cluster_state_t s;
    ratfw_cluster_init(&c, RATFW_OBS_LAST);
    feed(&c, 1.0f, 0x1u);
    feed(&c, 2.0f, 0x2u);
    feed(&c, 3.0f, 0x0u);
    ratfw_cluster_close(&c, 9u, 0u, &s);
    CHECK_FEQ(s.vel[0], 3.0f);
    CHECK_FEQ(s.gyro[2], 9.0f);
    CHECK_FEQ(s.quat[3], -0.75f);
    CHECK_EQ_INT(s.contacts, 0); /* last tick's bits, not the OR */
    CHECK_EQ_INT(s.n_air, 1);    /* n_air uses those bits */
    CHECK_EQ_INT(s.n_ticks, 3);
    /* unknown modes mean "mean" */
    ratfw_cluster_init(&c, 7u);
    CHECK_EQ_INT(c.obs_mode, RATFW_OBS_MEAN);
}

static void test_single_tick(void)
{
    ratfw_cluster_t c;
    ratfw_cluster_state_t s;
    ratfw_cluster_init(&c, RATFW_OBS_MEAN);
    feed(&c, 0.123f, 0u);
    ratfw_cluster_close(&c, 0u, 0u, &s);
    CHECK_FEQ(s.vel[0], 0.123f); /* w_old = 0, w_new = 1 */
    CHECK_EQ_INT(s.n_ticks, 1);
}

int main(void)
{
    RUN(test_mean_exact);
    RUN(test_contacts_and_n_air);
    RUN(test_last_mode);
    RUN(test_single_tick);
    TEST_MAIN_END();
}
