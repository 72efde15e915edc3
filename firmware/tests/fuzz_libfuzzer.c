/* fuzz_libfuzzer.c - libFuzzer target of the receive path (clang -fsanitize=fuzzer).
 * Build with the host-fuzz preset; run e.g.  build/host-fuzz/tests/fuzz_libfuzzer -runs=1000000 */
#include <stddef.h>
#include <stdint.h>

#include "fuzz_common.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static fuzz_ctx_t ctx;
static fuzz_stats_t stats;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_one(&ctx, data, size, &stats);
    return 0;
}
