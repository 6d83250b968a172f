/* Host unit tests of the hardware-free core (make -C firmware test). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../core/sl_cobs.h"
#include "../core/sl_crc.h"
#include "../core/sl_device.h"

static int failures, checks;
#define CHECK(cond)                                                                       \
    do {                                                                                  \
        checks++;                                                                         \
        if (!(cond)) {                                                                    \
            failures++;                                                                   \
            printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);                        \
        }                                                                                 \
    } while (0)
#define CHECK_EQ(a, b)                                                                    \
    do {                                                                                  \
        long long a_ = (long long)(a), b_ = (long long)(b);                               \
        checks++;                                                                         \
        if (a_ != b_) {                                                                   \
            failures++;                                                                   \
            printf("FAIL %s:%d: %s == %lld, expected %s == %lld\n", __FILE__, __LINE__, #a, \
                   a_, #b, b_);                                                           \
        }                                                                                 \
    } while (0)

/* ---- a fake board: records the output and the bytes written ---------------------- */
typedef struct {
    int16_t mv;
    int outputs; /* set_output_mv calls */
    uint8_t out[4096];
    size_t n;
    uint16_t counts[SL_BOARD_COUNTERS]; /* the board's error counts (COUNTERS) */
} fake_board;

static void fb_counters(void *ctx, uint16_t out[SL_BOARD_COUNTERS])
{
    const fake_board *b = ctx;
    int i;
    for (i = 0; i < SL_BOARD_COUNTERS; i++)
        out[i] = b->counts[i];
}

static void fb_set(void *ctx, int16_t mv)
{
    fake_board *b = ctx;
    b->mv = mv;
    b->outputs++;
}

static void fb_write(void *ctx, const uint8_t *bytes, uint8_t n)
{
    fake_board *b = ctx;
    if (b->n + n <= sizeof b->out) {
        memcpy(b->out + b->n, bytes, n);
        b->n += n;
    }
}

static const sl_config EMU = {10000, 10000, 10000, 50, "servolab-emu"};

static sl_device dev;
static fake_board fb;

static void setup(void)
{
    sl_board board = {fb_set, fb_write, NULL, &fb, fb_counters};
    memset(&fb, 0, sizeof fb);
    sl_init(&dev, &EMU, &board, 0);
    fb.n = 0;
}

/* Decode the frames written so far; returns the payload of the last one of type t. */
static int last_payload(uint8_t type, uint8_t *payload)
{
    size_t i, start = 0;
    int found = -1;
    for (i = 0; i < fb.n; i++) {
        if (fb.out[i] == 0) {
            uint8_t raw[256];
            int m = sl_cobs_decode(fb.out + start, i - start, raw);
            if (m >= 3 && sl_crc16(raw, (size_t)m - 2) == sl_be16(raw + m - 2) && raw[0] == type) {
                memcpy(payload, raw, (size_t)m - 2);
                found = m - 2;
            }
            start = i + 1;
        }
    }
    return found;
}

typedef struct {
    uint32_t seq, time_us, cmd_seq;
    int32_t count;
    int16_t applied_mv;
    uint8_t flags;
    uint16_t bad_cobs, bad_crc, bad_type;
} telemetry;

static telemetry tick(uint32_t now_us, int32_t count)
{
    uint8_t p[64];
    telemetry t;
    fb.n = 0;
    sl_tick(&dev, now_us, count);
    CHECK_EQ(last_payload(SL_TELEMETRY, p), 26);
    t.seq = sl_be32(p + 1);
    t.time_us = sl_be32(p + 5);
    t.count = (int32_t)sl_be32(p + 9);
    t.applied_mv = (int16_t)sl_be16(p + 13);
    t.cmd_seq = sl_be32(p + 15);
    t.flags = p[19];
    t.bad_cobs = sl_be16(p + 20);
    t.bad_crc = sl_be16(p + 22);
    t.bad_type = sl_be16(p + 24);
    return t;
}

static size_t frame_of(const uint8_t *payload, uint8_t n, uint8_t *out)
{
    return sl_frame(payload, n, out);
}

static void send(const uint8_t *payload, uint8_t n, uint32_t now_us)
{
    uint8_t w[80];
    size_t len = frame_of(payload, n, w);
    sl_rx(&dev, w, len, now_us);
}

static void hello(uint8_t version, uint32_t now)
{
    uint8_t p[2] = {SL_HELLO, version};
    send(p, 2, now);
}

static void arm(uint16_t wd, uint32_t now)
{
    uint8_t p[3] = {SL_ARM, 0, 0};
    sl_put_be16(p + 1, wd);
    send(p, 3, now);
}

static void command(uint32_t seq, int16_t mv, uint32_t now)
{
    uint8_t p[7] = {SL_COMMAND};
    sl_put_be32(p + 1, seq);
    sl_put_be16(p + 5, (uint16_t)mv);
    send(p, 7, now);
}

static void disarm(uint32_t now)
{
    uint8_t p[1] = {SL_DISARM};
    send(p, 1, now);
}

static int hexeq(const uint8_t *a, size_t n, const char *hex)
{
    size_t i;
    for (i = 0; i < n; i++) {
        unsigned v;
        while (*hex == ' ')
            hex++;
        if (sscanf(hex, "%2x", &v) != 1 || v != a[i])
            return 0;
        hex += 2;
    }
    while (*hex == ' ')
        hex++;
    return *hex == 0;
}

/* ---- framing ----------------------------------------------------------------------- */
static void test_crc_and_cobs(void)
{
    uint8_t out[300], back[300], in[253];
    size_t i, n;
    CHECK_EQ(sl_crc16((const uint8_t *)"123456789", 9), 0x29B1);
    {
        const uint8_t a[] = {0x11, 0x22, 0x00, 0x33}, z[] = {0};
        n = sl_cobs_encode(a, 4, out);
        CHECK(hexeq(out, n, "03 11 22 02 33"));
        n = sl_cobs_encode(z, 1, out);
        CHECK(hexeq(out, n, "01 01"));
    }
    srand(1);
    for (i = 0; i < 2000; i++) {
        size_t len = 1 + (size_t)rand() % 66, j;
        int m;
        for (j = 0; j < len; j++)
            in[j] = (rand() % 3 == 0) ? 0 : (uint8_t)rand();
        n = sl_cobs_encode(in, len, out);
        CHECK(n == len + 1);
        CHECK(memchr(out, 0, n) == NULL);
        m = sl_cobs_decode(out, n, back);
        CHECK(m == (int)len && memcmp(in, back, len) == 0);
    }
    { /* strict: a code byte pointing past the end, a zero code, 0xFF in a short frame */
        const uint8_t past[] = {0x05, 0x01, 0x02}, zero[] = {0x02, 0x00}, ff[] = {0xFF, 1, 2};
        CHECK_EQ(sl_cobs_decode(past, 3, back), -1);
        CHECK_EQ(sl_cobs_decode(zero, 2, back), -1);
        CHECK_EQ(sl_cobs_decode(ff, 3, back), -1);
    }
}

/* The example frames of docs/protocol.md section 9. */
static void test_conformance_vectors(void)
{
    uint8_t w[80], p[64];
    size_t n;
    const uint8_t hello_p[] = {0x01, 0x02}, hello1_p[] = {0x01, 0x01};
    const uint8_t arm_p[] = {0x02, 0x00, 0x32}, arm0_p[] = {0x02, 0x00, 0x00};
    const uint8_t cmd_p[] = {0x03, 0x00, 0x00, 0x04, 0xd2, 0xf6, 0x3c};
    const uint8_t disarm_p[] = {0x04};
    n = frame_of(hello_p, 2, w);
    CHECK(hexeq(w, n, "05 01 02 0e 7c 00"));
    n = frame_of(hello1_p, 2, w);
    CHECK(hexeq(w, n, "05 01 01 3e 1f 00"));
    n = frame_of(arm_p, 3, w);
    CHECK(hexeq(w, n, "02 02 04 32 b4 ed 00"));
    n = frame_of(arm0_p, 3, w);
    CHECK(hexeq(w, n, "02 02 01 03 a2 fc 00"));
    n = frame_of(cmd_p, 7, w);
    CHECK(hexeq(w, n, "02 03 01 07 04 d2 f6 3c a6 f1 00"));
    n = frame_of(disarm_p, 1, w);
    CHECK(hexeq(w, n, "04 04 a1 74 00"));

    /* INFO as this core sends it for the emulator's configuration */
    setup();
    hello(SL_PROTOCOL_VERSION, 0);
    CHECK(hexeq(fb.out, fb.n,
                "03 81 02 01 03 27 10 01 05 27 10 27 10 0e 32 73 65 72 76 6f 6c 61 62 2d 65 6d 75 "
                "01 01 01 03 a1 af 00"));
    /* TELEMETRY seq 1235 at 12.35 s, count -4321, -2.5 V answering 1234,
     * ARMED+HANDSHAKE+COMMAND, bad_crc 1 */
    arm(50, 12340000);
    dev.seq = 1235;
    dev.bad_crc = 1;
    command(1234, -2500, 12345000);
    fb.n = 0;
    sl_tick(&dev, 12350000, -4321);
    CHECK(hexeq(fb.out, fb.n,
                "02 82 01 03 04 d3 0a bc 72 30 ff ff ef 1f f6 3c 01 04 04 d2 19 01 01 02 01 01 03 "
                "28 ee 00"));
    CHECK_EQ(last_payload(SL_TELEMETRY, p), 26);
    /* TELEMETRY seq 0 (just wrapped), 5 ms, count 17, 0.7 V, cmd_seq 0xFFFFFFFF */
    setup();
    hello(SL_PROTOCOL_VERSION, 0);
    arm(0, 0);
    dev.seq = 0xFFFFFFFFu;
    tick(0, 0);
    command(0xFFFFFFFFu, 700, 1000);
    fb.n = 0;
    sl_tick(&dev, 5000, 17);
    CHECK(hexeq(fb.out, fb.n,
                "02 82 01 01 01 01 01 03 13 88 01 01 09 11 02 bc ff ff ff ff 19 01 01 01 01 01 03 "
                "24 84 00"));
    /* TELEMETRY seq 7, 70 ms, count 0, armed, no command yet */
    setup();
    hello(SL_PROTOCOL_VERSION, 0);
    arm(0, 65000);
    dev.seq = 7;
    fb.n = 0;
    sl_tick(&dev, 70000, 0);
    CHECK(hexeq(fb.out, fb.n,
                "02 82 01 01 02 07 04 01 11 70 01 01 01 01 01 01 01 01 01 02 09 01 01 01 01 01 03 "
                "6f b5 00"));
}

/* ---- session ----------------------------------------------------------------------- */
static void test_handshake_and_arm(void)
{
    telemetry t;
    uint8_t p[64];
    setup();
    t = tick(0, 0); /* telemetry from power-on, before any HELLO */
    CHECK_EQ(t.flags, 0);
    CHECK_EQ(t.cmd_seq, 0);
    arm(50, 1000); /* no handshake yet: rejected */
    t = tick(10000, 0);
    CHECK_EQ(t.flags, SL_FLAG_ARM_REJECTED);
    hello(1, 11000); /* another version: INFO (ours), no handshake, rejection cleared */
    CHECK_EQ(last_payload(SL_INFO, p), 30);
    CHECK_EQ(p[1], SL_PROTOCOL_VERSION);
    t = tick(20000, 0);
    CHECK_EQ(t.flags, 0);
    arm(50, 21000);
    t = tick(30000, 0);
    CHECK_EQ(t.flags, SL_FLAG_ARM_REJECTED);
    fb.n = 0;
    hello(SL_PROTOCOL_VERSION, 31000); /* INFO at once, not at the next tick */
    CHECK_EQ(last_payload(SL_INFO, p), 30);
    CHECK_EQ(sl_be16(p + 12), 50);
    CHECK_EQ(sl_be32(p + 2), 10000);
    CHECK_EQ(sl_be32(p + 6), 10000);
    CHECK_EQ(sl_be16(p + 10), 10000);
    arm(200, 32000);
    t = tick(40000, 7);
    CHECK_EQ(t.flags, SL_FLAG_ARMED | SL_FLAG_HANDSHAKE);
    CHECK_EQ(t.applied_mv, 0); /* zero until the first command */
    CHECK_EQ(t.cmd_seq, 0);
    CHECK_EQ(t.count, 7);
    CHECK_EQ(t.seq, 4); /* never reset by HELLO or ARM */
    CHECK_EQ(t.time_us, 40000);
    CHECK_EQ(dev.watchdog_ms, 200);
    fb.n = 0;
    hello(SL_PROTOCOL_VERSION, 41000); /* HELLO goes back to the default watchdog */
    CHECK_EQ(last_payload(SL_INFO, p), 30);
    CHECK_EQ(sl_be16(p + 12), 50);
    CHECK_EQ(dev.watchdog_ms, 50);
    t = tick(50000, 0);
    CHECK_EQ(t.flags, SL_FLAG_HANDSHAKE);
    CHECK_EQ(t.seq, 5);
}

/* An ARM with a watchdog out of max(20 ms, 2 periods)..10000 ms changes nothing but
 * ARM_REJECTED; an accepted ARM clears it. */
/* On a device of period ``period_us`` (and default watchdog ``config_ms``, 0: EMU's), an
 * ARM one below ``smallest`` [ms] is rejected and ``smallest``, sent at ``arm_at``, taken. */
static void check_smallest_watchdog(uint32_t period_us, uint16_t config_ms, uint16_t smallest,
                                    uint32_t arm_at)
{
    sl_config c = EMU;
    sl_board board = {fb_set, fb_write, NULL, &fb, fb_counters};
    c.period_us = period_us;
    if (config_ms)
        c.watchdog_ms = config_ms;
    sl_init(&dev, &c, &board, 0);
    hello(SL_PROTOCOL_VERSION, 0);
    arm((uint16_t)(smallest - 1), 0);
    CHECK_EQ(tick(period_us, 0).flags, SL_FLAG_HANDSHAKE | SL_FLAG_ARM_REJECTED);
    arm(smallest, arm_at);
    CHECK_EQ(tick(2 * period_us, 0).flags, SL_FLAG_HANDSHAKE | SL_FLAG_ARMED);
}

static void test_arm_range(void)
{
    static const uint16_t bad_10ms[] = {1, 19, 10001, 65535};
    telemetry t;
    size_t i;
    setup();
    hello(SL_PROTOCOL_VERSION, 0);
    for (i = 0; i < sizeof bad_10ms / sizeof bad_10ms[0]; i++) {
        arm(bad_10ms[i], 1000);
        t = tick(10000 * (uint32_t)(i + 1), 0);
        CHECK_EQ(t.flags, SL_FLAG_HANDSHAKE | SL_FLAG_ARM_REJECTED);
    }
    arm(20, 50000);
    t = tick(60000, 0);
    CHECK_EQ(t.flags, SL_FLAG_HANDSHAKE | SL_FLAG_ARMED);
    command(t.seq, 500, 61000);
    t = tick(70000, 0);
    arm(10001, 71000); /* rejected while armed: still armed, the output held */
    command(t.seq, 600, 72000);
    t = tick(80000, 0);
    CHECK_EQ(t.flags, SL_FLAG_HANDSHAKE | SL_FLAG_ARMED | SL_FLAG_COMMAND | SL_FLAG_ARM_REJECTED);
    CHECK_EQ(t.applied_mv, 600);
    arm(10000, 81000);
    t = tick(90000, 0);
    CHECK_EQ(t.flags, SL_FLAG_HANDSHAKE | SL_FLAG_ARMED);
    CHECK_EQ(dev.watchdog_ms, 10000);
    /* at 20 ms a period, the smallest watchdog is two periods: 40 ms */
    check_smallest_watchdog(20000, 0, 40, 21000);
    /* at 30 Hz (33333 us, not a whole ms) two periods are 66.666 ms: rounded UP to 67
     * (66 would trip on one late sample); issue 23, defect 3 */
    check_smallest_watchdog(33333, 67, 67, 34000);
}

static void test_command_applied_at_next_tick_and_clamped(void)
{
    telemetry t;
    setup();
    hello(SL_PROTOCOL_VERSION, 0);
    arm(50, 0);
    t = tick(10000, 0);
    command(t.seq, 2500, 11000);
    CHECK_EQ(fb.mv, 0); /* not before the tick */
    t = tick(20000, 0);
    CHECK_EQ(t.applied_mv, 2500);
    CHECK_EQ(fb.mv, 2500);
    CHECK_EQ(t.cmd_seq, t.seq - 1);
    CHECK_EQ(t.flags, SL_FLAG_ARMED | SL_FLAG_HANDSHAKE | SL_FLAG_COMMAND);
    command(t.seq, 30000, 21000);
    command(t.seq, -32768, 22000); /* the latest one wins, clamped */
    t = tick(30000, 0);
    CHECK_EQ(t.applied_mv, -10000);
    CHECK_EQ(fb.mv, -10000);
    CHECK(t.flags & SL_FLAG_SATURATED);
    t = tick(40000, 0); /* no new command: output, cmd_seq and SATURATED held */
    CHECK_EQ(t.applied_mv, -10000);
    CHECK_EQ(t.cmd_seq, t.seq - 2);
    CHECK(t.flags & SL_FLAG_SATURATED);
    command(t.seq, 10000, 41000); /* exactly the limit is not clamped */
    t = tick(50000, 0);
    CHECK_EQ(t.flags & SL_FLAG_SATURATED, 0);
    CHECK_EQ(t.applied_mv, 10000);
    command(t.seq, 12000, 51000);
    t = tick(60000, 0);
    CHECK(t.flags & SL_FLAG_SATURATED);
    arm(0, 61000); /* ARM while armed: zero, no command, SATURATED cleared, pending dropped */
    CHECK_EQ(fb.mv, 0);
    t = tick(70000, 0);
    CHECK_EQ(t.flags, SL_FLAG_ARMED | SL_FLAG_HANDSHAKE);
    CHECK_EQ(t.applied_mv, 0);
    CHECK_EQ(t.cmd_seq, 0);
    command(t.seq, 100, 71000);
    arm(0, 72000); /* discards the pending command */
    t = tick(80000, 0);
    CHECK_EQ(t.applied_mv, 0);
    CHECK_EQ(t.flags, SL_FLAG_ARMED | SL_FLAG_HANDSHAKE);
    command(t.seq, 100, 81000);
    t = tick(90000, 0);
    CHECK_EQ(t.applied_mv, 100);
    disarm(91000);
    CHECK_EQ(fb.mv, 0);
    t = tick(100000, 0);
    CHECK_EQ(t.flags, SL_FLAG_HANDSHAKE); /* DISARM is not a fault */
    CHECK_EQ(t.applied_mv, 0);
    CHECK_EQ(t.cmd_seq, 0);
    command(t.seq, 3000, 101000); /* ignored unless armed, and not pending later */
    arm(0, 102000);
    t = tick(110000, 0);
    CHECK_EQ(t.applied_mv, 0);
    CHECK_EQ(t.flags, SL_FLAG_ARMED | SL_FLAG_HANDSHAKE);
    CHECK_EQ(t.bad_type + t.bad_crc + t.bad_cobs, 0);
}

/* ---- watchdog ---------------------------------------------------------------------- */
static void watchdog_case(uint16_t wd, uint32_t gap_us)
{
    /* commands arrive gap_us after each tick; the last one answers the sample at 100 ms */
    uint32_t t_us, last = 0;
    telemetry t;
    setup();
    hello(SL_PROTOCOL_VERSION, 0);
    arm(wd, 0);
    for (t_us = 10000; t_us <= 100000; t_us += 10000) {
        t = tick(t_us, 0);
        CHECK_EQ(t.flags & SL_FLAG_TRIPPED, 0);
        command(t.seq, 1000, t_us + gap_us);
        last = t_us + gap_us;
    }
    for (;; t_us += 10000) {
        t = tick(t_us, 0);
        if (t.flags & SL_FLAG_TRIPPED)
            break;
        CHECK(t.flags & SL_FLAG_ARMED);
        CHECK_EQ(t.applied_mv, 1000);
        if (t_us > 200000000u)
            break;
    }
    /* the first tick more than wd after the last command trips; at most wd + T */
    CHECK(t_us - last > (uint32_t)wd * 1000u);
    CHECK(t_us - last <= (uint32_t)wd * 1000u + 10000u);
    CHECK_EQ(t.applied_mv, 0);
    CHECK_EQ(fb.mv, 0);
    CHECK_EQ(t.flags, SL_FLAG_HANDSHAKE | SL_FLAG_TRIPPED);
    CHECK_EQ(t.cmd_seq, 0);
    command(t.seq, 1000, t_us + 1000); /* stays at zero */
    t = tick(t_us + 10000, 0);
    CHECK_EQ(t.applied_mv, 0);
    CHECK(t.flags & SL_FLAG_TRIPPED);
    disarm(t_us + 11000); /* DISARM does not clear the trip */
    t = tick(t_us + 20000, 0);
    CHECK_EQ(t.flags, SL_FLAG_HANDSHAKE | SL_FLAG_TRIPPED);
    arm(0, t_us + 21000); /* an accepted ARM clears it; zero until a command */
    t = tick(t_us + 30000, 0);
    CHECK_EQ(t.flags, SL_FLAG_ARMED | SL_FLAG_HANDSHAKE);
    CHECK_EQ(t.applied_mv, 0);
    CHECK_EQ(dev.watchdog_ms, 50); /* ARM 0 arms with the default */
    CHECK_EQ(dev.trips, 1);
    dev.tripped = 1;
    hello(SL_PROTOCOL_VERSION, t_us + 31000); /* so does HELLO */
    CHECK_EQ(tick(t_us + 40000, 0).flags, SL_FLAG_HANDSHAKE);
}

static void test_watchdog(void)
{
    watchdog_case(50, 1);
    watchdog_case(50, 9999);
    watchdog_case(50, 5000);
    watchdog_case(20, 3000);
    watchdog_case(1000, 100);
    { /* exactly wd after the last command is not yet a trip; 1 us more is */
        telemetry t;
        setup();
        hello(SL_PROTOCOL_VERSION, 0);
        arm(50, 0);
        command(0, 500, 10000);
        t = tick(60000, 0);
        CHECK_EQ(t.flags & SL_FLAG_TRIPPED, 0);
        t = tick(60001, 0);
        CHECK(t.flags & SL_FLAG_TRIPPED);
    }
    { /* across the 32-bit wrap of device time */
        telemetry t;
        setup();
        hello(SL_PROTOCOL_VERSION, 0xFFFFF000u);
        arm(50, 0xFFFFF000u);
        t = tick(0xFFFFF000u + 40000u, 0); /* wrapped; 40 ms after the ARM */
        CHECK(t.flags & SL_FLAG_ARMED);
        t = tick(0xFFFFF000u + 50001u, 0);
        CHECK(t.flags & SL_FLAG_TRIPPED);
    }
    { /* a command stamped after the tick's latched time (it completed between the timer
       * interrupt and the tick's handling) is recent, not 2^32 us old */
        telemetry t;
        setup();
        hello(SL_PROTOCOL_VERSION, 0);
        arm(50, 0);
        command(0, 500, 10300);
        t = tick(10000, 0);
        CHECK_EQ(t.flags, SL_FLAG_ARMED | SL_FLAG_HANDSHAKE | SL_FLAG_COMMAND);
        CHECK_EQ(t.applied_mv, 500);
    }
    { /* no command after ARM: the ARM starts the watchdog */
        telemetry t;
        setup();
        hello(SL_PROTOCOL_VERSION, 0);
        arm(50, 5000);
        t = tick(55000, 0);
        CHECK(t.flags & SL_FLAG_ARMED);
        t = tick(65000, 0);
        CHECK(t.flags & SL_FLAG_TRIPPED);
    }
}

/* ---- corruption: counted, dropped, never acted on ---------------------------------- */
typedef struct {
    uint16_t cobs, crc, type;
} counts;

static counts counters(void) { counts c = {dev.bad_cobs, dev.bad_crc, dev.bad_type}; return c; }

/* Feed wire bytes to a handshaken, armed device; check nothing happened but counters. */
static counts no_effect(const uint8_t *wire, size_t n)
{
    telemetry t;
    counts before, after;
    int outputs;
    setup();
    hello(SL_PROTOCOL_VERSION, 0);
    arm(50, 0);
    t = tick(10000, 0);
    command(t.seq, 1234, 11000);
    t = tick(20000, 0);
    CHECK_EQ(t.applied_mv, 1234);
    before = counters();
    outputs = fb.outputs;
    fb.n = 0;
    sl_rx(&dev, wire, n, 21000);
    sl_rx(&dev, (const uint8_t *)"", 1, 21000); /* a delimiter ends any partial frame */
    CHECK_EQ(fb.n, 0);                           /* no INFO */
    CHECK_EQ(fb.outputs, outputs);
    CHECK_EQ(dev.pending, 0);
    t = tick(30000, 0);
    CHECK_EQ(t.applied_mv, 1234);
    CHECK_EQ(t.flags, SL_FLAG_ARMED | SL_FLAG_HANDSHAKE | SL_FLAG_COMMAND);
    CHECK_EQ(t.cmd_seq, t.seq - 2);
    after = counters();
    after.cobs -= before.cobs;
    after.crc -= before.crc;
    after.type -= before.type;
    CHECK_EQ(t.bad_cobs, dev.bad_cobs);
    CHECK_EQ(t.bad_crc, dev.bad_crc);
    CHECK_EQ(t.bad_type, dev.bad_type);
    return after;
}

static void expect(const uint8_t *wire, size_t n, int cobs, int crc, int type)
{
    counts c = no_effect(wire, n);
    CHECK_EQ(c.cobs, cobs);
    CHECK_EQ(c.crc, crc);
    CHECK_EQ(c.type, type);
}

static void test_corruption_classes(void)
{
    uint8_t w[200], raw[80];
    size_t n, i;
    int bit;
    const uint8_t cmd_p[] = {SL_COMMAND, 0, 0, 0, 5, 0x0f, 0xa0}; /* seq 5, 4 V */
    const uint8_t hello_p[] = {SL_HELLO, SL_PROTOCOL_VERSION};
    const uint8_t disarm_p[] = {SL_DISARM};

    /* 1. every single-bit flip of every byte of a COMMAND, a HELLO and a DISARM */
    {
        const uint8_t *ps[3] = {cmd_p, hello_p, disarm_p};
        const uint8_t ns[3] = {7, 2, 1};
        int k;
        for (k = 0; k < 3; k++) {
            n = frame_of(ps[k], ns[k], w);
            for (i = 0; i + 1 < n; i++)
                for (bit = 0; bit < 8; bit++) {
                    counts c;
                    uint8_t v[80];
                    memcpy(v, w, n);
                    v[i] ^= (uint8_t)(1 << bit);
                    c = no_effect(v, n);
                    CHECK(c.cobs + c.crc + c.type >= 1);
                }
        }
    }
    /* 2. a bad CRC (last byte) */
    n = frame_of(cmd_p, 7, w);
    w[n - 2] ^= 0x01;
    expect(w, n, 0, 1, 0);
    /* 3. truncated: every prefix of a COMMAND frame */
    n = frame_of(cmd_p, 7, w);
    for (i = 1; i + 1 < n; i++) {
        counts c = no_effect(w, i);
        CHECK_EQ(c.cobs + c.crc + c.type, 1);
    }
    /* 4. overlong: 68 non-zero bytes, then more, one COBS error */
    memset(w, 0x41, 150);
    expect(w, 68, 1, 0, 0);
    expect(w, 150, 1, 0, 0);
    expect(w, 67, 1, 0, 0); /* 67 bytes is the longest frame: decoded, and bad */
    /* 5. a code byte pointing past the end; 6. a 0xFF code */
    {
        const uint8_t past[] = {0x09, 0x03, 0x01, 0x02};
        const uint8_t ff[] = {0xFF, 0x03, 0x01};
        expect(past, 4, 1, 0, 0);
        expect(ff, 3, 1, 0, 0);
    }
    /* 7. fewer than 3 decoded bytes */
    {
        const uint8_t one[] = {0x02, 0x03}, two[] = {0x03, 0x03, 0x04};
        expect(one, 2, 1, 0, 0);
        expect(two, 3, 1, 0, 0);
    }
    /* 8. an unknown type, and a device-to-host type, with a good CRC */
    {
        const uint8_t unk[] = {0x7e, 1, 2}, info[] = {SL_INFO, 1};
        uint8_t tel[1 + SL_TELEMETRY_BODY] = {SL_TELEMETRY};
        n = frame_of(unk, 3, w);
        expect(w, n, 0, 0, 1);
        n = frame_of(info, 2, w);
        expect(w, n, 0, 0, 1);
        n = frame_of(tel, sizeof tel, w);
        expect(w, n, 0, 0, 1);
    }
    /* 9. a known type with a wrong length (each type, one byte short and one long) */
    {
        const uint8_t types[4] = {SL_HELLO, SL_ARM, SL_COMMAND, SL_DISARM};
        const uint8_t lens[4] = {2, 3, 7, 1};
        int k;
        for (k = 0; k < 4; k++) {
            memset(raw, 0, sizeof raw);
            raw[0] = types[k];
            raw[1] = SL_PROTOCOL_VERSION;
            if (lens[k] > 1) {
                n = frame_of(raw, (uint8_t)(lens[k] - 1), w);
                expect(w, n, 0, 0, 1);
            }
            n = frame_of(raw, (uint8_t)(lens[k] + 1), w);
            expect(w, n, 0, 0, 1);
        }
    }
    /* 10. two frames run together without their delimiter */
    {
        size_t a = frame_of(cmd_p, 7, w) - 1;
        size_t b = frame_of(hello_p, 2, w + a) - 1;
        counts c = no_effect(w, a + b);
        CHECK_EQ(c.cobs + c.crc + c.type, 1);
    }
    /* 11. garbage before a frame: one bad frame, then the frame itself is valid */
    {
        const uint8_t g[] = {0x55, 0xAA, 0x00};
        expect(g, 3, 1, 0, 0);
    }
    /* padding is not an error */
    {
        const uint8_t zz[] = {0, 0, 0};
        expect(zz, 3, 0, 0, 0);
    }
    /* a good frame split byte by byte is acted on */
    setup();
    hello(SL_PROTOCOL_VERSION, 0);
    arm(50, 0);
    n = frame_of(cmd_p, 7, w);
    for (i = 0; i < n; i++)
        sl_rx(&dev, w + i, 1, 1000);
    {
        telemetry t = tick(10000, 0);
        CHECK_EQ(t.applied_mv, 4000);
        CHECK_EQ(t.cmd_seq, 5);
    }
    /* counters wrap at 65536 */
    setup();
    dev.bad_crc = 0xFFFF;
    n = frame_of(cmd_p, 7, w);
    w[1] ^= 0x10;
    sl_rx(&dev, w, n, 0);
    CHECK_EQ(tick(10000, 0).bad_crc, 0);
    /* HELLO resets them (after itself); ARM, DISARM and a trip do not */
    setup();
    sl_rx(&dev, w, n, 0);
    sl_rx(&dev, (const uint8_t *)"\x55", 2, 0);
    hello(SL_PROTOCOL_VERSION, 1000);
    {
        telemetry t = tick(10000, 0);
        CHECK_EQ(t.bad_crc + t.bad_cobs + t.bad_type, 0);
        sl_rx(&dev, w, n, 11000);
        arm(50, 12000);
        disarm(13000);
        arm(50, 14000);
        t = tick(100000, 0); /* tripped */
        CHECK(t.flags & SL_FLAG_TRIPPED);
        CHECK_EQ(t.bad_crc, 1);
    }
}

/* ---- sequence numbers -------------------------------------------------------------- */
static void test_seq(void)
{
    telemetry t;
    uint32_t k;
    setup();
    for (k = 0; k < 5; k++)
        CHECK_EQ(tick(k * 10000u, 0).seq, k);
    hello(SL_PROTOCOL_VERSION, 50000);
    arm(50, 50000);
    dev.seq = 0xFFFFFFFEu;
    t = tick(60000, 0);
    CHECK_EQ(t.seq, 0xFFFFFFFEu);
    command(t.seq, 100, 61000);
    t = tick(70000, 0);
    CHECK_EQ(t.seq, 0xFFFFFFFFu);
    CHECK_EQ(t.cmd_seq, 0xFFFFFFFEu);
    command(t.seq, 200, 71000);
    t = tick(80000, 0);
    CHECK_EQ(t.seq, 0);
    CHECK_EQ(t.applied_mv, 200);
    command(t.seq, 300, 81000);
    t = tick(90000, 0);
    CHECK_EQ(t.seq, 1);
    CHECK_EQ(t.cmd_seq, 0);
    CHECK(t.flags & SL_FLAG_COMMAND); /* cmd_seq 0 is a command: the flag says so */
    disarm(91000);
    hello(SL_PROTOCOL_VERSION, 92000); /* seq runs on through a session */
    CHECK_EQ(tick(100000, 0).seq, 2);
    sl_power_on(&dev, 0xFFFFFFF0u); /* any start value */
    CHECK_EQ(tick(110000, 0).seq, 0xFFFFFFF0u);
}

/* STATUS -> COUNTERS: the board's counts and the trips since the last HELLO, wrapping;
 * a STATUS changes nothing else, and one of the wrong length is a type error. */
static void test_counters(void)
{
    uint8_t p[64];
    const uint8_t status[1] = {SL_STATUS}, long_status[2] = {SL_STATUS, 0};
    setup();
    fb.counts[SL_ENCODER_ERRORS] = 65530u; /* before the HELLO: not this session's */
    hello(SL_PROTOCOL_VERSION, 0);
    fb.counts[SL_ENCODER_ERRORS] = 3; /* wrapped: 65530 -> 3 is 9 lost steps */
    fb.counts[SL_RX_DROPPED] = 4;
    fb.counts[SL_TX_DROPPED] = 5;
    fb.counts[SL_TICK_OVERRUNS] = 6;
    arm(50, 0);
    tick(10000, 0);
    tick(70000, 0); /* no command for 70 ms: a trip */
    CHECK(dev.tripped);
    fb.n = 0;
    send(status, 1, 71000);
    CHECK_EQ(last_payload(SL_COUNTERS, p), 1 + SL_COUNTERS_BODY);
    CHECK_EQ(sl_be16(p + 1), 9);
    CHECK_EQ(sl_be16(p + 3), 4);
    CHECK_EQ(sl_be16(p + 5), 5);
    CHECK_EQ(sl_be16(p + 7), 6);
    CHECK_EQ(sl_be16(p + 9), 1);
    CHECK(dev.tripped && !dev.armed && dev.bad_type == 0);
    send(long_status, 2, 72000);
    CHECK_EQ(dev.bad_type, 1);
    hello(SL_PROTOCOL_VERSION, 80000); /* a session's counts start at its HELLO */
    fb.n = 0;
    send(status, 1, 81000);
    CHECK_EQ(last_payload(SL_COUNTERS, p), 1 + SL_COUNTERS_BODY);
    CHECK_EQ(sl_be16(p + 1) + sl_be16(p + 3) + sl_be16(p + 5) + sl_be16(p + 7) + sl_be16(p + 9), 0);
}

int main(void)
{
    test_crc_and_cobs();
    test_conformance_vectors();
    test_handshake_and_arm();
    test_arm_range();
    test_command_applied_at_next_tick_and_clamped();
    test_watchdog();
    test_corruption_classes();
    test_seq();
    test_counters();
    printf("%s: %d checks, %d failed\n", failures ? "FAIL" : "ok", checks, failures);
    return failures ? 1 : 0;
}
