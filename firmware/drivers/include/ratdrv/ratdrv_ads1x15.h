/* ADS1015 / ADS1115 four-channel ADC driver (TI SBAS473 / SBAS444): the foot-sole sensors,
 * AIN0..AIN3 single-ended against GND (feet FL, FR, RL, RR).
 *
 * Two schedules:
 *  - RATDRV_ADS_SINGLE_SHOT: every tick each channel is converted in turn: config write with
 *    OS = 1 (start), a wait of one conversion (1/DR plus the datasheet's 10 % rate tolerance),
 *    the OS bit polled until the conversion is done, the conversion register read. Every
 *    foot is fresh each tick; the waits (4 x 0.34 ms at 3300 SPS on the ADS1015, 4 x 1.3 ms
 *    at 860 SPS on the ADS1115) are the tick's cost.
 *  - RATDRV_ADS_CONTINUOUS: no waits; each tick reads the one channel converting since the
 *    last tick, then switches the MUX to the next channel. Each foot is refreshed every
 *    fourth tick (67 ms at 60 Hz). */
#ifndef RATDRV_ADS1X15_H
#define RATDRV_ADS1X15_H

#include "ratdrv/ratdrv_i2c.h"

#ifdef __cplusplus
extern "C" {
#endif

#define RATDRV_ADS1X15_ADDR 0x48u
#define RATDRV_ADS1X15_N_CH 4u
#define RATDRV_ADS1X15_REG_CONVERSION 0x00u
#define RATDRV_ADS1X15_REG_CONFIG 0x01u
#define RATDRV_ADS1X15_OS 0x8000u
#define RATDRV_ADS1X15_MODE_SINGLE 0x0100u
#define RATDRV_ADS1X15_COMP_OFF 0x0003u

enum ratdrv_ads_variant { RATDRV_ADS1015 = 0, RATDRV_ADS1115 = 1 };
enum ratdrv_ads_schedule { RATDRV_ADS_SINGLE_SHOT = 0, RATDRV_ADS_CONTINUOUS = 1 };

typedef struct ratdrv_ads1x15_cfg {
    uint8_t addr;     /**< 0: 0x48 */
    uint8_t variant;  /**< enum ratdrv_ads_variant */
    uint8_t schedule; /**< enum ratdrv_ads_schedule */
    uint8_t pga;      /**< config bits 11:9 (2: +-2.048 V) */
    uint8_t dr;       /**< config bits 7:5 (ADS1015 6: 3300 SPS; ADS1115 7: 860 SPS) */
} ratdrv_ads1x15_cfg_t;

typedef struct ratdrv_ads1x15 {
    ratdrv_i2c_t *bus;
    ratdrv_ads1x15_cfg_t cfg;
    uint8_t ready;
    uint8_t next_ch;          /**< CONTINUOUS: the channel converting now */
    uint8_t fresh;            /**< bit k: volts[k] was read in the last tick */
    uint8_t seen;             /**< bit k: volts[k] has ever been read */
    int16_t raw[RATDRV_ADS1X15_N_CH]; /**< the conversion register as read */
    float volts[RATDRV_ADS1X15_N_CH];
    float fsr_v;              /**< full scale of the PGA setting */
    uint32_t conv_us;         /**< the wait for one conversion */
    ratdrv_faults_t faults;
} ratdrv_ads1x15_t;

void ratdrv_ads1x15_cfg_default(ratdrv_ads1x15_cfg_t *cfg, uint8_t variant);
/** The config register for a conversion of channel ch (single-shot: with OS set). */
uint16_t ratdrv_ads1x15_config_word(const ratdrv_ads1x15_cfg_t *cfg, uint8_t ch);
int ratdrv_ads1x15_init(ratdrv_ads1x15_t *dev, ratdrv_i2c_t *bus, const ratdrv_ads1x15_cfg_t *cfg);
/** One tick (see the schedules above). RATDRV_OK: dev->volts / dev->fresh updated. */
int ratdrv_ads1x15_read(ratdrv_ads1x15_t *dev);

#ifdef __cplusplus
}
#endif
#endif
