/*
 * ratfw_linux.c - the Linux port: the firmware core as a process on the robot's computer
 * (Raspberry Pi Zero 2 W / 3 / 4 class), its drivers in the board layer (ports/board).
 *
 *   timerfd at the tick rate  -> a frame: host bytes -> ratfw_rx; ratfw_tick_begin ->
 *                                ratboard_output (PCA9685) -> ratboard_input (MPU-6050 FIFO,
 *                                foot ADC or GPIO) -> ratfw_tick_end; ratfw_tx_pop -> link
 *   host link                 -> a serial device (the Pi's UART, USB gadget serial; a pty in
 *                                tests), MAVLink; or SocketCAN (--can IFACE)
 *   I2C                       -> /dev/i2c-N (I2C_RDWR), or unix:PATH (device models)
 *   GPIO                      -> libgpiod (optional): the PCA9685's OE line, foot switches
 *   storage                   -> calibration.bin and signing.key in --state-dir, atomic
 *
 * Options: ratfw-linux --help. SIGTERM / SIGINT: servos full-off, OE off, the signing
 * timestamp stored, exit 0. docs/hardware.md has the wiring, the build and a first run.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <inttypes.h>
#include <net/if.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/random.h>
#include <sys/socket.h>
#include <sys/timerfd.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>

#include "linux_gpio.h"
#include "linux_i2c.h"
#include "linux_store.h"
#include "ratboard.h"
#include "ratboard_status.h"
#include "ratfw/ratfw.h"
#include "ratfw_port_calib.h"

#define STATUS_EVERY_FRAMES 60u   /* RAT_BOARD_STATUS once a second at 60 Hz */
#define RECOVER_EVERY_FRAMES 60u  /* a safe board, disarmed: re-initialise once a second */
#define KEY_STORE_EVERY_S 10      /* the newest signing timestamp, while it moves */
#define TX_BUF 8192u

typedef struct options {
    const char *i2c;
    const char *serial;
    const char *can;
    const char *state_dir;
    const char *gpio_chip;
    const char *jitter_log;
    int oe_line;
    int feet_gpio[4];
    int have_feet_gpio;
    int rt_prio;
    int sim;
    long baud;
    long ticks;
    float tick_hz;
    uint32_t robot_id;
} options_t;

static volatile sig_atomic_t g_stop;

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static void usage(FILE *f)
{
    fprintf(f,
            "usage: ratfw-linux --i2c /dev/i2c-1|unix:PATH (--serial DEV [--baud B] | --can IFACE)\n"
            "                   [--state-dir DIR] [--tick-hz HZ] [--rt PRIO] [--robot-id N]\n"
            "                   [--gpio-chip /dev/gpiochip0 [--oe-line N] [--feet-gpio A,B,C,D]]\n"
            "                   [--sim] [--ticks N] [--jitter-log FILE]\n"
            "  --i2c        the servo board, IMU and foot ADC's bus: a /dev/i2c-N adapter, or a\n"
            "               Unix socket served by device models (tests: rat-hil hitl)\n"
            "  --serial     the host link's serial device (MAVLink; default 1000000 baud)\n"
            "  --can        the host link on SocketCAN (e.g. can0; docs/can.md)\n"
            "  --state-dir  calibration.bin and signing.key (default /var/lib/rat-fw)\n"
            "  --rt PRIO    SCHED_FIFO at PRIO and mlockall (needs CAP_SYS_NICE)\n"
            "  --oe-line    the PCA9685's OE pin on this GPIO line (high = outputs off)\n"
            "  --feet-gpio  foot switches FL,FR,RL,RR on these lines (pressed = low) instead of\n"
            "               the ADC\n"
            "  --sim        a simulator serves the bus (RAT_CAP_SITL / SITL_TRUTH, episodes)\n"
            "  --ticks N    stop after N frames; --jitter-log: per frame ns late and ns of work\n"
            "libgpiod: %s\n",
            linux_gpio_available() ? "built in" : "not built in (no OE line, no GPIO feet)");
}

static int parse_feet(const char *s, int *out)
{
    return sscanf(s, "%d,%d,%d,%d", &out[0], &out[1], &out[2], &out[3]) == 4 ? 0 : -1;
}

static int parse(int argc, char **argv, options_t *o)
{
    static const struct option longs[] = {
        {"i2c", required_argument, NULL, 'i'},       {"serial", required_argument, NULL, 's'},
        {"can", required_argument, NULL, 'c'},       {"state-dir", required_argument, NULL, 'd'},
        {"baud", required_argument, NULL, 'b'},      {"tick-hz", required_argument, NULL, 'z'},
        {"rt", required_argument, NULL, 'r'},        {"gpio-chip", required_argument, NULL, 'g'},
        {"oe-line", required_argument, NULL, 'o'},   {"feet-gpio", required_argument, NULL, 'f'},
        {"sim", no_argument, NULL, 'S'},             {"ticks", required_argument, NULL, 'n'},
        {"jitter-log", required_argument, NULL, 'j'}, {"robot-id", required_argument, NULL, 'R'},
        {"help", no_argument, NULL, 'h'},            {NULL, 0, NULL, 0}};
    int c;
    memset(o, 0, sizeof *o);
    o->state_dir = "/var/lib/rat-fw";
    o->oe_line = -1;
    o->baud = 1000000L;
    o->tick_hz = RATFW_TICK_HZ_DEFAULT;
    o->ticks = -1;
    while ((c = getopt_long(argc, argv, "h", longs, NULL)) != -1) {
        switch (c) {
        case 'i': o->i2c = optarg; break;
        case 's': o->serial = optarg; break;
        case 'c': o->can = optarg; break;
        case 'd': o->state_dir = optarg; break;
        case 'b': o->baud = strtol(optarg, NULL, 10); break;
        case 'z': o->tick_hz = strtof(optarg, NULL); break;
        case 'r': o->rt_prio = (int)strtol(optarg, NULL, 10); break;
        case 'g': o->gpio_chip = optarg; break;
        case 'o': o->oe_line = (int)strtol(optarg, NULL, 10); break;
        case 'f':
            if (parse_feet(optarg, o->feet_gpio) != 0) {
                fprintf(stderr, "ratfw-linux: --feet-gpio wants four lines A,B,C,D\n");
                return -1;
            }
            o->have_feet_gpio = 1;
            break;
        case 'S': o->sim = 1; break;
        case 'n': o->ticks = strtol(optarg, NULL, 10); break;
        case 'j': o->jitter_log = optarg; break;
        case 'R': o->robot_id = (uint32_t)strtoul(optarg, NULL, 0); break;
        case 'h': usage(stdout); exit(0);
        default: usage(stderr); return -1;
        }
    }
    if (o->i2c == NULL || (o->serial == NULL) == (o->can == NULL) || !(o->tick_hz >= 1.0f)) {
        usage(stderr);
        return -1;
    }
    return 0;
}

/* ---- the host link ----------------------------------------------------------------------- */
static speed_t baud_of(long b)
{
    switch (b) {
    case 115200: return B115200;
    case 230400: return B230400;
    case 460800: return B460800;
    case 921600: return B921600;
    case 1000000: return B1000000;
    case 2000000: return B2000000;
    default: return B1000000;
    }
}

static int open_serial(const char *path, long baud)
{
    struct termios t;
    int fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        return -1;
    }
    if (tcgetattr(fd, &t) == 0) { /* raw 8N1: binary frames, no echo, no line editing */
        cfmakeraw(&t);
        t.c_cflag |= (tcflag_t)(CLOCAL | CREAD);
        (void)cfsetspeed(&t, baud_of(baud));
        (void)tcsetattr(fd, TCSANOW, &t);
    }
    return fd;
}

static int open_can(const char *iface)
{
    struct sockaddr_can addr;
    struct ifreq ifr;
    int fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    can_err_mask_t errs = CAN_ERR_MASK; /* error frames too: the core counts bus-off */
    if (fd < 0) {
        return -1;
    }
    memset(&ifr, 0, sizeof ifr);
    snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", iface);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
        (void)close(fd);
        return -1;
    }
    (void)setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &errs, sizeof errs);
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        (void)close(fd);
        return -1;
    }
    return fd;
}

/* Linux's can_id flags (EFF bit 31, RTR bit 30, ERR bit 29) -> the core's record (extended
   bit 31, error frame bit 30, remote bit 29: ratfw_link_can.h) and back */
static uint32_t record_id(canid_t id)
{
    uint32_t r = id & CAN_EFF_MASK;
    r |= (id & CAN_EFF_FLAG) ? 0x80000000u : 0u;
    r |= (id & CAN_ERR_FLAG) ? 0x40000000u : 0u;
    r |= (id & CAN_RTR_FLAG) ? 0x20000000u : 0u;
    return r;
}

static canid_t linux_id(uint32_t r)
{
    canid_t id = (canid_t)(r & CAN_EFF_MASK);
    id |= (r & 0x80000000u) ? CAN_EFF_FLAG : 0u;
    id |= (r & 0x20000000u) ? CAN_RTR_FLAG : 0u;
    return id;
}

typedef struct link {
    int fd;
    int can;
    uint8_t pending[TX_BUF]; /* bytes the link did not take yet (serial), whole records (CAN) */
    size_t n_pending;
    uint32_t dropped;
} link_t;

static void link_rx(link_t *l, ratfw_t *fw)
{
    if (l->can) {
        struct can_frame f;
        while (read(l->fd, &f, sizeof f) == (ssize_t)sizeof f) {
            uint8_t rec[RATFW_CAN_RECORD_LEN];
            uint32_t id = record_id(f.can_id);
            memset(rec, 0, sizeof rec);
            memcpy(rec, &id, 4u);
            rec[4] = f.can_dlc > 8u ? 8u : f.can_dlc;
            memcpy(&rec[5], f.data, rec[4]);
            (void)ratfw_rx(fw, rec, sizeof rec);
        }
        return;
    }
    for (;;) {
        uint8_t buf[1024];
        ssize_t n = read(l->fd, buf, sizeof buf);
        if (n <= 0) {
            return;
        }
        (void)ratfw_rx(fw, buf, (size_t)n);
    }
}

static void link_flush(link_t *l)
{
    if (l->can) {
        size_t off = 0u;
        while (l->n_pending - off >= RATFW_CAN_RECORD_LEN) {
            struct can_frame f;
            uint32_t id;
            memset(&f, 0, sizeof f);
            memcpy(&id, &l->pending[off], 4u);
            f.can_id = linux_id(id);
            f.can_dlc = l->pending[off + 4u] > 8u ? 8u : l->pending[off + 4u];
            memcpy(f.data, &l->pending[off + 5u], 8u);
            if (write(l->fd, &f, sizeof f) != (ssize_t)sizeof f) {
                break; /* the socket's queue is full: later */
            }
            off += RATFW_CAN_RECORD_LEN;
        }
        memmove(l->pending, &l->pending[off], l->n_pending - off);
        l->n_pending -= off;
        return;
    }
    while (l->n_pending > 0u) {
        ssize_t n = write(l->fd, l->pending, l->n_pending);
        if (n <= 0) {
            return; /* EAGAIN: the host is not reading; kept (and dropped when full) */
        }
        memmove(l->pending, &l->pending[n], l->n_pending - (size_t)n);
        l->n_pending -= (size_t)n;
    }
}

static void link_queue(link_t *l, const uint8_t *p, size_t n)
{
    if (n > sizeof l->pending - l->n_pending) {
        l->dropped += (uint32_t)n; /* nobody reads: the newest bytes are lost, counted */
        return;
    }
    memcpy(&l->pending[l->n_pending], p, n);
    l->n_pending += n;
}

static void link_pump(link_t *l, ratfw_t *fw)
{
    for (;;) {
        size_t room = sizeof l->pending - l->n_pending, n;
        if (l->can) {
            room -= room % RATFW_CAN_RECORD_LEN;
        }
        if (room == 0u) {
            break;
        }
        n = ratfw_tx_pop(fw, &l->pending[l->n_pending], room);
        if (n == 0u) {
            break;
        }
        l->n_pending += n;
        link_flush(l);
    }
    link_flush(l);
}

/* ---- storage ------------------------------------------------------------------------------ */
typedef struct store {
    const char *dir;
    uint8_t key[RATFW_KEY_LEN];
    uint8_t have_key;
    uint64_t ts_stored;
    time_t ts_at;
    ratfw_port_calib_store_t cal;
    uint32_t calib_load;
} store_t;

static void store_key(store_t *st, const uint8_t key[RATFW_KEY_LEN], uint64_t ts)
{
    uint8_t blob[RATFW_KEY_LEN + 8u];
    unsigned k;
    memcpy(blob, key, RATFW_KEY_LEN);
    for (k = 0u; k < 8u; k++) {
        blob[RATFW_KEY_LEN + k] = (uint8_t)(ts >> (8u * k));
    }
    if (linux_store_write(st->dir, LINUX_STORE_KEY, blob, sizeof blob, 0600u) != 0) {
        fprintf(stderr, "ratfw-linux: cannot store %s/%s: %s\n", st->dir, LINUX_STORE_KEY,
                strerror(errno));
        return;
    }
    memcpy(st->key, key, RATFW_KEY_LEN);
    st->have_key = 1u;
    st->ts_stored = ts;
    st->ts_at = time(NULL);
}

static void store_boot(store_t *st, ratfw_t *fw)
{
    uint8_t blob[RATFW_KEY_LEN + 8u], rec[RATFW_PORT_CALIB_MAX_LEN];
    uint64_t ts = 0u, seed = 0u;
    long n = linux_store_read(st->dir, LINUX_STORE_KEY, blob, sizeof blob);
    if (n == (long)sizeof blob) {
        unsigned k;
        for (k = 0u; k < 8u; k++) {
            ts |= (uint64_t)blob[RATFW_KEY_LEN + k] << (8u * k);
        }
        ts += 1u; /* never the same across boots (as ports/cortex-m/main.c) */
        store_key(st, blob, ts);
        ratfw_set_signing_key(fw, blob, ts);
    } else if (n != 0) {
        fprintf(stderr, "ratfw-linux: %s/%s is not a key file (%ld bytes): unpaired\n", st->dir,
                LINUX_STORE_KEY, n);
    }
    if (getrandom(&seed, sizeof seed, 0) != (ssize_t)sizeof seed) {
        seed = (uint64_t)time(NULL) ^ ((uint64_t)getpid() << 32);
    }
    ratfw_set_entropy(fw, seed ^ (ts * 0x9E3779B97F4A7C15ull));
    n = linux_store_read(st->dir, LINUX_STORE_CALIB, rec, sizeof rec);
    st->calib_load = (uint32_t)ratfw_port_calib_unpack(fw, rec, n > 0 ? (size_t)n : 0u);
    ratfw_port_calib_store_init(&st->cal, fw);
}

static void store_poll(store_t *st, ratfw_t *fw, int force_ts)
{
    uint8_t key[RATFW_KEY_LEN], rec[RATFW_PORT_CALIB_MAX_LEN];
    uint64_t ts;
    size_t n;
    if (ratfw_take_signing_key(fw, key, &ts)) {
        store_key(st, key, ts); /* rat-hil pair: at once */
    } else if (st->have_key && ratfw_signing_timestamp(fw) != st->ts_stored &&
               (force_ts || time(NULL) - st->ts_at >= KEY_STORE_EVERY_S)) {
        store_key(st, st->key, ratfw_signing_timestamp(fw));
    }
    n = ratfw_port_calib_poll(&st->cal, fw, rec, sizeof rec);
    if (n > 0u) {
        if (linux_store_write(st->dir, LINUX_STORE_CALIB, rec, n, 0644u) == 0) {
            ratfw_port_calib_stored(&st->cal);
        } else {
            fprintf(stderr, "ratfw-linux: cannot store %s/%s: %s (retried)\n", st->dir,
                    LINUX_STORE_CALIB, strerror(errno));
        }
    }
}

/* ---- real time ---------------------------------------------------------------------------- */
static void go_realtime(int prio)
{
    struct sched_param sp;
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = prio;
    if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) {
        fprintf(stderr, "ratfw-linux: SCHED_FIFO %d refused (%s): running as a normal process\n",
                prio, strerror(errno));
    }
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) { /* no page fault inside a frame */
        fprintf(stderr, "ratfw-linux: mlockall refused (%s)\n", strerror(errno));
    }
}

static int64_t ns_of(const struct timespec *t)
{
    return (int64_t)t->tv_sec * 1000000000 + t->tv_nsec;
}

/* ---- main --------------------------------------------------------------------------------- */
int main(int argc, char **argv)
{
    static ratfw_t fw;       /* 5.5 kB: not on the stack */
    static ratboard_t board;
    static linux_i2c_t bus;
    static linux_gpio_t gpio;
    static link_t link;
    static store_t store;
    options_t o;
    ratfw_config_t cfg;
    ratboard_cfg_t bcfg;
    struct itimerspec its;
    struct timespec t0;
    struct sigaction sa;
    FILE *jitter = NULL;
    uint8_t status_buf[RATBOARD_STATUS_FRAME_MAX], status_seq = 0u;
    uint32_t frames = 0u, late = 0u, pending_seed = 0u;
    uint8_t seeded = 0u;
    int tfd, rc;
    int64_t period_ns, next_ns;

    if (parse(argc, argv, &o) != 0) {
        return 2;
    }
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    (void)sigaction(SIGTERM, &sa, NULL);
    (void)sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    if (linux_i2c_open(&bus, o.i2c) != 0) {
        fprintf(stderr, "ratfw-linux: cannot open the I2C bus %s: %s\n", o.i2c, strerror(errno));
        return 1;
    }
    link.can = o.can != NULL;
    link.fd = link.can ? open_can(o.can) : open_serial(o.serial, o.baud);
    if (link.fd < 0) {
        fprintf(stderr, "ratfw-linux: cannot open the host link %s: %s\n",
                link.can ? o.can : o.serial, strerror(errno));
        return 1;
    }

    ratboard_cfg_default(&bcfg);
    if (o.gpio_chip != NULL) {
        if (linux_gpio_open(&gpio, o.gpio_chip, o.oe_line, o.have_feet_gpio ? o.feet_gpio : NULL) != 0) {
            fprintf(stderr, "ratfw-linux: GPIO %s unusable (%s): no OE line, no GPIO feet\n",
                    o.gpio_chip, linux_gpio_available() ? "cannot request the lines"
                                                        : "built without libgpiod");
        } else {
            if (o.oe_line >= 0) {
                bcfg.output_enable = linux_gpio_oe;
                bcfg.oe_ctx = &gpio;
            }
            if (o.have_feet_gpio) {
                unsigned k;
                bcfg.feet = (uint8_t)RATDRV_FEET_GPIO;
                bcfg.gpio_read = linux_gpio_foot;
                bcfg.gpio_ctx = &gpio;
                for (k = 0u; k < 4u; k++) {
                    bcfg.gpio.pin[k] = (uint16_t)k;
                }
                bcfg.gpio.active_low = 0x0Fu; /* switches to GND, pull-ups */
            }
        }
    }
    rc = ratboard_init(&board, &bcfg, &bus.ops);
    {
        ratboard_status_t st;
        ratboard_status(&board, &st);
        fprintf(stderr,
                "ratfw-linux: board %s: PCA9685 0x%02x %s (%.2f Hz), MPU-6050 0x%02x %s "
                "(WHO_AM_I 0x%02x, %.0f Hz), feet %s%s\n",
                rc == RATDRV_OK ? "up" : "SAFE", st.pwm_addr,
                (st.devices & RATBOARD_DEV_PWM) ? "ok" : "missing", (double)st.pwm_hz,
                st.imu_addr, (st.devices & RATBOARD_DEV_IMU) ? "ok" : "missing", st.who_am_i,
                (double)st.imu_rate_hz,
                st.feet_kind == RATDRV_FEET_GPIO ? "GPIO"
                : (st.devices & RATBOARD_DEV_ADC) ? (st.adc_variant ? "ADS1115 ok" : "ADS1015 ok")
                                                   : "ADC missing",
                (st.devices & RATBOARD_DEV_OE) ? ", OE line" : "");
    }

    ratfw_config_default(&cfg);
    cfg.tick_hz = o.tick_hz;
    cfg.robot_id = o.robot_id;
    if (o.sim) { /* a simulator behind the bus: the host may seed episodes, truth follows */
        cfg.port_caps = RATFW_CAP_SITL | RATFW_CAP_SITL_TRUTH;
    }
    if (ratfw_init_link(&fw, &cfg, link.can ? &ratfw_link_can : &ratfw_link_mavlink) !=
        (int)RATFW_RESULT_ACCEPTED) {
        fprintf(stderr, "ratfw-linux: the core refused the configuration\n");
        return 1;
    }
    store.dir = o.state_dir;
    store_boot(&store, &fw);
    if (store.calib_load > (uint32_t)RATFW_PORT_CALIB_NONE) {
        fprintf(stderr, "ratfw-linux: %s/%s ignored (ratfw_port_calib_result %u): the default "
                "table\n", o.state_dir, LINUX_STORE_CALIB, (unsigned)store.calib_load);
    }
    if (o.rt_prio > 0) {
        go_realtime(o.rt_prio);
    }
    if (o.jitter_log != NULL) {
        jitter = fopen(o.jitter_log, "w");
    }

    tfd = timerfd_create(CLOCK_MONOTONIC, TFD_CLOEXEC);
    period_ns = (int64_t)(1e9 / (double)o.tick_hz + 0.5);
    (void)clock_gettime(CLOCK_MONOTONIC, &t0);
    next_ns = ns_of(&t0) + period_ns;
    memset(&its, 0, sizeof its);
    its.it_interval.tv_sec = (time_t)(period_ns / 1000000000);
    its.it_interval.tv_nsec = (long)(period_ns % 1000000000);
    its.it_value.tv_sec = (time_t)(next_ns / 1000000000);
    its.it_value.tv_nsec = (long)(next_ns % 1000000000);
    if (tfd < 0 || timerfd_settime(tfd, TFD_TIMER_ABSTIME, &its, NULL) != 0) {
        fprintf(stderr, "ratfw-linux: timerfd: %s\n", strerror(errno));
        return 1;
    }
    fprintf(stderr, "ratfw-linux: running at %.1f Hz on %s, link %s\n", (double)o.tick_hz,
            o.i2c, link.can ? o.can : o.serial);

    while (!g_stop && (o.ticks < 0 || (long)frames < o.ticks)) {
        struct pollfd pf[2];
        uint64_t expirations = 0u;
        pf[0].fd = tfd;
        pf[0].events = POLLIN;
        pf[1].fd = link.fd;
        pf[1].events = (short)(POLLIN | (link.n_pending ? POLLOUT : 0));
        if (poll(pf, 2, -1) < 0) {
            continue; /* EINTR: a signal */
        }
        if (pf[1].revents & POLLIN) {
            link_rx(&link, &fw); /* between frames, as an MCU's RX interrupt fills its ring */
        }
        if (pf[0].revents & POLLIN && read(tfd, &expirations, sizeof expirations) > 0) {
            struct timespec now, done;
            ratfw_servo_out_t out;
            int64_t wake_ns;
            (void)clock_gettime(CLOCK_MONOTONIC, &now);
            wake_ns = ns_of(&now);
            if (expirations > 1u) { /* frames missed: run one, count the rest (main.c) */
                late += (uint32_t)(expirations - 1u);
                next_ns += (int64_t)(expirations - 1u) * period_ns;
            }
            link_rx(&link, &fw);
            frames++;
            rc = ratfw_tick_begin(&fw, &out);
            if (rc == (int)RATFW_STEP_OPEN) {
                ratfw_sensor_sample_t s;
                linux_i2c_tick_t t;
                (void)ratboard_output(&board, &out);
                if (o.sim) {
                    uint32_t seed;
                    if (ratfw_sitl_take_reset(&fw, &seed)) {
                        pending_seed = seed;
                        seeded = 1u;
                    }
                    t.frame = frames;
                    t.tick = ratfw_tick_count(&fw) + 1u;
                    t.cluster_id = out.cluster_id;
                    t.seed = pending_seed;
                    t.state = out.state;
                    t.tick_in_cluster = out.tick_in_cluster;
                    t.enabled = out.enabled;
                    t.seeded = seeded;
                    if (out.state != (uint8_t)RATFW_STATE_DISARMED) {
                        seeded = 0u; /* taken by this arm's episode */
                    }
                    if (linux_i2c_tick(&bus, &t) != 0) {
                        fprintf(stderr, "ratfw-linux: the simulator closed the bus\n");
                        g_stop = 1;
                    }
                }
                (void)ratboard_input(&board, &s);
                (void)ratfw_tick_end(&fw, &s);
            }
            if (ratboard_safe_changed(&board) || frames % STATUS_EVERY_FRAMES == 0u) {
                size_t n;
                if (board.board.safe) {
                    fprintf(stderr, "ratfw-linux: board safe (reason %u, last error %d)\n",
                            (unsigned)board.board.reason, (int)board.board.last_error);
                }
                n = link.can ? 0u
                             : ratboard_status_frame(&board, ratfw_tick_count(&fw),
                                                     RATFW_SYSTEM_ID_DEFAULT, &status_seq,
                                                     status_buf, sizeof status_buf);
                link_pump(&link, &fw); /* the core's frames first: never inside one */
                link_queue(&link, status_buf, n);
            }
            if (board.board.safe && ratfw_state(&fw) == (uint8_t)RATFW_STATE_DISARMED &&
                frames % RECOVER_EVERY_FRAMES == 0u) {
                (void)ratboard_recover(&board);
            }
            store_poll(&store, &fw, 0);
            link_pump(&link, &fw);
            (void)clock_gettime(CLOCK_MONOTONIC, &done);
            if (jitter != NULL) {
                fprintf(jitter, "%" PRId64 " %" PRId64 "\n", wake_ns - next_ns,
                        ns_of(&done) - wake_ns);
            }
            next_ns += period_ns;
        } else if (pf[1].revents & POLLOUT) {
            link_flush(&link);
        }
    }
    { /* outputs off whatever the core was doing, then the freshness stored */
        ratfw_servo_out_t off;
        memset(&off, 0, sizeof off);
        (void)ratboard_output(&board, &off);
        linux_gpio_close(&gpio);
        store_poll(&store, &fw, 1);
    }
    if (jitter != NULL) {
        fclose(jitter);
    }
    fprintf(stderr, "ratfw-linux: stopped after %u frames (%u late), %u link bytes dropped\n",
            (unsigned)frames, (unsigned)late, (unsigned)link.dropped);
    linux_i2c_close(&bus);
    return 0;
}
