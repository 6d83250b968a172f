#include "sl_device.h"

#include "sl_cobs.h"
#include "sl_crc.h"

void sl_put_be16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v >> 8);
    p[1] = (uint8_t)v;
}

void sl_put_be32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24);
    p[1] = (uint8_t)(v >> 16);
    p[2] = (uint8_t)(v >> 8);
    p[3] = (uint8_t)v;
}

uint16_t sl_be16(const uint8_t *p) { return (uint16_t)(((uint16_t)p[0] << 8) | p[1]); }

uint32_t sl_be32(const uint8_t *p)
{
    return ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | p[3];
}

uint8_t sl_frame(const uint8_t *payload, uint8_t n, uint8_t *out)
{
    uint8_t raw[SL_MAX_PAYLOAD + 2];
    uint8_t i, len;
    uint16_t crc = sl_crc16(payload, n);
    for (i = 0; i < n; i++)
        raw[i] = payload[i];
    sl_put_be16(raw + n, crc);
    len = (uint8_t)sl_cobs_encode(raw, (size_t)n + 2, out);
    out[len++] = 0;
    return len;
}

static void send_payload(sl_device *d, const uint8_t *payload, uint8_t n)
{
    uint8_t wire[SL_MAX_ENCODED + 1];
    uint8_t len = sl_frame(payload, n, wire);
    d->board.write(d->board.ctx, wire, len);
}

static void board_counts(const sl_device *d, uint16_t out[SL_BOARD_COUNTERS])
{
    uint8_t i;
    for (i = 0; i < SL_BOARD_COUNTERS; i++)
        out[i] = 0;
    if (d->board.counters)
        d->board.counters(d->board.ctx, out);
}

/* COUNTERS: the board's counts and the watchdog trips since the last HELLO (since
 * power-on before any), each a u16 that wraps. */
static void send_counters(sl_device *d)
{
    uint8_t p[1 + SL_COUNTERS_BODY];
    uint16_t now[SL_BOARD_COUNTERS];
    uint8_t i;
    board_counts(d, now);
    p[0] = SL_COUNTERS;
    for (i = 0; i < SL_BOARD_COUNTERS; i++)
        sl_put_be16(p + 1 + 2 * i, (uint16_t)(now[i] - d->counter_base[i]));
    sl_put_be16(p + 1 + 2 * SL_BOARD_COUNTERS, d->session_trips);
    send_payload(d, p, sizeof p);
}

static void set_output(sl_device *d, int16_t mv)
{
    d->output_mv = mv;
    d->board.set_output_mv(d->board.ctx, mv);
}

/* Output zero, disarmed, no command applied or pending, not saturated (the second
 * row of the table of docs/protocol.md section 6). */
static void zero(sl_device *d)
{
    d->armed = 0;
    d->has_command = 0;
    d->saturated = 0;
    d->pending = 0;
    d->cmd_seq = 0;
    set_output(d, 0);
}

void sl_power_on(sl_device *d, uint32_t seq_start)
{
    d->rx_len = 0;
    d->rx_skip = 0;
    d->seq = seq_start;
    d->handshake = 0;
    d->tripped = 0;
    d->arm_rejected = 0;
    d->watchdog_ms = d->cfg.watchdog_ms;
    d->bad_cobs = d->bad_crc = d->bad_type = 0;
    d->last_feed_us = 0;
    board_counts(d, d->counter_base);
    d->session_trips = 0;
    zero(d);
}

void sl_init(sl_device *d, const sl_config *cfg, const sl_board *board, uint32_t seq_start)
{
    d->cfg = *cfg;
    d->board = *board;
    d->frames = d->trips = 0;
    sl_power_on(d, seq_start);
}

uint8_t sl_flags(const sl_device *d)
{
    return (uint8_t)((d->armed ? SL_FLAG_ARMED : 0) | (d->tripped ? SL_FLAG_TRIPPED : 0) |
                     (d->saturated && d->has_command ? SL_FLAG_SATURATED : 0) |
                     (d->handshake ? SL_FLAG_HANDSHAKE : 0) |
                     (d->has_command && d->armed ? SL_FLAG_COMMAND : 0) |
                     (d->arm_rejected ? SL_FLAG_ARM_REJECTED : 0));
}

uint32_t sl_min_watchdog_ms(uint32_t period_us)
{
    /* two periods rounded UP to a whole ms (docs/protocol.md sections 7.2 and 13): at
     * 30 Hz 66.666 ms is 67, since with 66 one late sample trips; 2ul: 32-bit on AVR */
    uint32_t lo = (2ul * period_us + 999ul) / 1000ul;
    return lo < SL_WATCHDOG_MIN_MS ? SL_WATCHDOG_MIN_MS : lo;
}

/* ARM: accepted with a handshake and a watchdog time of 0 (the default) or in
 * max(20 ms, 2 periods)..10000 ms; otherwise nothing changes but ARM_REJECTED. */
static void arm(sl_device *d, uint16_t w, uint32_t now_us)
{
    uint32_t lo = sl_min_watchdog_ms(d->cfg.period_us);
    if (!d->handshake || (w != 0 && (w < lo || w > SL_WATCHDOG_MAX_MS))) {
        d->arm_rejected = 1;
        return;
    }
    zero(d);
    d->watchdog_ms = w ? w : d->cfg.watchdog_ms;
    d->armed = 1;
    d->tripped = 0;
    d->arm_rejected = 0;
    d->last_feed_us = now_us;
}

static void send_info(sl_device *d)
{
    uint8_t p[1 + SL_INFO_BODY];
    uint8_t i;
    p[0] = SL_INFO;
    p[1] = SL_PROTOCOL_VERSION;
    sl_put_be32(p + 2, d->cfg.period_us);
    sl_put_be32(p + 6, d->cfg.counts_per_rev);
    sl_put_be16(p + 10, d->cfg.u_limit_mv);
    sl_put_be16(p + 12, d->watchdog_ms);
    for (i = 0; i < 16; i++)
        p[14 + i] = (uint8_t)d->cfg.name[i];
    send_payload(d, p, sizeof p);
}

/* A payload whose CRC was checked: type and length, then its effect. */
static void on_payload(sl_device *d, const uint8_t *p, uint8_t m, uint32_t now_us)
{
    switch (p[0]) {
    case SL_HELLO: /* any version: the HELLO column of section 6, then INFO at once */
        if (m != 2)
            break;
        zero(d);
        d->tripped = 0;
        d->arm_rejected = 0;
        d->watchdog_ms = d->cfg.watchdog_ms;
        d->bad_cobs = d->bad_crc = d->bad_type = 0;
        board_counts(d, d->counter_base);
        d->session_trips = 0;
        d->handshake = (p[1] == SL_PROTOCOL_VERSION);
        send_info(d);
        if (d->board.on_hello)
            d->board.on_hello(d->board.ctx);
        return;
    case SL_ARM:
        if (m != 3)
            break;
        arm(d, sl_be16(p + 1), now_us);
        return;
    case SL_COMMAND:
        if (m != 7)
            break;
        if (d->armed) {
            d->pending_seq = sl_be32(p + 1);
            d->pending_mv = (int16_t)sl_be16(p + 5);
            d->pending = 1; /* the latest one wins */
            d->last_feed_us = now_us;
        }
        return;
    case SL_STATUS: /* COUNTERS at once; changes nothing else */
        if (m != 1)
            break;
        send_counters(d);
        return;
    case SL_DISARM: /* not a fault: WATCHDOG_TRIPPED stays as it is */
        if (m != 1)
            break;
        zero(d);
        return;
    default:
        break;
    }
    d->bad_type++; /* unknown type (device-to-host ones included) or wrong length */
}

/* One frame (the bytes before a 0x00), already known to be at most SL_MAX_ENCODED. */
static void on_frame(sl_device *d, uint32_t now_us)
{
    uint8_t raw[SL_MAX_ENCODED];
    int m;
    if (d->rx_len == 0)
        return; /* padding */
    m = sl_cobs_decode(d->rx, d->rx_len, raw);
    if (m < 3) {
        d->bad_cobs++;
        return;
    }
    if (sl_crc16(raw, (size_t)m - 2) != sl_be16(raw + m - 2)) {
        d->bad_crc++;
        return;
    }
    d->frames++;
    on_payload(d, raw, (uint8_t)(m - 2), now_us);
}

void sl_rx(sl_device *d, const uint8_t *bytes, size_t n, uint32_t now_us)
{
    size_t i;
    for (i = 0; i < n; i++) {
        uint8_t b = bytes[i];
        if (b == 0) {
            if (!d->rx_skip)
                on_frame(d, now_us);
            d->rx_len = 0;
            d->rx_skip = 0;
        } else if (d->rx_skip) {
            /* the rest of an overlong frame: already counted */
        } else if (d->rx_len == SL_MAX_ENCODED) {
            d->bad_cobs++; /* more than 67 bytes without a delimiter: one COBS error */
            d->rx_skip = 1;
            d->rx_len = 0;
        } else {
            d->rx[d->rx_len++] = b;
        }
    }
}

void sl_tick(sl_device *d, uint32_t now_us, int32_t count)
{
    uint8_t p[1 + SL_TELEMETRY_BODY];
    /* 1. watchdog, by signed modular difference (time_us wraps every 71.6 minutes; a
     * feed stamped after the tick's latched time, a frame that completed between the
     * timer interrupt and this call, is "not before" the tick, not 71 minutes ago) */
    if (d->armed && (int32_t)(now_us - d->last_feed_us) > (int32_t)d->watchdog_ms * 1000l) {
        zero(d);
        d->tripped = 1;
        d->trips++;
        d->session_trips++;
    }
    /* 2. apply the latest command that arrived since the previous tick */
    if (d->armed && d->pending) {
        int16_t mv = d->pending_mv, lim = (int16_t)d->cfg.u_limit_mv;
        d->saturated = (uint8_t)(mv > lim || mv < -lim);
        if (mv > lim)
            mv = lim;
        if (mv < -lim)
            mv = (int16_t)-lim;
        set_output(d, mv);
        d->cmd_seq = d->pending_seq;
        d->has_command = 1;
        d->pending = 0;
    }
    /* 3. sample (latched by the caller), 4. send */
    p[0] = SL_TELEMETRY;
    sl_put_be32(p + 1, d->seq);
    sl_put_be32(p + 5, now_us);
    sl_put_be32(p + 9, (uint32_t)count);
    sl_put_be16(p + 13, (uint16_t)d->output_mv);
    sl_put_be32(p + 15, d->has_command ? d->cmd_seq : 0);
    p[19] = sl_flags(d);
    sl_put_be16(p + 20, d->bad_cobs);
    sl_put_be16(p + 22, d->bad_crc);
    sl_put_be16(p + 24, d->bad_type);
    send_payload(d, p, sizeof p);
    d->seq++;
}
