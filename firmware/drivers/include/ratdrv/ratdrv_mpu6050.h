/* MPU-6050 IMU driver (InvenSense register map RM-MPU-6000A rev 4.2), FIFO mode.
 *
 * ratdrv_mpu6050_init: WHO_AM_I (0x68), DEVICE_RESET, clock from the X gyro's PLL, DLPF,
 * sample-rate divider, +-16 g and +-2000 deg/s, FIFO with accelerometer and gyro (12-byte
 * frames), read back. Each tick ratdrv_mpu6050_read reads INT_STATUS (FIFO_OFLOW: the FIFO
 * is reset and the tick has no sample), FIFO_COUNT and every whole frame, and averages them
 * into the tick's sample in SI units (2048 LSB/g, 16.4 LSB/(deg/s)).
 *
 * Another part of the family at the same interface (MPU-6500, MPU-9250: WHO_AM_I 0x70 /
 * 0x71, the same registers for all of this) needs only cfg.who_am_i; a part with another
 * register map (ICM-42688, BMI270) gets its own file with these three functions. */
#ifndef RATDRV_MPU6050_H
#define RATDRV_MPU6050_H

#include "ratdrv/ratdrv_i2c.h"

#ifdef __cplusplus
extern "C" {
#endif

#define RATDRV_MPU6050_ADDR 0x68u
#define RATDRV_MPU6050_WHO_AM_I_VALUE 0x68u
#define RATDRV_MPU6050_FRAME_BYTES 12u   /* accel x y z, gyro x y z, int16 big-endian */
#define RATDRV_MPU6050_FIFO_BYTES 1024u
#define RATDRV_MPU6050_ACC_LSB_PER_G 2048.0f   /* AFS_SEL 3, +-16 g */
#define RATDRV_MPU6050_GYRO_LSB_PER_DPS 16.4f  /* FS_SEL 3, +-2000 deg/s */
#define RATDRV_STANDARD_GRAVITY 9.80665f
/** frames read per transfer (bounds the stack buffer; more are read in further transfers) */
#define RATDRV_MPU6050_READ_FRAMES 16u

/* registers */
#define RATDRV_MPU6050_SMPLRT_DIV 0x19u
#define RATDRV_MPU6050_CONFIG 0x1Au
#define RATDRV_MPU6050_GYRO_CONFIG 0x1Bu
#define RATDRV_MPU6050_ACCEL_CONFIG 0x1Cu
#define RATDRV_MPU6050_FIFO_EN 0x23u
#define RATDRV_MPU6050_INT_STATUS 0x3Au
#define RATDRV_MPU6050_USER_CTRL 0x6Au
#define RATDRV_MPU6050_PWR_MGMT_1 0x6Bu
#define RATDRV_MPU6050_FIFO_COUNTH 0x72u
#define RATDRV_MPU6050_FIFO_R_W 0x74u
#define RATDRV_MPU6050_WHO_AM_I 0x75u
#define RATDRV_MPU6050_INT_FIFO_OFLOW 0x10u
#define RATDRV_MPU6050_USER_FIFO_EN 0x40u
#define RATDRV_MPU6050_USER_FIFO_RESET 0x04u
#define RATDRV_MPU6050_PWR_DEVICE_RESET 0x80u
#define RATDRV_MPU6050_CLKSEL_PLL_XGYRO 0x01u
#define RATDRV_MPU6050_FIFO_EN_XYZG_ACCEL 0x78u

typedef struct ratdrv_mpu6050_cfg {
    uint8_t addr;       /**< 0: 0x68 */
    uint8_t who_am_i;   /**< expected WHO_AM_I (0: 0x68) */
    uint8_t dlpf_cfg;   /**< CONFIG DLPF_CFG 1..6 (0xFF: the default 2, 94/98 Hz) */
    uint8_t smplrt_div; /**< rate = 1 kHz / (1 + div) with the DLPF on (default 1: 500 Hz) */
} ratdrv_mpu6050_cfg_t;

/** One tick's IMU sample: the mean of the FIFO frames read this tick. */
typedef struct ratdrv_imu_sample {
    float acc[3];      /**< m/s^2, sensor axes */
    float gyro[3];     /**< rad/s, sensor axes */
    uint16_t n_frames; /**< frames averaged (0: no sample) */
} ratdrv_imu_sample_t;

typedef struct ratdrv_mpu6050 {
    ratdrv_i2c_t *bus;
    ratdrv_mpu6050_cfg_t cfg;
    uint8_t ready;
    uint8_t who_am_i_read; /**< what WHO_AM_I read at the last init */
    uint32_t overflows;
    uint32_t frames;       /**< frames read in all */
    uint32_t ticks;
    ratdrv_faults_t faults;
} ratdrv_mpu6050_t;

void ratdrv_mpu6050_cfg_default(ratdrv_mpu6050_cfg_t *cfg);
/** Sample rate (Hz) the configuration gives. */
float ratdrv_mpu6050_rate_hz(const ratdrv_mpu6050_cfg_t *cfg);
int ratdrv_mpu6050_init(ratdrv_mpu6050_t *dev, ratdrv_i2c_t *bus, const ratdrv_mpu6050_cfg_t *cfg);
/** The init sequence again (same configuration, fault counters kept). */
int ratdrv_mpu6050_reinit(ratdrv_mpu6050_t *dev);
/** One tick: RATDRV_OK with out->n_frames > 0, or a fault (out->n_frames 0). A FIFO
 *  overflow is recovered here (FIFO reset), a lost configuration is RATDRV_E_DEVICE_RESET
 *  (the caller re-initialises). */
int ratdrv_mpu6050_read(ratdrv_mpu6050_t *dev, ratdrv_imu_sample_t *out);

#ifdef __cplusplus
}
#endif
#endif
