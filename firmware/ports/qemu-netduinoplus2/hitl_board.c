/*
 * hitl_board.c - the firmware image for HITL: the core on QEMU's netduinoplus2 (STM32F405,
 * Cortex-M4F) with a board whose drivers are the simulator (rat_hil/sim/hitl.py, `rat-hil hitl`).
 * The core is unchanged and does not know it is simulated (the PX4 model): what the twin
 * replaces are the servo PWM driver and the IMU / foot sensor drivers.
 *
 *   USART1   the host link, exactly the robot's (MAVLink to LinkRobot, `rat-hil deploy`)
 *   USART2   the simulator bus: RAT_HIL_CLOCK (the simulator's frame clock), RAT_HIL_FRAME
 *            (the board's report after each half of a frame, with instruction counts),
 *            RAT_HIL_SERVO (the
 *            tick's pulses, instead of the PWM timer), RAT_HIL_SENSOR (the tick's sample,
 *            instead of the sensor drivers)
 *   SysTick  the 60 Hz frame timer (timer mode, the chip's own clock)
 *   TIM2     instruction counter: with QEMU `-icount shift=0` the virtual clock advances 1 ns
 *            per instruction and TIM2 (1 GHz, prescaler 1) counts it: exact instruction counts
 *            of ratfw_tick_begin / ratfw_tick_end / ratfw_rx / the on-board policy step.
 *
 * A frame is the SITL's split tick (rat_hil/sim/sitl/): ratfw_tick_begin -> RAT_HIL_SERVO -> the
 * simulator applies the pulses, steps the twin one tick and answers RAT_HIL_SENSOR ->
 * ratfw_tick_end(sample).  The simulator's first RAT_HIL_CLOCK picks the clock:
 *   command 0 (lockstep)     every frame is the simulator's trigger; it carries how many
 *                            host-link bytes the simulator forwarded before it, and exactly
 *                            those are fed to ratfw_rx first, so the firmware sees the host's
 *                            bytes between the same frames as in the SITL (same schedule,
 *                            same cluster states);
 *   command 3 (timer mode)   SysTick at the tick rate triggers the frames; a sample that has
 *                            not come by the next SysTick counts as missing (NULL sample).
 * In lockstep mode command 4 feeds host bytes without a frame (the SITL's ratfw_rx between
 * frames) and is answered with a phase 4 report (state, episode) after their replies went out.
 * Arming (DISARMED/FAULT -> ARMED) starts an episode: the report carries the episode number
 * and the seed of the host's RAT_CMD_SITL_RESET, so the simulator resets the twin as the
 * SITL does.  Received bytes go into rings from the UART interrupts; the main loop sleeps
 * (WFI) when there is nothing to do.  QEMU's USART sends a written byte at once, so TX is
 * polled.
 */
#include <string.h>

#include "ratfw_port.h"
#include "ratfw_port_ring.h"

#include "rat_hil/mavlink.h"

/* ---- STM32F405 registers (RM0090) ------------------------------------------------------- */
#define REG32(addr) (*(volatile uint32_t *)(addr))
#define USART1_BASE 0x40011000u
#define USART2_BASE 0x40004400u
#define USART_SR(b) REG32((b) + 0x00u)
#define USART_DR(b) REG32((b) + 0x04u)
#define USART_BRR(b) REG32((b) + 0x08u)
#define USART_CR1(b) REG32((b) + 0x0Cu)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_UE (1u << 13)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RE (1u << 2)
#define USART1_IRQ 37u
#define USART2_IRQ 38u
#define NVIC_ISER(n) REG32(0xE000E100u + 4u * (n))
#define TIM2_BASE 0x40000000u
#define TIM_CR1 REG32(TIM2_BASE + 0x00u)
#define TIM_EGR REG32(TIM2_BASE + 0x14u)
#define TIM_CNT REG32(TIM2_BASE + 0x24u)
#define TIM_PSC REG32(TIM2_BASE + 0x28u)
#define TIM_ARR REG32(TIM2_BASE + 0x2Cu)
#define SYST_CSR REG32(0xE000E010u)
#define SYST_RVR REG32(0xE000E014u)
#define SYST_CVR REG32(0xE000E018u)
#define RCC_APB1ENR REG32(0x40023840u)
#define RCC_APB2ENR REG32(0x40023844u)

/** netduinoplus2's system clock (QEMU: 168 MHz, SysTick on the processor clock). */
#define HITL_SYSCLK_HZ 168000000u
#define HITL_BRR_1MBAUD 0x0054u /* 84 MHz APB2 / 1 Mbaud (QEMU ignores it; a chip does not) */
/** MAVLink ids of the board on the simulator bus (the host link uses the core's 1/1). */
#define HITL_SYSTEM_ID 1u
#define HITL_COMPONENT_ID 201u

/* RAT_HIL_CLOCK.command (0, 3, 4) and RAT_HIL_FRAME.phase (1, 2, 4, 5) */
enum hitl_phase {
    PHASE_TRIGGER = 0,
    PHASE_BEGIN = 1,
    PHASE_END = 2,
    PHASE_TIMER = 3,
    PHASE_FEED = 4,
    PHASE_BOOT = 5,
    PHASE_SEMIHOST = 6
};
enum hitl_clock { CLOCK_NONE = 0, CLOCK_SIM = 1, CLOCK_TIMER = 2 };

/* ---- state (static: one board per image) ------------------------------------------------ */
static ratfw_t g_fw;
static volatile uint8_t g_host_rx_buf[RATFW_PORT_RX_RING];
static volatile uint8_t g_sim_rx_buf[RATFW_PORT_RX_RING];
static ratfw_port_ring_t g_host_rx = {0u, 0u, g_host_rx_buf, RATFW_PORT_RX_RING - 1u};
static ratfw_port_ring_t g_sim_rx = {0u, 0u, g_sim_rx_buf, RATFW_PORT_RX_RING - 1u};
static volatile uint32_t g_systicks; /* SysTick interrupts (timer mode frames) */

typedef struct hitl_sim {
    mavlink_message_t work, msg, tx;
    mavlink_status_t rx_status, tx_status;
    uint8_t frame[MAVLINK_MAX_PACKET_LEN];
    uint8_t clock;           /* enum hitl_clock */
    uint8_t semihost;        /* 1: the bus runs over semihosting files, not USART2 */
    uint8_t lockstep;        /* the core's lockstep setting at init (simulator clock) */
    int32_t sh_in, sh_out;   /* their handles */
    uint8_t trigger;         /* 1: a frame trigger waits, 2: a feed request */
    uint8_t have_sample;     /* 1: sample holds RAT_HIL_SENSOR of tick sample_tick */
    uint32_t trigger_frame;  /* frame number of the trigger */
    uint32_t trigger_bytes;  /* host-link bytes to feed before it */
    uint32_t sample_tick;
    ratfw_sensor_sample_t sample;
} hitl_sim_t;

typedef struct hitl_counts {
    uint32_t fed;         /* host-link bytes given to ratfw_rx */
    uint32_t episode;     /* arms seen */
    uint32_t seed;        /* RAT_CMD_SITL_RESET seed of the last arm */
    uint8_t seeded;
    uint8_t state;        /* core state after the last check */
    uint32_t insn_rx;     /* instructions in ratfw_rx since the last report */
    uint32_t rx_frames;   /* valid frames of those calls */
    uint32_t insn_policy; /* instructions in ratfw_auto_step during this frame */
    uint32_t insn_est;    /* instructions in ratfw_est_step during this frame */
} hitl_counts_t;

static hitl_sim_t g_sim;
static hitl_counts_t g_cnt;

/* ---- instruction counter ---------------------------------------------------------------- */
static uint32_t insn_now(void)
{
    return TIM_CNT;
}

static uint32_t g_insn_overhead; /* two back-to-back insn_now(): subtracted from every span */

static uint32_t insn_since(uint32_t start)
{
    uint32_t d = insn_now() - start;
    return d > g_insn_overhead ? d - g_insn_overhead : 0u;
}

#ifdef RATFW_WITH_POLICY
/* The on-board policy step, counted: the image links with -Wl,--wrap=ratfw_auto_step, so the
   core's call lands here (the core is not changed for the measurement). */
unsigned __real_ratfw_auto_step(ratfw_auto_t *a, const ratfw_cluster_state_t *cs,
                                float action_out[RATFW_N_SERVOS]);
unsigned __wrap_ratfw_auto_step(ratfw_auto_t *a, const ratfw_cluster_state_t *cs,
                                float action_out[RATFW_N_SERVOS]);
unsigned __wrap_ratfw_auto_step(ratfw_auto_t *a, const ratfw_cluster_state_t *cs,
                                float action_out[RATFW_N_SERVOS])
{
    uint32_t t0 = insn_now();
    unsigned r = __real_ratfw_auto_step(a, cs, action_out);
    g_cnt.insn_policy += insn_since(t0);
    return r;
}
#endif

/* The estimator step, counted the same way (-Wl,--wrap=ratfw_est_step): it runs inside
   ratfw_tick_end on every tick of a cluster. */
void __real_ratfw_est_step(ratfw_est_t *e, const float acc[3], const float gyro[3],
                           uint8_t contacts, const float angle_rad[RATFW_N_SERVOS],
                           ratfw_est_out_t *out);
void __wrap_ratfw_est_step(ratfw_est_t *e, const float acc[3], const float gyro[3],
                           uint8_t contacts, const float angle_rad[RATFW_N_SERVOS],
                           ratfw_est_out_t *out);
void __wrap_ratfw_est_step(ratfw_est_t *e, const float acc[3], const float gyro[3],
                           uint8_t contacts, const float angle_rad[RATFW_N_SERVOS],
                           ratfw_est_out_t *out)
{
    uint32_t t0 = insn_now();
    __real_ratfw_est_step(e, acc, gyro, contacts, angle_rad, out);
    g_cnt.insn_est += insn_since(t0);
}

/* ---- interrupts ------------------------------------------------------------------------- */
/* A full ring stops reading: the interrupt is masked and QEMU's USART holds the next byte
   (no loss; the main loop unmasks it after taking bytes out).  A chip would overrun. */
static void uart_rx_isr(uint32_t base, ratfw_port_ring_t *ring)
{
    while (USART_SR(base) & USART_SR_RXNE) {
        if (ratfw_ring_used(ring) > ring->mask) {
            USART_CR1(base) &= ~USART_CR1_RXNEIE;
            return;
        }
        (void)ratfw_ring_put(ring, (uint8_t)USART_DR(base));
    }
}

static void uart_rx_resume(uint32_t base)
{
    USART_CR1(base) |= USART_CR1_RXNEIE;
}

/* startup.c routes every device interrupt to IRQ_Handler: both UARTs are handled here. */
void IRQ_Handler(void);
void IRQ_Handler(void)
{
    uart_rx_isr(USART1_BASE, &g_host_rx);
    uart_rx_isr(USART2_BASE, &g_sim_rx);
}

void SysTick_Handler(void);
void SysTick_Handler(void)
{
    g_systicks++;
}

/* ---- UART TX (polled: QEMU's USART sends a written byte at once) ------------------------- */
static void uart_write(uint32_t base, const uint8_t *p, size_t n)
{
    size_t i;
    for (i = 0u; i < n; ++i) {
        while (!(USART_SR(base) & USART_SR_TXE)) {
        }
        USART_DR(base) = p[i];
    }
}

static void pump_host_tx(void)
{
    uint8_t chunk[64];
    size_t n;
    while ((n = ratfw_tx_pop(&g_fw, chunk, sizeof chunk)) > 0u) {
        uart_write(USART1_BASE, chunk, n);
    }
}

/* ---- semihosting (QEMU -semihosting-config enable=on,target=native) ----------------------- */
#define SYS_OPEN 0x01u
#define SYS_WRITE 0x05u
#define SYS_READ 0x06u
/* The simulator bus in lockstep: two named pipes in QEMU's working directory.  QEMU's USART
   model takes one byte per round trip of its main loop (measured 80-120 us per byte on a
   loaded host: 10 ms for one RAT_HIL_SENSOR); a semihosting call moves a whole message. */
#define HITL_SH_IN "hitl_to_board"
#define HITL_SH_OUT "hitl_from_board"

static int32_t semihost(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return (int32_t)r0;
}

static int32_t sh_open(const char *name, uint32_t mode)
{
    uint32_t args[3];
    args[0] = (uint32_t)(uintptr_t)name;
    args[1] = mode;
    args[2] = (uint32_t)strlen(name);
    return semihost(SYS_OPEN, args);
}

static void sim_send(void)
{
    uint16_t len = mavlink_msg_to_send_buffer(g_sim.frame, &g_sim.tx);
    if (g_sim.semihost) {
        uint32_t args[3];
        args[0] = (uint32_t)g_sim.sh_out;
        args[1] = (uint32_t)(uintptr_t)g_sim.frame;
        args[2] = len;
        (void)semihost(SYS_WRITE, args);
    } else {
        uart_write(USART2_BASE, g_sim.frame, len);
    }
}

/* ---- host link: bytes into the core, episodes --------------------------------------------- */
static int active(uint8_t state)
{
    return state == (uint8_t)RATFW_STATE_ARMED || state == (uint8_t)RATFW_STATE_RUNNING;
}

/* After every ratfw_rx: an arm starts an episode (as the SITL's _check_state). */
static void check_state(void)
{
    uint8_t now = ratfw_state(&g_fw);
    if (active(now) && !active(g_cnt.state)) {
        g_cnt.episode++;
        g_cnt.seeded = (uint8_t)ratfw_sitl_take_reset(&g_fw, &g_cnt.seed);
        if (!g_cnt.seeded) {
            g_cnt.seed = 0u;
        }
    }
    g_cnt.state = now;
}

/* Feed received host-link bytes, at most up to byte number `limit` (free running). */
static void feed_host(uint32_t limit)
{
    uint8_t chunk[64];
    uint32_t n = 0u;
    uint8_t b;
    while (n < sizeof chunk && (int32_t)(limit - g_cnt.fed) > 0 && ratfw_ring_get(&g_host_rx, &b)) {
        chunk[n++] = b;
        g_cnt.fed++;
    }
    uart_rx_resume(USART1_BASE);
    if (n > 0u) {
        uint32_t t0 = insn_now();
        size_t frames = ratfw_rx(&g_fw, chunk, n);
        g_cnt.insn_rx += insn_since(t0);
        g_cnt.rx_frames += (uint32_t)frames;
        check_state();
    }
}

static void feed_host_all(void)
{
    while (ratfw_ring_used(&g_host_rx) != 0u) {
        feed_host(g_cnt.fed + RATFW_PORT_RX_RING);
    }
}

/* ---- simulator bus ------------------------------------------------------------------------ */
static void sim_handle(const mavlink_message_t *msg)
{
    if (msg->msgid == MAVLINK_MSG_ID_RAT_HIL_CLOCK) {
        mavlink_rat_hil_clock_t m;
        mavlink_msg_rat_hil_clock_decode(msg, &m);
        if ((m.command == (uint8_t)PHASE_TRIGGER || m.command == (uint8_t)PHASE_FEED) &&
            g_sim.clock != (uint8_t)CLOCK_TIMER) {
            if (g_sim.clock == (uint8_t)CLOCK_NONE) {
                g_sim.lockstep = 1u;
            }
            g_sim.clock = (uint8_t)CLOCK_SIM;
            g_sim.trigger = m.command == (uint8_t)PHASE_TRIGGER ? 1u : 2u;
            g_sim.trigger_frame = m.frame;
            g_sim.trigger_bytes = m.host_bytes;
        } else if (m.command == (uint8_t)PHASE_TIMER && g_sim.clock == (uint8_t)CLOCK_NONE) {
            g_sim.clock = (uint8_t)CLOCK_TIMER;
        } else if (m.command == (uint8_t)PHASE_SEMIHOST && g_sim.clock == (uint8_t)CLOCK_NONE) {
            g_sim.sh_in = sh_open(HITL_SH_IN, 0u);   /* "r" */
            g_sim.sh_out = sh_open(HITL_SH_OUT, 4u); /* "w" */
            g_sim.semihost = g_sim.sh_in >= 0 && g_sim.sh_out >= 0 ? 1u : 0u;
            g_sim.clock = (uint8_t)CLOCK_SIM;
            g_sim.lockstep = m.frame != 0u ? 1u : 0u; /* the SITL's start setting */
        }
    } else if (msg->msgid == MAVLINK_MSG_ID_RAT_HIL_SENSOR) {
        mavlink_rat_hil_sensor_t m;
        ratfw_sensor_sample_t *s = &g_sim.sample;
        mavlink_msg_rat_hil_sensor_decode(msg, &m);
        memcpy(s->acc, m.acc, sizeof s->acc);
        memcpy(s->gyro, m.gyro, sizeof s->gyro);
        memcpy(s->vel, m.vel, sizeof s->vel);
        memcpy(s->quat, m.quat, sizeof s->quat);
        memcpy(s->foot_force, m.foot_force, sizeof s->foot_force);
        s->contacts = m.contacts;
        g_sim.sample_tick = m.tick;
        g_sim.have_sample = 1u;
    }
}

static void sim_parse(uint8_t b)
{
    if (mavlink_frame_char_buffer(&g_sim.work, &g_sim.rx_status, b, &g_sim.msg, NULL) ==
        MAVLINK_FRAMING_OK) {
        sim_handle(&g_sim.msg);
    }
}

static void poll_sim(void)
{
    uint8_t b;
    while (ratfw_ring_get(&g_sim_rx, &b)) {
        sim_parse(b);
    }
    uart_rx_resume(USART2_BASE);
}

/* Semihosting: block until the simulator sends (it always does: the bus is request/answer). */
static void sim_read_blocking(void)
{
    static uint8_t chunk[128];
    uint32_t args[3];
    int32_t left;
    uint32_t i, n;
    args[0] = (uint32_t)g_sim.sh_in;
    args[1] = (uint32_t)(uintptr_t)chunk;
    args[2] = sizeof chunk;
    left = semihost(SYS_READ, args); /* bytes not read */
    n = left < 0 || (uint32_t)left > sizeof chunk ? 0u : (uint32_t)(sizeof chunk - (uint32_t)left);
    for (i = 0u; i < n; ++i) {
        sim_parse(chunk[i]);
    }
}

static void report(uint8_t phase, uint32_t frame, int result, const ratfw_servo_out_t *out,
                   uint32_t insn_begin, uint32_t insn_end)
{
    mavlink_rat_hil_frame_t m;
    memset(&m, 0, sizeof m);
    m.frame = frame;
    m.host_bytes = g_cnt.fed;
    m.tick = ratfw_tick_count(&g_fw);
    m.cluster_id = out->cluster_id;
    m.episode = g_cnt.episode;
    m.seed = g_cnt.seed;
    m.seeded = g_cnt.seeded;
    m.insn_begin = insn_begin;
    m.insn_end = insn_end;
    m.insn_rx = g_cnt.insn_rx;
    m.insn_policy = g_cnt.insn_policy;
    m.insn_estimator = g_cnt.insn_est;
    m.rx_frames = (uint16_t)(g_cnt.rx_frames > 0xFFFFu ? 0xFFFFu : g_cnt.rx_frames);
    m.flags = ratfw_flags(&g_fw);
    m.phase = phase;
    m.result = (uint8_t)result;
    m.state = ratfw_state(&g_fw);
    m.tick_in_cluster = out->tick_in_cluster;
    g_cnt.insn_rx = 0u;
    g_cnt.rx_frames = 0u;
    pump_host_tx(); /* what this phase sent to the host is on its way before the report */
    (void)mavlink_msg_rat_hil_frame_encode_status(HITL_SYSTEM_ID, HITL_COMPONENT_ID,
                                                  &g_sim.tx_status, &g_sim.tx, &m);
    sim_send();
}

/* The PWM driver, replaced: this tick's pulses go to the simulator. */
static void write_pulses(const ratfw_servo_out_t *out, uint32_t frame)
{
    mavlink_rat_hil_servo_t m;
    memset(&m, 0, sizeof m);
    m.tick = out->tick;
    m.hil_tick = frame;
    m.cluster_id = out->cluster_id;
    memcpy(m.servo_us, out->pulse_us, sizeof m.servo_us);
    m.flags = out->flags;
    m.state = out->state;
    (void)mavlink_msg_rat_hil_servo_encode_status(HITL_SYSTEM_ID, HITL_COMPONENT_ID,
                                                  &g_sim.tx_status, &g_sim.tx, &m);
    sim_send();
}

/* Sleep until an interrupt unless work is already there (WFI wakes on a pending interrupt
   even while they are masked, so none is lost between the check and the sleep). */
static void idle_unless(int (*ready)(void))
{
    __asm__ volatile("cpsid i" ::: "memory");
    if (!ready()) {
        __asm__ volatile("wfi" ::: "memory"); /* (busy polling is 5x slower in QEMU) */
    }
    __asm__ volatile("cpsie i" ::: "memory");
}

static uint32_t g_wait_frame;   /* frame whose sample is awaited */
static uint32_t g_wait_systick; /* timer mode: the SysTick count of the frame */

static int sample_ready(void)
{
    return ratfw_ring_used(&g_sim_rx) != 0u ||
           (g_sim.clock == (uint8_t)CLOCK_TIMER && g_systicks != g_wait_systick);
}

/* The sensor drivers, replaced: the simulator's sample for this frame, or NULL when it has
   not come by the next SysTick (timer mode). */
static const ratfw_sensor_sample_t *read_sample(uint32_t frame)
{
    g_wait_frame = frame;
    for (;;) {
        poll_sim();
        if (g_sim.have_sample && g_sim.sample_tick == g_wait_frame) {
            g_sim.have_sample = 0u;
            return &g_sim.sample;
        }
        g_sim.have_sample = 0u; /* a stale sample (an earlier frame's): not this tick's */
        if (g_sim.clock == (uint8_t)CLOCK_TIMER && g_systicks != g_wait_systick) {
            return NULL;
        }
        if (g_sim.semihost) {
            sim_read_blocking();
        } else {
            idle_unless(sample_ready);
        }
    }
}

static void run_frame(uint32_t frame)
{
    ratfw_servo_out_t out;
    uint32_t t0 = insn_now();
    uint32_t insn_begin;
    int r;
    g_cnt.insn_policy = 0u;
    g_cnt.insn_est = 0u;
    r = ratfw_tick_begin(&g_fw, &out);
    insn_begin = insn_since(t0);
    g_cnt.state = ratfw_state(&g_fw); /* the watchdog may disarm here (no episode) */
    report((uint8_t)PHASE_BEGIN, frame, r, &out, insn_begin, 0u);
    if (r == (int)RATFW_STEP_OPEN) {
        const ratfw_sensor_sample_t *s;
        uint32_t insn_end;
        write_pulses(&out, frame);
        pump_host_tx(); /* the tick's heartbeat or status first, as the SITL does */
        s = read_sample(frame);
        t0 = insn_now();
        r = ratfw_tick_end(&g_fw, s);
        insn_end = insn_since(t0);
        g_cnt.state = ratfw_state(&g_fw);
        report((uint8_t)PHASE_END, frame, r, &out, insn_begin, insn_end);
    }
    pump_host_tx();
}

/* ---- board setup and the main loop -------------------------------------------------------- */
static void uart_init(uint32_t base, uint32_t irq)
{
    USART_BRR(base) = HITL_BRR_1MBAUD;
    USART_CR1(base) = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    NVIC_ISER(irq / 32u) = 1u << (irq % 32u);
}

static void counter_init(void)
{
    uint32_t a;
    TIM_PSC = 0u;
    TIM_ARR = 0xFFFFFFFFu;
    TIM_EGR = 1u; /* load the prescaler */
    TIM_CR1 = 1u; /* count */
    a = insn_now();
    g_insn_overhead = insn_now() - a;
}

/** Self-check of the counter, reported at boot: a loop of exactly 2 x HITL_CAL_LOOPS
 *  instructions (subs, bne), measured. */
#define HITL_CAL_LOOPS 1000u
static uint32_t counter_check(void)
{
    uint32_t n = HITL_CAL_LOOPS;
    uint32_t t0 = insn_now();
    __asm__ volatile("1:\n\tsubs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
    return insn_since(t0);
}

/* Lockstep mode waits for the simulator (host bytes wait for its trigger); timer mode for
   anything. */
static int sim_ready(void)
{
    if (g_sim.clock != (uint8_t)CLOCK_TIMER) {
        return ratfw_ring_used(&g_sim_rx) != 0u;
    }
    return ratfw_ring_used(&g_sim_rx) != 0u || ratfw_ring_used(&g_host_rx) != 0u ||
           g_systicks != g_wait_systick;
}

static int host_ready(void)
{
    return ratfw_ring_used(&g_host_rx) != 0u;
}

int main(void)
{
    ratfw_config_t cfg;
    RCC_APB2ENR |= 1u << 4; /* USART1 (a chip needs the clocks; QEMU does not model them) */
    RCC_APB1ENR |= (1u << 17) | 1u; /* USART2, TIM2 */
    counter_init();
    uart_init(USART1_BASE, USART1_IRQ);
    uart_init(USART2_BASE, USART2_IRQ);
    {   /* QEMU's USART drops what arrives before it is enabled: say that it is */
        ratfw_servo_out_t none;
        memset(&none, 0, sizeof none);
        report((uint8_t)PHASE_BOOT, 0u, 0, &none, counter_check(), g_insn_overhead);
    }

    /* The simulator's first RAT_HIL_CLOCK picks the clock; the core starts after it. */
    while (g_sim.clock == (uint8_t)CLOCK_NONE) {
        poll_sim();
        if (g_sim.clock == (uint8_t)CLOCK_NONE) {
            idle_unless(sim_ready);
        }
    }
    ratfw_config_default(&cfg);
    cfg.lockstep = g_sim.clock == (uint8_t)CLOCK_SIM ? g_sim.lockstep : 0u;
    /* a simulated robot: RAT_CMD_SITL_RESET seeds the twin, the simulator sends the truth */
    cfg.port_caps = RATFW_CAP_SITL | RATFW_CAP_SITL_TRUTH;
    (void)ratfw_init(&g_fw, &cfg);
    g_cnt.state = ratfw_state(&g_fw);
    if (g_sim.clock == (uint8_t)CLOCK_TIMER) {
        SYST_RVR = (uint32_t)((float)HITL_SYSCLK_HZ / cfg.tick_hz) - 1u;
        SYST_CVR = 0u;
        SYST_CSR = 7u; /* processor clock, interrupt, enable */
    }
    g_wait_systick = g_systicks;
    if (g_sim.clock == (uint8_t)CLOCK_SIM) {
        ratfw_servo_out_t none;
        memset(&none, 0, sizeof none);
        report((uint8_t)PHASE_SEMIHOST, 0u, g_sim.semihost, &none, 0u, 0u);
    }

    for (;;) {
        poll_sim();
        if (g_sim.clock == (uint8_t)CLOCK_SIM) {
            if (g_sim.trigger) {
                uint32_t frame = g_sim.trigger_frame;
                uint8_t kind = g_sim.trigger;
                g_sim.trigger = 0u;
                /* exactly the host bytes forwarded before the request, then the frame */
                while ((int32_t)(g_sim.trigger_bytes - g_cnt.fed) > 0) {
                    feed_host(g_sim.trigger_bytes);
                    if ((int32_t)(g_sim.trigger_bytes - g_cnt.fed) > 0) {
                        idle_unless(host_ready);
                    }
                }
                if (kind == 1u) {
                    run_frame(frame);
                } else {
                    ratfw_servo_out_t none;
                    memset(&none, 0, sizeof none);
                    report((uint8_t)PHASE_FEED, frame, 0, &none, 0u, 0u);
                }
            }
        } else {
            feed_host_all();
            if (g_systicks != g_wait_systick) {
                uint32_t due = g_systicks; /* (if the loop fell behind: one frame, as main.c) */
                g_wait_systick = due;
                run_frame(due);
            }
        }
        pump_host_tx();
        if (g_sim.semihost) {
            sim_read_blocking();
        } else {
            idle_unless(sim_ready);
        }
    }
}
