/*
 * ratfw_port_calib.h - the calibration record the Cortex-M port keeps in flash
 * (board_load_calibration / board_store_calibration, ratfw_port.h), and when main.c stores it.
 * Uses the core's public API only (ratfw_calibration, ratfw_set_calibration, ...), so it
 * builds for the host too (firmware/tests/test_port_calib.c).
 *
 * Record, little-endian, no padding (not a struct dump: the layout is the same whatever the
 * compiler does with ratfw_servo_cal_t):
 *
 *   off  size  field
 *     0     4  magic 0x43544152 ("RATC" in flash order)
 *     4     2  version (RATFW_PORT_CALIB_VERSION)
 *     6     2  length: payload bytes that follow
 *     8   168  servo table, 8 x 21 bytes, the bytes ratfw_servo_cal_hash covers: centre_us,
 *              us_per_rad, min_rad, max_rad (float32), min_us, max_us (uint16), direction (int8)
 *   176    52  IMU calibration, 13 float32: gyro_bias[3], acc_offset[3], acc_scale[3],
 *              mounting[4] (the bytes ratfw_imu_cal_hash covers)
 *   228    16  foot thresholds, 4 float32 FL, FR, RL, RR; "none" as the NaN 0x7FC00000 (the
 *              bytes ratfw_foot_cal_hash covers). Versions 2 and 3.
 *   244   480  the estimator's leg table, 120 float32 in the order leg, axis, term (the bytes
 *              ratfw_est_legs_hash covers). Versions 3 and 4.
 *   724     9  the estimator's servo model: speed_rad_s, joint_tau_s (float32), latency_ticks
 *              (uint8) (the bytes ratfw_est_servo_model_hash covers). Version 4 only.
 *   733     4  CRC-32 (IEEE 802.3, the zlib one) of bytes 0 .. 8 + length - 1 (version 1: at
 *              228, version 2: at 244, version 3: at 724)
 *
 * Versions: 1 (length 220, no foot section: the CRC at 228, 232 bytes), 2 (length 236, 248
 * bytes), 3 (length 716, 728 bytes) and 4 (length 725, 737 bytes). Written: version 4. An
 * older record (a previous firmware's) loads with the tables it lacks at their default (feet
 * all NaN, the generated leg table and servo model), so a firmware update keeps the servo,
 * IMU and foot calibration and the leg table.
 * Applied all or nothing: a value the core refuses in any table leaves all five at default.
 *
 * A torn write or a foreign page fails the magic, length or CRC check; a record from a newer
 * firmware (a version this one does not know) is refused whole.
 *
 * Adding a table: append its section after the last one, bump RATFW_PORT_CALIB_VERSION and
 * RATFW_PORT_CALIB_MAX_LEN by its size, and let ratfw_port_calib_unpack accept the older
 * (version, length) pairs too, with the new table at its default. The sections never move, so
 * older offsets stay valid. The store trigger (ratfw_port_calib_poll) then compares the new
 * table's hash too.
 */
#ifndef RATFW_PORT_CALIB_H
#define RATFW_PORT_CALIB_H

#include <stddef.h>
#include <stdint.h>

#include "ratfw/ratfw.h"

#define RATFW_PORT_CALIB_MAGIC 0x43544152u
#define RATFW_PORT_CALIB_VERSION 4u /**< written; 1, 2 and 3 are still read */
#define RATFW_PORT_CALIB_HEADER_LEN 8u
#define RATFW_PORT_CALIB_SERVO_LEN 21u /**< bytes per servo */
#define RATFW_PORT_CALIB_IMU_LEN 52u
#define RATFW_PORT_CALIB_FEET_LEN (RATFW_N_FEET * 4u)
#define RATFW_PORT_CALIB_PAYLOAD_V1 (RATFW_N_SERVOS * RATFW_PORT_CALIB_SERVO_LEN + \
                                     RATFW_PORT_CALIB_IMU_LEN)
#define RATFW_PORT_CALIB_PAYLOAD_V2 (RATFW_PORT_CALIB_PAYLOAD_V1 + RATFW_PORT_CALIB_FEET_LEN)
#define RATFW_PORT_CALIB_LEGS_LEN (RATFW_EST_LEG_ROWS * RATFW_EST_LEG_TERMS * 4u)
#define RATFW_PORT_CALIB_PAYLOAD_V3 (RATFW_PORT_CALIB_PAYLOAD_V2 + RATFW_PORT_CALIB_LEGS_LEN)
#define RATFW_PORT_CALIB_SERVO_MODEL_LEN 9u
#define RATFW_PORT_CALIB_PAYLOAD_V4 (RATFW_PORT_CALIB_PAYLOAD_V3 + RATFW_PORT_CALIB_SERVO_MODEL_LEN)
/** The largest record this firmware writes or reads: the flash area a board reserves. */
#define RATFW_PORT_CALIB_MAX_LEN (RATFW_PORT_CALIB_HEADER_LEN + RATFW_PORT_CALIB_PAYLOAD_V4 + 4u)

/** Frames the calibration must stay unchanged (and the firmware DISARMED) before it is
 *  stored: an upload is 8 RAT_CALIB_SET, a RAT_CALIB_IMU_SET, a RAT_CALIB_FEET_SET, 12
 *  RAT_EST_LEGS_SET and a RAT_EST_SERVO_SET, one flash erase for all. */
#ifndef RATFW_PORT_CALIB_SETTLE_FRAMES
#define RATFW_PORT_CALIB_SETTLE_FRAMES 30u
#endif

/** What loading a record did (ratfw_port_stats_t.calib_load). */
enum ratfw_port_calib_result {
    RATFW_PORT_CALIB_LOADED = 0,      /**< applied */
    RATFW_PORT_CALIB_NONE = 1,        /**< nothing stored (board_load_calibration: 0 bytes) */
    RATFW_PORT_CALIB_BAD_MAGIC = 2,   /**< not a calibration record (erased or foreign page) */
    RATFW_PORT_CALIB_BAD_LENGTH = 3,  /**< truncated, or a length field past the data */
    RATFW_PORT_CALIB_BAD_CRC = 4,     /**< torn write or flipped bits */
    RATFW_PORT_CALIB_BAD_VERSION = 5, /**< a version (or its length) this firmware does not know */
    RATFW_PORT_CALIB_REFUSED = 6      /**< intact, but the core refuses a value */
};

/** CRC-32 (reflected 0xEDB88320, init and final xor 0xFFFFFFFF; crc32("123456789") =
 *  0xCBF43926). Bitwise: no 1 KiB table in flash, and it runs at boot and on a store only. */
uint32_t ratfw_port_crc32(const uint8_t *p, size_t n);
/** The record of fw's calibration into rec; returns its length, 0 if cap is too small. */
size_t ratfw_port_calib_pack(const ratfw_t *fw, uint8_t *rec, size_t cap);
/** Apply a record of n bytes to fw (DISARMED): all of it or, on any error, none (fw keeps or
 *  gets back the default table). Returns enum ratfw_port_calib_result. */
int ratfw_port_calib_unpack(ratfw_t *fw, const uint8_t *rec, size_t n);

/** When to store: the hashes last stored (or loaded) and the settle count. Caller-owned. */
typedef struct ratfw_port_calib_store {
    uint32_t stored[5]; /**< servo, IMU, foot, leg table and servo model hashes in flash (at
                             boot: loaded) */
    uint32_t seen[5];   /**< the hashes at the previous poll */
    uint32_t settled;   /**< polls the hashes stayed at seen[] while DISARMED */
} ratfw_port_calib_store_t;

/** At boot, after the record was loaded (or not): fw's calibration counts as stored. */
void ratfw_port_calib_store_init(ratfw_port_calib_store_t *st, const ratfw_t *fw);
/** Once per frame. If fw is DISARMED and its calibration differs from what was stored and has
 *  not changed for RATFW_PORT_CALIB_SETTLE_FRAMES polls: packs it into rec and returns the
 *  length to store (then call ratfw_port_calib_stored if the board wrote it); else 0. Never
 *  while ARMED or RUNNING (a flash erase stalls the CPU for milliseconds). */
size_t ratfw_port_calib_poll(ratfw_port_calib_store_t *st, const ratfw_t *fw, uint8_t *rec,
                             size_t cap);
/** The record of the last poll is in flash. (Not called after a failed write: the next poll
 *  after another settle period tries again.) */
void ratfw_port_calib_stored(ratfw_port_calib_store_t *st);

#endif /* RATFW_PORT_CALIB_H */
