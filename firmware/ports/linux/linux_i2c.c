/* The Linux port's I2C leaves (linux_i2c.h). */
#define _GNU_SOURCE
#include "linux_i2c.h"

#include <errno.h>
#include <fcntl.h>
#include <linux/i2c-dev.h>
#include <linux/i2c.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#define SOCK_PREFIX "unix:"

static int write_all(int fd, const uint8_t *p, size_t n)
{
    while (n > 0u) {
        ssize_t k = write(fd, p, n);
        if (k < 0) {
            if (errno == EINTR) {
                continue;
            }
            return -1;
        }
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

static int read_all(int fd, uint8_t *p, size_t n)
{
    while (n > 0u) {
        ssize_t k = read(fd, p, n);
        if (k <= 0) {
            if (k < 0 && errno == EINTR) {
                continue;
            }
            return -1;
        }
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

/* ---- /dev/i2c-N ------------------------------------------------------------------------- */
static int dev_xfer(void *ctx, uint8_t addr, const uint8_t *wr, size_t n_wr, uint8_t *rd,
                    size_t n_rd)
{
    linux_i2c_t *bus = (linux_i2c_t *)ctx;
    struct i2c_msg msgs[2];
    struct i2c_rdwr_ioctl_data data;
    unsigned n = 0u;
    if (n_wr > 0u || n_rd == 0u) { /* an address-only transfer is a write of nothing */
        msgs[n].addr = addr;
        msgs[n].flags = 0u;
        msgs[n].len = (uint16_t)n_wr;
        msgs[n].buf = (uint8_t *)(uintptr_t)wr;
        n++;
    }
    if (n_rd > 0u) {
        msgs[n].addr = addr;
        msgs[n].flags = I2C_M_RD;
        msgs[n].len = (uint16_t)n_rd;
        msgs[n].buf = rd;
        n++;
    }
    data.msgs = msgs;
    data.nmsgs = n;
    if (ioctl(bus->fd, I2C_RDWR, &data) < 0) {
        /* the adapters say ENXIO / EREMOTEIO for a NACK, ETIMEDOUT for a timeout and EAGAIN
           for lost arbitration or a bus that stays busy */
        if (errno == ETIMEDOUT) {
            return RATDRV_E_TIMEOUT;
        }
        if (errno == EAGAIN || errno == EBUSY) {
            return RATDRV_E_BUS_STUCK;
        }
        return RATDRV_E_NACK;
    }
    return RATDRV_OK;
}

static void dev_delay(void *ctx, uint32_t us)
{
    struct timespec ts;
    (void)ctx;
    ts.tv_sec = (time_t)(us / 1000000u);
    ts.tv_nsec = (long)(us % 1000000u) * 1000L;
    while (nanosleep(&ts, &ts) != 0 && errno == EINTR) {
    }
}

/* ---- the socket to the device models ------------------------------------------------------ */
static int sock_xfer(void *ctx, uint8_t addr, const uint8_t *wr, size_t n_wr, uint8_t *rd,
                     size_t n_rd)
{
    linux_i2c_t *bus = (linux_i2c_t *)ctx;
    uint8_t hdr[6];
    int8_t rc;
    hdr[0] = (uint8_t)'X';
    hdr[1] = addr;
    hdr[2] = (uint8_t)(n_wr & 0xFFu);
    hdr[3] = (uint8_t)(n_wr >> 8);
    hdr[4] = (uint8_t)(n_rd & 0xFFu);
    hdr[5] = (uint8_t)(n_rd >> 8);
    if (write_all(bus->fd, hdr, sizeof hdr) != 0 || write_all(bus->fd, wr, n_wr) != 0 ||
        read_all(bus->fd, (uint8_t *)&rc, 1u) != 0) {
        return RATDRV_E_TIMEOUT; /* the simulator is gone: nothing answers */
    }
    if (rc != 0) {
        return (int)rc;
    }
    return read_all(bus->fd, rd, n_rd) == 0 ? RATDRV_OK : RATDRV_E_TIMEOUT;
}

static void sock_delay(void *ctx, uint32_t us)
{
    linux_i2c_t *bus = (linux_i2c_t *)ctx;
    uint8_t m[5], ack;
    m[0] = (uint8_t)'D';
    memcpy(&m[1], &us, 4u); /* little-endian hosts only (x86-64, aarch64) */
    if (write_all(bus->fd, m, sizeof m) == 0) {
        (void)read_all(bus->fd, &ack, 1u);
    }
}

static int sock_recover(void *ctx)
{
    linux_i2c_t *bus = (linux_i2c_t *)ctx;
    uint8_t m = (uint8_t)'R';
    int8_t rc;
    if (write_all(bus->fd, &m, 1u) != 0 || read_all(bus->fd, (uint8_t *)&rc, 1u) != 0) {
        return RATDRV_E_TIMEOUT;
    }
    return (int)rc;
}

int linux_i2c_tick(linux_i2c_t *bus, const linux_i2c_tick_t *t)
{
    uint8_t m[1u + LINUX_I2C_TICK_BYTES], ack;
    if (!bus->sock) {
        return 0;
    }
    m[0] = (uint8_t)'T';
    memcpy(&m[1], &t->frame, 4u);
    memcpy(&m[5], &t->tick, 4u);
    memcpy(&m[9], &t->cluster_id, 4u);
    memcpy(&m[13], &t->seed, 4u);
    m[17] = t->state;
    m[18] = t->tick_in_cluster;
    m[19] = t->enabled;
    m[20] = t->seeded;
    if (write_all(bus->fd, m, sizeof m) != 0 || read_all(bus->fd, &ack, 1u) != 0) {
        return -1;
    }
    return 0;
}

int linux_i2c_open(linux_i2c_t *bus, const char *spec)
{
    memset(bus, 0, sizeof *bus);
    bus->ops.ctx = bus;
    if (strncmp(spec, SOCK_PREFIX, strlen(SOCK_PREFIX)) == 0) {
        struct sockaddr_un sa;
        const char *path = spec + strlen(SOCK_PREFIX);
        memset(&sa, 0, sizeof sa);
        sa.sun_family = AF_UNIX;
        if (strlen(path) >= sizeof sa.sun_path) {
            errno = ENAMETOOLONG;
            return -1;
        }
        memcpy(sa.sun_path, path, strlen(path) + 1u);
        bus->fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
        if (bus->fd < 0 || connect(bus->fd, (struct sockaddr *)&sa, sizeof sa) != 0) {
            return -1;
        }
        bus->sock = 1;
        bus->ops.xfer = sock_xfer;
        bus->ops.delay_us = sock_delay;
        bus->ops.recover = sock_recover;
        return 0;
    }
    bus->fd = open(spec, O_RDWR | O_CLOEXEC);
    if (bus->fd < 0) {
        return -1;
    }
    bus->ops.xfer = dev_xfer;
    bus->ops.delay_us = dev_delay;
    /* no recovery: the kernel's adapter driver does the nine clocks itself (i2c_recover_bus)
       where the controller can; user space cannot reach SCL */
    bus->ops.recover = NULL;
    return 0;
}

void linux_i2c_close(linux_i2c_t *bus)
{
    if (bus->fd >= 0) {
        (void)close(bus->fd);
    }
    bus->fd = -1;
}
