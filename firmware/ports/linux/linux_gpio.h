/* linux_gpio.h - GPIO lines through the GPIO character device (libgpiod 1.x), optional at
 * build time (RATFW_LINUX_GPIOD): the PCA9685's OE line and the GPIO foot switches. Without
 * libgpiod, linux_gpio_open fails and the port runs without them (ADC feet, OE not wired). */
#ifndef LINUX_GPIO_H
#define LINUX_GPIO_H

#include <stdint.h>

#define LINUX_GPIO_MAX_LINES 5u /* OE + four feet */

typedef struct linux_gpio {
    void *chip;
    void *oe;                       /**< the OE line (output, high = outputs off) */
    void *feet[4];                  /**< foot switch lines (inputs) */
} linux_gpio_t;

/** 1 if this build has libgpiod. */
int linux_gpio_available(void);
/** Open chip (e.g. /dev/gpiochip0) with the OE line oe_line (-1: none) and the foot lines
 *  (feet NULL: none); 0 on success, -1 otherwise. OE starts high (outputs off). */
int linux_gpio_open(linux_gpio_t *g, const char *chip, int oe_line, const int *feet);
void linux_gpio_close(linux_gpio_t *g);
/** ratdrv_output_enable_fn on the OE line (enable 1: OE low, outputs on). */
int linux_gpio_oe(void *ctx, int enable);
/** ratdrv_gpio_read_fn of foot pin 0..3: its level (0/1), or a negative ratdrv_err. */
int linux_gpio_foot(void *ctx, uint16_t pin);

#endif /* LINUX_GPIO_H */
