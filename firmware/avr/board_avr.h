/* ATmega2560 (Arduino Mega 2560) board: build-time constants and pin map.
 *
 *   D2  PE4 INT4   encoder A      (any change)
 *   D3  PE5 INT5   encoder B      (any change)
 *   D6  PH3 OC4A   bridge PWM, positive voltage (e.g. BTS7960 RPWM, DRV8871 IN1)
 *   D7  PH4 OC4B   bridge PWM, negative voltage (e.g. BTS7960 LPWM, DRV8871 IN2)
 *   D8  PH5        bridge enable, high once the PWM is set up (BTS7960 R_EN + L_EN)
 *                  (10 kOhm pull-downs on D6, D7, D8: the pins are inputs during a reset)
 *   D13 PB7        LED: on while the output is not zero
 *   D0/D1 RXD0/TXD0  the protocol, through the board's USB serial (/dev/ttyACM0)
 *
 * Override any constant with make avr CFLAGS_EXTRA="-DSL_SUPPLY_MV=24000 ...". */
#ifndef BOARD_AVR_H
#define BOARD_AVR_H

#ifndef SL_PERIOD_US
#define SL_PERIOD_US 10000ul /* 1000..32767 (Timer1 at 2 MHz, 16-bit compare) */
#endif
#ifndef SL_COUNTS_PER_REV
#define SL_COUNTS_PER_REV 10000ul /* a 2500-line encoder decoded x4 */
#endif
#ifndef SL_U_LIMIT_MV
#define SL_U_LIMIT_MV 10000 /* |u| <= 10 V */
#endif
#ifndef SL_SUPPLY_MV
#define SL_SUPPLY_MV 12000l /* the bridge's supply: 100 % duty gives this voltage */
#endif
#ifndef SL_DEFAULT_WATCHDOG_MS
#define SL_DEFAULT_WATCHDOG_MS 50
#endif
#ifndef SL_BAUD
#define SL_BAUD 1000000ul /* 16 MHz / (8 (UBRR + 1)) with U2X: exact at 1 Mbaud */
#endif
#define SL_PWM_TOP 799 /* 16 MHz / (1 (TOP + 1)) = 20 kHz, above hearing */
#define SL_NAME "servolab-m2560"

#if SL_PERIOD_US < 1000 || SL_PERIOD_US > 32767
#error "SL_PERIOD_US must be in 1000..32767"
#endif
#if SL_U_LIMIT_MV > SL_SUPPLY_MV
#error "SL_U_LIMIT_MV must not exceed SL_SUPPLY_MV"
#endif

#endif
