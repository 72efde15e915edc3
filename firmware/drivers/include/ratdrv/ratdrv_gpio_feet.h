/* Foot switches on GPIO inputs, debounced: the alternative to the ADC's pressure sensors.
 *
 * A pin is read once per tick through the caller's ops callback (Linux: the GPIO character
 * device; an MCU: its port register). Debouncing is an integrator per foot: it counts up on
 * a pressed read and down on a released one within 0..n_debounce, and the contact flips only
 * at the ends, so a bounce shorter than n_debounce ticks never shows. */
#ifndef RATDRV_GPIO_FEET_H
#define RATDRV_GPIO_FEET_H

#include "ratdrv/ratdrv_i2c.h"

#ifdef __cplusplus
extern "C" {
#endif

#define RATDRV_GPIO_N_FEET 4u

/** Level of pin (0 or 1), or a negative ratdrv_err. */
typedef int (*ratdrv_gpio_read_fn)(void *ctx, uint16_t pin);

typedef struct ratdrv_gpio_feet_cfg {
    uint16_t pin[RATDRV_GPIO_N_FEET]; /**< the line of foot k (FL, FR, RL, RR) */
    uint8_t active_low;                /**< bit k: foot k is pressed at level 0 (pull-up) */
    uint8_t n_debounce;                /**< ticks to accept a change (1: none; 0: 2) */
} ratdrv_gpio_feet_cfg_t;

typedef struct ratdrv_gpio_feet {
    ratdrv_gpio_read_fn read;
    void *ctx;
    ratdrv_gpio_feet_cfg_t cfg;
    uint8_t integ[RATDRV_GPIO_N_FEET];
    uint8_t contacts; /**< bit k: foot k in contact (debounced) */
    ratdrv_faults_t faults;
} ratdrv_gpio_feet_t;

int ratdrv_gpio_feet_init(ratdrv_gpio_feet_t *dev, ratdrv_gpio_read_fn read, void *ctx,
                          const ratdrv_gpio_feet_cfg_t *cfg);
/** One tick: reads the four pins, updates dev->contacts. */
int ratdrv_gpio_feet_read(ratdrv_gpio_feet_t *dev);

#ifdef __cplusplus
}
#endif
#endif
