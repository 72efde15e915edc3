/*
 * board_drivers.c - the Cortex-M port's board hooks on the real drivers (firmware/drivers
 * through the board layer, ports/board/ratboard.h): PCA9685 servo board, MPU-6050 IMU and
 * ADS1115 foot ADC on one I2C bus. Linked instead of board_stub.c's weak board_init /
 * board_read_sample / board_write_pulses (the image ratfw_cm4_drivers.elf).
 *
 * The I2C peripheral is the board's: it supplies board_i2c_xfer (one combined transfer:
 * write n_wr bytes, repeated START, read n_rd, STOP; RATDRV_OK or a negative ratdrv_err) and
 * board_delay_us; the weak defaults here answer nothing (every transfer NACKed), so an image
 * without them boots with the board in its safe state and every servo off. A bus recovery
 * (nine SCL clocks) is board_i2c_recover, weak default: none.
 *
 * main.c's frame is read -> step -> write: the sample a frame reads was taken under the
 * previous frame's pulses (the robot's order; the SITL's split tick is the same with the
 * frame boundary moved).
 */
#include "ratboard.h"
#include "ratfw_port.h"

#define RATFW_WEAK __attribute__((weak))

int board_i2c_xfer(uint8_t addr, const uint8_t *wr, size_t n_wr, uint8_t *rd, size_t n_rd);
void board_delay_us(uint32_t us);
int board_i2c_recover(void);
/** The board layer (inspection: RAT_BOARD_STATUS needs a port that writes its link). */
ratboard_t *board_drivers(void);

static ratboard_t g_board;
static ratdrv_i2c_t g_i2c;

RATFW_WEAK int board_i2c_xfer(uint8_t addr, const uint8_t *wr, size_t n_wr, uint8_t *rd,
                              size_t n_rd)
{
    (void)addr;
    (void)wr;
    (void)n_wr;
    (void)rd;
    (void)n_rd;
    return RATDRV_E_NACK;
}

RATFW_WEAK void board_delay_us(uint32_t us)
{
    volatile uint32_t n = us * 42u; /* about 1 us per 4 loop cycles at 168 MHz */
    while (n > 0u) {
        n--;
    }
}

RATFW_WEAK int board_i2c_recover(void)
{
    return RATDRV_E_BUS_STUCK;
}

static int xfer(void *ctx, uint8_t addr, const uint8_t *wr, size_t n_wr, uint8_t *rd,
                size_t n_rd)
{
    (void)ctx;
    return board_i2c_xfer(addr, wr, n_wr, rd, n_rd);
}

static void delay(void *ctx, uint32_t us)
{
    (void)ctx;
    board_delay_us(us);
}

static int recover(void *ctx)
{
    (void)ctx;
    return board_i2c_recover();
}

void board_init(void)
{
    ratboard_cfg_t cfg;
    g_i2c.xfer = xfer;
    g_i2c.delay_us = delay;
    g_i2c.recover = recover;
    g_i2c.ctx = NULL;
    ratboard_cfg_default(&cfg);
    (void)ratboard_init(&g_board, &cfg, &g_i2c); /* a device that failed: the board is safe */
}

int board_read_sample(ratfw_sensor_sample_t *s)
{
    return ratboard_input(&g_board, s);
}

void board_write_pulses(const uint16_t pulse_us[RATFW_N_SERVOS])
{
    ratfw_servo_out_t out;
    unsigned k;
    out.enabled = 0u;
    for (k = 0u; k < RATFW_N_SERVOS; k++) {
        out.pulse_us[k] = pulse_us[k];
        if (pulse_us[k] != 0u) {
            out.enabled = 1u; /* main.c hands over pulses only: 0 everywhere is off */
        }
    }
    (void)ratboard_output(&g_board, &out);
}

ratboard_t *board_drivers(void)
{
    return &g_board;
}
