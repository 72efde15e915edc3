/* RAT_BOARD_STATUS as a MAVLink 2 frame (ratboard_status.h). */
#include "ratboard_status.h"

#include <string.h>

#include "rat_hil/mavlink.h"

size_t ratboard_status_frame(const ratboard_t *b, uint32_t tick, uint8_t system_id, uint8_t *seq,
                             uint8_t *buf, size_t cap)
{
    ratboard_status_t st;
    mavlink_rat_board_status_t m;
    mavlink_status_t status;
    mavlink_message_t msg;
    if (cap < (size_t)MAVLINK_MAX_PACKET_LEN || cap < RATBOARD_STATUS_FRAME_MAX) {
        return 0u;
    }
    ratboard_status(b, &st);
    memset(&m, 0, sizeof m);
    m.tick = tick;
    m.board_ticks = st.board_ticks;
    m.bad_ticks = st.bad_ticks;
    m.safe_entries = st.safe_entries;
    m.i2c_xfers = st.i2c_xfers;
    m.i2c_failed = st.i2c_failed;
    m.fifo_overflows = st.fifo_overflows;
    m.imu_frames = st.imu_frames;
    memcpy(m.faults, st.faults, sizeof m.faults);
    m.pwm_hz = st.pwm_hz;
    m.imu_rate_hz = st.imu_rate_hz;
    m.imu_frames_per_tick = st.imu_frames_per_tick;
    memcpy(m.foot_v, st.foot_v, sizeof m.foot_v);
    memcpy(m.foot_force, st.foot_force, sizeof m.foot_force);
    m.devices = st.devices;
    m.pwm_addr = st.pwm_addr;
    m.imu_addr = st.imu_addr;
    m.adc_addr = st.adc_addr;
    m.who_am_i = st.who_am_i;
    m.pwm_prescale = st.pwm_prescale;
    m.adc_variant = st.adc_variant;
    m.feet_kind = st.feet_kind;
    m.safe = st.safe;
    m.reason = st.reason;
    m.last_error = st.last_error;
    m.contacts = st.contacts;
    memset(&status, 0, sizeof status);
    status.current_tx_seq = *seq;
    (void)mavlink_msg_rat_board_status_encode_status(system_id, (uint8_t)RATBOARD_COMPONENT_ID,
                                                     &status, &msg, &m);
    *seq = (uint8_t)(*seq + 1u);
    return (size_t)mavlink_msg_to_send_buffer(buf, &msg);
}

/* the status's fault array is the drivers' codes -1 .. -(RATDRV_N_ERR - 1) */
typedef char ratboard_faults_check[(MAVLINK_MSG_RAT_BOARD_STATUS_FIELD_FAULTS_LEN ==
                                    RATDRV_N_ERR - 1) ? 1 : -1];
