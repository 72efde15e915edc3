/*
 * ratfw_init.c - ratfw_init: the core with its default transport, MAVLink. A file of its
 * own so that a core without that transport (ratfw_core_nolink, a CAN-only image) does
 * not reference its ops table; the transport only exports the table.
 */
#include "ratfw_internal.h"

int ratfw_init(ratfw_t *fw, const ratfw_config_t *cfg)
{
    return ratfw_init_link(fw, cfg, &ratfw_link_mavlink);
}
