/* PCA9685 16-channel 12-bit PWM driver (NXP PCA9685 datasheet rev. 4): the servo board.
 *
 * ratdrv_pca9685_init: optional software reset (general call 0x00, byte 0x06), all outputs
 * full-off (ALL_LED_OFF_H bit 4), prescale for the PWM rate (written while asleep: the chip
 * ignores PRE_SCALE otherwise), totem-pole outputs, auto-increment, wake, 500 us for the
 * oscillator, then MODE1 / MODE2 / PRE_SCALE read back. Each tick ratdrv_pca9685_write reads
 * MODE1 (a chip that reset reads SLEEP set and AI clear: the driver then refuses to drive
 * until it is initialised again) and writes every mapped channel in one auto-increment
 * burst. A pulse of 0 us is full-off for that channel. */
#ifndef RATDRV_PCA9685_H
#define RATDRV_PCA9685_H

#include "ratdrv/ratdrv_i2c.h"

#ifdef __cplusplus
extern "C" {
#endif

#define RATDRV_PCA9685_ADDR 0x40u
#define RATDRV_PCA9685_N_SERVOS 8u
#define RATDRV_PCA9685_N_CHANNELS 16u
#define RATDRV_PCA9685_OSC_HZ 25000000.0f /* internal oscillator (untrimmed) */
#define RATDRV_PCA9685_PWM_HZ 60.0f

/* registers and bits (datasheet section 7.3) */
#define RATDRV_PCA9685_MODE1 0x00u
#define RATDRV_PCA9685_MODE2 0x01u
#define RATDRV_PCA9685_LED0_ON_L 0x06u
#define RATDRV_PCA9685_ALL_LED_ON_L 0xFAu
#define RATDRV_PCA9685_ALL_LED_OFF_H 0xFDu
#define RATDRV_PCA9685_PRE_SCALE 0xFEu
#define RATDRV_PCA9685_MODE1_RESTART 0x80u
#define RATDRV_PCA9685_MODE1_AI 0x20u
#define RATDRV_PCA9685_MODE1_SLEEP 0x10u
#define RATDRV_PCA9685_MODE2_OUTDRV 0x04u
#define RATDRV_PCA9685_FULL 0x10u /* bit 4 of LEDn_ON_H / LEDn_OFF_H */

/** What the calibration gives the servo board (the caller fills it): servo k's output
 *  channel and the pulse range it may ever get (pulses outside are clamped). */
typedef struct ratdrv_pca9685_cal {
    uint8_t channel[RATDRV_PCA9685_N_SERVOS]; /**< PCA9685 output 0..15 of servo k, distinct */
    uint16_t min_us[RATDRV_PCA9685_N_SERVOS];
    uint16_t max_us[RATDRV_PCA9685_N_SERVOS];
} ratdrv_pca9685_cal_t;

typedef struct ratdrv_pca9685_cfg {
    float osc_hz;      /**< oscillator (0: the internal 25 MHz) */
    float pwm_hz;      /**< PWM rate (0: 60 Hz) */
    uint8_t addr;      /**< 7-bit address (0: 0x40) */
    uint8_t soft_reset; /**< 1: general-call software reset first (resets every PCA9685) */
} ratdrv_pca9685_cfg_t;

typedef struct ratdrv_pca9685 {
    ratdrv_i2c_t *bus;
    ratdrv_pca9685_cfg_t cfg;
    ratdrv_pca9685_cal_t cal;
    float us_per_count; /**< from the prescale actually written */
    uint8_t prescale;
    uint8_t mode1;      /**< what MODE1 must read back (RESTART masked) */
    uint8_t ready;      /**< 1: initialised and the last read-back matched */
    uint8_t first_ch;   /**< the burst's span of channels */
    uint8_t last_ch;
    uint8_t driving;    /**< 1: the last write drove at least one channel */
    uint32_t resets_detected;
    uint32_t writes;
    ratdrv_faults_t faults;
} ratdrv_pca9685_t;

void ratdrv_pca9685_cfg_default(ratdrv_pca9685_cfg_t *cfg);
/** The 60 Hz servo default: servo k on channel k, 700-2300 us. */
void ratdrv_pca9685_cal_default(ratdrv_pca9685_cal_t *cal);
/** prescale = round(osc / (4096 * pwm)) - 1, clamped to the chip's 3..255. */
uint8_t ratdrv_pca9685_prescale(float osc_hz, float pwm_hz);
/** Off count of a pulse (on count 0): round(us / us_per_count), 1..4095; 0 for 0 us. */
uint16_t ratdrv_pca9685_counts(const ratdrv_pca9685_t *dev, uint16_t pulse_us);
/** cfg and cal may be NULL (defaults). Returns RATDRV_OK or the fault; on failure the
 *  driver is not ready and refuses to drive. */
int ratdrv_pca9685_init(ratdrv_pca9685_t *dev, ratdrv_i2c_t *bus, const ratdrv_pca9685_cfg_t *cfg,
                        const ratdrv_pca9685_cal_t *cal);
/** The init sequence again with the same configuration (after a detected chip reset);
 *  keeps the fault counters. */
int ratdrv_pca9685_reinit(ratdrv_pca9685_t *dev);
/** One tick: MODE1 check, then servo k's pulse_us[k] (0 = full-off) in one burst. */
int ratdrv_pca9685_write(ratdrv_pca9685_t *dev, const uint16_t pulse_us[RATDRV_PCA9685_N_SERVOS]);
/** Every output full-off (ALL_LED_OFF_H), whether ready or not. */
int ratdrv_pca9685_all_off(ratdrv_pca9685_t *dev);
/** MODE1 read-back: RATDRV_E_DEVICE_RESET if the chip lost its configuration. */
int ratdrv_pca9685_check(ratdrv_pca9685_t *dev);

#ifdef __cplusplus
}
#endif
#endif
