/* Host unit tests of the drivers against a small fake bus in C (fake_chips.c: register files
 * with the behaviour the drivers rely on). The register-level device models in Python
 * (rat_hil/devices, tests/test_devices.py) are the thorough check; this one runs in ctest. */
#include "ratdrv/ratdrv_board.h"
#include "fake_chips.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static int failures;
#define CHECK(c)                                                                        \
    do {                                                                                \
        if (!(c)) {                                                                     \
            printf("%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #c);                \
            failures++;                                                                 \
        }                                                                               \
    } while (0)

static int oe_write(void *ctx, int enable)
{
    ((fake_t *)ctx)->oe_on = enable;
    return RATDRV_OK;
}

static void test_math(void)
{
    ratdrv_pca9685_t d;
    CHECK(ratdrv_pca9685_prescale(25e6f, 60.0f) == 101u);  /* twin-facts: 60 Hz -> 101 */
    CHECK(ratdrv_pca9685_prescale(25e6f, 1526.0f) == 3u);
    CHECK(ratdrv_pca9685_prescale(25e6f, 10.0f) == 255u);  /* clamped */
    CHECK(ratdrv_pca9685_prescale(25e6f, 50.0f) == 121u);
    memset(&d, 0, sizeof d);
    d.us_per_count = 102.0f * 1e6f / 25e6f;
    CHECK(ratdrv_pca9685_counts(&d, 1500u) == 368u);
    CHECK(ratdrv_pca9685_counts(&d, 0u) == 0u);
    CHECK(ratdrv_pca9685_counts(&d, 60000u) == 4095u);
}

static void test_board(void)
{
    static fake_t f;
    ratdrv_i2c_t bus;
    ratdrv_pca9685_t pwm;
    ratdrv_mpu6050_t imu;
    ratdrv_ads1x15_t adc;
    ratdrv_ads1x15_cfg_t acfg;
    ratdrv_board_t b;
    ratdrv_board_cfg_t bcfg;
    ratdrv_board_sample_t s;
    const uint16_t pulses[8] = {1500u, 1500u, 700u, 2300u, 0u, 1000u, 2000u, 3000u};
    int i, rc;

    memset(&f, 0, sizeof f);
    memset(&bcfg, 0, sizeof bcfg);
    bcfg.max_bad_ticks = 3u;
    bcfg.feet = RATDRV_FEET_ADC;
    bcfg.bus_recovery = 1u;
    bcfg.output_enable = oe_write;
    bcfg.oe_ctx = &f;
    fake_pca_power_on(&f);
    f.mpu[0x75] = 0x68u;
    f.mpu[0x6B] = 0x40u;
    memset(&bus, 0, sizeof bus);
    bus.xfer = fake_xfer;
    bus.ctx = &f;
    CHECK(ratdrv_pca9685_init(&pwm, &bus, NULL, NULL) == RATDRV_OK);
    CHECK(f.pca[0xFE] == 101u && f.pca[0x00] == 0x20u && f.pca[0x01] == 0x04u);
    CHECK(f.pca[0xFD] == 0x10u); /* ALL_LED_OFF full-off */
    CHECK(ratdrv_mpu6050_init(&imu, &bus, NULL) == RATDRV_OK);
    CHECK(f.mpu[0x19] == 1u && f.mpu[0x1B] == 0x18u && f.mpu[0x1C] == 0x18u);
    CHECK(f.mpu[0x6B] == 0x01u && f.mpu[0x23] == 0x78u);
    ratdrv_ads1x15_cfg_default(&acfg, RATDRV_ADS1115);
    CHECK(ratdrv_ads1x15_init(&adc, &bus, &acfg) == RATDRV_OK);
    CHECK(ratdrv_board_init(&b, &bcfg, &bus, &pwm, &imu, &adc, NULL) == RATDRV_OK);

    /* disarmed: nothing driven */
    f.fifo_frames = 8u;
    CHECK(ratdrv_board_output(&b, pulses, 0) == RATDRV_OK);
    CHECK(ratdrv_board_input(&b, &s) == RATDRV_OK && s.valid);
    CHECK(s.imu.n_frames == 8u);
    CHECK(fabsf(s.imu.acc[2] - 9.80665f) < 1e-4f);
    CHECK(fabsf(s.imu.gyro[0] - 100.0f / 16.4f * 0.0174532925f) < 1e-5f);
    CHECK(fabsf(s.foot[1] - 0x2000 * 2.048f / 32768.0f) < 1e-6f && s.foot_fresh == 0x0Fu);
    CHECK((f.pca[0x06 + 3] & 0x10u) != 0u);
    CHECK(f.oe_on == 0);

    /* armed: one burst, clamped, 0 = full-off; OE enables the outputs after it */
    CHECK(ratdrv_board_output(&b, pulses, 1) == RATDRV_OK);
    CHECK(f.oe_on == 1);
    CHECK(f.pca[0x06 + 2] == (368u & 0xFFu) && f.pca[0x06 + 3] == (368u >> 8));
    CHECK(f.pca[0x06 + 4 * 4 + 3] == 0x10u);
    CHECK(f.pca[0x06 + 4 * 7 + 2] == (ratdrv_pca9685_counts(&pwm, 2300u) & 0xFFu));
    CHECK(ratdrv_board_input(&b, &s) == RATDRV_OK && s.valid);

    /* a NACK storm: three bad ticks in a row -> safe, full-off */
    for (i = 0; i < 3; i++) {
        f.nack_left = 100;
        (void)ratdrv_board_output(&b, pulses, 1);
        rc = ratdrv_board_input(&b, &s);
        CHECK(rc == RATDRV_E_NACK && !s.valid);
        CHECK(b.safe == (i == 2));
    }
    CHECK(f.oe_on == 0); /* the bus is dead, the OE line is not */
    f.nack_left = 0;
    CHECK(b.reason == RATDRV_REASON_BAD_TICKS);
    CHECK(ratdrv_board_output(&b, pulses, 1) == RATDRV_OK);
    CHECK(f.pca[0xFD] == 0x10u); /* stays off while safe, even armed */
    CHECK(ratdrv_board_recover(&b) == RATDRV_E_NOT_READY); /* armed */
    CHECK(ratdrv_board_output(&b, pulses, 0) == RATDRV_OK);
    CHECK(ratdrv_board_recover(&b) == RATDRV_OK && !b.safe);

    /* the PCA9685 resets mid-run: detected, safe at once, refuses to drive */
    CHECK(ratdrv_board_output(&b, pulses, 1) == RATDRV_OK);
    fake_pca_power_on(&f);
    CHECK(ratdrv_board_output(&b, pulses, 1) == RATDRV_E_DEVICE_RESET);
    CHECK(b.safe && b.reason == RATDRV_REASON_PWM_RESET && !pwm.ready);
    CHECK(ratdrv_pca9685_write(&pwm, pulses) == RATDRV_E_NOT_READY);
    CHECK(f.pca[0x06 + 3] == 0x10u);

    /* wrong WHO_AM_I */
    f.mpu[0x75] = 0x71u;
    CHECK(ratdrv_mpu6050_init(&imu, &bus, NULL) == RATDRV_E_WHO_AM_I);
    CHECK(ratdrv_board_init(&b, &bcfg, &bus, &pwm, &imu, &adc, NULL) != RATDRV_OK);
    CHECK(b.safe && b.reason == RATDRV_REASON_PWM_INIT);
}

static int gpio_level[4];
static int gpio_read(void *ctx, uint16_t pin)
{
    (void)ctx;
    return gpio_level[pin & 3u];
}

static void test_gpio(void)
{
    ratdrv_gpio_feet_t g;
    ratdrv_gpio_feet_cfg_t c = {{0u, 1u, 2u, 3u}, 0x0Fu, 3u};
    int i;
    CHECK(ratdrv_gpio_feet_init(&g, gpio_read, NULL, &c) == RATDRV_OK);
    for (i = 0; i < 4; i++) {
        gpio_level[i] = 1; /* released (active low) */
    }
    gpio_level[0] = 0;
    CHECK(ratdrv_gpio_feet_read(&g) == RATDRV_OK && g.contacts == 0u);
    CHECK(ratdrv_gpio_feet_read(&g) == RATDRV_OK && g.contacts == 0u);
    CHECK(ratdrv_gpio_feet_read(&g) == RATDRV_OK && g.contacts == 1u);
    gpio_level[0] = 1; /* one bouncing tick does not release it */
    CHECK(ratdrv_gpio_feet_read(&g) == RATDRV_OK && g.contacts == 1u);
    gpio_level[0] = 0;
    CHECK(ratdrv_gpio_feet_read(&g) == RATDRV_OK && g.contacts == 1u);
    gpio_level[2] = -1;
    CHECK(ratdrv_gpio_feet_read(&g) == -1 && g.faults.count[1] == 1u);
}

int main(void)
{
    test_math();
    test_board();
    test_gpio();
    if (failures != 0) {
        printf("test_drivers: %d failures\n", failures);
        return 1;
    }
    printf("test_drivers: ok\n");
    return 0;
}
