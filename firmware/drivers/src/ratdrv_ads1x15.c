/* ADS1015 / ADS1115 driver (ratdrv_ads1x15.h). */
#include "ratdrv/ratdrv_ads1x15.h"

#include <string.h>

#define MUX_SINGLE_AIN0 4u /* MUX 0b100..0b111: AINk against GND */
#define BUSY_POLLS 4u

/* samples per second of the DR field, per variant (datasheet tables) */
static const uint16_t ads1015_sps[8] = {128u, 250u, 490u, 920u, 1600u, 2400u, 3300u, 3300u};
static const uint16_t ads1115_sps[8] = {8u, 16u, 32u, 64u, 128u, 250u, 475u, 860u};
/* full-scale range in mV of the PGA field (0b101..0b111 are all +-0.256 V) */
static const uint16_t fsr_mv[8] = {6144u, 4096u, 2048u, 1024u, 512u, 256u, 256u, 256u};

void ratdrv_ads1x15_cfg_default(ratdrv_ads1x15_cfg_t *cfg, uint8_t variant)
{
    cfg->addr = RATDRV_ADS1X15_ADDR;
    cfg->variant = variant;
    cfg->schedule = RATDRV_ADS_SINGLE_SHOT;
    cfg->pga = 2u; /* +-2.048 V: the foot sensors' divider stays below 2 V */
    cfg->dr = variant == RATDRV_ADS1115 ? 7u : 6u; /* the fastest rate of each */
}

uint16_t ratdrv_ads1x15_config_word(const ratdrv_ads1x15_cfg_t *cfg, uint8_t ch)
{
    uint16_t w = (uint16_t)((uint16_t)(MUX_SINGLE_AIN0 + (ch & 3u)) << 12);
    w |= (uint16_t)((uint16_t)(cfg->pga & 7u) << 9);
    w |= (uint16_t)((uint16_t)(cfg->dr & 7u) << 5);
    w |= RATDRV_ADS1X15_COMP_OFF;
    if (cfg->schedule == RATDRV_ADS_SINGLE_SHOT) {
        w |= RATDRV_ADS1X15_OS | RATDRV_ADS1X15_MODE_SINGLE;
    }
    return w;
}

static int write_config(ratdrv_ads1x15_t *dev, uint16_t w)
{
    uint8_t b[2];
    b[0] = (uint8_t)(w >> 8);
    b[1] = (uint8_t)(w & 0xFFu);
    return ratdrv_i2c_write_reg(dev->bus, dev->cfg.addr, RATDRV_ADS1X15_REG_CONFIG, b, 2u);
}

static int read16(ratdrv_ads1x15_t *dev, uint8_t reg, uint16_t *v)
{
    uint8_t b[2];
    int rc = ratdrv_i2c_read_reg(dev->bus, dev->cfg.addr, reg, b, 2u);
    *v = (uint16_t)(((uint16_t)b[0] << 8) | b[1]);
    return rc;
}

static void store(ratdrv_ads1x15_t *dev, uint8_t ch, uint16_t raw)
{
    int16_t r = (int16_t)raw;
    /* the ADS1015's 12-bit result is left-justified: the same volts per 16-bit count */
    if (dev->cfg.variant == RATDRV_ADS1015) {
        r = (int16_t)(r / 16 * 16);
    }
    dev->raw[ch] = r;
    dev->volts[ch] = (float)r * dev->fsr_v / 32768.0f;
    dev->fresh |= (uint8_t)(1u << ch);
    dev->seen |= (uint8_t)(1u << ch);
}

int ratdrv_ads1x15_init(ratdrv_ads1x15_t *dev, ratdrv_i2c_t *bus, const ratdrv_ads1x15_cfg_t *cfg)
{
    uint16_t back, want;
    uint32_t sps;
    int rc;
    if (dev == NULL || bus == NULL || cfg == NULL || cfg->variant > RATDRV_ADS1115 ||
        cfg->schedule > RATDRV_ADS_CONTINUOUS || cfg->pga > 7u || cfg->dr > 7u) {
        return RATDRV_E_ARG;
    }
    memset(dev, 0, sizeof *dev);
    dev->bus = bus;
    dev->cfg = *cfg;
    if (dev->cfg.addr == 0u) {
        dev->cfg.addr = RATDRV_ADS1X15_ADDR;
    }
    dev->fsr_v = (float)fsr_mv[cfg->pga] / 1000.0f;
    sps = cfg->variant == RATDRV_ADS1115 ? ads1115_sps[cfg->dr] : ads1015_sps[cfg->dr];
    /* one conversion: 1/DR, the data rate being within +-10 %; + 10 us of wake-up */
    dev->conv_us = 1100000u / sps + 10u;
    /* config without a conversion: CONTINUOUS starts converting AIN0 here */
    want = ratdrv_ads1x15_config_word(&dev->cfg, 0u);
    if ((rc = write_config(dev, (uint16_t)(want & (uint16_t)~RATDRV_ADS1X15_OS))) != RATDRV_OK) {
        return ratdrv_fault(&dev->faults, rc);
    }
    if ((rc = read16(dev, RATDRV_ADS1X15_REG_CONFIG, &back)) != RATDRV_OK) {
        return ratdrv_fault(&dev->faults, rc);
    }
    /* OS reads 1 when idle (single shot) and is not part of the setting */
    if ((back & 0x7FFFu) != (want & 0x7FFFu)) {
        return ratdrv_fault(&dev->faults, RATDRV_E_VERIFY);
    }
    dev->next_ch = 0u;
    dev->ready = 1u;
    return RATDRV_OK;
}

static int convert_one(ratdrv_ads1x15_t *dev, uint8_t ch)
{
    uint16_t v;
    uint32_t i;
    int rc;
    if ((rc = write_config(dev, ratdrv_ads1x15_config_word(&dev->cfg, ch))) != RATDRV_OK) {
        return rc;
    }
    for (i = 0;; i++) {
        ratdrv_delay(dev->bus, i == 0u ? dev->conv_us : dev->conv_us / 4u + 1u);
        if ((rc = read16(dev, RATDRV_ADS1X15_REG_CONFIG, &v)) != RATDRV_OK) {
            return rc;
        }
        if ((v & RATDRV_ADS1X15_OS) != 0u) {
            break; /* OS reads 1: no conversion in progress */
        }
        if (i + 1u >= BUSY_POLLS) {
            return RATDRV_E_TIMEOUT;
        }
    }
    if ((rc = read16(dev, RATDRV_ADS1X15_REG_CONVERSION, &v)) != RATDRV_OK) {
        return rc;
    }
    store(dev, ch, v);
    return RATDRV_OK;
}

int ratdrv_ads1x15_read(ratdrv_ads1x15_t *dev)
{
    uint16_t v;
    uint8_t ch;
    int rc;
    if (dev == NULL) {
        return RATDRV_E_ARG;
    }
    dev->fresh = 0u;
    if (!dev->ready) {
        return ratdrv_fault(&dev->faults, RATDRV_E_NOT_READY);
    }
    if (dev->cfg.schedule == RATDRV_ADS_SINGLE_SHOT) {
        for (ch = 0; ch < RATDRV_ADS1X15_N_CH; ch++) {
            if ((rc = convert_one(dev, ch)) != RATDRV_OK) {
                return ratdrv_fault(&dev->faults, rc);
            }
        }
        return RATDRV_OK;
    }
    /* continuous: the channel selected last tick has converted many times since */
    if ((rc = read16(dev, RATDRV_ADS1X15_REG_CONVERSION, &v)) != RATDRV_OK) {
        return ratdrv_fault(&dev->faults, rc);
    }
    store(dev, dev->next_ch, v);
    dev->next_ch = (uint8_t)((dev->next_ch + 1u) % RATDRV_ADS1X15_N_CH);
    if ((rc = write_config(dev, ratdrv_ads1x15_config_word(&dev->cfg, dev->next_ch))) != RATDRV_OK) {
        return ratdrv_fault(&dev->faults, rc);
    }
    return RATDRV_OK;
}
