/*
 * ratfw.h - the rat robot firmware core: time-cluster filter, servo mapping, state machine,
 * watchdog, late-action / lockstep timing and the host link.
 *
 * Pure C99: no I/O, no malloc, no globals.  All state lives in a caller-owned ratfw_t (one
 * per robot/link).  A port supplies the edges: it calls ratfw_step() (or the split pair
 * ratfw_tick_begin() / ratfw_tick_end()) once per servo frame, feeds received link bytes to
 * ratfw_rx() and drains outgoing bytes with ratfw_tx_pop().  Nothing here blocks; every loop
 * is bounded by a compile-time constant or by the length of the caller's buffer.
 *
 * Not reentrant: call all functions of one ratfw_t from one context (or lock around them).
 *
 * docs/protocol.md specifies the link, the timing and the state machine.
 */
#ifndef RATFW_H
#define RATFW_H

#include <stddef.h>
#include <stdint.h>

#include "ratfw/ratfw_cluster.h"
#include "ratfw/ratfw_estimator.h"
#include "ratfw/ratfw_imu_calib.h"
#include "ratfw/ratfw_link.h"
#include "ratfw/ratfw_link_can.h"
#include "ratfw/ratfw_servo.h"
#include "ratfw/ratfw_version.h"

/* Built with an on-board policy (CMake -DRATFW_WITH_POLICY=ON -DRATFW_POLICY_DIR=...): the
 * generated policy.h and firmware/policy/ratfw_autonomous.h.  The define must be the same for
 * every file that includes this header (CMake makes it a public compile definition). */
#ifdef RATFW_WITH_POLICY
#include "ratfw_autonomous.h"
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* ---- limits and defaults --------------------------------------------------------------- */
#define RATFW_N_STEP_MIN 1u
#define RATFW_N_STEP_MAX 16u
#define RATFW_N_STEP_DEFAULT 5u
#define RATFW_TICK_HZ_DEFAULT 60.0f
/** Default watchdog timeout; converted to ticks (rounded up) by ratfw_config_default(). */
#define RATFW_WATCHDOG_MS_DEFAULT 250u
/** Watchdog range the link may set (RAT_CONFIG_SET), in ticks; equal to the dialect's
 *  RAT_WATCHDOG_TICKS_MIN/MAX/DEFAULT (checked at compile time in ratfw_link_mavlink.c).
 *  0 (off) is accepted from the link only in a debug build (RATFW_ALLOW_WATCHDOG_OFF); a
 *  port's own init configuration may use 0 (a harness that calls the API without a link). */
#define RATFW_WATCHDOG_TICKS_MIN 2u
#define RATFW_WATCHDOG_TICKS_MAX 30u
#define RATFW_WATCHDOG_TICKS_DEFAULT 15u
/** Firmware's own change limit of host actions: |a - previous| <= this / 1000 * n_step per
 *  cluster and servo (0.2 per tick: twice the hobby servos' speed, the host's default).
 *  Equal to the dialect's RAT_MAX_DELTA_PER_TICK_MILLI. */
#define RATFW_MAX_DELTA_PER_TICK_MILLI 200u
/** A session with no frame from its host for this many frames while DISARMED ends (link
 *  loss; while armed the watchdog ends it much sooner). 30 s at 60 Hz. */
#define RATFW_SESSION_IDLE_FRAMES 1800u
/** Length of the MAVLink 2 signing key. */
#define RATFW_KEY_LEN 32u
/** A signed frame whose MAVLink timestamp is more than this ahead of the newest accepted
 *  (10 us units: 60 s) is refused (rx_future) and not adopted, unless it is a hello with the
 *  current challenge (fresh by the challenge: a robot that was off for a week). */
#define RATFW_SIGNING_FUTURE_WINDOW 6000000u
/** The same for the CAN link's RAT_AUTH counter (one per message: about 9 h at 30/s). */
#define RATFW_CAN_FUTURE_WINDOW 1000000u
/** Consecutive non-finite sensor samples that fault an armed or running firmware. */
#define RATFW_SENSOR_FAULT_TICKS 5u
/** A partial frame is dropped (and its bytes after the start byte re-parsed) at the
 *  RATFW_RX_PARTIAL_FRAMES-th frame (ratfw_tick_begin) after its start byte arrived: after 1
 *  to 2 ticks with the default 2.  Host frames must therefore arrive within one tick: at
 *  60 Hz the largest (RAT_HIL_SENSOR, 85 bytes) needs >= 51 kbaud. */
#ifndef RATFW_RX_PARTIAL_FRAMES
#define RATFW_RX_PARTIAL_FRAMES 2u
#endif
/** Size of the TX ring in bytes; a power of two. Override with -DRATFW_TX_RING_SIZE=... */
#ifndef RATFW_TX_RING_SIZE
#define RATFW_TX_RING_SIZE 2048u
#endif
/** MAVLink system / component id of the firmware; the host uses system id 255. */
#define RATFW_SYSTEM_ID_DEFAULT 1u
#define RATFW_COMPONENT_ID_DEFAULT 1u

/* ---- enums (values equal the dialect's enums; ratfw_link_mavlink.c checks this) --------- */
enum ratfw_state {
    RATFW_STATE_DISARMED = 0, /**< servo outputs off (no pulses) */
    RATFW_STATE_ARMED = 1,    /**< servos at neutral, waiting for the first action */
    RATFW_STATE_RUNNING = 2,  /**< executing clusters */
    RATFW_STATE_FAULT = 3     /**< outputs off; needs RATFW_CMD_CLEAR_FAULT */
};

enum ratfw_flag {
    RATFW_FLAG_LATE = 1u << 0,
    RATFW_FLAG_WATCHDOG = 1u << 1,
    RATFW_FLAG_FAULT = 1u << 2,
    RATFW_FLAG_ACTION_REJECTED = 1u << 3,
    RATFW_FLAG_ACTION_CLAMPED = 1u << 4,
    RATFW_FLAG_SERVO_LIMITED = 1u << 5,
    RATFW_FLAG_LOCKSTEP = 1u << 6,
    RATFW_FLAG_SENSOR_INVALID = 1u << 7,
    RATFW_FLAG_SEQ_GAP = 1u << 8,
    RATFW_FLAG_ACTION_OVERWRITTEN = 1u << 9,
    RATFW_FLAG_TX_OVERFLOW = 1u << 10,
    RATFW_FLAG_HANDSHAKE = 1u << 11,
    RATFW_FLAG_AUTONOMOUS = 1u << 12,
    RATFW_FLAG_ACTION_REPEATED = 1u << 13,
    RATFW_FLAG_PAIRED = 1u << 14,      /**< a signing key is set: unsigned frames refused */
    RATFW_FLAG_RATE_LIMITED = 1u << 15 /**< the firmware's change limit limited the action */
};

enum ratfw_cmd {
    RATFW_CMD_ARM = 1,
    RATFW_CMD_DISARM = 2,
    RATFW_CMD_CLEAR_FAULT = 3,
    RATFW_CMD_FAULT = 4,
    RATFW_CMD_GET_CONFIG = 5,
    RATFW_CMD_GET_STATUS = 6,
    RATFW_CMD_RESET_COUNTERS = 7,
    RATFW_CMD_SITL_RESET = 8, /**< SITL only: seed (param) of the next arm's twin episode */
    RATFW_CMD_AUTO_ENTER = 9, /**< the on-board policy chooses the actions */
    RATFW_CMD_AUTO_LEAVE = 10, /**< the host's actions count again */
    RATFW_CMD_RESEND_STATE = 11, /**< send the last cluster state again */
    RATFW_CMD_SETUP_SIGNING = 12 /**< ack command of RAT_SETUP_SIGNING (not a RAT_COMMAND) */
};

enum ratfw_result {
    RATFW_RESULT_ACCEPTED = 0,
    RATFW_RESULT_DENIED = 1,
    RATFW_RESULT_INVALID = 2,
    RATFW_RESULT_UNSUPPORTED = 3,
    RATFW_RESULT_NO_HANDSHAKE = 4
};

enum ratfw_fault {
    RATFW_FAULT_NONE = 0,
    RATFW_FAULT_SENSOR = 1,
    RATFW_FAULT_CONFIG = 2,
    RATFW_FAULT_HOST = 3
};

enum ratfw_cap {
    RATFW_CAP_LOCKSTEP = 1u << 0,
    RATFW_CAP_TELEMETRY = 1u << 1,
    RATFW_CAP_HIL = 1u << 2,
    RATFW_CAP_CALIBRATION = 1u << 3,
    RATFW_CAP_OBS_LAST = 1u << 4,
    RATFW_CAP_SITL = 1u << 5,      /**< set by the SITL port (ratfw_config_t.port_caps) */
    RATFW_CAP_SITL_TRUTH = 1u << 6, /**< set by the SITL port: it sends RAT_SITL_TRUTH */
    RATFW_CAP_POLICY = 1u << 7,     /**< built with an on-board policy (RATFW_WITH_POLICY) */
    RATFW_CAP_RX_TIMEOUT = 1u << 8, /**< partial frames time out (RATFW_RX_PARTIAL_FRAMES) */
    RATFW_CAP_ARM_SLEW = 1u << 9,   /**< arm slews to neutral (ratfw_config_t.arm_slew_us) */
    RATFW_CAP_RESEND_STATE = 1u << 10, /**< RATFW_CMD_RESEND_STATE */
    RATFW_CAP_SESSION = 1u << 11,      /**< sessions bound to the host that said hello */
    RATFW_CAP_SIGNING = 1u << 12,      /**< MAVLink 2 signing (RAT_SETUP_SIGNING) */
    RATFW_CAP_ESTIMATOR = 1u << 13,    /**< on-board estimator, RATFW_OBS_ESTIMATED */
    RATFW_CAP_IMU_CALIBRATION = 1u << 14, /**< IMU calibration (ratfw_set_imu_calibration) */
    RATFW_CAP_FOOT_CALIBRATION = 1u << 15, /**< foot thresholds (ratfw_set_foot_calibration) */
    RATFW_CAP_EST_LEGS = 1u << 16, /**< the estimator's leg table (ratfw_set_est_leg_row) */
    RATFW_CAP_EST_SERVO = 1u << 17 /**< the estimator's servo model (ratfw_set_est_servo_model) */
};
/** Capabilities of the core itself; RAT_INFO adds the port's (ratfw_config_t.port_caps). */
#define RATFW_CAPABILITIES                                                                  \
    (RATFW_CAP_LOCKSTEP | RATFW_CAP_TELEMETRY | RATFW_CAP_HIL | RATFW_CAP_CALIBRATION |     \
     RATFW_CAP_OBS_LAST | RATFW_CAP_RX_TIMEOUT | RATFW_CAP_ARM_SLEW | RATFW_CAP_RESEND_STATE |  \
     RATFW_CAP_SESSION | RATFW_CAP_SIGNING | RATFW_CAP_ESTIMATOR | RATFW_CAP_IMU_CALIBRATION | \
     RATFW_CAP_FOOT_CALIBRATION | RATFW_CAP_EST_LEGS | RATFW_CAP_EST_SERVO)
/** Capability bits a port may announce through ratfw_config_t.port_caps. */
#define RATFW_PORT_CAPS_MASK (RATFW_CAP_SITL | RATFW_CAP_SITL_TRUTH)

/** RAT_HEARTBEAT.node of the firmware (the dialect's RAT_NODE_FIRMWARE). */
#define RATFW_NODE_FIRMWARE 2u

enum ratfw_severity {
    RATFW_SEV_EMERGENCY = 0,
    RATFW_SEV_ERROR = 3,
    RATFW_SEV_WARNING = 4,
    RATFW_SEV_INFO = 6,
    RATFW_SEV_DEBUG = 7
};

/** Results of ratfw_step() / ratfw_tick_begin() / ratfw_tick_end() / ratfw_step_hil(). */
enum ratfw_step_result {
    RATFW_STEP_ERROR = -1,       /**< bad arguments or call order; nothing happened */
    RATFW_STEP_IDLE = 0,         /**< tick consumed outside a cluster (disarmed/armed/fault) */
    RATFW_STEP_TICK = 1,         /**< tick consumed inside a cluster */
    RATFW_STEP_CLUSTER_DONE = 2, /**< tick consumed and it closed a cluster */
    RATFW_STEP_WAITING = 3,      /**< lockstep: waiting for the action; tick not consumed */
    RATFW_STEP_OPEN = 4,         /**< tick_begin only: tick opened, call ratfw_tick_end() */
    RATFW_STEP_NO_SAMPLE = 5     /**< step_hil only: no RAT_HIL_SENSOR sample pending */
};

/* ---- data ------------------------------------------------------------------------------ */
/** One tick's sensor sample. Foot order FL, FR, RL, RR; contacts bit k = foot k. */
typedef struct ratfw_sensor_sample {
    float acc[3];        /**< m/s^2, body frame */
    float gyro[3];       /**< rad/s, body frame */
    float vel[3];        /**< m/s, body frame */
    float quat[4];       /**< (w, x, y, z) */
    float foot_force[4]; /**< N (or raw sensor value) */
    uint8_t contacts;
} ratfw_sensor_sample_t;

/** The foot calibration (RAT_CALIB_FEET_SET): contact bit k = foot_force[k] > threshold[k]
 *  for each foot with a threshold; a NaN threshold (the default, all four) keeps the port's
 *  bit, so an uncalibrated robot's contacts are bitwise what they were. */
#define RATFW_FOOT_THRESHOLD_MAX 1000.0f /**< |threshold|: a typo, not a sensor (N or raw) */
typedef struct ratfw_foot_cal {
    float threshold[RATFW_N_FEET]; /**< FL, FR, RL, RR; NaN (canonical) = the port's bit */
    uint8_t mask;                  /**< bit k: foot k has a threshold */
} ratfw_foot_cal_t;

/** Servo outputs of one tick. pulse_us == 0 means "no pulse" (servo off). */
typedef struct ratfw_servo_out {
    uint16_t pulse_us[RATFW_N_SERVOS];
    float angle_rad[RATFW_N_SERVOS]; /**< applied (limited) angle; 0 when off */
    uint32_t tick;                   /**< tick counter of this tick */
    uint32_t cluster_id;             /**< cluster this tick belongs to (RUNNING) */
    uint16_t flags;                  /**< ratfw_flags() at this tick */
    uint8_t state;                   /**< enum ratfw_state */
    uint8_t enabled;                 /**< 1 if pulses are output */
    uint8_t tick_in_cluster;         /**< 1..n_step in RUNNING, else 0 */
} ratfw_servo_out_t;

/** Configuration. tick_hz, robot_id, port_caps and the ids are fixed at init; the rest may be set
 *  while DISARMED (RAT_CONFIG_SET / ratfw_set_config()). */
typedef struct ratfw_config {
    float tick_hz;
    uint32_t robot_id;
    uint32_t port_caps;      /**< RATFW_PORT_CAPS_MASK bits the port adds to RAT_INFO */
    uint16_t watchdog_ticks; /**< 0 = watchdog off */
    uint16_t arm_slew_us;    /**< arm slew, us per tick (0 = outputs jump to neutral) */
    uint8_t n_step;          /**< 1..RATFW_N_STEP_MAX */
    uint8_t obs_mode;        /**< enum ratfw_obs_mode */
    uint8_t lockstep;        /**< 1 = wait for each action */
    uint8_t telemetry;       /**< 1 = RAT_TICK_TELEMETRY every tick */
    uint8_t hil;             /**< 1 = RAT_HIL_SERVO every tick */
    uint8_t system_id;
    uint8_t component_id;
} ratfw_config_t;

/** Counters (RAT_STATUS carries most of them). */
typedef struct ratfw_counters {
    uint32_t rx_frames;        /**< valid frames from the host */
    uint32_t rx_errors;        /**< frames dropped by the parser */
    uint32_t rx_ignored;       /**< valid frames not for us (own system id, signed, ...) */
    uint32_t seq_skipped;      /**< host frames missing by sequence number */
    uint32_t seq_repeated;     /**< host frames with a repeated sequence number */
    uint32_t actions;          /**< actions accepted into the pending slot */
    uint32_t actions_denied;   /**< actions received while not armed */
    uint32_t overwritten_actions;
    uint32_t rejected_actions; /**< non-finite actions */
    uint32_t late_clusters;    /**< clusters that held the previous action */
    uint32_t clusters;         /**< clusters closed */
    uint32_t invalid_samples;  /**< non-finite sensor samples */
    uint32_t tx_frames;        /**< frames queued for TX */
    uint32_t tx_dropped;       /**< frames dropped, TX ring full */
    uint32_t watchdog_trips;
    uint32_t auto_steps;       /**< on-board policy steps */
    uint32_t auto_nan;         /**< on-board policy outputs that were not finite */
    uint32_t rx_timeouts;      /**< partial frames dropped by the timeout (in rx_errors too) */
    uint32_t repeated_actions; /**< repeated RAT_ACTIONs dropped */
    uint32_t rx_unsigned;      /**< unsigned frames refused while paired */
    uint32_t rx_bad_signature; /**< signed frames with a wrong signature */
    uint32_t rx_replayed;      /**< correctly signed frames with an old timestamp (replays) */
    uint32_t rx_foreign;       /**< valid frames from a sender other than the session's host */
    uint32_t no_session;       /**< session-only requests refused: no session open */
    uint32_t rate_limited;     /**< clusters whose host action the change limit limited */
    uint32_t sessions;         /**< sessions opened */
    uint32_t unsigned_stops;   /**< DISARM / FAULT obeyed from outside the session */
    uint32_t rx_future;        /**< signed frames too far ahead of the newest (not adopted) */
} ratfw_counters_t;

/** The session: opened by a RAT_HELLO (signed, if paired), bound to its sender; ARM, actions,
 *  configuration and calibration are accepted inside it only. Ends on disarm, fault, the
 *  watchdog, link loss (RATFW_SESSION_IDLE_FRAMES) or a new HELLO; nothing of it survives. */
typedef struct ratfw_session {
    uint32_t nonce;  /**< of the HELLO that opened it */
    uint8_t open;
    uint8_t sysid;   /**< the host's MAVLink system id */
    uint8_t compid;  /**< and component id */
    uint8_t link_id; /**< signing link id of its frames (0 unsigned) */
} ratfw_session_t;

/** A transport's table of callbacks (core/src/ratfw_link_api.h); the core calls its link
 *  only through it. ratfw_link_mavlink (the default of ratfw_init) and ratfw_link_can. */
typedef struct ratfw_link_ops ratfw_link_ops_t;
extern const ratfw_link_ops_t ratfw_link_mavlink;
extern const ratfw_link_ops_t ratfw_link_can;

/** The whole firmware state. Caller-owned; treat the fields as private. */
typedef struct ratfw {
    ratfw_config_t cfg;
    ratfw_config_t boot_cfg; /**< the port's configuration: what every session starts from */
    ratfw_session_t session;
    ratfw_servo_cal_t cal[RATFW_N_SERVOS];
    ratfw_imu_cal_t imu_cal; /**< corrects each IMU sample before the estimator */
    ratfw_foot_cal_t foot_cal; /**< contact thresholds (none by default) */
    ratfw_cluster_t cluster;
    ratfw_est_t est;         /**< state estimator: every tick from power-up; rearmed (or, on a
                                  simulator port, reset) at the first action after an arm */
    ratfw_est_out_t est_out; /**< its output of the last tick */
    ratfw_counters_t cnt;
    ratfw_cluster_state_t last_cluster;
    ratfw_sensor_sample_t last_sample; /**< last valid sample (replaces invalid ones) */
    ratfw_sensor_sample_t hil_sample;  /**< pending RAT_HIL_SENSOR sample */
    ratfw_servo_out_t out;             /**< outputs of the current (or last) tick */
    float action[RATFW_N_SERVOS];      /**< action being executed (clamped, finite) */
    float pend_action[RATFW_N_SERVOS];
    uint16_t cur_pulse[RATFW_N_SERVOS]; /**< outputs (slewing towards tgt_* after an arm) */
    float cur_angle[RATFW_N_SERVOS];
    uint16_t tgt_pulse[RATFW_N_SERVOS]; /**< what the state and action ask for */
    float tgt_angle[RATFW_N_SERVOS];
    uint16_t last_on_pulse[RATFW_N_SERVOS]; /**< pulses when the outputs were last on (0: never) */
    uint32_t action_id;
    uint32_t pend_id;
    uint32_t tick;          /**< ticks consumed */
    uint32_t calls;         /**< tick_begin calls (wall-clock frames) */
    uint32_t since_rx;      /**< frames since the last valid host frame */
    uint32_t hb_countdown;  /**< frames to the next heartbeat */
    uint32_t hil_tick;      /**< host tick of the pending HIL sample */
    uint32_t hil_used_tick; /**< host tick of the HIL sample of the open tick */
    uint16_t action_flags;  /**< flags from taking the cluster's action */
    uint16_t event_flags;   /**< flags of events since the last cluster state */
    uint16_t latched_flags; /**< RATFW_FLAG_WATCHDOG until the next arm */
    uint8_t pend;           /**< 1 if an action is pending */
    uint8_t pend_rejected;  /**< pending action was non-finite */
    uint8_t have_action;    /**< 1 once an action ran since arm */
    uint8_t state;
    uint8_t fault;
    uint8_t key_changed;    /**< 1: a new signing key waits for the port (ratfw_take_key) */
    uint8_t tick_open;      /**< 1 between tick_begin and tick_end */
    uint8_t tick_clustered; /**< the open tick belongs to a cluster */
    uint8_t hil_pending;
    uint8_t invalid_run;    /**< consecutive invalid samples */
    uint8_t sitl_reset;     /**< 1: a RAT_CMD_SITL_RESET is waiting for the port */
    uint8_t auto_mode;      /**< 1: autonomous mode (RAT_CMD_AUTO_ENTER) */
    uint8_t pend_auto;      /**< the pending action is the on-board policy's */
    uint8_t cur_auto;       /**< the executing action is the on-board policy's */
    uint8_t slewing;        /**< 1 while the outputs slew after an arm */
    uint32_t sitl_seed;     /**< its seed */
#ifdef RATFW_WITH_POLICY
    ratfw_auto_t autonomous; /**< the on-board loop (firmware/policy/ratfw_autonomous.h) */
#endif
    uint32_t tx_head;       /**< TX ring write index (free running) */
    uint32_t tx_tail;       /**< TX ring read index (free running) */
    uint8_t tx_ring[RATFW_TX_RING_SIZE];
    const ratfw_link_ops_t *link_ops; /**< the transport (ratfw_init_link, ratfw_set_link) */
    uint8_t key[RATFW_KEY_LEN];       /**< signing key (all zero: unpaired) */
    uint8_t paired;                   /**< 1: a key is set, host frames must be signed */
    uint8_t rx_from_host;             /**< the message being handled is the session host's */
    uint32_t challenge; /**< the nonce the next signed hello must carry (RAT_INFO.challenge) */
    uint64_t rng;       /**< the challenge generator's state (ratfw_set_entropy) */
    union ratfw_links {               /**< the state of the transport in use */
        ratfw_link_t mavlink;
        ratfw_link_can_t can;
    } link;
} ratfw_t;

/* ---- lifecycle ------------------------------------------------------------------------- */
/** Defaults: 60 Hz, N_step 5, mean, free running, telemetry and hil off, watchdog 250 ms. */
void ratfw_config_default(ratfw_config_t *cfg);
/** Initialise (DISARMED, default calibration) with the MAVLink link. cfg NULL = defaults.
 *  Returns RATFW_RESULT_*. (core/src/ratfw_init.c: in a core built with the MAVLink
 *  transport only.) */
int ratfw_init(ratfw_t *fw, const ratfw_config_t *cfg);
/** ratfw_init with the given transport (&ratfw_link_mavlink, &ratfw_link_can, or a port's
 *  own); link NULL is RATFW_RESULT_INVALID (fw untouched). */
int ratfw_init_link(ratfw_t *fw, const ratfw_config_t *cfg, const ratfw_link_ops_t *link);
/** Change the transport: ends the session, resets the link state and hands the signing key
 *  on with the old link's freshness (a CAN link takes a MAVLink timestamp above 2^32 - 1 as
 *  2^32 - 1: set the key again with the CAN counter). Only while DISARMED (else
 *  RATFW_RESULT_DENIED). */
int ratfw_set_link(ratfw_t *fw, const ratfw_link_ops_t *link);
/** sizeof(ratfw_t), for bindings that allocate it (ctypes). */
size_t ratfw_sizeof(void);

/* ---- the tick -------------------------------------------------------------------------- */
/**
 * One servo frame: ratfw_tick_begin() then, unless it returned RATFW_STEP_WAITING,
 * ratfw_tick_end(in).  *out gets the tick's servo outputs (also when waiting: then they
 * are the outputs being held).  in may be NULL (counts as an invalid sample).
 */
int ratfw_step(ratfw_t *fw, const ratfw_sensor_sample_t *in, ratfw_servo_out_t *out);
/**
 * First half of a tick: watchdog, heartbeat, cluster boundary (take the pending action,
 * hold it if late, or wait in lockstep), servo outputs into *out.  Returns
 * RATFW_STEP_OPEN (call ratfw_tick_end next), RATFW_STEP_WAITING or RATFW_STEP_ERROR.
 * Use the split form when the sensor sample of a tick is taken after its outputs were
 * applied (SITL: outputs -> physics -> sample).
 */
int ratfw_tick_begin(ratfw_t *fw, ratfw_servo_out_t *out);
/** Second half: feed the tick's sample to the filter, close the cluster on its last tick,
 *  send telemetry.  Returns RATFW_STEP_IDLE, _TICK, _CLUSTER_DONE or _ERROR. */
int ratfw_tick_end(ratfw_t *fw, const ratfw_sensor_sample_t *in);
/** ratfw_step() with the pending RAT_HIL_SENSOR sample (consumed only if the tick was);
 *  RATFW_STEP_NO_SAMPLE if none is pending. */
int ratfw_step_hil(ratfw_t *fw, ratfw_servo_out_t *out);

/* ---- the link -------------------------------------------------------------------------- */
/** Parse received bytes and handle complete frames; returns the number of valid frames. */
size_t ratfw_rx(ratfw_t *fw, const uint8_t *bytes, size_t n);
/** Move up to cap outgoing bytes into buf; returns the number moved. */
size_t ratfw_tx_pop(ratfw_t *fw, uint8_t *buf, size_t cap);
/** Outgoing bytes waiting in the TX ring. */
size_t ratfw_tx_pending(const ratfw_t *fw);

/* ---- logical messages as direct calls (the link uses them; so may ports and tests) ----- */
/** RAT_HELLO as a direct call: opens a session (for the port itself, system id 0) if the
 *  version matches, ending any previous one. Returns RATFW_RESULT_*. */
int ratfw_hello(ratfw_t *fw, uint16_t protocol_version);
/** End the session (disarms; the configuration returns to the port's). */
void ratfw_session_end(ratfw_t *fw);
/** 1 while a session is open. */
int ratfw_session_open(const ratfw_t *fw);

/* ---- signing (the port stores the key: SITL a file, MCU flash) ---------------------------- */
/** Load the key at boot (from the port's storage) with the newest timestamp it saw; an all-zero
 *  key unpairs. From then on only frames signed with it open sessions and act in them. */
void ratfw_set_signing_key(ratfw_t *fw, const uint8_t key[RATFW_KEY_LEN], uint64_t timestamp);
/** Port: take a key set by RAT_SETUP_SIGNING since the last call (1, and the key and timestamp
 *  to store), else 0. */
int ratfw_take_signing_key(ratfw_t *fw, uint8_t key[RATFW_KEY_LEN], uint64_t *timestamp);
/** The newest signing timestamp seen (the port persists it: replays after a reboot). */
uint64_t ratfw_signing_timestamp(const ratfw_t *fw);
/** Port, at boot (after ratfw_init and the key): mix entropy (a hardware RNG, /dev/urandom)
 *  into the generator of the session challenges and draw a new one. A paired firmware opens
 *  a session only for a signed hello carrying the current challenge, so a recorded session
 *  never opens one after a power cycle; without fresh entropy at every boot that fails. */
void ratfw_set_entropy(ratfw_t *fw, uint64_t seed);
/** The current challenge (RAT_INFO.challenge). */
uint32_t ratfw_challenge(const ratfw_t *fw);
/** 1 if a signing key is set. */
int ratfw_paired(const ratfw_t *fw);
/** RAT_COMMAND (without the ACK frame), param 0. Returns RATFW_RESULT_*. */
int ratfw_command(ratfw_t *fw, uint8_t cmd);
/** RAT_COMMAND with its parameter (RATFW_CMD_SITL_RESET: the seed). */
int ratfw_command_param(ratfw_t *fw, uint8_t cmd, uint32_t param);
/** SITL port: take a RAT_CMD_SITL_RESET request. Returns 1 and its seed if one was
 *  accepted since the last call, else 0. The port applies it at the next arm. */
int ratfw_sitl_take_reset(ratfw_t *fw, uint32_t *seed);
/** Runtime part of a configuration (n_step, obs_mode, lockstep, telemetry, hil,
 *  watchdog_ticks); only while DISARMED. Returns RATFW_RESULT_*. */
int ratfw_set_config(ratfw_t *fw, const ratfw_config_t *cfg);
/** RAT_ACTION: becomes the pending action (taken at the next cluster boundary).
 *  Non-finite values: accepted but flagged rejected (the last valid action is held).
 *  A repeat (the cluster id of the action taken last or of the pending one) is dropped:
 *  RATFW_RESULT_DENIED, counted in repeated_actions, flagged ACTION_REPEATED. */
int ratfw_set_action(ratfw_t *fw, uint32_t cluster_id, const float action[RATFW_N_SERVOS]);
/** RAT_CALIB_SET; only while DISARMED. Returns RATFW_RESULT_*. */
int ratfw_set_calibration(ratfw_t *fw, uint8_t servo, const ratfw_servo_cal_t *cal);
/** RAT_CALIB_IMU_SET; only while DISARMED. Returns RATFW_RESULT_*. */
int ratfw_set_imu_calibration(ratfw_t *fw, const ratfw_imu_cal_values_t *v);
/** RAT_CALIB_FEET_SET; only while DISARMED; each threshold NaN or finite with
 *  |threshold| <= RATFW_FOOT_THRESHOLD_MAX (else RATFW_RESULT_INVALID, unchanged). */
int ratfw_set_foot_calibration(ratfw_t *fw, const float threshold[RATFW_N_FEET]);
/** RAT_EST_SERVO_SET: the robot's servo model for the estimator's leg odometry
 *  (ratfw_est_set_servo_model): a property of the robot's servos (it survives sessions; a
 *  port may store it with the calibration).  Only while DISARMED; RATFW_RESULT_INVALID
 *  (unchanged) if ratfw_est_servo_model_check refuses a value.  Returns RATFW_RESULT_*. */
int ratfw_set_est_servo_model(ratfw_t *fw, const ratfw_est_servo_model_t *model);
/** RAT_EST_LEGS_SET: one row of the estimator's leg table (row = 3 * leg + axis, the
 *  RATFW_EST_LEG_TERMS coefficients of ratfw_est_legs_t.poly[leg][axis]).  A property of
 *  the robot's legs (it survives sessions; a port may store it with the calibration).  Only
 *  while DISARMED; RATFW_RESULT_INVALID (unchanged) for a row past RATFW_EST_LEG_ROWS or a
 *  coefficient ratfw_est_legs_valid refuses.  Returns RATFW_RESULT_*. */
int ratfw_set_est_leg_row(ratfw_t *fw, uint8_t row, const float coef[RATFW_EST_LEG_TERMS]);
/** The whole leg table at once (a port loading it from its storage), as
 *  ratfw_set_est_leg_row. Returns RATFW_RESULT_*. */
int ratfw_set_est_legs(ratfw_t *fw, const ratfw_est_legs_t *legs);
/** Back to the generated default leg table; only while DISARMED. Returns RATFW_RESULT_*. */
int ratfw_set_est_legs_default(ratfw_t *fw);
/** 1 if ratfw_set_foot_calibration would take these thresholds (state aside). */
int ratfw_foot_cal_valid(const float threshold[RATFW_N_FEET]);
/** FNV-1a 32 of 4 thresholds as float32 little-endian, a NaN as 0x7FC00000. */
uint32_t ratfw_foot_cal_hash(const float threshold[RATFW_N_FEET]);
/** RAT_HIL_SENSOR: store a sample for ratfw_step_hil(). */
void ratfw_hil_sample(ratfw_t *fw, const ratfw_sensor_sample_t *s, uint32_t host_tick);

/* ---- inspection ------------------------------------------------------------------------ */
uint8_t ratfw_state(const ratfw_t *fw);
uint8_t ratfw_fault(const ratfw_t *fw);
/** Current status flags (latched watchdog, fault, lockstep, handshake). */
uint16_t ratfw_flags(const ratfw_t *fw);
const ratfw_config_t *ratfw_config(const ratfw_t *fw);
const ratfw_counters_t *ratfw_counters(const ratfw_t *fw);
const ratfw_cluster_state_t *ratfw_last_cluster(const ratfw_t *fw);
const ratfw_servo_cal_t *ratfw_calibration(const ratfw_t *fw, uint8_t servo);
uint32_t ratfw_calibration_hash(const ratfw_t *fw);
/** The IMU calibration in use (identity by default) and its hash (RAT_CALIB_IMU). */
const ratfw_imu_cal_values_t *ratfw_imu_calibration(const ratfw_t *fw);
uint32_t ratfw_imu_calibration_hash(const ratfw_t *fw);
/** The foot thresholds in use (4, NaN = none) and their hash (RAT_CALIB_FEET). */
const float *ratfw_foot_calibration(const ratfw_t *fw);
uint32_t ratfw_foot_calibration_hash(const ratfw_t *fw);
/** The estimator's leg table in use (the generated default until one is uploaded) and its
 *  hash (RAT_EST_LEGS.leg_table_hash, ratfw_est_legs_hash). */
const ratfw_est_legs_t *ratfw_est_legs(const ratfw_t *fw);
uint32_t ratfw_est_legs_hash_of(const ratfw_t *fw);
/** The estimator's servo model in use (the generated default until one is uploaded) and its
 *  hash (RAT_EST_SERVO.servo_model_hash, ratfw_est_servo_model_hash). */
const ratfw_est_servo_model_t *ratfw_est_servo_model(const ratfw_t *fw);
uint32_t ratfw_est_servo_model_hash_of(const ratfw_t *fw);
uint32_t ratfw_tick_count(const ratfw_t *fw);
/** Watchdog frames since the last valid host frame (lockstep ticks inside a cluster do not
 *  count; see docs/protocol.md section 7). */
uint32_t ratfw_frames_since_host(const ratfw_t *fw);
/** RAT_INFO.capabilities: the core's and the port's. */
uint32_t ratfw_capabilities(const ratfw_t *fw);
/** Id of the on-board policy (16 hex digits, NUL-terminated), "" if built without one. */
const char *ratfw_policy_id(void);

#ifdef __cplusplus
}
#endif
#endif /* RATFW_H */
