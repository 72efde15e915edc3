/*
 * ratfw_link.h - state of the MAVLink transport (MAVLink 2 over a byte stream).
 *
 * The core (ratfw.c) deals in logical messages only; this transport (ratfw_link_mavlink.c)
 * turns bytes into them and them into bytes, with the parser and packer that pymavlink's
 * mavgen generates from firmware/protocol/rat_hil.xml.  The CAN transport's state is
 * ratfw_link_can.h; ratfw_t holds the one in use (a union), the core reaches it through
 * the ops table of core/src/ratfw_link_api.h.
 *
 * mavlink_types.h is generated (copied by mavgen into the build tree); it holds only the
 * generic frame and parser types, no dialect.
 */
#ifndef RATFW_LINK_H
#define RATFW_LINK_H

#include <stdint.h>

#include "mavlink_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Largest frame on the wire (MAVLink 2, signed, 255 byte payload). */
#define RATFW_LINK_FRAME_MAX MAVLINK_MAX_PACKET_LEN

typedef struct ratfw_link {
    mavlink_message_t rx_work; /**< parser working buffer */
    mavlink_message_t rx_msg;  /**< last complete frame */
    mavlink_status_t rx_status;
    mavlink_status_t tx_status; /**< outgoing sequence numbers */
    mavlink_message_t tx_msg;   /**< packing scratch */
    uint8_t tx_frame[RATFW_LINK_FRAME_MAX];
    /* Resynchronisation: the raw bytes of the frame being parsed are kept, and when the frame
       turns out bad, every byte after its start byte is parsed again, so a good frame that
       began inside a bad one (garbage, a truncated frame) is not lost. */
    uint8_t cand[RATFW_LINK_FRAME_MAX];
    uint8_t requeue[RATFW_LINK_FRAME_MAX];
    uint16_t cand_len;
    uint16_t requeue_len;
    uint16_t requeue_pos;
    mavlink_signing_t signing;          /**< key and newest timestamp (MAVLink 2 signing) */
    mavlink_signing_streams_t streams;  /**< per-sender timestamps: replays are refused */
    uint8_t cand_age;  /**< frames (ratfw_tick_begin) since the candidate's start byte */
    uint8_t last_seq;  /**< sequence number of the last host frame */
    uint8_t have_seq;  /**< 1 once a host frame was seen */
} ratfw_link_t;

#ifdef __cplusplus
}
#endif
#endif /* RATFW_LINK_H */
