/*
 * drivers_bench.c - the drivers' instructions per tick on the Cortex-M4F (issue 28): a bare
 * image for QEMU's netduinoplus2 with the real drivers and the board layer (firmware/drivers,
 * ports/board/ratboard.c) on an I2C ops table whose leaf is the fake chips of
 * drivers/tests/fake_chips.c (the host unit tests' register files). Run by
 * rat_hil/bench/drivers_cm4.py with QEMU `-icount shift=0`: the virtual clock advances 1 ns
 * per instruction and TIM2 (1 GHz) counts it, as in hitl_board.c.
 *
 * Per tick, as a port's frame does: ratboard_output (PCA9685 MODE1 check + one burst of the
 * 8 pulses, armed, 1500 us) then ratboard_input (MPU-6050 INT_STATUS, FIFO_COUNT, FIFO read
 * and mean; the feet: ADS1x15 conversions or four GPIO reads). The MPU-6050 reports the
 * frames of 500 Hz in a 60 Hz tick (8 or 9).
 *
 * The fake's own instructions are not the drivers': every leaf behind the ops (I2C transfer,
 * delay, GPIO read) is called through a timing wrapper that reads TIM2 around the leaf, and
 * the wrapper's own bookkeeping is measured once against a leaf that returns at once (the
 * same call through the wrapper and without it). So "drivers" below are the instructions of
 * the tick with a bus leaf that costs nothing but its return (a real I2C peripheral's code
 * and its waits are the board's: bus time, in the bench's i2c_*_ms fields).
 *
 * Each set-up runs twice from power-on: with the timing wrappers, and with the fake as the
 * bare leaf (no wrapper), whose measured tick must be the wrapped one's less exactly the
 * calibrated bookkeeping per call: a check of the calibration at the drivers' own call sites
 * (rat_hil/bench/drivers_cm4.py).
 *
 * Output (semihosting SYS_WRITE0, one line each; QEMU exits by SYS_EXIT):
 *   check <loop instructions> <measured> <read overhead>
 *   cal <leaf> <wrapper bookkeeping> <window of a null leaf>
 *   tick <feet> <i> <drivers out> <drivers in> <fake out+in> <measured out+in>
 *        <xfer calls> <delay calls> <gpio calls> <valid>
 *   bare <feet> <i> <measured out+in>
 *   done <feet> <init rc>
 */
#include <string.h>

#include "fake_chips.h"
#include "ratboard.h"

/* ---- TIM2 as the instruction counter (hitl_board.c) --------------------------------------- */
#define REG32(addr) (*(volatile uint32_t *)(addr))
#define TIM2_BASE 0x40000000u
#define TIM_CR1 REG32(TIM2_BASE + 0x00u)
#define TIM_EGR REG32(TIM2_BASE + 0x14u)
#define TIM_CNT REG32(TIM2_BASE + 0x24u)
#define TIM_PSC REG32(TIM2_BASE + 0x28u)
#define TIM_ARR REG32(TIM2_BASE + 0x2Cu)
#define RCC_APB1ENR REG32(0x40023840u)

#define BENCH_TICKS 240u
#define BENCH_WARMUP 5u
#define BENCH_CAL_LOOPS 1000u
#define BENCH_IMU_HZ 500u
#define BENCH_TICK_HZ 60u

static uint32_t insn_now(void)
{
    return TIM_CNT;
}

static uint32_t g_overhead; /* two back-to-back reads */

/* ---- semihosting (QEMU -semihosting-config enable=on) -------------------------------------- */
#define SYS_WRITE0 0x04u
#define SYS_EXIT 0x18u
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u
#define ADP_STOPPED_RUNTIME_ERROR 0x20023u

static void semihost(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
}

static char g_line[160];
static size_t g_len;

static void put_str(const char *s)
{
    while (*s != '\0' && g_len + 2u < sizeof g_line) {
        g_line[g_len++] = *s++;
    }
}

static void put_u32(uint32_t v)
{
    char d[11];
    size_t n = 0u;
    do {
        d[n++] = (char)('0' + (char)(v % 10u));
        v /= 10u;
    } while (v != 0u);
    put_str(" ");
    while (n > 0u && g_len + 2u < sizeof g_line) {
        g_line[g_len++] = d[--n];
    }
}

static void put_i32(int32_t v)
{
    if (v < 0) {
        put_str(" -");
        g_len--; /* put_u32 writes its own space */
        put_u32((uint32_t)(-(v + 1)) + 1u);
    } else {
        put_u32((uint32_t)v);
    }
}

static void line_end(void)
{
    g_line[g_len++] = '\n';
    g_line[g_len] = '\0';
    semihost(SYS_WRITE0, g_line);
    g_len = 0u;
}

/* ---- the counter's self-check -------------------------------------------------------------- */
/* Both reads in one asm block, so that nothing but the loop lies between them: span(n) -
   span(0-length) must be exactly 2 n (subs, bne per iteration). */
static uint32_t span_loop(uint32_t n)
{
    uint32_t t0, t1;
    volatile uint32_t *cnt = &TIM_CNT;
    __asm__ volatile("ldr %0, [%3]\n\t"
                     "1:\n\t"
                     "subs %2, %2, #1\n\t"
                     "bne 1b\n\t"
                     "ldr %1, [%3]"
                     : "=&r"(t0), "=&r"(t1), "+r"(n)
                     : "r"(cnt)
                     : "cc", "memory");
    return t1 - t0;
}

static uint32_t span_empty(void)
{
    uint32_t t0, t1;
    volatile uint32_t *cnt = &TIM_CNT;
    __asm__ volatile("ldr %0, [%2]\n\t"
                     "ldr %1, [%2]"
                     : "=&r"(t0), "=&r"(t1)
                     : "r"(cnt)
                     : "memory");
    return t1 - t0;
}

/* ---- the leaves behind the ops table, each through a timing wrapper ---------------------- */
enum leaf_kind { LEAF_XFER = 0, LEAF_DELAY = 1, LEAF_GPIO = 2, N_LEAF = 3 };
static const char *const leaf_names[N_LEAF] = {"xfer", "delay", "gpio"};

typedef struct leaf_acc {
    uint32_t window; /* TIM2 ticks between the wrapper's two reads, summed */
    uint32_t calls;
} leaf_acc_t;

static leaf_acc_t g_acc[N_LEAF];
/* through volatile pointers: the leaf is never inlined into its wrapper, so the wrapper's
   code is the same for the fake and for the null leaf of the calibration */
static ratdrv_i2c_xfer_fn volatile g_xfer_leaf;
static ratdrv_delay_fn volatile g_delay_leaf;
static ratdrv_gpio_read_fn volatile g_gpio_leaf;

static int timed_xfer(void *ctx, uint8_t addr, const uint8_t *wr, size_t n_wr, uint8_t *rd,
                      size_t n_rd)
{
    uint32_t t0 = insn_now();
    int rc = g_xfer_leaf(ctx, addr, wr, n_wr, rd, n_rd);
    g_acc[LEAF_XFER].window += insn_now() - t0;
    g_acc[LEAF_XFER].calls++;
    return rc;
}

static void timed_delay(void *ctx, uint32_t us)
{
    uint32_t t0 = insn_now();
    g_delay_leaf(ctx, us);
    g_acc[LEAF_DELAY].window += insn_now() - t0;
    g_acc[LEAF_DELAY].calls++;
}

static int timed_gpio(void *ctx, uint16_t pin)
{
    uint32_t t0 = insn_now();
    int level = g_gpio_leaf(ctx, pin);
    g_acc[LEAF_GPIO].window += insn_now() - t0;
    g_acc[LEAF_GPIO].calls++;
    return level;
}

/* the leaves that do nothing (calibration) */
static int null_xfer(void *ctx, uint8_t addr, const uint8_t *wr, size_t n_wr, uint8_t *rd,
                     size_t n_rd)
{
    (void)ctx;
    (void)addr;
    (void)wr;
    (void)n_wr;
    (void)rd;
    (void)n_rd;
    return RATDRV_OK;
}

static void null_delay(void *ctx, uint32_t us)
{
    (void)ctx;
    (void)us;
}

static int null_gpio(void *ctx, uint16_t pin)
{
    (void)ctx;
    (void)pin;
    return 1;
}

/* the fake's delay: its conversions finish at once (fake_chips.c); the GPIO feet: levels the
   bench changes every 30 ticks, so the debouncing runs */
static uint8_t g_gpio_levels;

static void fake_delay(void *ctx, uint32_t us)
{
    (void)ctx;
    (void)us;
}

static int fake_gpio(void *ctx, uint16_t pin)
{
    (void)ctx;
    return (g_gpio_levels >> (pin & 3u)) & 1u;
}

/* Per leaf: what one call through the wrapper costs beyond a direct call of the same leaf
   (bookkeeping), and the wrapper's window for the null leaf; both from the same call site. */
static uint32_t g_bookkeeping[N_LEAF], g_null_window[N_LEAF];

/* One call of fn, measured. One function for the wrapped and the bare call, so that the code
   around the call is the same instructions for both (separate call sites may be scheduled
   differently by the compiler). */
__attribute__((noinline)) static uint32_t span_xfer(ratdrv_i2c_xfer_fn fn)
{
    uint8_t b = 0u;
    uint32_t t0 = insn_now();
    (void)fn(NULL, 0x40u, &b, 1u, &b, 1u);
    return insn_now() - t0;
}

__attribute__((noinline)) static uint32_t span_delay(ratdrv_delay_fn fn)
{
    uint32_t t0 = insn_now();
    fn(NULL, 100u);
    return insn_now() - t0;
}

__attribute__((noinline)) static uint32_t span_gpio(ratdrv_gpio_read_fn fn)
{
    uint32_t t0 = insn_now();
    (void)fn(NULL, 1u);
    return insn_now() - t0;
}

static void calibrate(void)
{
    unsigned k;
    g_xfer_leaf = null_xfer;
    g_delay_leaf = null_delay;
    g_gpio_leaf = null_gpio;
    memset(g_acc, 0, sizeof g_acc);
    g_bookkeeping[LEAF_XFER] = span_xfer(timed_xfer) - span_xfer(null_xfer);
    g_bookkeeping[LEAF_DELAY] = span_delay(timed_delay) - span_delay(null_delay);
    g_bookkeeping[LEAF_GPIO] = span_gpio(timed_gpio) - span_gpio(null_gpio);
    for (k = 0u; k < (unsigned)N_LEAF; k++) {
        g_null_window[k] = g_acc[k].window; /* one call each */
        put_str("cal ");
        put_str(leaf_names[k]);
        put_u32(g_bookkeeping[k]);
        put_u32(g_null_window[k]);
        line_end();
    }
}

/* The leaves' share of a span: their windows, and per call the bookkeeping, less what a null
   leaf's window holds (a null leaf's own instructions stay in the drivers' figure). */
static uint32_t leaf_share(const leaf_acc_t acc[N_LEAF], uint32_t *fake)
{
    uint32_t share = 0u, f = 0u;
    unsigned k;
    for (k = 0u; k < (unsigned)N_LEAF; k++) {
        share += acc[k].window + acc[k].calls * (g_bookkeeping[k] - g_null_window[k]);
        f += acc[k].window - acc[k].calls * g_null_window[k];
    }
    *fake += f;
    return share;
}

/* ---- one feet configuration, BENCH_TICKS ticks ------------------------------------------- */
static fake_t g_fake;
static ratdrv_i2c_t g_bus;
static ratboard_t g_board;

static void run_config(const char *name, uint8_t feet, uint8_t variant, uint8_t schedule,
                       int bare)
{
    ratboard_cfg_t cfg;
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s;
    leaf_acc_t acc_out[N_LEAF];
    uint32_t t0, t1, span_out, span_in, fake, drv_out, drv_in;
    unsigned k, t;
    int rc, valid;

    fake_power_on(&g_fake);
    memset(&g_bus, 0, sizeof g_bus);
    g_bus.xfer = bare ? fake_xfer : timed_xfer;
    g_bus.delay_us = bare ? fake_delay : timed_delay;
    g_bus.ctx = &g_fake;
    g_xfer_leaf = fake_xfer;
    g_delay_leaf = fake_delay;
    g_gpio_leaf = fake_gpio;
    g_gpio_levels = 0x0Fu; /* released (active low) */
    ratboard_cfg_default(&cfg);
    cfg.feet = feet;
    cfg.adc_variant = variant;
    cfg.adc_schedule = schedule;
    if (feet == (uint8_t)RATDRV_FEET_GPIO) {
        cfg.gpio_read = bare ? fake_gpio : timed_gpio;
        cfg.gpio.active_low = 0x0Fu;
        for (k = 0u; k < 4u; k++) {
            cfg.gpio.pin[k] = (uint16_t)k;
        }
    }
    rc = ratboard_init(&g_board, &cfg, &g_bus);
    memset(&out, 0, sizeof out);
    out.enabled = 1u;
    for (k = 0u; k < RATFW_N_SERVOS; k++) {
        out.pulse_us[k] = 1500u;
    }
    for (t = 0u; rc == RATDRV_OK && t < BENCH_WARMUP + BENCH_TICKS; t++) {
        g_fake.fifo_frames = (uint16_t)((t + 1u) * BENCH_IMU_HZ / BENCH_TICK_HZ -
                                        t * BENCH_IMU_HZ / BENCH_TICK_HZ);
        if (t % 30u == 0u) {
            g_gpio_levels = (uint8_t)(g_gpio_levels ^ (1u << ((t / 30u) & 3u)));
        }
        memset(g_acc, 0, sizeof g_acc);
        t0 = insn_now();
        (void)ratboard_output(&g_board, &out);
        t1 = insn_now();
        span_out = t1 - t0 - g_overhead;
        memcpy(acc_out, g_acc, sizeof acc_out);
        memset(g_acc, 0, sizeof g_acc);
        t0 = insn_now();
        valid = ratboard_input(&g_board, &s);
        t1 = insn_now();
        span_in = t1 - t0 - g_overhead;
        if (t < BENCH_WARMUP) {
            continue;
        }
        if (bare) {
            put_str("bare ");
            put_str(name);
            put_u32(t - BENCH_WARMUP);
            put_u32(span_out + span_in);
            line_end();
            continue;
        }
        fake = 0u;
        drv_out = span_out - leaf_share(acc_out, &fake);
        drv_in = span_in - leaf_share(g_acc, &fake);
        put_str("tick ");
        put_str(name);
        put_u32(t - BENCH_WARMUP);
        put_u32(drv_out);
        put_u32(drv_in);
        put_u32(fake);
        put_u32(span_out + span_in);
        for (k = 0u; k < (unsigned)N_LEAF; k++) {
            put_u32(acc_out[k].calls + g_acc[k].calls);
        }
        put_u32((uint32_t)valid);
        line_end();
    }
    put_str("done ");
    put_str(name);
    put_i32(rc);
    line_end();
}

int main(void);
int main(void)
{
    uint32_t a, empty, loop;
    int bare;
    RCC_APB1ENR |= 1u; /* TIM2 (a chip needs the clock; QEMU does not model it) */
    TIM_PSC = 0u;
    TIM_ARR = 0xFFFFFFFFu;
    TIM_EGR = 1u; /* load the prescaler */
    TIM_CR1 = 1u;
    a = insn_now();
    g_overhead = insn_now() - a;
    empty = span_empty();
    loop = span_loop(BENCH_CAL_LOOPS);
    put_str("check");
    put_u32(2u * BENCH_CAL_LOOPS);
    put_u32(loop - empty);
    put_u32(g_overhead);
    line_end();
    calibrate();
    for (bare = 0; bare < 2; bare++) {
        run_config("ads1015_single_shot_3300sps", (uint8_t)RATDRV_FEET_ADC,
                   (uint8_t)RATDRV_ADS1015, (uint8_t)RATDRV_ADS_SINGLE_SHOT, bare);
        run_config("ads1115_single_shot_860sps", (uint8_t)RATDRV_FEET_ADC,
                   (uint8_t)RATDRV_ADS1115, (uint8_t)RATDRV_ADS_SINGLE_SHOT, bare);
        run_config("ads1115_continuous_860sps", (uint8_t)RATDRV_FEET_ADC,
                   (uint8_t)RATDRV_ADS1115, (uint8_t)RATDRV_ADS_CONTINUOUS, bare);
        run_config("gpio_switches", (uint8_t)RATDRV_FEET_GPIO, (uint8_t)RATDRV_ADS1115,
                   (uint8_t)RATDRV_ADS_SINGLE_SHOT, bare);
    }
    semihost(SYS_EXIT, (const void *)ADP_STOPPED_APPLICATION_EXIT);
    for (;;) {
    }
}
