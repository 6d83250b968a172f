/* The board interface: what a port of the firmware to another board writes.
 *
 * core/sl_loop.c is the whole main program on a microcontroller: it calls these
 * functions and the core (sl_device.h). A board file (avr/board_avr.c is the reference)
 * implements them with its timers, pins and UART. */
#ifndef SL_BOARD_H
#define SL_BOARD_H
#include <stdint.h>

#include "sl_device.h"

/* The device's constants, reported in INFO (period, counts/rev, limit, watchdog, name). */
extern const sl_config board_config;

/* Set up clocks, the period timer, the PWM output (at zero), the encoder inputs and
 * the UART; enable interrupts. */
void board_init(void);

/* The first seq after power-on (any value is allowed; 0 unless a test hook sets it). */
uint32_t board_seq_start(void);

/* Device time [us], wrapping at 2^32 (the core compares times by modular difference). */
uint32_t board_micros(void);

/* Returns 1 once per period, after the period timer fired, with the time and the
 * encoder count latched by the timer interrupt at the tick; 0 otherwise. */
uint8_t board_tick_due(uint32_t *time_us, int32_t *count);

/* Drive the output stage to mv millivolts (the core has clamped it to u_limit_mv). */
void board_set_output_mv(int16_t mv);

/* One received byte, if any (non-blocking): returns 1 and stores it, else 0. */
uint8_t board_uart_read(uint8_t *byte);

/* Queue bytes for sending (non-blocking; a full buffer drops bytes, as a UART would). */
void board_uart_write(const uint8_t *bytes, uint8_t n);

/* Its error counts since power-on (wrapping u16), in the order SL_ENCODER_ERRORS,
 * SL_RX_DROPPED, SL_TX_DROPPED, SL_TICK_OVERRUNS: reported by COUNTERS. */
void board_counters(uint16_t out[SL_BOARD_COUNTERS]);

/* Nothing to do: sleep until the next interrupt (or return at once). */
void board_idle(void);

#endif
