/* The bus interface's helpers (ratdrv_i2c.h). */
#include "ratdrv/ratdrv_i2c.h"

#include <string.h>

#define RATDRV_MAX_REG_WRITE 32u

int ratdrv_i2c_transfer(ratdrv_i2c_t *bus, uint8_t addr, const uint8_t *wr, size_t n_wr,
                        uint8_t *rd, size_t n_rd)
{
    int rc;
    if (bus == NULL || bus->xfer == NULL || addr > 0x7Fu || (n_wr == 0u && n_rd == 0u) ||
        (n_wr > 0u && wr == NULL) || (n_rd > 0u && rd == NULL)) {
        return RATDRV_E_ARG;
    }
    bus->n_xfers++;
    /* one address byte per segment: the repeated start re-sends it */
    bus->n_bytes += (uint32_t)(n_wr + n_rd) + (n_wr > 0u ? 1u : 0u) + (n_rd > 0u ? 1u : 0u);
    rc = bus->xfer(bus->ctx, addr, wr, n_wr, rd, n_rd);
    if (rc != RATDRV_OK) {
        bus->n_failed++;
        /* a leaf may only report bus faults; anything else is a NACK */
        if (rc != RATDRV_E_TIMEOUT && rc != RATDRV_E_BUS_STUCK) {
            rc = RATDRV_E_NACK;
        }
    }
    return rc;
}

int ratdrv_i2c_write_reg(ratdrv_i2c_t *bus, uint8_t addr, uint8_t reg, const uint8_t *data,
                         size_t n)
{
    uint8_t buf[1u + RATDRV_MAX_REG_WRITE];
    if (n > RATDRV_MAX_REG_WRITE || (n > 0u && data == NULL)) {
        return RATDRV_E_ARG;
    }
    buf[0] = reg;
    if (n > 0u) {
        memcpy(&buf[1], data, n);
    }
    return ratdrv_i2c_transfer(bus, addr, buf, n + 1u, NULL, 0u);
}

int ratdrv_i2c_read_reg(ratdrv_i2c_t *bus, uint8_t addr, uint8_t reg, uint8_t *data, size_t n)
{
    return ratdrv_i2c_transfer(bus, addr, &reg, 1u, data, n);
}

void ratdrv_delay(ratdrv_i2c_t *bus, uint32_t us)
{
    if (bus != NULL && bus->delay_us != NULL) {
        bus->delay_us(bus->ctx, us);
    }
}

int ratdrv_fault(ratdrv_faults_t *f, int err)
{
    if (f != NULL && err < 0 && err > -RATDRV_N_ERR) {
        f->count[-err]++;
        f->last = (int8_t)err;
    }
    return err;
}
