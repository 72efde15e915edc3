/* ratboard.h - the board layer the ports with real drivers share: the servo board, the IMU
 * and the foot sensors of firmware/drivers behind the core's tick, on one I2C ops table.
 *
 * The core does not know about it (the PX4 model: the SITL replaces the drivers; here the
 * drivers replace the SITL's ideal samples). A port owns a ratboard_t, gives it a bus leaf
 * (Linux /dev/i2c-N or a socket to the device models, an MCU's I2C peripheral) and per
 * frame calls
 *
 *     ratfw_tick_begin(fw, &out);
 *     ratboard_output(&b, &out);       servo pulses, full-off unless out.enabled
 *     ratboard_input(&b, &sample);     IMU FIFO mean, foot sensors -> the core's sample
 *     ratfw_tick_end(fw, &sample);
 *
 * A tick whose drivers failed hands the core an invalid sample (NaN acceleration): the core
 * counts it and faults an armed robot after RATFW_SENSOR_FAULT_TICKS of them; after
 * cfg.max_bad_ticks bad ticks the board's own safe state switches every servo off whatever
 * the core says (ratdrv_board.h). ratboard_status() is what RAT_BOARD_STATUS reports.
 *
 * No sensor measures the trunk's velocity or orientation: vel is 0 and quat the identity
 * (the on-board estimator, RATFW_OBS_ESTIMATED, is what a robot observes with).
 * Caller-owned state, no malloc. */
#ifndef RATBOARD_H
#define RATBOARD_H

#include "ratdrv/ratdrv_board.h"
#include "ratfw/ratfw.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The foot sensors' amplifier: newtons per ADC volt (0.4 V per N, 5 N at 2.0 V, below the
 *  ADC's +-2.048 V range; docs/hardware.md). A port with other sensors sets cfg.foot_n_per_v. */
#define RATBOARD_FOOT_N_PER_V 2.5f
/** The port's contact bit without a foot calibration: force above this (N). `rat-hil
 *  calibrate --only feet` replaces it with a threshold per foot (RAT_CALIB_FEET_SET). */
#define RATBOARD_CONTACT_N 0.05f

typedef struct ratboard_cfg {
    uint8_t feet;          /**< enum ratdrv_feet_kind (default RATDRV_FEET_ADC) */
    uint8_t adc_variant;   /**< enum ratdrv_ads_variant (default RATDRV_ADS1115) */
    uint8_t adc_schedule;  /**< enum ratdrv_ads_schedule (default single shot) */
    uint8_t bus_recovery;  /**< 1: the board frees a stuck bus (default 1) */
    uint16_t max_bad_ticks; /**< 0: the board's default (15) */
    float foot_n_per_v;    /**< ADC volts -> N */
    float foot_v_zero;     /**< ADC volts at no load */
    float contact_n;       /**< the port's contact threshold (N) */
    ratdrv_pca9685_cfg_t pwm;
    ratdrv_pca9685_cal_t pwm_cal; /**< channel map and absolute pulse range */
    ratdrv_mpu6050_cfg_t imu;
    ratdrv_gpio_feet_cfg_t gpio;  /**< with feet == RATDRV_FEET_GPIO */
    ratdrv_gpio_read_fn gpio_read;
    void *gpio_ctx;
    ratdrv_output_enable_fn output_enable; /**< the PCA9685's OE line, NULL: not wired */
    void *oe_ctx;
} ratboard_cfg_t;

typedef struct ratboard {
    ratboard_cfg_t cfg;
    ratdrv_i2c_t *bus;
    ratdrv_pca9685_t pwm;
    ratdrv_mpu6050_t imu;
    ratdrv_ads1x15_t adc;
    ratdrv_gpio_feet_t gpio;
    ratdrv_board_t board;
    ratdrv_board_sample_t last; /**< the last tick's driver sample */
    int init_rc;                /**< what ratboard_init returned */
    uint32_t invalid;           /**< samples handed to the core as invalid */
    uint8_t was_safe;           /**< the safe state as ratboard_safe_changed last saw it */
} ratboard_t;

/** What RAT_BOARD_STATUS carries (firmware/protocol/rat_hil.xml). */
typedef struct ratboard_status {
    uint32_t board_ticks, bad_ticks, safe_entries, i2c_xfers, i2c_failed, fifo_overflows;
    uint32_t imu_frames;
    uint32_t faults[RATDRV_N_ERR - 1]; /**< faults[k - 1]: code -k, summed over the drivers */
    float pwm_hz, imu_rate_hz, imu_frames_per_tick;
    float foot_v[4], foot_force[4];
    uint8_t devices; /**< RATBOARD_DEV_* */
    uint8_t pwm_addr, imu_addr, adc_addr, who_am_i, pwm_prescale, adc_variant, feet_kind;
    uint8_t safe, reason, contacts;
    int8_t last_error;
} ratboard_status_t;

enum ratboard_dev {
    RATBOARD_DEV_PWM = 1,
    RATBOARD_DEV_IMU = 2,
    RATBOARD_DEV_ADC = 4,
    RATBOARD_DEV_GPIO = 8,
    RATBOARD_DEV_OE = 16
};

void ratboard_cfg_default(ratboard_cfg_t *cfg);
/** sizeof ratboard_t (which 0), ratboard_cfg_t (1), ratboard_status_t (2): for bindings. */
size_t ratboard_sizeof(int which);
/** Every device's init, then the board's. The outputs are full-off whatever happens; a
 *  device that did not come up leaves the board in its safe state with the reason.
 *  Returns RATDRV_OK or the first fault. */
int ratboard_init(ratboard_t *b, const ratboard_cfg_t *cfg, ratdrv_i2c_t *bus);
/** The tick's pulses (out->enabled 0: full-off). Returns RATDRV_OK or the servo board's fault. */
int ratboard_output(ratboard_t *b, const ratfw_servo_out_t *out);
/** The tick's sample for ratfw_tick_end; closes the board's tick. Returns 1 if valid (0: acc
 *  is NaN, the core counts an invalid sample). */
int ratboard_input(ratboard_t *b, ratfw_sensor_sample_t *s);
/** Leave the board's safe state (re-initialise the devices); only while the core is disarmed. */
int ratboard_recover(ratboard_t *b);
void ratboard_status(const ratboard_t *b, ratboard_status_t *st);
/** 1 once each time the board's safe state changed since the last call (report it at once). */
int ratboard_safe_changed(ratboard_t *b);

#ifdef __cplusplus
}
#endif
#endif /* RATBOARD_H */
