/* test_port_main.c - the Cortex-M port's main loop (ports/cortex-m/main.c, built with
   RATFW_PORT_NO_MAIN) on the host, with this file as the board: its UART is the test (bytes
   into ratfw_port_uart_rx_isr, out of ratfw_port_uart_tx_isr), its 60 Hz timer a call of
   ratfw_port_timer_isr, its flash a RAM page. A calibration uploaded over the link is written
   once it settled, only while DISARMED, and is back after a reboot (the foot thresholds
   alone are an upload too); a corrupt page at boot
   leaves the default table and says so in ratfw_port_stats. */
#include "ratfw_port.h"
#include "ratfw_port_calib.h"

#include "host_side.h"
#include "ratfw_test.h"

#define PAGE_LEN 1024u

static struct {
    uint8_t page[PAGE_LEN]; /* erased: 0xFF */
    int written;            /* 1 once a record was stored (load returns the page) */
    int stores;             /* board_store_calibration calls */
    int fail_next;          /* the next write fails (returns 0) */
    uint8_t armed_at_store; /* the firmware's state at the last store */
} flash;

/* ---- the board ------------------------------------------------------------------------- */
void board_init(void)
{
}

uint32_t board_robot_id(void)
{
    return 42u;
}

int board_read_sample(ratfw_sensor_sample_t *s)
{
    s->acc[2] = 9.81f;
    s->quat[0] = 1.0f;
    return 1;
}

void board_write_pulses(const uint16_t pulse_us[RATFW_N_SERVOS])
{
    (void)pulse_us;
}

void board_uart_kick_tx(void)
{
}

int board_link_can(void)
{
    return 0;
}

void board_can_kick_tx(void)
{
}

/* the key record in "flash" (a board without entropy: board_entropy returns 0) */
static struct {
    uint8_t key[RATFW_KEY_LEN];
    uint64_t ts;
    int stored;
    int stores;
} keyrec;

int board_load_signing_key(uint8_t key[RATFW_KEY_LEN], uint64_t *timestamp)
{
    if (!keyrec.stored) {
        return 0;
    }
    memcpy(key, keyrec.key, RATFW_KEY_LEN);
    *timestamp = keyrec.ts;
    return 1;
}

void board_store_signing_key(const uint8_t key[RATFW_KEY_LEN], uint64_t timestamp)
{
    memcpy(keyrec.key, key, RATFW_KEY_LEN);
    keyrec.ts = timestamp;
    keyrec.stored = 1;
    keyrec.stores++;
}

uint64_t board_entropy(void)
{
    return 0u;
}

size_t board_load_calibration(void *blob, size_t cap)
{
    size_t n = cap < PAGE_LEN ? cap : PAGE_LEN;
    if (!flash.written) {
        return 0u;
    }
    memcpy(blob, flash.page, n);
    return n;
}

int board_store_calibration(const void *blob, size_t n)
{
    flash.stores++;
    flash.armed_at_store = ratfw_state(ratfw_port_firmware());
    if (flash.fail_next) {
        flash.fail_next = 0;
        return 0;
    }
    memset(flash.page, 0xFF, sizeof flash.page);
    memcpy(flash.page, blob, n);
    flash.written = 1;
    return 1;
}

void board_idle(void)
{
}

/* ---- the host side ---------------------------------------------------------------------- */
static host_t host;

static void send_frame(void)
{
    uint16_t i;
    for (i = 0u; i < host.frame_len; ++i) {
        ratfw_port_uart_rx_isr(host.frame[i]);
    }
}

/* One 60 Hz frame: the timer interrupt, a pass of the main loop, the UART's bytes parsed
   into host.msgs. */
static void frame(void)
{
    uint8_t b;
    ratfw_port_timer_isr();
    ratfw_port_poll();
    while (ratfw_port_uart_tx_isr(&b)) {
        mavlink_message_t m;
        if (mavlink_frame_char_buffer(&host.rx_work, &host.rx_status, b, &m, NULL) ==
                MAVLINK_FRAMING_OK &&
            host.n_msgs < HOST_MAX_MSGS) {
            host.msgs[host.n_msgs++] = m;
        }
    }
}

static void frames(uint32_t n, int heartbeat)
{
    uint32_t i;
    for (i = 0u; i < n; ++i) {
        if (heartbeat) { /* keeps an armed session out of the watchdog */
            host_heartbeat(&host, NULL);
            send_frame();
        }
        frame();
    }
}

static void upload(float centre_offset)
{
    uint8_t s;
    host_clear(&host);
    for (s = 0u; s < RATFW_N_SERVOS; ++s) {
        mavlink_msg_rat_calib_set_pack_status(HOST_IDS(&host), 1490.0f + centre_offset + (float)s,
                                              520.0f, -1.0f, 1.1f, 800u, 2200u, s,
                                              (int8_t)((s & 1u) ? -1 : 1));
        host_finish(&host, NULL);
        send_frame();
        frame(); /* one message a frame, as a host sends them */
    }
    /* answered through the TX ring, all accepted */
    CHECK_EQ_INT(host_count(&host, MAVLINK_MSG_ID_RAT_CALIB), RATFW_N_SERVOS);
    CHECK_EQ_INT(mavlink_msg_rat_calib_get_result(host_last(&host, MAVLINK_MSG_ID_RAT_CALIB)),
                 RATFW_RESULT_ACCEPTED);
}

static void hello(void)
{
    host_hello(&host, NULL, RATFW_PROTOCOL_VERSION, 7u);
    send_frame();
    frame();
}

static void command(uint8_t cmd)
{
    host_command(&host, NULL, cmd);
    send_frame();
    frame();
}

static uint32_t default_hash, default_feet_hash;

static void test_boot_empty(void)
{
    ratfw_port_init();
    CHECK_EQ_INT(ratfw_port_stats()->calib_load, RATFW_PORT_CALIB_NONE);
    CHECK_EQ_INT(ratfw_calibration_hash(ratfw_port_firmware()), default_hash);
    frames(5u * RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, 0); /* the default table is not written */
}

static void test_upload_is_stored_once_settled(void)
{
    uint32_t h;
    hello();
    upload(0.0f);
    h = ratfw_calibration_hash(ratfw_port_firmware());
    CHECK(h != default_hash); /* the upload went through the UART ring into the core */
    CHECK_EQ_INT(flash.stores, 0); /* eight messages, eight frames: not settled yet */
    frames(RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, 1); /* the whole upload in one write */
    CHECK_EQ_INT(flash.armed_at_store, RATFW_STATE_DISARMED);
    CHECK_EQ_INT(ratfw_port_stats()->calib_stored, 1);
    frames(5u * RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, 1);
    /* reboot: the record is loaded, the hash is the uploaded one, nothing is rewritten */
    ratfw_port_init();
    CHECK_EQ_INT(ratfw_port_stats()->calib_load, RATFW_PORT_CALIB_LOADED);
    CHECK_EQ_INT(ratfw_calibration_hash(ratfw_port_firmware()), h);
    frames(5u * RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, 1);
}

static void test_never_while_armed(void)
{
    uint32_t h;
    int stores = flash.stores;
    hello();
    upload(5.0f);
    h = ratfw_calibration_hash(ratfw_port_firmware());
    command(RATFW_CMD_ARM); /* before it settled */
    CHECK_EQ_INT(ratfw_state(ratfw_port_firmware()), RATFW_STATE_ARMED);
    frames(10u * RATFW_PORT_CALIB_SETTLE_FRAMES, 1);
    CHECK_EQ_INT(ratfw_state(ratfw_port_firmware()), RATFW_STATE_ARMED); /* armed all along */
    CHECK_EQ_INT(flash.stores, stores);
    command(RATFW_CMD_DISARM);
    CHECK_EQ_INT(ratfw_state(ratfw_port_firmware()), RATFW_STATE_DISARMED);
    frames(RATFW_PORT_CALIB_SETTLE_FRAMES, 1);
    CHECK_EQ_INT(flash.stores, stores + 1);
    CHECK_EQ_INT(flash.armed_at_store, RATFW_STATE_DISARMED);
    ratfw_port_init();
    CHECK_EQ_INT(ratfw_port_stats()->calib_load, RATFW_PORT_CALIB_LOADED);
    CHECK_EQ_INT(ratfw_calibration_hash(ratfw_port_firmware()), h);
}

static void test_failed_write_is_retried(void)
{
    int stores = flash.stores;
    hello();
    upload(9.0f);
    flash.fail_next = 1;
    frames(RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, stores + 1);
    CHECK_EQ_INT(ratfw_port_stats()->calib_store_failed, 1);
    frames(RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, stores + 2);
    CHECK_EQ_INT(ratfw_port_stats()->calib_stored, 1);
}

static void test_feet_alone_are_stored(void)
{
    const float th[RATFW_N_FEET] = {0.5f, NAN, 2.25f, 7.0f};
    ratfw_t *fw = ratfw_port_firmware();
    uint32_t servo, imu, feet;
    int stores = flash.stores;
    hello();
    frames(5u * RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, stores); /* the previous test's table is already stored */
    servo = ratfw_calibration_hash(fw);
    imu = ratfw_imu_calibration_hash(fw);
    CHECK(servo != default_hash); /* so the record must carry it along with the feet */
    host_clear(&host);
    mavlink_msg_rat_calib_feet_set_pack_status(HOST_IDS(&host), th);
    host_finish(&host, NULL);
    send_frame();
    frame();
    CHECK_EQ_INT(host_count(&host, MAVLINK_MSG_ID_RAT_CALIB_FEET), 1);
    CHECK_EQ_INT(mavlink_msg_rat_calib_feet_get_result(host_last(&host,
                                                                 MAVLINK_MSG_ID_RAT_CALIB_FEET)),
                 RATFW_RESULT_ACCEPTED);
    feet = ratfw_foot_calibration_hash(fw);
    CHECK(feet != default_feet_hash);
    CHECK_EQ_INT(ratfw_calibration_hash(fw), servo);
    frames(RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, stores + 1);
    CHECK_EQ_INT(flash.armed_at_store, RATFW_STATE_DISARMED);
    /* reboot: all three tables back, the NaN foot still without a threshold */
    ratfw_port_init();
    fw = ratfw_port_firmware();
    CHECK_EQ_INT(ratfw_port_stats()->calib_load, RATFW_PORT_CALIB_LOADED);
    CHECK_EQ_INT(ratfw_foot_calibration_hash(fw), feet);
    CHECK_EQ_INT(ratfw_calibration_hash(fw), servo);
    CHECK_EQ_INT(ratfw_imu_calibration_hash(fw), imu);
    CHECK(isnan(ratfw_foot_calibration(fw)[1]));
    CHECK_FEQ(ratfw_foot_calibration(fw)[2], 2.25f);
    frames(5u * RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, stores + 1);
}

static void test_corrupt_page_at_boot(void)
{
    int stores = flash.stores;
    flash.page[RATFW_PORT_CALIB_HEADER_LEN + 3u] ^= 0x04u; /* a flipped bit in servo 0 */
    ratfw_port_init();
    CHECK_EQ_INT(ratfw_port_stats()->calib_load, RATFW_PORT_CALIB_BAD_CRC);
    CHECK_EQ_INT(ratfw_calibration_hash(ratfw_port_firmware()), default_hash);
    CHECK_EQ_INT(ratfw_foot_calibration_hash(ratfw_port_firmware()), default_feet_hash);
    frames(5u * RATFW_PORT_CALIB_SETTLE_FRAMES, 0);
    CHECK_EQ_INT(flash.stores, stores); /* the default table: nothing new to write */
    memset(flash.page, 0xFF, sizeof flash.page); /* an erased page */
    ratfw_port_init();
    CHECK_EQ_INT(ratfw_port_stats()->calib_load, RATFW_PORT_CALIB_BAD_MAGIC);
    CHECK_EQ_INT(ratfw_calibration_hash(ratfw_port_firmware()), default_hash);
}

/* Issue 26: a board without entropy still draws another challenge at every boot (the stored
   timestamp is bumped and stored again), so a recorded hello never opens a session. */
static void test_boots_without_entropy_draw_new_challenges(void)
{
    uint32_t c1, c2;
    memset(&keyrec, 0, sizeof keyrec);
    memset(keyrec.key, 7, sizeof keyrec.key);
    keyrec.ts = 1000u;
    keyrec.stored = 1;
    ratfw_port_init();
    c1 = ratfw_challenge(ratfw_port_firmware());
    CHECK_EQ_INT(keyrec.ts, 1001);
    CHECK_EQ_INT(keyrec.stores, 1);
    CHECK(ratfw_paired(ratfw_port_firmware()));
    ratfw_port_init(); /* a power cycle */
    c2 = ratfw_challenge(ratfw_port_firmware());
    CHECK_EQ_INT(keyrec.ts, 1002);
    CHECK(c1 != c2);
    memset(&keyrec, 0, sizeof keyrec);
}

int main(void)
{
    ratfw_t *fw;
    host_init(&host);
    memset(flash.page, 0xFF, sizeof flash.page);
    ratfw_port_init();
    fw = ratfw_port_firmware();
    default_hash = ratfw_calibration_hash(fw);
    default_feet_hash = ratfw_foot_calibration_hash(fw);
    RUN(test_boot_empty);
    RUN(test_upload_is_stored_once_settled);
    RUN(test_never_while_armed);
    RUN(test_failed_write_is_retried);
    RUN(test_feet_alone_are_stored);
    RUN(test_corrupt_page_at_boot);
    RUN(test_boots_without_entropy_draw_new_challenges);
    TEST_MAIN_END();
}
