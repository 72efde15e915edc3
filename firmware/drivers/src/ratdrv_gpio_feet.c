/* Debounced GPIO foot switches (ratdrv_gpio_feet.h). */
#include "ratdrv/ratdrv_gpio_feet.h"

#include <string.h>

int ratdrv_gpio_feet_init(ratdrv_gpio_feet_t *dev, ratdrv_gpio_read_fn read, void *ctx,
                          const ratdrv_gpio_feet_cfg_t *cfg)
{
    if (dev == NULL || read == NULL || cfg == NULL) {
        return RATDRV_E_ARG;
    }
    memset(dev, 0, sizeof *dev);
    dev->read = read;
    dev->ctx = ctx;
    dev->cfg = *cfg;
    if (dev->cfg.n_debounce == 0u) {
        dev->cfg.n_debounce = 2u;
    }
    return RATDRV_OK;
}

int ratdrv_gpio_feet_read(ratdrv_gpio_feet_t *dev)
{
    uint8_t k;
    int worst = RATDRV_OK;
    if (dev == NULL) {
        return RATDRV_E_ARG;
    }
    for (k = 0; k < RATDRV_GPIO_N_FEET; k++) {
        const uint8_t bit = (uint8_t)(1u << k);
        int level = dev->read(dev->ctx, dev->cfg.pin[k]);
        int pressed;
        if (level < 0) {
            worst = ratdrv_fault(&dev->faults, level); /* this foot keeps its state */
            continue;
        }
        pressed = (level != 0) != ((dev->cfg.active_low & bit) != 0u);
        if (pressed && dev->integ[k] < dev->cfg.n_debounce) {
            dev->integ[k]++;
        } else if (!pressed && dev->integ[k] > 0u) {
            dev->integ[k]--;
        }
        if (dev->integ[k] >= dev->cfg.n_debounce) {
            dev->contacts |= bit;
        } else if (dev->integ[k] == 0u) {
            dev->contacts &= (uint8_t)~bit;
        }
    }
    return worst;
}
