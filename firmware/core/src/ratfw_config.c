/*
 * ratfw_config.c - the configuration: defaults, what is valid, the part a host may change
 * (RAT_CONFIG_SET) and its read-back.
 */
#include <math.h>
#include <string.h>

#include "ratfw_internal.h"

static uint16_t watchdog_ticks_from_ms(uint32_t ms, float tick_hz)
{
    /* ceil(ms * tick_hz / 1000), with a little slack so that 250 ms at 60 Hz is 15, not 16 */
    float t = ceilf((float)ms * tick_hz / 1000.0f - 1e-3f);
    if (!(t >= 1.0f)) {
        return 1u;
    }
    if (t > 65535.0f) {
        return 65535u;
    }
    return (uint16_t)t;
}

static int runtime_config_valid(const ratfw_config_t *c)
{
    return c->n_step >= RATFW_N_STEP_MIN && c->n_step <= RATFW_N_STEP_MAX &&
           c->obs_mode <= (uint8_t)RATFW_OBS_ESTIMATED && c->lockstep <= 1u && c->telemetry <= 1u &&
           c->hil <= 1u;
}

/* A watchdog the link may set: the range, or 0 (off) in a debug build only. */
static int watchdog_settable(uint16_t ticks)
{
#ifdef RATFW_ALLOW_WATCHDOG_OFF
    if (ticks == 0u) {
        return 1;
    }
#endif
    return ticks >= RATFW_WATCHDOG_TICKS_MIN && ticks <= RATFW_WATCHDOG_TICKS_MAX;
}

int core_config_valid(const ratfw_config_t *c)
{
    return isfinite(c->tick_hz) && c->tick_hz >= 1.0f && c->tick_hz <= 10000.0f &&
           runtime_config_valid(c);
}

void ratfw_config_default(ratfw_config_t *cfg)
{
    memset(cfg, 0, sizeof *cfg);
    cfg->tick_hz = RATFW_TICK_HZ_DEFAULT;
    cfg->robot_id = 0u;
    cfg->n_step = (uint8_t)RATFW_N_STEP_DEFAULT;
    cfg->obs_mode = (uint8_t)RATFW_OBS_MEAN;
    cfg->lockstep = 0u;
    cfg->telemetry = 0u;
    cfg->hil = 0u;
    cfg->system_id = (uint8_t)RATFW_SYSTEM_ID_DEFAULT;
    cfg->component_id = (uint8_t)RATFW_COMPONENT_ID_DEFAULT;
    cfg->watchdog_ticks = watchdog_ticks_from_ms(RATFW_WATCHDOG_MS_DEFAULT, cfg->tick_hz);
}

/* The part of the configuration a host may change (RAT_CONFIG_SET) taken from src: a new
   host configuration, or the port's boot configuration when a session ends. */
void core_take_runtime_config(ratfw_t *fw, const ratfw_config_t *src)
{
    fw->cfg.n_step = src->n_step;
    fw->cfg.obs_mode = src->obs_mode;
    fw->cfg.lockstep = src->lockstep;
    fw->cfg.telemetry = src->telemetry;
    fw->cfg.hil = src->hil;
    fw->cfg.watchdog_ticks = src->watchdog_ticks;
    fw->cfg.arm_slew_us = src->arm_slew_us;
    ratfw_cluster_init(&fw->cluster, fw->cfg.obs_mode);
}

int ratfw_set_config(ratfw_t *fw, const ratfw_config_t *cfg)
{
    if (fw == NULL || cfg == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    if (!runtime_config_valid(cfg) || !watchdog_settable(cfg->watchdog_ticks)) {
        return (int)RATFW_RESULT_INVALID;
    }
    core_take_runtime_config(fw, cfg);
    return (int)RATFW_RESULT_ACCEPTED;
}

void ratfw_core_on_config_set(ratfw_t *fw, const ratfw_config_t *cfg)
{
    int r = ratfw_set_config(fw, cfg);
    core_send_ack(fw, 0u, (uint8_t)r);
    if (r == (int)RATFW_RESULT_ACCEPTED) {
        core_send_config(fw);
    }
}

const ratfw_config_t *ratfw_config(const ratfw_t *fw)
{
    return &fw->cfg;
}
