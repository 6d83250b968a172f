/* The device side of docs/protocol.md, free of any hardware.
 *
 * A board calls sl_rx() with the bytes its UART received and sl_tick() once per period
 * (from its timer), passing the time and the encoder count; the core calls back the
 * board to set the output and to send bytes. No dynamic memory, no floating point. */
#ifndef SL_DEVICE_H
#define SL_DEVICE_H
#include <stddef.h>
#include <stdint.h>

#define SL_PROTOCOL_VERSION 2
#define SL_MAX_PAYLOAD 64
#define SL_MAX_ENCODED (SL_MAX_PAYLOAD + 2 + 1)

/* message types */
#define SL_HELLO 0x01
#define SL_ARM 0x02
#define SL_COMMAND 0x03
#define SL_DISARM 0x04
#define SL_STATUS 0x05 /* since issue 41, optional in version 2: asks for COUNTERS */
#define SL_INFO 0x81
#define SL_TELEMETRY 0x82
#define SL_COUNTERS 0x83 /* the answer to STATUS */

/* TELEMETRY flags */
#define SL_FLAG_ARMED 0x01
#define SL_FLAG_TRIPPED 0x02
#define SL_FLAG_SATURATED 0x04
#define SL_FLAG_HANDSHAKE 0x08
#define SL_FLAG_COMMAND 0x10
#define SL_FLAG_ARM_REJECTED 0x20

/* ARM watchdog range [ms]: max(SL_WATCHDOG_MIN_MS, 2 periods)..SL_WATCHDOG_MAX_MS */
#define SL_WATCHDOG_MIN_MS 20
#define SL_WATCHDOG_MAX_MS 10000

#define SL_INFO_BODY 29
#define SL_TELEMETRY_BODY 25
#define SL_COUNTERS_BODY 10

/* The board's error counts (free running from power-on, wrapping), in COUNTERS order. */
#define SL_ENCODER_ERRORS 0 /* impossible quadrature transitions: lost steps */
#define SL_RX_DROPPED 1     /* received bytes lost to a full buffer */
#define SL_TX_DROPPED 2     /* bytes to send lost to a full buffer */
#define SL_TICK_OVERRUNS 3  /* ticks that came before the previous one was handled */
#define SL_BOARD_COUNTERS 4

typedef struct {
    uint32_t period_us;      /* sampling period T */
    uint32_t counts_per_rev; /* encoder counts per revolution */
    uint16_t u_limit_mv;     /* every command is clamped to +-u_limit_mv */
    uint16_t watchdog_ms;    /* default watchdog time: power-on, HELLO, ARM 0 (in range) */
    char name[16];           /* INFO name, ASCII, NUL padded */
} sl_config;

/* The board's side: set the output stage [mV], queue bytes for the UART, (optional, may
 * be NULL) a hook called on every HELLO (the host build homes its plant), and (optional)
 * its error counts (SL_BOARD_COUNTERS of them, from power-on) for COUNTERS. */
typedef struct {
    void (*set_output_mv)(void *ctx, int16_t mv);
    void (*write)(void *ctx, const uint8_t *bytes, uint8_t n);
    void (*on_hello)(void *ctx);
    void *ctx;
    void (*counters)(void *ctx, uint16_t out[SL_BOARD_COUNTERS]);
} sl_board;

typedef struct {
    sl_config cfg;
    sl_board board;
    /* receiver */
    uint8_t rx[SL_MAX_ENCODED];
    uint8_t rx_len;
    uint8_t rx_skip; /* dropping an overlong frame up to the next 0x00 */
    /* session */
    uint32_t seq; /* free running from power-on, never reset by a session */
    uint8_t handshake, armed, tripped, saturated, has_command, arm_rejected;
    uint16_t watchdog_ms;
    int16_t output_mv;
    uint32_t cmd_seq; /* meaningful only with has_command */
    uint8_t pending; /* a valid COMMAND arrived since the last tick */
    uint32_t pending_seq;
    int16_t pending_mv;
    uint32_t last_feed_us; /* when the watchdog was last fed (valid COMMAND or ARM) */
    /* counters of dropped frames (wrap at 65536) */
    uint16_t bad_cobs, bad_crc, bad_type;
    /* COUNTERS: the board's counts at the last HELLO, and the trips since it */
    uint16_t counter_base[SL_BOARD_COUNTERS];
    uint16_t session_trips;
    /* statistics (not on the wire) */
    uint32_t frames, trips;
} sl_device;

/* Power-on state (docs/protocol.md section 6) with seq starting at seq_start. */
void sl_init(sl_device *d, const sl_config *cfg, const sl_board *board, uint32_t seq_start);
/* Power-on again (the host build: each TCP connection, as the emulator does). */
void sl_power_on(sl_device *d, uint32_t seq_start);
/* Bytes received at device time now_us; complete frames are acted on at once (an
 * INFO answer is written before this returns). */
void sl_rx(sl_device *d, const uint8_t *bytes, size_t n, uint32_t now_us);
/* One sample at device time now_us with the encoder count latched at that time:
 * watchdog, apply, sample, send TELEMETRY (docs/protocol.md section 7). */
void sl_tick(sl_device *d, uint32_t now_us, int32_t count);
/* The smallest watchdog an ARM may set [ms]: max(20, two periods rounded up). */
uint32_t sl_min_watchdog_ms(uint32_t period_us);
/* Current TELEMETRY flags. */
uint8_t sl_flags(const sl_device *d);

/* Big-endian helpers (also used by the tests). */
void sl_put_be16(uint8_t *p, uint16_t v);
void sl_put_be32(uint8_t *p, uint32_t v);
uint16_t sl_be16(const uint8_t *p);
uint32_t sl_be32(const uint8_t *p);
/* Encode payload (type + body) into a wire frame with CRC and delimiter; out needs
 * SL_MAX_ENCODED + 1 bytes. Returns the frame length. */
uint8_t sl_frame(const uint8_t *payload, uint8_t n, uint8_t *out);

#endif
