/*
 * ratfw_link_can.h - state of the CAN transport (ratfw_link_can.c, docs/can.md).
 *
 * Between the core and a port a CAN frame is a 13-byte record: identifier u32 LE (bit 31
 * extended, bit 30 error frame, bit 29 remote frame), dlc u8, data[8] zero padded. The
 * port's CAN RX interrupt turns each received frame into a record for ratfw_rx(); the TX
 * ring (ratfw_tx_pop) holds records, one per frame to send.  Nothing generated is needed
 * here: the frames' layouts are cantools' code from firmware/protocol/rat_hil.dbc, used
 * inside ratfw_link_can.c only.
 */
#ifndef RATFW_LINK_CAN_H
#define RATFW_LINK_CAN_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Bytes of one frame record. */
#define RATFW_CAN_RECORD_LEN 13u
#define RATFW_CAN_ID_EXTENDED (1ul << 31)
#define RATFW_CAN_ID_ERROR (1ul << 30)
#define RATFW_CAN_ID_REMOTE (1ul << 29)
/** Segments of the longest host message (RAT_CALIB_IMU_SET). */
#define RATFW_CAN_RX_SEGMENTS 7u
/** Segments of the longest firmware message (RAT_AUTO_ACTION). */
#define RATFW_CAN_TX_SEGMENTS 18u

typedef struct ratfw_link_can {
    uint8_t rec[RATFW_CAN_RECORD_LEN]; /**< a record split over ratfw_rx calls */
    uint8_t rec_len;
    /* the host message being assembled, its segments' data zero padded (the MAC covers
       them as sent) */
    uint8_t seg[RATFW_CAN_RX_SEGMENTS][8];
    uint8_t dlc[RATFW_CAN_RX_SEGMENTS]; /**< their DLCs */
    uint16_t first_id; /**< identifier of its segment 0 */
    uint8_t n_have;    /**< segments received, 0: none */
    uint8_t n_total;   /**< segments of the message */
    uint8_t age;       /**< frames (ratfw_tick_begin) since its segment 0 */
    uint8_t waiting;   /**< complete, waiting for its RAT_AUTH (paired) */
    uint32_t newest;   /**< newest RAT_AUTH counter accepted */
    /** one message's records, and its RAT_FW_AUTH when paired */
    uint8_t tx[(RATFW_CAN_TX_SEGMENTS + 1u) * RATFW_CAN_RECORD_LEN];
} ratfw_link_can_t;

#ifdef __cplusplus
}
#endif
#endif /* RATFW_LINK_CAN_H */
