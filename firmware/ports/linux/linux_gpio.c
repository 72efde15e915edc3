/* GPIO of the Linux port (linux_gpio.h). */
#define _GNU_SOURCE /* gpiod.h uses struct timespec */
#include "linux_gpio.h"

#include <string.h>

#include "ratdrv/ratdrv_i2c.h"

#define CONSUMER "rat-fw"

#ifdef RATFW_LINUX_GPIOD
#include <gpiod.h>

int linux_gpio_available(void)
{
    return 1;
}

int linux_gpio_open(linux_gpio_t *g, const char *chip, int oe_line, const int *feet)
{
    unsigned k;
    memset(g, 0, sizeof *g);
    g->chip = gpiod_chip_open(chip);
    if (g->chip == NULL) {
        return -1;
    }
    if (oe_line >= 0) {
        struct gpiod_line *l = gpiod_chip_get_line((struct gpiod_chip *)g->chip, (unsigned)oe_line);
        if (l == NULL || gpiod_line_request_output(l, CONSUMER, 1) != 0) { /* high: off */
            linux_gpio_close(g);
            return -1;
        }
        g->oe = l;
    }
    for (k = 0u; feet != NULL && k < 4u; k++) {
        struct gpiod_line *l = gpiod_chip_get_line((struct gpiod_chip *)g->chip, (unsigned)feet[k]);
        if (l == NULL || gpiod_line_request_input(l, CONSUMER) != 0) {
            linux_gpio_close(g);
            return -1;
        }
        g->feet[k] = l;
    }
    return 0;
}

void linux_gpio_close(linux_gpio_t *g)
{
    if (g->oe != NULL) {
        (void)gpiod_line_set_value((struct gpiod_line *)g->oe, 1); /* outputs off */
    }
    if (g->chip != NULL) {
        gpiod_chip_close((struct gpiod_chip *)g->chip); /* releases the lines */
    }
    memset(g, 0, sizeof *g);
}

int linux_gpio_oe(void *ctx, int enable)
{
    linux_gpio_t *g = (linux_gpio_t *)ctx;
    if (g->oe == NULL) {
        return RATDRV_OK;
    }
    return gpiod_line_set_value((struct gpiod_line *)g->oe, enable ? 0 : 1) == 0 ? RATDRV_OK
                                                                               : RATDRV_E_NACK;
}

int linux_gpio_foot(void *ctx, uint16_t pin)
{
    linux_gpio_t *g = (linux_gpio_t *)ctx;
    int v;
    if (pin >= 4u || g->feet[pin] == NULL) {
        return RATDRV_E_ARG;
    }
    v = gpiod_line_get_value((struct gpiod_line *)g->feet[pin]);
    return v < 0 ? RATDRV_E_NACK : v;
}
#else
int linux_gpio_available(void)
{
    return 0;
}

int linux_gpio_open(linux_gpio_t *g, const char *chip, int oe_line, const int *feet)
{
    (void)chip;
    (void)oe_line;
    (void)feet;
    memset(g, 0, sizeof *g);
    return -1;
}

void linux_gpio_close(linux_gpio_t *g)
{
    memset(g, 0, sizeof *g);
}

int linux_gpio_oe(void *ctx, int enable)
{
    (void)ctx;
    (void)enable;
    return RATDRV_E_NOT_READY;
}

int linux_gpio_foot(void *ctx, uint16_t pin)
{
    (void)ctx;
    (void)pin;
    return RATDRV_E_NOT_READY;
}
#endif
