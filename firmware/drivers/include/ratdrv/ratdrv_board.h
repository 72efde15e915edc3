/* The board: the servo board, the IMU and the foot sensors as one, for the firmware core.
 *
 * Per tick the core calls ratdrv_board_output (the pulses, or full-off when not armed) and
 * then ratdrv_board_input (the sample, with a valid flag), which closes the tick: a tick with
 * any driver fault is bad; after cfg.max_bad_ticks bad ticks in a row, or at once on a
 * servo-board reset or a failed init, the board is in its safe state: every servo full-off,
 * latched with a reason code until ratdrv_board_recover succeeds (re-initialises everything;
 * only while disarmed). Nothing is driven before the core arms. With cfg.output_enable (the
 * PCA9685's OE pin on a GPIO) the outputs are also switched off by that line, which works
 * when the bus does not: a NACK storm or a stuck bus cannot keep the servos driven. */
#ifndef RATDRV_BOARD_H
#define RATDRV_BOARD_H

#include "ratdrv/ratdrv_ads1x15.h"
#include "ratdrv/ratdrv_gpio_feet.h"
#include "ratdrv/ratdrv_mpu6050.h"
#include "ratdrv/ratdrv_pca9685.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Why the board is in its safe state. */
enum ratdrv_board_reason {
    RATDRV_REASON_NONE = 0,
    RATDRV_REASON_PWM_INIT = 1,   /**< the servo board failed its init */
    RATDRV_REASON_IMU_INIT = 2,   /**< the IMU failed its init (e.g. wrong WHO_AM_I) */
    RATDRV_REASON_FEET_INIT = 3,  /**< the ADC failed its init */
    RATDRV_REASON_PWM_RESET = 4,  /**< the servo board reset while running */
    RATDRV_REASON_BAD_TICKS = 5   /**< max_bad_ticks bad ticks in a row (see last_error) */
};

enum ratdrv_feet_kind { RATDRV_FEET_NONE = 0, RATDRV_FEET_ADC = 1, RATDRV_FEET_GPIO = 2 };

/** Drive the PCA9685's OE pin (active low) through a GPIO: enable 1 = outputs on (OE low),
 *  0 = outputs off (OE high). Returns RATDRV_OK or a negative ratdrv_err. */
typedef int (*ratdrv_output_enable_fn)(void *ctx, int enable);

typedef struct ratdrv_board_cfg {
    uint16_t max_bad_ticks;   /**< bad ticks in a row before the safe state (0: 15, 250 ms) */
    uint8_t feet;             /**< enum ratdrv_feet_kind */
    uint8_t bus_recovery;     /**< 1: call bus->recover when the bus is stuck */
    /** optional (NULL: OE not wired): the only way to stop the servos when the bus is dead;
     *  outputs are enabled only while armed and not safe */
    ratdrv_output_enable_fn output_enable;
    void *oe_ctx;
} ratdrv_board_cfg_t;

typedef struct ratdrv_board_sample {
    ratdrv_imu_sample_t imu;
    float foot[4];      /**< ADC: volts (stale ones kept); GPIO: 1.0 pressed / 0.0 */
    uint8_t contacts;   /**< GPIO: debounced contact bits (ADC: 0, the core thresholds) */
    uint8_t foot_fresh; /**< bit k: foot[k] read this tick */
    uint8_t valid;      /**< 1: the IMU part is this tick's and every driver was fine */
} ratdrv_board_sample_t;

typedef struct ratdrv_board {
    ratdrv_board_cfg_t cfg;
    ratdrv_i2c_t *bus;
    ratdrv_pca9685_t *pwm;
    ratdrv_mpu6050_t *imu;
    ratdrv_ads1x15_t *adc;       /**< with feet == RATDRV_FEET_ADC */
    ratdrv_gpio_feet_t *gpio;    /**< with feet == RATDRV_FEET_GPIO */
    uint8_t safe;                /**< 1: safe state (latched) */
    uint8_t reason;              /**< enum ratdrv_board_reason */
    int8_t last_error;           /**< the last fault of any driver */
    uint8_t tick_bad;            /**< this tick saw a fault (output or input) */
    uint8_t armed;               /**< what the last output was told */
    uint8_t oe_on;               /**< the OE line enables the outputs (as last driven) */
    uint16_t bad_ticks;          /**< in a row */
    uint32_t ticks, bad_ticks_total, safe_entries, bus_recoveries;
} ratdrv_board_t;

/** The board over devices the caller initialised (ratdrv_pca9685_init, ratdrv_mpu6050_init,
 *  ratdrv_ads1x15_init or ratdrv_gpio_feet_init; pwm and imu required, all on bus). A device
 *  that is not ready puts the board in its safe state with the reason (returned: its last
 *  fault); RATDRV_OK otherwise. Outputs are full-off. */
int ratdrv_board_init(ratdrv_board_t *b, const ratdrv_board_cfg_t *cfg, ratdrv_i2c_t *bus,
                      ratdrv_pca9685_t *pwm, ratdrv_mpu6050_t *imu, ratdrv_ads1x15_t *adc,
                      ratdrv_gpio_feet_t *gpio);
/** The tick's pulses (servo k, 0 = off). Not armed or safe: full-off (written once on the
 *  change, then only the MODE1 check). Returns the servo board's fault or RATDRV_OK. */
int ratdrv_board_output(ratdrv_board_t *b, const uint16_t pulse_us[RATDRV_PCA9685_N_SERVOS],
                        int armed);
/** The tick's sample; closes the tick (bad-tick count, safe state). Returns RATDRV_OK or
 *  the tick's first fault; out->valid says whether the core may use the sample. */
int ratdrv_board_input(ratdrv_board_t *b, ratdrv_board_sample_t *out);
/** Leave the safe state: re-initialise every device (refused while armed). RATDRV_OK when
 *  all came up; otherwise the board stays safe with the new reason. */
int ratdrv_board_recover(ratdrv_board_t *b);

#ifdef __cplusplus
}
#endif
#endif
