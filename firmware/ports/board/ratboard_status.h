/* ratboard_status.h - RAT_BOARD_STATUS as a MAVLink 2 frame (the generated dialect code), for
 * a port that writes its host link itself (the Linux port; firmware/protocol/rat_hil.xml). */
#ifndef RATBOARD_STATUS_H
#define RATBOARD_STATUS_H

#include <stddef.h>
#include <stdint.h>

#include "ratboard.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The board's component of the firmware's system (the core is component 1). */
#define RATBOARD_COMPONENT_ID 2u
/** Frame cap the caller's buffer needs (MAVLINK_MAX_PACKET_LEN). */
#define RATBOARD_STATUS_FRAME_MAX 280u

/** Pack the status into buf (cap >= RATBOARD_STATUS_FRAME_MAX); returns its length (0: cap too
 *  small). seq is the port's own sequence counter of component 2 (incremented). */
size_t ratboard_status_frame(const ratboard_t *b, uint32_t tick, uint8_t system_id, uint8_t *seq,
                             uint8_t *buf, size_t cap);

#ifdef __cplusplus
}
#endif
#endif /* RATBOARD_STATUS_H */
