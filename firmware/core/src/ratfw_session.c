/*
 * ratfw_session.c - the session and signing: hello, opening and ending a session, which
 * received message may act (docs/protocol.md sections 12-13), the session challenge,
 * pairing and the signing key.
 */
#include <string.h>

#include "ratfw_internal.h"

/* Close the session: nothing of it survives into the next one (the runtime configuration
   returns to the port's, a pending SITL reset and the last cluster state are dropped). The
   robot is disarmed unless it is in FAULT (which stays until cleared in a new session). */
void core_end_session(ratfw_t *fw)
{
    if (core_armed_or_running(fw)) {
        core_do_disarm(fw);
    }
    memset(&fw->session, 0, sizeof fw->session);
    core_take_runtime_config(fw, &fw->boot_cfg);
    fw->sitl_reset = 0u;
    fw->hil_pending = 0u;
    memset(&fw->last_cluster, 0, sizeof fw->last_cluster);
}

static void open_session(ratfw_t *fw, uint32_t nonce, uint8_t sysid, uint8_t compid,
                         uint8_t link_id)
{
    core_end_session(fw);
    fw->session.open = 1u;
    fw->session.nonce = nonce;
    fw->session.sysid = sysid;
    fw->session.compid = compid;
    fw->session.link_id = link_id;
    fw->since_rx = 0u;
    fw->cnt.sessions++;
}

/* The session challenge: splitmix64 over the port's entropy (ratfw_set_entropy). It need not
   be secret (only the key holder can sign a hello with it), only never repeat: a new value
   per session, and per boot from fresh entropy. 0 is never drawn (it means "none"). */
void core_draw_challenge(ratfw_t *fw)
{
    do {
        uint64_t z = (fw->rng += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        z ^= z >> 31;
        fw->challenge = (uint32_t)(z >> 32) ^ (uint32_t)z;
    } while (fw->challenge == 0u);
}

int ratfw_hello(ratfw_t *fw, uint16_t protocol_version)
{
    if (protocol_version == (uint16_t)RATFW_PROTOCOL_VERSION) {
        open_session(fw, 0u, 0u, 0u, 0u);
        return (int)RATFW_RESULT_ACCEPTED;
    }
    core_end_session(fw);
    return (int)RATFW_RESULT_INVALID;
}

void ratfw_session_end(ratfw_t *fw)
{
    if (fw != NULL) {
        core_end_session(fw);
    }
}

int ratfw_session_open(const ratfw_t *fw)
{
    return fw != NULL && fw->session.open;
}

/* ---- admission of received messages --------------------------------------------------------- */

static void count_refusal(ratfw_t *fw, enum ratfw_auth why)
{
    if (why == RATFW_AUTH_UNSIGNED) {
        fw->cnt.rx_unsigned++;
    } else if (why == RATFW_AUTH_BAD_SIGNATURE) {
        fw->cnt.rx_bad_signature++;
    } else if (why == RATFW_AUTH_REPLAY) {
        fw->cnt.rx_replayed++;
    } else if (why == RATFW_AUTH_FUTURE) {
        fw->cnt.rx_future++;
    }
}

enum msg_kind { KIND_READ, KIND_STOP, KIND_HELLO, KIND_PAIR, KIND_SESSION };

/* What a message may do: read-only requests and stops are obeyed from anyone (a stop fails
   safe); a hello opens a session; pairing has its own rule; everything else could move the
   robot or change its configuration and is accepted from the session's host only. */
static enum msg_kind msg_kind(enum ratfw_msg msg, uint8_t arg)
{
    switch (msg) {
    case RATFW_MSG_HELLO:
        return KIND_HELLO;
    case RATFW_MSG_SETUP_SIGNING:
        return KIND_PAIR;
    case RATFW_MSG_CALIB_GET:
        return KIND_READ;
    case RATFW_MSG_COMMAND:
        if (arg == (uint8_t)RATFW_CMD_GET_CONFIG || arg == (uint8_t)RATFW_CMD_GET_STATUS ||
            arg == (uint8_t)RATFW_CMD_RESEND_STATE) {
            return KIND_READ;
        }
        if (arg == (uint8_t)RATFW_CMD_DISARM || arg == (uint8_t)RATFW_CMD_FAULT) {
            return KIND_STOP;
        }
        return KIND_SESSION;
    default:
        return KIND_SESSION; /* heartbeat (feeds the watchdog), actions, config, calibration */
    }
}

/* A session-only request without a session: say so, so that a host knows to say hello. */
static void refuse_no_session(ratfw_t *fw, enum ratfw_msg msg, uint8_t arg)
{
    fw->cnt.no_session++;
    switch (msg) {
    case RATFW_MSG_COMMAND:
        core_send_ack(fw, arg, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_CONFIG_SET:
        core_send_ack(fw, 0u, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_CALIB_SET:
        core_send_calib(fw, arg, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_CALIB_IMU_SET:
        core_send_calib_imu(fw, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_CALIB_FEET_SET:
        core_send_calib_feet(fw, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_EST_LEGS_SET:
        core_send_est_legs(fw, arg, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_EST_SERVO_SET:
        core_send_est_servo(fw, (uint8_t)RATFW_RESULT_NO_HANDSHAKE, 0u);
        break;
    default:
        break;
    }
}

int ratfw_core_admit(ratfw_t *fw, enum ratfw_msg msg, uint8_t arg, enum ratfw_auth auth,
                     const ratfw_sender_t *from)
{
    enum msg_kind kind = msg_kind(msg, arg);
    int host = ratfw_core_from_host(fw, from);
    fw->rx_from_host = (uint8_t)(host ? 1u : 0u); /* what acts next: the host's or not */
    if (kind == KIND_HELLO || kind == KIND_PAIR) {
        count_refusal(fw, auth); /* a hello that opens no session, a pairing needing the key */
    }
    if (kind == KIND_SESSION) {
        if (auth != RATFW_AUTH_OK) {
            count_refusal(fw, auth);
            return (int)RATFW_ADMIT_REFUSED;
        }
        if (!fw->session.open) {
            refuse_no_session(fw, msg, arg);
            return (int)RATFW_ADMIT_REFUSED;
        }
        if (!host) {
            fw->cnt.rx_foreign++;
            return (int)RATFW_ADMIT_REFUSED;
        }
    }
    if (host && msg != RATFW_MSG_HELLO) { /* the session host feeds the watchdog */
        fw->since_rx = 0u;
        return (int)RATFW_ADMIT_HOST;
    }
    if (kind == KIND_STOP) {
        fw->cnt.unsigned_stops++;
    }
    return (int)RATFW_ADMIT_OTHER;
}

int ratfw_core_from_host(const ratfw_t *fw, const ratfw_sender_t *from)
{
    const ratfw_session_t *s = &fw->session;
    return from->authentic && s->open && from->sysid == s->sysid &&
           from->compid == s->compid && from->link_id == s->link_id;
}

void ratfw_core_on_seq_event(ratfw_t *fw, uint32_t skipped, uint32_t repeated)
{
    fw->cnt.seq_skipped += skipped;
    fw->cnt.seq_repeated += repeated;
    fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_SEQ_GAP);
}

/* ---- hello and signing --------------------------------------------------------------------- */

void ratfw_core_on_hello(ratfw_t *fw, uint16_t protocol_version, uint32_t nonce,
                         const ratfw_sender_t *from)
{
    if (!from->authentic) {
        /* paired and not correctly signed: identify ourselves (RAT_INFO, flag PAIRED), but
           open no session and leave the current one alone */
    } else if (fw->paired && nonce != fw->challenge) {
        /* correctly signed but not for this challenge: a hello recorded before (this boot or
           an earlier one), or a host that did not read RAT_INFO.challenge */
        fw->cnt.rx_replayed++;
        core_send_statustext(fw, (uint8_t)RATFW_SEV_WARNING, "hello: stale challenge, no session");
    } else if (protocol_version == (uint16_t)RATFW_PROTOCOL_VERSION) {
        open_session(fw, nonce, from->sysid, from->compid, from->link_id);
        core_draw_challenge(fw); /* used up: the next session needs a new one */
    } else {
        core_end_session(fw);
        core_send_statustext(fw, (uint8_t)RATFW_SEV_ERROR, "hello: protocol mismatch");
    }
    core_send_info(fw, nonce);
}

uint32_t ratfw_core_challenge(const ratfw_t *fw)
{
    return fw->challenge;
}

void ratfw_core_on_stale_hello(ratfw_t *fw, enum ratfw_auth auth, uint32_t newest,
                               const char *unit)
{
    char text[50];
    uint32_t p;
    p = core_str_put(text, 0u, sizeof text,
                     auth == RATFW_AUTH_FUTURE ? "signing: hello too new, robot at "
                                               : "signing: hello too old, robot at ");
    p = core_str_put_u32(text, p, sizeof text, newest);
    (void)core_str_put(text, p, sizeof text, unit);
    core_send_statustext(fw, (uint8_t)RATFW_SEV_WARNING, text);
}

void ratfw_core_on_setup_signing(ratfw_t *fw, const uint8_t key[RATFW_KEY_LEN],
                                 uint64_t timestamp, const ratfw_sender_t *from)
{
    uint8_t result = (uint8_t)RATFW_RESULT_ACCEPTED;
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        result = (uint8_t)RATFW_RESULT_DENIED;
    } else if (fw->paired && !(from->authentic && from->is_signed)) {
        result = (uint8_t)RATFW_RESULT_DENIED; /* re-keying needs the current key */
    } else {
        uint64_t ts = ratfw_signing_timestamp(fw);
        ratfw_set_signing_key(fw, key, timestamp > ts ? timestamp : ts);
        fw->key_changed = 1u;
        core_end_session(fw);
        core_send_statustext(fw, (uint8_t)RATFW_SEV_INFO,
                             fw->paired ? "signing: paired" : "signing: unpaired");
    }
    core_send_ack(fw, (uint8_t)RATFW_CMD_SETUP_SIGNING, result);
}

void ratfw_set_signing_key(ratfw_t *fw, const uint8_t key[RATFW_KEY_LEN], uint64_t timestamp)
{
    uint32_t i;
    uint8_t any = 0u;
    if (fw == NULL || key == NULL) {
        return;
    }
    for (i = 0u; i < RATFW_KEY_LEN; ++i) {
        any = (uint8_t)(any | key[i]);
    }
    memcpy(fw->key, key, RATFW_KEY_LEN);
    fw->paired = any ? 1u : 0u;
    fw->link_ops->set_key(fw, timestamp);
}

int ratfw_take_signing_key(ratfw_t *fw, uint8_t key[RATFW_KEY_LEN], uint64_t *timestamp)
{
    if (fw == NULL || !fw->key_changed) {
        return 0;
    }
    fw->key_changed = 0u;
    if (key != NULL) {
        memcpy(key, fw->key, RATFW_KEY_LEN);
    }
    if (timestamp != NULL) {
        *timestamp = fw->link_ops->freshness(fw);
    }
    return 1;
}

uint64_t ratfw_signing_timestamp(const ratfw_t *fw)
{
    return fw == NULL ? 0u : fw->link_ops->freshness(fw);
}

void ratfw_set_entropy(ratfw_t *fw, uint64_t seed)
{
    if (fw == NULL) {
        return;
    }
    fw->rng ^= seed;
    core_draw_challenge(fw);
}

uint32_t ratfw_challenge(const ratfw_t *fw)
{
    return fw == NULL ? 0u : fw->challenge;
}

int ratfw_paired(const ratfw_t *fw)
{
    return fw != NULL && fw->paired;
}
