/*
 * ratfw_vectors.c - golden vectors of the rat_hil dialect, C side (host tool, not firmware).
 *
 *   ratfw_vectors messages      JSON: every message of the dialect in three variants
 *                               (pattern, zero tail, extremes), field values and the frame
 *                               that the generated C encoder makes -> tests/vectors/messages.json
 *   ratfw_vectors decode        hex frames on stdin (one per line) -> one JSON line each with
 *                               the fields decoded by the generated C parser/decoder and
 *                               whether re-encoding gives the same bytes
 *   ratfw_vectors session       JSON: a scripted session of the firmware core (host frames in,
 *                               ticks, firmware frames out) -> tests/vectors/session.json
 *
 * tests/test_protocol.py compares these with pymavlink byte for byte, in both directions.
 */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <stddef.h> /* offsetof, used by the generated message info tables */

#define MAVLINK_USE_MESSAGE_INFO
#include "rat_hil/mavlink.h"

#include "ratfw/ratfw.h"

/* Every message of the dialect: X(lower_name, UPPER_NAME, sent_by_host). */
#define RAT_MESSAGES(X)                                                                      \
    X(heartbeat, HEARTBEAT, 0)                                                               \
    X(rat_heartbeat, RAT_HEARTBEAT, 1)                                                       \
    X(rat_hello, RAT_HELLO, 1)                                                               \
    X(rat_info, RAT_INFO, 0)                                                                 \
    X(rat_command, RAT_COMMAND, 1)                                                           \
    X(rat_command_ack, RAT_COMMAND_ACK, 0)                                                   \
    X(rat_config_set, RAT_CONFIG_SET, 1)                                                     \
    X(rat_config, RAT_CONFIG, 0)                                                             \
    X(rat_action, RAT_ACTION, 1)                                                             \
    X(rat_cluster_state, RAT_CLUSTER_STATE, 0)                                               \
    X(rat_auto_action, RAT_AUTO_ACTION, 0)                                                   \
    X(rat_tick_telemetry, RAT_TICK_TELEMETRY, 0)                                             \
    X(rat_hil_sensor, RAT_HIL_SENSOR, 1)                                                     \
    X(rat_hil_servo, RAT_HIL_SERVO, 0)                                                       \
    X(rat_statustext, RAT_STATUSTEXT, 0)                                                     \
    X(rat_status, RAT_STATUS, 0)                                                             \
    X(rat_calib_get, RAT_CALIB_GET, 1)                                                       \
    X(rat_calib_set, RAT_CALIB_SET, 1)                                                       \
    X(rat_calib, RAT_CALIB, 0)                                                               \
    X(rat_calib_imu_set, RAT_CALIB_IMU_SET, 1)                                               \
    X(rat_calib_imu, RAT_CALIB_IMU, 0)                                                       \
    X(rat_calib_feet_set, RAT_CALIB_FEET_SET, 1)                                             \
    X(rat_calib_feet, RAT_CALIB_FEET, 0)                                                     \
    X(rat_est_legs_set, RAT_EST_LEGS_SET, 1)                                                 \
    X(rat_est_legs, RAT_EST_LEGS, 0)                                                         \
    X(rat_est_servo_set, RAT_EST_SERVO_SET, 1)                                               \
    X(rat_est_servo, RAT_EST_SERVO, 0)                                                       \
    X(rat_sitl_truth, RAT_SITL_TRUTH, 0)                                                     \
    X(rat_hil_frame, RAT_HIL_FRAME, 0)                                                       \
    X(rat_hil_clock, RAT_HIL_CLOCK, 1)                                                       \
    X(rat_setup_signing, RAT_SETUP_SIGNING, 1)                                               \
    X(rat_board_status, RAT_BOARD_STATUS, 0)

typedef union any_msg {
#define X(lname, UNAME, host) mavlink_##lname##_t lname;
    RAT_MESSAGES(X)
#undef X
    unsigned char bytes[MAVLINK_MAX_PAYLOAD_LEN];
} any_msg_t;

static uint16_t encode(uint32_t msgid, uint8_t sysid, uint8_t compid, mavlink_status_t *st,
                       mavlink_message_t *msg, const any_msg_t *u)
{
    switch (msgid) {
#define X(lname, UNAME, host)                                                                \
    case MAVLINK_MSG_ID_##UNAME:                                                             \
        return mavlink_msg_##lname##_encode_status(sysid, compid, st, msg, &u->lname);
        RAT_MESSAGES(X)
#undef X
    default:
        return 0u;
    }
}

static size_t decode(const mavlink_message_t *msg, any_msg_t *u)
{
    memset(u, 0, sizeof *u);
    switch (msg->msgid) {
#define X(lname, UNAME, host)                                                                \
    case MAVLINK_MSG_ID_##UNAME:                                                             \
        mavlink_msg_##lname##_decode(msg, &u->lname);                                        \
        return sizeof(u->lname);
        RAT_MESSAGES(X)
#undef X
    default:
        return 0u;
    }
}

static int sent_by_host(uint32_t msgid)
{
    switch (msgid) {
#define X(lname, UNAME, host)                                                                \
    case MAVLINK_MSG_ID_##UNAME:                                                             \
        return host;
        RAT_MESSAGES(X)
#undef X
    default:
        return 0;
    }
}

static const uint32_t all_ids[] = {
#define X(lname, UNAME, host) MAVLINK_MSG_ID_##UNAME,
    RAT_MESSAGES(X)
#undef X
};

/* ---- JSON output ----------------------------------------------------------------------- */

static void put_hex(const uint8_t *b, size_t n)
{
    size_t i;
    putchar('"');
    for (i = 0u; i < n; ++i) {
        printf("%02x", b[i]);
    }
    putchar('"');
}

static void put_float(float f)
{
    if (isnan(f)) {
        printf("NaN");
    } else if (isinf(f)) {
        printf(f > 0.0f ? "Infinity" : "-Infinity");
    } else {
        printf("%.9g", (double)f);
    }
}

static void put_string(const char *s, size_t max)
{
    size_t i;
    putchar('"');
    for (i = 0u; i < max && s[i] != '\0'; ++i) {
        unsigned char c = (unsigned char)s[i];
        if (c == '"' || c == '\\') {
            printf("\\%c", c);
        } else if (c < 0x20u || c >= 0x7Fu) {
            printf("\\u%04x", c);
        } else {
            putchar((int)c);
        }
    }
    putchar('"');
}

static void put_scalar(const unsigned char *p, mavlink_message_type_t t)
{
    switch (t) {
    case MAVLINK_TYPE_UINT8_T: {
        uint8_t v;
        memcpy(&v, p, sizeof v);
        printf("%u", (unsigned)v);
        break;
    }
    case MAVLINK_TYPE_INT8_T: {
        int8_t v;
        memcpy(&v, p, sizeof v);
        printf("%d", (int)v);
        break;
    }
    case MAVLINK_TYPE_UINT16_T: {
        uint16_t v;
        memcpy(&v, p, sizeof v);
        printf("%u", (unsigned)v);
        break;
    }
    case MAVLINK_TYPE_INT16_T: {
        int16_t v;
        memcpy(&v, p, sizeof v);
        printf("%d", (int)v);
        break;
    }
    case MAVLINK_TYPE_UINT32_T: {
        uint32_t v;
        memcpy(&v, p, sizeof v);
        printf("%lu", (unsigned long)v);
        break;
    }
    case MAVLINK_TYPE_INT32_T: {
        int32_t v;
        memcpy(&v, p, sizeof v);
        printf("%ld", (long)v);
        break;
    }
    case MAVLINK_TYPE_UINT64_T: {
        uint64_t v;
        memcpy(&v, p, sizeof v);
        printf("%llu", (unsigned long long)v);
        break;
    }
    case MAVLINK_TYPE_FLOAT: {
        float v;
        memcpy(&v, p, sizeof v);
        put_float(v);
        break;
    }
    case MAVLINK_TYPE_DOUBLE: {
        double v;
        memcpy(&v, p, sizeof v);
        if (isnan(v)) {
            printf("NaN");
        } else if (isinf(v)) {
            printf(v > 0.0 ? "Infinity" : "-Infinity");
        } else {
            printf("%.17g", v);
        }
        break;
    }
    default:
        printf("null");
        break;
    }
}

static size_t type_size(mavlink_message_type_t t)
{
    switch (t) {
    case MAVLINK_TYPE_CHAR:
    case MAVLINK_TYPE_UINT8_T:
    case MAVLINK_TYPE_INT8_T:
        return 1u;
    case MAVLINK_TYPE_UINT16_T:
    case MAVLINK_TYPE_INT16_T:
        return 2u;
    case MAVLINK_TYPE_UINT32_T:
    case MAVLINK_TYPE_INT32_T:
    case MAVLINK_TYPE_FLOAT:
        return 4u;
    default:
        return 8u;
    }
}

static void put_fields(const mavlink_message_info_t *info, const any_msg_t *u)
{
    unsigned f;
    printf("{");
    for (f = 0u; f < info->num_fields; ++f) {
        const mavlink_field_info_t *fi = &info->fields[f];
        const unsigned char *p = u->bytes + fi->structure_offset;
        printf("%s\"%s\": ", f ? ", " : "", fi->name);
        if (fi->type == MAVLINK_TYPE_CHAR) {
            put_string((const char *)p, fi->array_length ? fi->array_length : 1u);
        } else if (fi->array_length > 0u) {
            unsigned e;
            printf("[");
            for (e = 0u; e < fi->array_length; ++e) {
                printf("%s", e ? ", " : "");
                put_scalar(p + e * type_size(fi->type), fi->type);
            }
            printf("]");
        } else {
            put_scalar(p, fi->type);
        }
    }
    printf("}");
}

/* ---- deterministic field values ---------------------------------------------------------- */

enum { VAR_PATTERN = 0, VAR_ZERO_TAIL = 1, VAR_EXTREMES = 2, N_VARIANTS = 3 };
static const char *const variant_names[N_VARIANTS] = {"pattern", "zero_tail", "extremes"};

static void fill_value(unsigned char *p, mavlink_message_type_t t, int var, unsigned f,
                       unsigned e)
{
    const unsigned k = 7u * f + 3u * e + 1u;
    if (var == VAR_ZERO_TAIL && !(f == 0u && e == 0u)) {
        return; /* zero: exercises MAVLink 2 trailing-zero truncation */
    }
    switch (t) {
    case MAVLINK_TYPE_UINT8_T: {
        uint8_t v = (uint8_t)(var == VAR_EXTREMES ? 0xFFu : (17u * k + 3u) & 0xFFu);
        memcpy(p, &v, sizeof v);
        break;
    }
    case MAVLINK_TYPE_INT8_T: {
        int8_t v = (int8_t)(var == VAR_EXTREMES ? -128 : -(int)(k % 100u) - 1);
        memcpy(p, &v, sizeof v);
        break;
    }
    case MAVLINK_TYPE_UINT16_T: {
        uint16_t v = (uint16_t)(var == VAR_EXTREMES ? 0xFFFFu : 1000u + 257u * k);
        memcpy(p, &v, sizeof v);
        break;
    }
    case MAVLINK_TYPE_INT16_T: {
        int16_t v = (int16_t)(var == VAR_EXTREMES ? -32768 : -(int)(1000u + k));
        memcpy(p, &v, sizeof v);
        break;
    }
    case MAVLINK_TYPE_UINT32_T: {
        uint32_t v = var == VAR_EXTREMES ? 0xFFFFFFFFu : 0x01020304u * k + 0x10u * e;
        memcpy(p, &v, sizeof v);
        break;
    }
    case MAVLINK_TYPE_INT32_T: {
        int32_t v = var == VAR_EXTREMES ? (int32_t)(-2147483647 - 1) : -(int32_t)(12345u * k);
        memcpy(p, &v, sizeof v);
        break;
    }
    case MAVLINK_TYPE_UINT64_T: {
        uint64_t v = var == VAR_EXTREMES ? UINT64_MAX : 0x0102030405060708ull * k;
        memcpy(p, &v, sizeof v);
        break;
    }
    case MAVLINK_TYPE_FLOAT: {
        float v;
        if (var == VAR_EXTREMES) {
            static const float ext[6] = {0.0f, 0.0f, 0.0f, FLT_MAX, -FLT_MIN, -0.0f};
            unsigned i = k % 6u;
            v = i == 0u ? NAN : i == 1u ? INFINITY : i == 2u ? -INFINITY : ext[i];
            if (i == 5u) {
                v = -(float)k * 1e-42f; /* a denormal */
            }
        } else {
            v = (float)k * 0.1234567f - 1.0f;
            if (var == VAR_ZERO_TAIL) {
                v = 1.0f / 3.0f;
            }
        }
        memcpy(p, &v, sizeof v);
        break;
    }
    case MAVLINK_TYPE_DOUBLE: {
        double v;
        if (var == VAR_EXTREMES) {
            static const double ext[6] = {0.0, 0.0, 0.0, DBL_MAX, -DBL_MIN, -0.0};
            unsigned i = k % 6u;
            v = i == 0u ? (double)NAN : i == 1u ? (double)INFINITY : i == 2u ? -(double)INFINITY : ext[i];
            if (i == 5u) {
                v = -(double)k * 1e-320; /* a denormal */
            }
        } else {
            v = (double)k * 0.123456789012345 - 1.0;
            if (var == VAR_ZERO_TAIL) {
                v = 1.0 / 3.0;
            }
        }
        memcpy(p, &v, sizeof v);
        break;
    }
    default:
        break;
    }
}

static void fill_message(const mavlink_message_info_t *info, int var, any_msg_t *u)
{
    unsigned f, e;
    memset(u, 0, sizeof *u);
    for (f = 0u; f < info->num_fields; ++f) {
        const mavlink_field_info_t *fi = &info->fields[f];
        unsigned char *p = u->bytes + fi->structure_offset;
        if (fi->type == MAVLINK_TYPE_CHAR) {
            const char *text = var == VAR_PATTERN    ? "rat-hil golden vector \"quoted\" \\ ok"
                               : var == VAR_EXTREMES ? "01234567890123456789012345678901234567890123456789xx"
                                                     : "z";
            size_t n = strlen(text);
            if (n > fi->array_length) {
                n = fi->array_length; /* full field, no NUL */
            }
            memcpy(p, text, n);
            continue;
        }
        for (e = 0u; e < (fi->array_length ? fi->array_length : 1u); ++e) {
            fill_value(p + e * type_size(fi->type), fi->type, var, f, e);
        }
    }
    if (info->msgid == MAVLINK_MSG_ID_HEARTBEAT) {
        u->heartbeat.mavlink_version = 3u; /* not writable: the packer always puts 3 */
    }
}

static int cmd_messages(void)
{
    mavlink_status_t st;
    mavlink_message_t msg;
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    size_t i;
    int var, first = 1;
    unsigned seq = 0u;
    memset(&st, 0, sizeof st);
    printf("{\n  \"generator\": \"firmware/tools/ratfw_vectors messages\",\n");
    printf("  \"protocol_version\": %d,\n  \"vectors\": [\n", RAT_PROTOCOL_VERSION);
    for (i = 0u; i < sizeof all_ids / sizeof all_ids[0]; ++i) {
        const mavlink_message_info_t *info = mavlink_get_message_info_by_id(all_ids[i]);
        for (var = 0; var < N_VARIANTS; ++var) {
            any_msg_t u;
            uint8_t sysid = sent_by_host(all_ids[i]) ? 255u : 1u;
            uint8_t compid = sent_by_host(all_ids[i]) ? 190u : 1u;
            uint16_t n;
            fill_message(info, var, &u);
            st.current_tx_seq = (uint8_t)(seq * 37u + 5u);
            seq++;
            (void)encode(all_ids[i], sysid, compid, &st, &msg, &u);
            n = mavlink_msg_to_send_buffer(buf, &msg);
            printf("%s    {\"name\": \"%s\", \"id\": %lu, \"variant\": \"%s\", \"seq\": %u, "
                   "\"sysid\": %u, \"compid\": %u,\n     \"fields\": ",
                   first ? "" : ",\n", info->name, (unsigned long)all_ids[i], variant_names[var],
                   (unsigned)msg.seq, (unsigned)sysid, (unsigned)compid);
            put_fields(info, &u);
            printf(",\n     \"hex\": ");
            put_hex(buf, n);
            printf("}");
            first = 0;
        }
    }
    printf("\n  ]\n}\n");
    return 0;
}

/* ---- decode -------------------------------------------------------------------------------- */

static int hexval(int c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    return -1;
}

static int cmd_decode(void)
{
    char line[2 * MAVLINK_MAX_PACKET_LEN + 16];
    while (fgets(line, sizeof line, stdin) != NULL) {
        uint8_t bytes[MAVLINK_MAX_PACKET_LEN];
        size_t n = 0u, i;
        mavlink_message_t work, msg;
        mavlink_status_t st, tx;
        int frames = 0, bad = 0;
        for (i = 0u; line[i] != '\0' && line[i] != '\n' && n < sizeof bytes; i += 2u) {
            int hi = hexval(line[i]), lo = hexval(line[i + 1u]);
            if (hi < 0 || lo < 0) {
                break;
            }
            bytes[n++] = (uint8_t)(hi * 16 + lo);
        }
        memset(&st, 0, sizeof st);
        for (i = 0u; i < n; ++i) {
            uint8_t r = mavlink_frame_char_buffer(&work, &st, bytes[i], &msg, NULL);
            frames += r == MAVLINK_FRAMING_OK;
            bad += r == MAVLINK_FRAMING_BAD_CRC || r == MAVLINK_FRAMING_BAD_SIGNATURE;
        }
        if (frames != 1 || bad != 0) {
            printf("{\"ok\": false, \"frames\": %d, \"bad\": %d}\n", frames, bad);
            continue;
        }
        {
            const mavlink_message_info_t *info = mavlink_get_message_info_by_id(msg.msgid);
            any_msg_t u;
            mavlink_message_t again;
            uint8_t buf[MAVLINK_MAX_PACKET_LEN];
            uint16_t len;
            if (info == NULL || decode(&msg, &u) == 0u) {
                printf("{\"ok\": false, \"unknown_id\": %lu}\n", (unsigned long)msg.msgid);
                continue;
            }
            memset(&tx, 0, sizeof tx);
            tx.current_tx_seq = msg.seq;
            (void)encode(msg.msgid, msg.sysid, msg.compid, &tx, &again, &u);
            len = mavlink_msg_to_send_buffer(buf, &again);
            printf("{\"ok\": true, \"name\": \"%s\", \"id\": %lu, \"seq\": %u, \"sysid\": %u, "
                   "\"compid\": %u, \"reencoded_equal\": %s, \"fields\": ",
                   info->name, (unsigned long)msg.msgid, (unsigned)msg.seq, (unsigned)msg.sysid,
                   (unsigned)msg.compid,
                   (len == n && memcmp(buf, bytes, n) == 0) ? "true" : "false");
            put_fields(info, &u);
            printf("}\n");
        }
    }
    return 0;
}

/* ---- session ------------------------------------------------------------------------------- */

static ratfw_t fw;
static mavlink_status_t host_st;
static mavlink_message_t host_msg;
static int session_first = 1;

static void session_emit(const char *kind, const uint8_t *in, size_t n_in,
                         const ratfw_sensor_sample_t *s, int step_result)
{
    uint8_t out[RATFW_TX_RING_SIZE];
    size_t n_out = ratfw_tx_pop(&fw, out, sizeof out);
    size_t i;
    printf("%s    {\"kind\": \"%s\"", session_first ? "" : ",\n", kind);
    if (in != NULL) {
        printf(", \"in\": ");
        put_hex(in, n_in);
    }
    if (s != NULL) {
        printf(", \"sample\": {\"acc\": [");
        for (i = 0u; i < 3u; ++i) {
            printf("%s", i ? ", " : "");
            put_float(s->acc[i]);
        }
        printf("], \"gyro\": [");
        for (i = 0u; i < 3u; ++i) {
            printf("%s", i ? ", " : "");
            put_float(s->gyro[i]);
        }
        printf("], \"vel\": [");
        for (i = 0u; i < 3u; ++i) {
            printf("%s", i ? ", " : "");
            put_float(s->vel[i]);
        }
        printf("], \"quat\": [");
        for (i = 0u; i < 4u; ++i) {
            printf("%s", i ? ", " : "");
            put_float(s->quat[i]);
        }
        printf("], \"foot_force\": [");
        for (i = 0u; i < 4u; ++i) {
            printf("%s", i ? ", " : "");
            put_float(s->foot_force[i]);
        }
        printf("], \"contacts\": %u}, \"result\": %d", (unsigned)s->contacts, step_result);
    }
    printf(",\n     \"out\": ");
    put_hex(out, n_out);
    printf("}");
    session_first = 0;
}

static void session_host(const char *kind)
{
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    uint16_t n = mavlink_msg_to_send_buffer(buf, &host_msg);
    ratfw_rx(&fw, buf, n);
    session_emit(kind, buf, n, NULL, 0);
}

static void session_tick(unsigned k)
{
    ratfw_sensor_sample_t s;
    ratfw_servo_out_t out;
    int r;
    unsigned i;
    memset(&s, 0, sizeof s);
    for (i = 0u; i < 3u; ++i) {
        s.acc[i] = 0.01f * (float)(k + i);
        s.gyro[i] = 0.1f * (float)k - 0.05f * (float)i;
        s.vel[i] = 0.3f + 0.07f * (float)(k * (i + 1u));
    }
    s.quat[0] = 0.99f;
    s.quat[1] = 0.01f * (float)k;
    s.quat[2] = -0.02f;
    s.quat[3] = 0.1f / (float)(k + 1u);
    for (i = 0u; i < 4u; ++i) {
        s.foot_force[i] = (float)((k + i) % 3u) * 0.5f;
    }
    s.contacts = (uint8_t)((k % 3u == 0u) ? 0x9u : 0u);
    r = ratfw_step(&fw, &s, &out);
    session_emit("tick", NULL, 0u, &s, r);
}

static int cmd_session(void)
{
    ratfw_config_t cfg;
    const float a1[8] = {0.5f, -0.5f, 0.25f, -0.25f, 1.0f, -1.0f, 0.0f, 1.5f};
    const float a2[8] = {0.1f, 0.2f, 0.3f, 0.4f, -0.1f, -0.2f, -0.3f, -0.4f};
    unsigned k;
    ratfw_config_default(&cfg);
    ratfw_init(&fw, &cfg);
    memset(&host_st, 0, sizeof host_st);
    printf("{\n  \"generator\": \"firmware/tools/ratfw_vectors session\",\n  \"steps\": [\n");
    mavlink_msg_rat_hello_pack_status(255u, 190u, &host_st, &host_msg, 0x12345678u,
                                      RAT_PROTOCOL_VERSION);
    session_host("host");
    mavlink_msg_rat_config_set_pack_status(255u, 190u, &host_st, &host_msg,
                                           RAT_WATCHDOG_TICKS_MAX, 3u, RAT_OBS_MODE_MEAN, 1u,
                                           1u, 1u, 0u);
    session_host("host");
    mavlink_msg_rat_command_pack_status(255u, 190u, &host_st, &host_msg, RAT_CMD_ARM, 0u);
    session_host("host");
    session_tick(0u); /* lockstep: waits for the first action */
    mavlink_msg_rat_action_pack_status(255u, 190u, &host_st, &host_msg, 1u, a1);
    session_host("host");
    for (k = 1u; k <= 4u; ++k) { /* 3 ticks of cluster 1, then waiting */
        session_tick(k);
    }
    mavlink_msg_rat_action_pack_status(255u, 190u, &host_st, &host_msg, 2u, a2);
    session_host("host");
    for (k = 5u; k <= 7u; ++k) {
        session_tick(k);
    }
    mavlink_msg_rat_calib_get_pack_status(255u, 190u, &host_st, &host_msg, 0u);
    session_host("host");
    mavlink_msg_rat_command_pack_status(255u, 190u, &host_st, &host_msg, RAT_CMD_GET_STATUS, 0u);
    session_host("host");
    mavlink_msg_rat_command_pack_status(255u, 190u, &host_st, &host_msg, RAT_CMD_DISARM, 0u);
    session_host("host");
    session_tick(8u);
    printf("\n  ]\n}\n");
    return 0;
}

int main(int argc, char **argv)
{
    if (argc == 2 && strcmp(argv[1], "messages") == 0) {
        return cmd_messages();
    }
    if (argc == 2 && strcmp(argv[1], "decode") == 0) {
        return cmd_decode();
    }
    if (argc == 2 && strcmp(argv[1], "session") == 0) {
        return cmd_session();
    }
    fprintf(stderr, "usage: %s messages|decode|session\n", argv[0]);
    return 2;
}
