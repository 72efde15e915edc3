/* The fake chips (fake_chips.h). */
#include "fake_chips.h"

#include <string.h>

void fake_pca_power_on(fake_t *f)
{
    int ch;
    memset(f->pca, 0, sizeof f->pca);
    f->pca[0x00] = 0x11u;
    f->pca[0x01] = 0x04u;
    f->pca[0xFE] = 0x1Eu;
    for (ch = 0; ch < 16; ch++) {
        f->pca[0x06 + 4 * ch + 3] = 0x10u;
    }
}

void fake_power_on(fake_t *f)
{
    memset(f, 0, sizeof *f);
    fake_pca_power_on(f);
    f->mpu[0x75] = 0x68u;
    f->mpu[0x6B] = 0x40u;
}

int fake_xfer(void *ctx, uint8_t addr, const uint8_t *wr, size_t n_wr, uint8_t *rd,
              size_t n_rd)
{
    fake_t *f = (fake_t *)ctx;
    size_t i;
    f->xfers++;
    if (f->nack_left > 0) {
        f->nack_left--;
        return RATDRV_E_NACK;
    }
    if (addr == 0x00u) { /* general call: SWRST */
        if (n_wr == 1u && wr[0] == 0x06u) {
            fake_pca_power_on(f);
        }
        return RATDRV_OK;
    }
    if (addr == 0x40u) {
        uint8_t reg = n_wr > 0u ? wr[0] : 0u;
        int ai = (f->pca[0] & 0x20u) != 0u;
        for (i = 1; i < n_wr; i++) {
            if (reg == 0xFEu && (f->pca[0] & 0x10u) == 0u) {
                /* PRE_SCALE ignored while awake */
            } else {
                f->pca[reg] = wr[i];
            }
            if (ai) {
                reg = (uint8_t)(reg + 1u);
            }
        }
        for (i = 0; i < n_rd; i++) {
            rd[i] = f->pca[reg];
            if (ai) {
                reg = (uint8_t)(reg + 1u);
            }
        }
        return RATDRV_OK;
    }
    if (addr == 0x68u) {
        uint8_t reg = wr[0];
        for (i = 1; i < n_wr; i++, reg++) {
            if (reg == 0x6Bu && (wr[i] & 0x80u)) {
                memset(f->mpu, 0, sizeof f->mpu);
                f->mpu[0x6B] = 0x40u;
                f->mpu[0x75] = 0x68u;
            } else {
                f->mpu[reg & 0x7Fu] = wr[i];
            }
        }
        for (i = 0; i < n_rd; i++) {
            if (reg == 0x74u) { /* FIFO: frames of accel (1 g on z) and gyro (+100 LSB x) */
                static const uint8_t frame[12] = {0, 0, 0, 0, 0x08, 0x00, 0, 100, 0, 0, 0, 0};
                rd[i] = frame[i % 12u];
            } else if (reg == 0x72u || reg == 0x73u) {
                uint16_t n = (uint16_t)(f->fifo_frames * 12u);
                rd[i] = reg == 0x72u ? (uint8_t)(n >> 8) : (uint8_t)(n & 0xFFu);
                reg++;
            } else {
                rd[i] = f->mpu[reg & 0x7Fu];
                reg++;
            }
        }
        return RATDRV_OK;
    }
    if (addr == 0x48u) {
        if (n_wr >= 1u) {
            f->ads_ptr = wr[0] & 3u;
        }
        if (n_wr == 3u && f->ads_ptr == 1u) {
            f->ads_cfg = (uint16_t)((wr[1] << 8) | wr[2]);
            f->ads_cfg |= 0x8000u; /* conversions finish at once here */
            f->ads_conv = (uint16_t)(0x1000u * (((f->ads_cfg >> 12) & 3u) + 1u));
        }
        if (n_rd == 2u) {
            uint16_t v = f->ads_ptr == 1u ? f->ads_cfg : f->ads_conv;
            rd[0] = (uint8_t)(v >> 8);
            rd[1] = (uint8_t)(v & 0xFFu);
        }
        return RATDRV_OK;
    }
    return RATDRV_E_NACK;
}
