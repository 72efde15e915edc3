/* linux_i2c.h - the Linux port's I2C bus leaves behind the drivers' ops table (ratdrv_i2c.h):
 *
 *   /dev/i2c-N     the kernel's I2C adapter, one I2C_RDWR ioctl per combined transfer
 *   unix:PATH      a Unix stream socket to a server of device models (tests: the twin's
 *                  register models, rat_hil/sim/hitl_linux.py), the protocol below
 *
 * Only the leaf differs: the drivers, the board layer and the core are the same binary.
 *
 * Socket protocol (little-endian, one request, one answer, in order):
 *   'X' addr:u8 n_wr:u16 n_rd:u16 wr[n_wr]  -> rc:i8, then rd[n_rd] if rc == 0
 *   'D' us:u32                              -> 0:u8 (the models' clock advanced; no sleep)
 *   'R'                                     -> rc:i8 (bus recovery)
 *   'T' linux_i2c_tick_t                    -> 0:u8 once the simulator has run the physics of
 *                                              this tick (the outputs are written, the
 *                                              sensors are read next)
 * rc is 0 or a negative ratdrv_err. */
#ifndef LINUX_I2C_H
#define LINUX_I2C_H

#include <stdint.h>

#include "ratdrv/ratdrv_i2c.h"

/** What the socket leaf tells the simulator at each tick's sample point. */
typedef struct linux_i2c_tick {
    uint32_t frame;      /**< the port's frame counter */
    uint32_t tick;       /**< ratfw_tick_count after this tick (the cluster state's tick) */
    uint32_t cluster_id; /**< the cluster this tick belongs to */
    uint32_t seed;       /**< with seeded: RAT_CMD_SITL_RESET's seed for the next episode */
    uint8_t state;       /**< enum ratfw_state after tick_begin */
    uint8_t tick_in_cluster;
    uint8_t enabled;     /**< the core's outputs are on */
    uint8_t seeded;
} linux_i2c_tick_t;

#define LINUX_I2C_TICK_BYTES 20u

typedef struct linux_i2c {
    int fd;
    int sock;         /**< 1: the socket leaf */
    uint16_t cur_addr;
    ratdrv_i2c_t ops; /**< hand &ops to the drivers */
} linux_i2c_t;

/** Open "/dev/i2c-N" or "unix:PATH"; 0 on success, -1 (errno set) otherwise. */
int linux_i2c_open(linux_i2c_t *bus, const char *spec);
void linux_i2c_close(linux_i2c_t *bus);
/** The socket leaf's sample point (a no-op on a real bus); 0, or -1 if the simulator is gone. */
int linux_i2c_tick(linux_i2c_t *bus, const linux_i2c_tick_t *t);

#endif /* LINUX_I2C_H */
