/* ratfw_test.h - minimal test harness for the C unit tests (no dependencies). */
#ifndef RATFW_TEST_H
#define RATFW_TEST_H

#include <math.h>
#include <stdio.h>
#include <string.h>

static int ratfw_test_failures = 0;
static int ratfw_test_checks = 0;

#define CHECK(cond)                                                                          \
    do {                                                                                     \
        ++ratfw_test_checks;                                                                 \
        if (!(cond)) {                                                                       \
            ++ratfw_test_failures;                                                           \
            fprintf(stderr, "%s:%d: CHECK(%s) failed\n", __FILE__, __LINE__, #cond);          \
        }                                                                                    \
    } while (0)

#define CHECK_EQ_INT(a, b)                                                                   \
    do {                                                                                     \
        long long va_ = (long long)(a), vb_ = (long long)(b);                                \
        ++ratfw_test_checks;                                                                 \
        if (va_ != vb_) {                                                                    \
            ++ratfw_test_failures;                                                           \
            fprintf(stderr, "%s:%d: %s == %s failed: %lld != %lld\n", __FILE__, __LINE__, #a, \
                    #b, va_, vb_);                                                           \
        }                                                                                    \
    } while (0)

#define CHECK_NEAR(a, b, tol)                                                                \
    do {                                                                                     \
        double va_ = (double)(a), vb_ = (double)(b);                                         \
        ++ratfw_test_checks;                                                                 \
        if (!(fabs(va_ - vb_) <= (double)(tol))) {                                           \
            ++ratfw_test_failures;                                                           \
            fprintf(stderr, "%s:%d: %s ~= %s failed: %.9g vs %.9g\n", __FILE__, __LINE__, #a, \
                    #b, va_, vb_);                                                           \
        }                                                                                    \
    } while (0)

/* Bitwise float equality (the filter must match the reference exactly). */
#define CHECK_FEQ(a, b)                                                                      \
    do {                                                                                     \
        float fa_ = (a), fb_ = (b);                                                          \
        ++ratfw_test_checks;                                                                 \
        if (memcmp(&fa_, &fb_, sizeof fa_) != 0) {                                           \
            ++ratfw_test_failures;                                                           \
            fprintf(stderr, "%s:%d: %s == %s (bitwise) failed: %.9g vs %.9g\n", __FILE__,     \
                    __LINE__, #a, #b, (double)fa_, (double)fb_);                             \
        }                                                                                    \
    } while (0)

#define RUN(test)                                                                            \
    do {                                                                                     \
        int before_ = ratfw_test_failures;                                                   \
        test();                                                                              \
        printf("%s %s\n", ratfw_test_failures == before_ ? "ok  " : "FAIL", #test);          \
    } while (0)

#define TEST_MAIN_END()                                                                      \
    do {                                                                                     \
        printf("%d checks, %d failures\n", ratfw_test_checks, ratfw_test_failures);          \
        return ratfw_test_failures == 0 ? 0 : 1;                                             \
    } while (0)

#endif /* RATFW_TEST_H */
