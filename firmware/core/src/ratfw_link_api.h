/*
 * ratfw_link_api.h - private interface between the core (ratfw*.c, logical messages) and a
 * transport (ratfw_link_mavlink.c, ratfw_link_can.c).  Not installed.
 *
 * The core decides what every message says (the ratfw_msg_*_t below) and which received
 * message may act (ratfw_core_admit); a transport only turns them into frames and frames
 * into calls of ratfw_core_on_*().  The core reaches its transport through the ops table
 * that ratfw_init_link() / ratfw_set_link() put into the caller-owned ratfw_t (callbacks in
 * the style of lwrb), so the core links against no transport: a transport is one file that
 * exports one table, and its state is its member of the union ratfw_t.link. (ratfw_init.c,
 * ratfw_init with the MAVLink table, is built only with that transport.)
 */
#ifndef RATFW_LINK_API_H
#define RATFW_LINK_API_H

#include "ratfw/ratfw.h"

/* ---- logical messages the core sends (fields as in the dialect) ---------------------------- */
typedef struct ratfw_msg_heartbeat {
    uint32_t tick;
    uint16_t flags;
    uint8_t state;
} ratfw_msg_heartbeat_t;

typedef struct ratfw_msg_info {
    uint32_t nonce;
    uint32_t firmware_version;
    uint32_t robot_id;
    uint32_t capabilities;
    uint32_t calibration_hash;
    uint32_t session_nonce;
    uint32_t challenge;
    float tick_hz;
    uint16_t protocol_version;
    uint16_t watchdog_ticks;
    uint16_t flags;
    uint8_t servo_count;
    uint8_t n_step;
    uint8_t obs_mode;
    uint8_t state;
    char policy_id[16]; /**< not NUL-terminated when 16 long */
} ratfw_msg_info_t;

typedef struct ratfw_msg_ack {
    uint32_t tick;
    uint16_t flags;
    uint8_t command;
    uint8_t result;
    uint8_t state;
} ratfw_msg_ack_t;

typedef struct ratfw_msg_status {
    uint32_t tick;
    uint16_t flags;
    uint8_t state;
    uint8_t fault;
    ratfw_counters_t cnt;
} ratfw_msg_status_t;

typedef struct ratfw_msg_calib {
    uint32_t calibration_hash;
    ratfw_servo_cal_t cal; /**< all zero for an invalid servo index */
    uint8_t servo;
    uint8_t result;
} ratfw_msg_calib_t;

typedef struct ratfw_msg_calib_imu {
    uint32_t imu_calibration_hash;
    ratfw_imu_cal_values_t v;
    uint8_t result;
} ratfw_msg_calib_imu_t;

typedef struct ratfw_msg_calib_feet {
    uint32_t foot_calibration_hash;
    float threshold[RATFW_N_FEET]; /**< NaN: the port's contact bit */
    uint8_t result;
} ratfw_msg_calib_feet_t;

typedef struct ratfw_msg_est_legs {
    uint32_t leg_table_hash;
    float coef[RATFW_EST_LEG_TERMS]; /**< all zero for an invalid row */
    uint8_t row;
    uint8_t result;
} ratfw_msg_est_legs_t;

typedef struct ratfw_msg_est_servo {
    uint32_t servo_model_hash;
    ratfw_est_servo_model_t model; /**< the model in use (after the request) */
    uint8_t result;
    uint8_t refused; /**< RATFW_EST_SERVO_BAD_* bits with RATFW_RESULT_INVALID, else 0 */
} ratfw_msg_est_servo_t;

typedef struct ratfw_msg_auto_action {
    uint32_t cluster_id;
    uint32_t tick;
    uint32_t steps;
    const float *state;  /**< 23 values */
    const float *action; /**< RATFW_N_SERVOS values */
    uint8_t flags;
} ratfw_msg_auto_action_t;

/* ---- the ops table: implemented by a transport ---------------------------------------------- */
struct ratfw_link_ops {
    /** Reset the transport's state (its member of fw->link). */
    void (*init)(ratfw_t *fw);
    /** fw->key / fw->paired were set: verify with them from now on, freshness newer than
     *  the given one (the MAVLink timestamp, the CAN counter). */
    void (*set_key)(ratfw_t *fw, uint64_t freshness);
    /** The newest freshness value accepted (the port persists it with the key). */
    uint64_t (*freshness)(const ratfw_t *fw);
    /** Received bytes; returns the valid frames (logical messages) they completed. */
    size_t (*rx)(ratfw_t *fw, const uint8_t *bytes, size_t n);
    /** Once per frame (ratfw_tick_begin): ages a partial frame and drops it when it is too
     *  old (RATFW_RX_PARTIAL_FRAMES); returns the frames that recovered. */
    size_t (*on_frame)(ratfw_t *fw);
    void (*send_heartbeat)(ratfw_t *fw, const ratfw_msg_heartbeat_t *m);
    void (*send_info)(ratfw_t *fw, const ratfw_msg_info_t *m);
    void (*send_ack)(ratfw_t *fw, const ratfw_msg_ack_t *m);
    void (*send_config)(ratfw_t *fw, const ratfw_config_t *cfg);
    void (*send_cluster_state)(ratfw_t *fw, const ratfw_cluster_state_t *cs);
    void (*send_tick_telemetry)(ratfw_t *fw, const ratfw_sensor_sample_t *s,
                                const ratfw_servo_out_t *out);
    /** RAT_HIL_SERVO (the HITL bus; a transport without it ignores it). */
    void (*send_hil_servo)(ratfw_t *fw, const ratfw_servo_out_t *out, uint32_t hil_tick);
    void (*send_statustext)(ratfw_t *fw, uint32_t tick, uint8_t severity, const char *text);
    void (*send_status)(ratfw_t *fw, const ratfw_msg_status_t *m);
    void (*send_calib)(ratfw_t *fw, const ratfw_msg_calib_t *m);
    void (*send_calib_imu)(ratfw_t *fw, const ratfw_msg_calib_imu_t *m);
    void (*send_calib_feet)(ratfw_t *fw, const ratfw_msg_calib_feet_t *m);
    void (*send_auto_action)(ratfw_t *fw, const ratfw_msg_auto_action_t *m);
    void (*send_est_legs)(ratfw_t *fw, const ratfw_msg_est_legs_t *m);
    void (*send_est_servo)(ratfw_t *fw, const ratfw_msg_est_servo_t *m);
};

/* ---- implemented by the core, called by the transport ------------------------------------- */
/** Who sent a frame, as the transport established it. */
typedef struct ratfw_sender {
    uint8_t sysid;
    uint8_t compid;
    uint8_t link_id;   /**< signing link id (0 if unsigned) */
    uint8_t is_signed; /**< the frame carried a signature */
    uint8_t authentic; /**< unpaired, or signed with our key and newer than its stream */
} ratfw_sender_t;

/** The host messages, for the core's admission rules. */
enum ratfw_msg {
    RATFW_MSG_HEARTBEAT,
    RATFW_MSG_HELLO,
    RATFW_MSG_SETUP_SIGNING,
    RATFW_MSG_COMMAND,
    RATFW_MSG_CONFIG_SET,
    RATFW_MSG_ACTION,
    RATFW_MSG_HIL_SENSOR,
    RATFW_MSG_CALIB_GET,
    RATFW_MSG_CALIB_SET,
    RATFW_MSG_CALIB_IMU_SET,
    RATFW_MSG_CALIB_FEET_SET,
    RATFW_MSG_EST_LEGS_SET,
    RATFW_MSG_EST_SERVO_SET,
    RATFW_MSG_OTHER /**< a firmware-to-host message sent to us */
};

/** The transport's verdict on a frame's authenticity. */
enum ratfw_auth {
    RATFW_AUTH_OK,            /**< unpaired, or correctly signed and fresh */
    RATFW_AUTH_UNSIGNED,      /**< paired, not signed */
    RATFW_AUTH_BAD_SIGNATURE, /**< paired, signed with something else */
    RATFW_AUTH_REPLAY,        /**< paired, correctly signed, not newer */
    RATFW_AUTH_FUTURE         /**< paired, correctly signed, too far ahead (not adopted) */
};

/** ratfw_core_admit's verdicts. */
enum ratfw_admit {
    RATFW_ADMIT_REFUSED = -1, /**< counted (and answered where the protocol says so); drop */
    RATFW_ADMIT_OTHER = 0,    /**< act on it, not from the session's host */
    RATFW_ADMIT_HOST = 1      /**< act on it, from the session's host (fed the watchdog) */
};

/** May this message act? The session and signing rules of docs/protocol.md sections 12-13:
 *  read-only requests and stops from anyone, a hello opens a session, pairing has its own
 *  rule, everything else only from the session's host. arg: the command of RATFW_MSG_COMMAND,
 *  the servo of RATFW_MSG_CALIB_SET or the row of RATFW_MSG_EST_LEGS_SET (for the refusal's
 *  answer), else 0. */
int ratfw_core_admit(ratfw_t *fw, enum ratfw_msg msg, uint8_t arg, enum ratfw_auth auth,
                     const ratfw_sender_t *from);
/** The nonce the next session-opening hello must carry (a transport exempts such a hello
 *  from the future window: it is fresh by the challenge). */
uint32_t ratfw_core_challenge(const ratfw_t *fw);
/** A signed hello refused for its freshness (RATFW_AUTH_REPLAY or _FUTURE): tell the host
 *  where the robot's freshness is (`newest` in `unit`), so a host whose clock jumped can
 *  sign from there with its key ("signing: hello too old, robot at N s"). */
void ratfw_core_on_stale_hello(ratfw_t *fw, enum ratfw_auth auth, uint32_t newest,
                               const char *unit);
/** 1 if the frame comes from the session's host (authentic, same ids and link id). */
int ratfw_core_from_host(const ratfw_t *fw, const ratfw_sender_t *from);
void ratfw_core_on_setup_signing(ratfw_t *fw, const uint8_t key[RATFW_KEY_LEN],
                                 uint64_t timestamp, const ratfw_sender_t *from);
/** Sequence-number anomalies of host frames. */
void ratfw_core_on_seq_event(ratfw_t *fw, uint32_t skipped, uint32_t repeated);
void ratfw_core_on_hello(ratfw_t *fw, uint16_t protocol_version, uint32_t nonce,
                         const ratfw_sender_t *from);
void ratfw_core_on_command(ratfw_t *fw, uint8_t command, uint32_t param);
void ratfw_core_on_config_set(ratfw_t *fw, const ratfw_config_t *cfg);
/** repeated: the frame had the same sequence number as the host's previous frame. */
void ratfw_core_on_action(ratfw_t *fw, uint32_t cluster_id, const float action[RATFW_N_SERVOS],
                          int repeated);
void ratfw_core_on_hil_sensor(ratfw_t *fw, const ratfw_sensor_sample_t *s, uint32_t host_tick);
/** RAT_CALIB_GET's servo value that asks for the IMU calibration (RAT_CALIB_IMU). */
#define RATFW_CALIB_GET_IMU 254u
/** RAT_CALIB_GET's servo value that asks for the foot calibration (RAT_CALIB_FEET). */
#define RATFW_CALIB_GET_FEET 253u
/** RAT_CALIB_GET's servo value that asks for the estimator's leg table (RATFW_EST_LEG_ROWS
 *  RAT_EST_LEGS, row 0 first). */
#define RATFW_CALIB_GET_LEGS 252u
/** RAT_CALIB_GET's servo value that asks for the estimator's servo model (RAT_EST_SERVO). */
#define RATFW_CALIB_GET_SERVO_MODEL 251u
void ratfw_core_on_calib_get(ratfw_t *fw, uint8_t servo);
void ratfw_core_on_est_legs_set(ratfw_t *fw, uint8_t row, const float coef[RATFW_EST_LEG_TERMS]);
void ratfw_core_on_est_servo_set(ratfw_t *fw, const ratfw_est_servo_model_t *model);
void ratfw_core_on_calib_imu_set(ratfw_t *fw, const ratfw_imu_cal_values_t *v);
void ratfw_core_on_calib_feet_set(ratfw_t *fw, const float threshold[RATFW_N_FEET]);
void ratfw_core_on_calib_set(ratfw_t *fw, uint8_t servo, const ratfw_servo_cal_t *cal);
/** Queue one whole frame for TX; returns 0, or -1 if it did not fit (then it is dropped). */
int ratfw_core_tx_push(ratfw_t *fw, const uint8_t *frame, size_t len);

#endif /* RATFW_LINK_API_H */
