/* The device side of docs/protocol.md, free of any hardware.
 *
 * A board calls sl_rx() with the bytes its UART received and sl_tick() once per period
 * (from its timer), passing the time and the encoder count; the core calls back the
 * board to set the output and to send bytes. No dynamic memory, no floating point. */
#ifndef SL_DEVICE_H
#define SL_DEVICE_H
#include <stddef.h>
#include <stdint.h>

#define SL_PROTOCOL_VERSION 1
#define SL_MAX_PAYLOAD 64
#define SL_MAX_ENCODED (SL_MAX_PAYLOAD + 2 + 1)
#define SL_NO_COMMAND 0xFFFFFFFFul

/* message types */
#define SL_HELLO 0x01
#define SL_ARM 0x02
#define SL_COMMAND 0x03
#define SL_DISARM 0x04
#define SL_INFO 0x81
#define SL_TELEMETRY 0x82

/* TELEMETRY flags */
#define SL_FLAG_ARMED 0x01
#define SL_FLAG_TRIPPED 0x02
#define SL_FLAG_SATURATED 0x04
#define SL_FLAG_HANDSHAKE 0x08

#define SL_INFO_BODY 29
#define SL_TELEMETRY_BODY 25

typedef struct {
    uint32_t period_us;      /* sampling period T */
    uint32_t counts_per_rev; /* encoder counts per revolution */
    uint16_t u_limit_mv;     /* every command is clamped to +-u_limit_mv */
    uint16_t watchdog_ms;    /* default watchdog time (power-on and each new session) */
    char name[16];           /* INFO name, ASCII, NUL padded */
} sl_config;

/* The board's side: set the output stage [mV] and queue bytes for the UART. */
typedef struct {
    void (*set_output_mv)(void *ctx, int16_t mv);
    void (*write)(void *ctx, const uint8_t *bytes, uint8_t n);
    void *ctx;
} sl_board;

typedef struct {
    sl_config cfg;
    sl_board board;
    /* receiver */
    uint8_t rx[SL_MAX_ENCODED];
    uint8_t rx_len;
    uint8_t rx_skip; /* dropping an overlong frame up to the next 0x00 */
    /* session */
    uint32_t seq;
    uint8_t handshake, armed, tripped, saturated;
    uint16_t watchdog_ms;
    int16_t output_mv;
    uint32_t cmd_seq;
    uint8_t pending; /* a valid COMMAND arrived since the last tick */
    uint32_t pending_seq;
    int16_t pending_mv;
    uint32_t last_cmd_us; /* time of the last valid COMMAND (or ARM) */
    /* counters of dropped frames (wrap at 65536) */
    uint16_t bad_cobs, bad_crc, bad_type;
    /* statistics (not on the wire) */
    uint32_t frames, trips;
} sl_device;

/* Power-on state, then sl_new_session(). */
void sl_init(sl_device *d, const sl_config *cfg, const sl_board *board);
/* A new session (a TCP connection on the host build): disarmed, zero output, no
 * handshake, counters and seq at zero, the default watchdog time. */
void sl_new_session(sl_device *d);
/* Bytes received at device time now_us; complete frames are acted on at once (an
 * INFO answer is written before this returns). */
void sl_rx(sl_device *d, const uint8_t *bytes, size_t n, uint32_t now_us);
/* One sample at device time now_us with the encoder count latched at that time:
 * watchdog, apply, sample, send TELEMETRY (docs/protocol.md section 7). */
void sl_tick(sl_device *d, uint32_t now_us, int32_t count);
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
