/* servolab-device: the firmware core over the emulated turntable, on the host.
 *
 *   servolab-device --listen 127.0.0.1:7100     TCP, one host at a time (a connection is a
 *                                               session, as with `servolab emulate`)
 *   servolab-device --pty                       a pseudo-terminal (HELLO starts a session)
 *   servolab-device --plant-steps < volts.txt   no link: one plant step per input line,
 *                                               prints "q qdot count" (for the tests)
 *
 * The device clock is CLOCK_MONOTONIC, less the time this process was not running when
 * a tick was due (a descheduled process is not a device that stopped receiving): ticks
 * keep their spacing in device time, and only the host's silences feed the watchdog.
 */
#define _GNU_SOURCE /* ppoll, posix_openpt, cfmakeraw */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "../core/sl_device.h"
#include "plant.h"

#define LATE_SLACK_NS 1000000LL /* a tick later than this: the process was not running */

static volatile sig_atomic_t stop;
static void on_signal(int sig)
{
    (void)sig;
    stop = 1;
}

typedef struct {
    int fd; /* where TELEMETRY and INFO go (-1: nobody) */
    int16_t mv;
    unsigned long dropped; /* bytes lost to a full buffer */
    plant *plant;
    int hold;               /* the table is held at home until the device is armed */
    unsigned long overruns; /* ticks more than LATE_SLACK_NS late (clock held) */
} link_t;

static void set_output(void *ctx, int16_t mv) { ((link_t *)ctx)->mv = mv; }

/* COUNTERS: no encoder and no receive buffer to overflow here; bytes dropped by a full
 * send buffer, and ticks run late (this process was not running when they were due). */
static void counters(void *ctx, uint16_t out[SL_BOARD_COUNTERS])
{
    const link_t *l = ctx;
    out[SL_TX_DROPPED] = (uint16_t)l->dropped;
    out[SL_TICK_OVERRUNS] = (uint16_t)l->overruns;
}

/* As the emulator: every HELLO homes the table, and it is held there (a brake, as it
 * were) until the device is armed, so that the load torque does not make it creep by an
 * amount that depends on how long the host took to arm. */
static void home(void *ctx)
{
    link_t *l = ctx;
    plant_reset(l->plant);
    l->hold = 1;
}

static void write_bytes(void *ctx, const uint8_t *bytes, uint8_t n)
{
    link_t *l = ctx;
    ssize_t w;
    if (l->fd < 0)
        return;
    w = write(l->fd, bytes, n); /* non-blocking: a full buffer drops, as a UART would */
    if (w < (ssize_t)n)
        l->dropped += (unsigned long)(n - (w > 0 ? w : 0));
}

/* Whether the host on fd has closed its end: its remaining bytes are handled first
 * (its safe stop, typically), stamped at device time dev_ns. */
static int host_gone(sl_device *dev, int fd, long long dev_ns)
{
    uint8_t buf[4096];
    for (;;) {
        ssize_t got = read(fd, buf, sizeof buf);
        if (got > 0) {
            sl_rx(dev, buf, (size_t)got, (uint32_t)(dev_ns / 1000LL));
            continue;
        }
        if (got == 0)
            return 1;
        return errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR;
    }
}

static long long mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void usage(FILE *f)
{
    fprintf(f,
            "usage: servolab-device (--listen HOST:PORT | --pty | --plant-steps) [options]\n"
            "  --rate-hz F          sampling rate, 1..1000 (default 100)\n"
            "  --watchdog-ms N      default watchdog time, 20..10000, >= 2 periods (default 50,\n"
            "                       or two periods rounded up where longer: 67 at 30 Hz)\n"
            "  --seq-start N        first seq of each session (default 0; tests of the wrap)\n"
            "  --name S             INFO name (default servolab-c)\n"
            "  --plant J,KE,KT,Ra,La,Tl,Td,ripple_amplitude,ripple_periods\n"
            "  --friction CODE:p1,p2,...   0 coulomb-viscous, 1 smooth, 2 stribeck\n"
            "  --armature 0|1  --substeps N  --u-limit V  --counts-per-rev N  --q0 R  --qdot0 R\n"
            "  (the defaults are the exp-1 plant of `servolab emulate`)\n");
}

static int bad(const char *opt, const char *val, const char *allowed)
{
    fprintf(stderr, "servolab-device: %s %s: %s\n", opt, val ? val : "(missing)", allowed);
    return 2;
}

static int parse_long(const char *s, long lo, long hi, long *out)
{
    char *end;
    long v;
    if (!s)
        return 0;
    errno = 0;
    v = strtol(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi)
        return 0;
    *out = v;
    return 1;
}

static int parse_u32(const char *s, uint32_t *out)
{
    char *end;
    unsigned long long v;
    if (!s || *s < '0' || *s > '9')
        return 0;
    errno = 0;
    v = strtoull(s, &end, 10);
    if (errno || *end || v > 0xFFFFFFFFull)
        return 0;
    *out = (uint32_t)v;
    return 1;
}

static int parse_double(const char *s, double *out)
{
    char *end;
    double v;
    if (!s)
        return 0;
    v = strtod(s, &end);
    if (end == s || *end || !isfinite(v))
        return 0;
    *out = v;
    return 1;
}

static int open_listener(const char *spec, char *url, size_t urlsz)
{
    char host[256];
    const char *colon = strrchr(spec, ':');
    struct addrinfo hints, *res;
    struct sockaddr_in sa;
    socklen_t salen = sizeof sa;
    int fd, one = 1;
    long port;
    if (!colon || colon == spec || (size_t)(colon - spec) >= sizeof host ||
        !parse_long(colon + 1, 0, 65535, &port))
        return -2;
    memcpy(host, spec, (size_t)(colon - spec));
    host[colon - spec] = 0;
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_INET;
    hints.ai_socktype = SOCK_STREAM;
    if (getaddrinfo(host, colon + 1, &hints, &res) != 0)
        return -2;
    fd = socket(AF_INET, SOCK_STREAM, 0);
    setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (fd < 0 || bind(fd, res->ai_addr, res->ai_addrlen) < 0 || listen(fd, 2) < 0) {
        fprintf(stderr, "servolab-device: cannot listen on %s: %s\n", spec, strerror(errno));
        freeaddrinfo(res);
        return -1;
    }
    freeaddrinfo(res);
    getsockname(fd, (struct sockaddr *)&sa, &salen);
    snprintf(url, urlsz, "socket://%s:%u", host, (unsigned)ntohs(sa.sin_port));
    fcntl(fd, F_SETFL, O_NONBLOCK);
    return fd;
}

static int open_pty(int *slave, char *url, size_t urlsz)
{
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    struct termios tio;
    const char *name;
    if (m < 0 || grantpt(m) < 0 || unlockpt(m) < 0 || !(name = ptsname(m)))
        return -1;
    snprintf(url, urlsz, "%s", name);
    *slave = open(name, O_RDWR | O_NOCTTY); /* held open: the master never sees EIO */
    if (*slave >= 0 && tcgetattr(*slave, &tio) == 0) {
        cfmakeraw(&tio);
        tcsetattr(*slave, TCSANOW, &tio);
    }
    fcntl(m, F_SETFL, O_NONBLOCK);
    return m;
}

static int plant_steps(plant *p, double period)
{
    char line[128];
    while (fgets(line, sizeof line, stdin)) {
        double v;
        line[strcspn(line, "\r\n")] = 0;
        if (!parse_double(line, &v))
            return bad("--plant-steps input", line, "one voltage [V] per line");
        plant_step(p, v, period);
        printf("%.17g %.17g %ld\n", p->x[0], p->x[1], (long)plant_count(p));
    }
    return 0;
}

int main(int argc, char **argv)
{
    sl_config cfg = {0, 10000, 10000, 50, "servolab-c"};
    plant pl;
    const char *listen_spec = NULL;
    int use_pty = 0, steps = 0, i, watchdog_given = 0;
    double rate_hz = 100.0, u_limit = 10.0;
    uint32_t seq_start = 0;
    link_t lk = {-1, 0, 0, NULL, 1, 0};
    sl_board board = {set_output, write_bytes, home, &lk, counters};
    sl_device dev;
    char url[300];
    int lfd = -1, client = -1, master = -1, slave = -1;
    long long period_ns, t0, lost = 0, next_tick;
    unsigned long ticks = 0, late = 0, sessions = 0, rejected = 0;
    double worst_late_ms = 0.0;

    plant_exp1(&pl);
    for (i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        long n;
        double x[N_PLANT];
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            usage(stdout);
            return 0;
        } else if (!strcmp(a, "--listen")) {
            if (!v)
                return bad(a, v, "HOST:PORT expected");
            listen_spec = v;
            i++;
        } else if (!strcmp(a, "--pty")) {
            use_pty = 1;
        } else if (!strcmp(a, "--plant-steps")) {
            steps = 1;
        } else if (!strcmp(a, "--rate-hz")) {
            if (!parse_double(v, &rate_hz) || rate_hz < 1.0 || rate_hz > 1000.0)
                return bad(a, v, "a rate in 1..1000 Hz");
            i++;
        } else if (!strcmp(a, "--watchdog-ms")) {
            if (!parse_long(v, SL_WATCHDOG_MIN_MS, SL_WATCHDOG_MAX_MS, &n))
                return bad(a, v, "an integer in 20..10000 (and at least two periods)");
            cfg.watchdog_ms = (uint16_t)n;
            watchdog_given = 1;
            i++;
        } else if (!strcmp(a, "--seq-start")) {
            if (!parse_u32(v, &seq_start))
                return bad(a, v, "an integer in 0..4294967295");
            i++;
        } else if (!strcmp(a, "--name")) {
            if (!v || strlen(v) > 16)
                return bad(a, v, "at most 16 ASCII characters");
            memset(cfg.name, 0, sizeof cfg.name);
            memcpy(cfg.name, v, strlen(v));
            i++;
        } else if (!strcmp(a, "--plant")) {
            int k = v ? plant_parse_list(v, x, N_PLANT) : -1, j;
            if (k != N_PLANT || x[0] <= 0.0 || x[3] <= 0.0)
                return bad(a, v, "9 numbers J,KE,KT,Ra,La,Tl,Td,ripple_amplitude,ripple_periods (J, Ra > 0)");
            for (j = 0; j < N_PLANT; j++)
                pl.pp[j] = x[j];
            i++;
        } else if (!strcmp(a, "--friction")) {
            int k = -1, j, code = -1;
            if (v && (v[0] >= '0' && v[0] <= '2') && v[1] == ':') {
                code = v[0] - '0';
                k = plant_parse_list(v + 2, x, 6);
            }
            if (k < 0 || (code == 0 && k != 3) || (code == 1 && k != 6) || (code == 2 && k != 5))
                return bad(a, v, "0:Tc,B,width | 1:a1,a2,a3,b1,b2,b3 | 2:Tc,Ts,vs,B,width");
            pl.fcode = code;
            for (j = 0; j < 6; j++)
                pl.fp[j] = j < k ? x[j] : 0.0;
            i++;
        } else if (!strcmp(a, "--armature")) {
            if (!parse_long(v, 0, 1, &n))
                return bad(a, v, "0 or 1");
            pl.armature = (int)n;
            i++;
        } else if (!strcmp(a, "--substeps")) {
            if (!parse_long(v, 1, 1000, &n))
                return bad(a, v, "an integer in 1..1000");
            pl.substeps = (int)n;
            i++;
        } else if (!strcmp(a, "--u-limit")) {
            if (!parse_double(v, &u_limit) || u_limit <= 0.0 || u_limit > 32.767)
                return bad(a, v, "a voltage in (0, 32.767] V");
            i++;
        } else if (!strcmp(a, "--counts-per-rev")) {
            if (!parse_long(v, 1, 0x7FFFFFFFL, &n))
                return bad(a, v, "a positive integer");
            pl.counts_per_rev = (uint32_t)n;
            i++;
        } else if (!strcmp(a, "--q0")) {
            if (!parse_double(v, &pl.q0))
                return bad(a, v, "a finite number [rad]");
            i++;
        } else if (!strcmp(a, "--qdot0")) {
            if (!parse_double(v, &pl.qdot0))
                return bad(a, v, "a finite number [rad/s]");
            i++;
        } else {
            return bad("argument", a, "see servolab-device --help");
        }
    }
    if (pl.armature && pl.pp[P_LA] <= 0.0)
        return bad("--armature", "1", "needs La > 0 in --plant");
    if ((listen_spec != NULL) + use_pty + steps != 1)
        return bad("mode", NULL, "exactly one of --listen HOST:PORT, --pty, --plant-steps");
    pl.u_limit = u_limit;
    plant_reset(&pl);
    cfg.period_us = (uint32_t)llround(1e6 / rate_hz);
    cfg.counts_per_rev = pl.counts_per_rev;
    cfg.u_limit_mv = (uint16_t)llround(u_limit * 1000.0);
    if (!watchdog_given && cfg.watchdog_ms < sl_min_watchdog_ms(cfg.period_us))
        cfg.watchdog_ms = (uint16_t)sl_min_watchdog_ms(cfg.period_us); /* 30 Hz: 67 ms */
    if (cfg.watchdog_ms < sl_min_watchdog_ms(cfg.period_us)) {
        char w[16], allowed[96];
        snprintf(w, sizeof w, "%u", (unsigned)cfg.watchdog_ms);
        snprintf(allowed, sizeof allowed,
                 "at least two periods of --rate-hz, rounded up: %lu..10000 at %g Hz",
                 (unsigned long)sl_min_watchdog_ms(cfg.period_us), rate_hz);
        return bad("--watchdog-ms", w, allowed);
    }
    if (steps)
        return plant_steps(&pl, cfg.period_us * 1e-6);

    if (listen_spec) {
        lfd = open_listener(listen_spec, url, sizeof url);
        if (lfd == -2)
            return bad("--listen", listen_spec, "HOST:PORT with a port in 0..65535");
        if (lfd < 0)
            return 2; /* the port is taken (or not ours): one line said why */
    } else {
        master = open_pty(&slave, url, sizeof url);
        if (master < 0) {
            fprintf(stderr, "servolab-device: cannot open a pty: %s\n", strerror(errno));
            return 1;
        }
        lk.fd = master;
        sessions = 1;
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    lk.plant = &pl;
    sl_init(&dev, &cfg, &board, seq_start);
    printf("servolab-device: %s (%s, %g Hz, %u counts/rev, |u| <= %g V, watchdog %u ms, "
           "protocol %d); device URL %s\n",
           listen_spec ? "listening" : "pty", cfg.name, rate_hz, (unsigned)cfg.counts_per_rev,
           u_limit, (unsigned)cfg.watchdog_ms, SL_PROTOCOL_VERSION, url);
    fflush(stdout);

    period_ns = (long long)cfg.period_us * 1000LL;
    t0 = mono_ns();
    next_tick = t0;
    while (!stop) {
        struct pollfd fds[2];
        int nfds = 0, r;
        long long now = mono_ns(), wait = next_tick - now;
        struct timespec ts;
        if (wait < 0)
            wait = 0;
        ts.tv_sec = (time_t)(wait / 1000000000LL);
        ts.tv_nsec = (long)(wait % 1000000000LL);
        if (lfd >= 0) {
            fds[nfds].fd = lfd;
            fds[nfds++].events = POLLIN;
        }
        if (client >= 0 || master >= 0) {
            fds[nfds].fd = client >= 0 ? client : master;
            fds[nfds++].events = POLLIN;
        }
        r = ppoll(fds, (nfds_t)nfds, &ts, NULL);
        if (r < 0 && errno != EINTR)
            break;
        now = mono_ns();
        if (now - next_tick > LATE_SLACK_NS) { /* not running when due: hold the device clock */
            long long behind = now - next_tick;
            lost += behind;
            next_tick = now;
            late++;
            lk.overruns++;
            if (behind / 1e6 > worst_late_ms)
                worst_late_ms = behind / 1e6;
        }
        /* received bytes first, stamped with the device time they were read at (never
         * after the tick that follows: the clock was held above) */
        if (client >= 0 || master >= 0) {
            uint8_t buf[4096];
            ssize_t got = read(client >= 0 ? client : master, buf, sizeof buf);
            if (got > 0) {
                sl_rx(&dev, buf, (size_t)got, (uint32_t)((now - t0 - lost) / 1000LL));
            } else if (client >= 0 && (got == 0 || (errno != EAGAIN && errno != EINTR))) {
                close(client); /* the host went away: safe state, wait for the next one */
                client = lk.fd = -1;
                sl_power_on(&dev, seq_start); /* disarmed, zero output */
            }
        }
        if (lfd >= 0) {
            int c = accept(lfd, NULL, NULL);
            if (c >= 0 && client >= 0 && host_gone(&dev, client, now - t0 - lost)) {
                /* the old host sent its last bytes and closed, and the newcomer came
                 * before this loop read that end of connection: the old session ends
                 * here (issue 23, defect 4: it used to be rejected as a second host) */
                close(client);
                client = lk.fd = -1;
                sl_power_on(&dev, seq_start);
            }
            if (c >= 0 && client >= 0) {
                close(c); /* one host at a time */
                rejected++;
            } else if (c >= 0) {
                int one = 1;
                fcntl(c, F_SETFL, O_NONBLOCK);
                setsockopt(c, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
                client = lk.fd = c;
                sessions++;
                /* a connection is a power-on, as with the emulator: seq at --seq-start,
                 * time_us at 0, counters at zero, the table homed */
                sl_power_on(&dev, seq_start);
                home(&lk);
                t0 = mono_ns();
                lost = 0;
                next_tick = t0;
            }
        }
        now = mono_ns();
        if (now >= next_tick) {
            sl_tick(&dev, (uint32_t)((next_tick - t0 - lost) / 1000LL), plant_count(&pl));
            if (dev.armed)
                lk.hold = 0;
            if (!lk.hold)
                plant_step(&pl, lk.mv / 1000.0, cfg.period_us * 1e-6);
            next_tick += period_ns;
            ticks++;
        }
    }
    fprintf(stderr,
            "servolab-device: %lu ticks, %lu session(s), %lu rejected, %lu watchdog trip(s); "
            "%lu tick(s) more than 1 ms late (device clock held, worst %.1f ms); %lu byte(s) "
            "dropped by a full buffer\n",
            ticks, sessions, rejected, (unsigned long)dev.trips, late, worst_late_ms, lk.dropped);
    return 0;
}
