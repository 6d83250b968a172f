/* The board interface (core/sl_board.h) on an ATmega2560 at 16 MHz: Timer1 ticks and
 * keeps time, Timer4 drives the H-bridge by PWM, INT4/INT5 decode the quadrature encoder,
 * USART0 carries the protocol with interrupt-driven ring buffers. Pins: board_avr.h. */
#include "board_avr.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "../core/sl_board.h"

const sl_config board_config = {SL_PERIOD_US, SL_COUNTS_PER_REV, SL_U_LIMIT_MV,
                                SL_DEFAULT_WATCHDOG_MS, SL_NAME};

/* ---- encoder: x4 quadrature decoding on every edge of A and B -------------------- */
static volatile int32_t enc_count;
static volatile uint8_t enc_state;
static volatile uint16_t enc_errors; /* both inputs changed at once: a lost step */
/* index: previous AB << 2 | new AB; +1 / -1 a step, 0 none, 2 an impossible jump */
static const int8_t QUAD[16] = {0, -1, 1, 2, 1, 0, 2, -1, -1, 2, 0, 1, 2, 1, -1, 0};

ISR(INT4_vect)
{
    uint8_t pins = PINE, ab = (uint8_t)(((pins >> 4) & 1) << 1 | ((pins >> 5) & 1));
    int8_t step = QUAD[(enc_state << 2) | ab];
    enc_state = ab;
    if (step == 2)
        enc_errors++;
    else
        enc_count += step;
}
ISR(INT5_vect, ISR_ALIASOF(INT4_vect));

/* ---- Timer1: the period, and the device clock ----------------------------------- */
#define TIMER1_TOP ((uint16_t)(SL_PERIOD_US * 2u - 1u)) /* 2 counts per us */
static volatile uint32_t tick_us;     /* device time of the last tick */
static volatile uint8_t tick_pending; /* ticks not yet handled by the main loop */
static volatile int32_t tick_count;   /* encoder count latched at the tick */
static volatile uint32_t tick_time;   /* device time latched at the tick */
static volatile uint16_t ticks_overrun; /* a tick came before the last was handled */

ISR(TIMER1_COMPA_vect)
{
    tick_us += SL_PERIOD_US;
    tick_time = tick_us;
    tick_count = enc_count; /* the encoder interrupts cannot run inside this one */
    if (tick_pending)
        ticks_overrun++;
    tick_pending = 1;
}

uint32_t board_micros(void)
{
    uint32_t base;
    uint16_t t;
    uint8_t late;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        base = tick_us;
        t = TCNT1;
        late = (TIFR1 & _BV(OCF1A)) != 0; /* the compare fired but its ISR has not run */
    }
    if (late && t < TIMER1_TOP / 2)
        base += SL_PERIOD_US;
    return base + (t >> 1);
}

uint8_t board_tick_due(uint32_t *time_us, int32_t *count)
{
    uint8_t due;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        due = tick_pending;
        tick_pending = 0;
        *time_us = tick_time;
        *count = tick_count;
    }
    if (due)
        wdt_reset(); /* the hardware watchdog: the main loop still ticks */
    return due;
}

/* ---- Timer4: PWM to the bridge ------------------------------------------------- */
void board_set_output_mv(int16_t mv)
{
    int32_t m = mv < 0 ? -(int32_t)mv : mv;
    uint16_t duty = (uint16_t)((m * (SL_PWM_TOP + 1) + SL_SUPPLY_MV / 2) / SL_SUPPLY_MV);
    if (duty > SL_PWM_TOP)
        duty = SL_PWM_TOP;
    uint8_t com = 0;
    if (duty && mv > 0)
        com = _BV(COM4A1);
    else if (duty && mv < 0)
        com = _BV(COM4B1);
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        OCR4A = mv > 0 ? duty : 0;
        OCR4B = mv < 0 ? duty : 0;
        /* fast PWM with OCR = 0 still pulses one clock a period: an idle channel is
         * disconnected from the timer and held low by its port bit instead */
        TCCR4A = (uint8_t)(com | _BV(WGM41));
    }
    if (mv != 0)
        PORTB |= _BV(PB7);
    else
        PORTB &= (uint8_t)~_BV(PB7);
}

/* ---- USART0: interrupt-driven ring buffers ------------------------------------- */
#define RX_SIZE 128 /* powers of two */
#define TX_SIZE 128
static volatile uint8_t rx_buf[RX_SIZE], tx_buf[TX_SIZE];
static volatile uint8_t rx_head, rx_tail, tx_head, tx_tail;
static volatile uint16_t rx_dropped, tx_dropped;

ISR(USART0_RX_vect)
{
    uint8_t b = UDR0, next = (uint8_t)((rx_head + 1) & (RX_SIZE - 1));
    if (next == rx_tail) {
        rx_dropped++; /* the next frame will fail its CRC or COBS check, and be counted */
        return;
    }
    rx_buf[rx_head] = b;
    rx_head = next;
}

ISR(USART0_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1) & (TX_SIZE - 1));
}

uint8_t board_uart_read(uint8_t *byte)
{
    if (rx_head == rx_tail)
        return 0;
    *byte = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1) & (RX_SIZE - 1));
    return 1;
}

void board_uart_write(const uint8_t *bytes, uint8_t n)
{
    uint8_t i;
    for (i = 0; i < n; i++) {
        uint8_t next = (uint8_t)((tx_head + 1) & (TX_SIZE - 1));
        if (next == tx_tail) {
            tx_dropped++;
            continue;
        }
        tx_buf[tx_head] = bytes[i];
        tx_head = next;
    }
    UCSR0B |= _BV(UDRIE0);
}

void board_counters(uint16_t out[SL_BOARD_COUNTERS])
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        out[SL_ENCODER_ERRORS] = enc_errors;
        out[SL_RX_DROPPED] = rx_dropped;
        out[SL_TX_DROPPED] = tx_dropped;
        out[SL_TICK_OVERRUNS] = ticks_overrun;
    }
}

void board_idle(void)
{
    cli();
    if (!tick_pending && rx_head == rx_tail) {
        sleep_enable();
        sei();
        sleep_cpu(); /* any interrupt wakes it: a byte, an edge, the tick */
        sleep_disable();
    }
    sei();
}

/* Test hook for the simavr harness (tests of the seq wrap): a start value planted in
 * RAM before the program runs. .noinit is not cleared at reset; a power-on leaves
 * garbage there, which matches the magic with probability 2^-32 (and any seq start is
 * allowed by the protocol anyway). */
#define SEED_MAGIC 0x5EEDC0DEul
struct sl_seed {
    uint32_t magic, seq;
};
struct sl_seed sl_seq_seed __attribute__((section(".noinit")));

uint32_t board_seq_start(void)
{
    if (sl_seq_seed.magic != SEED_MAGIC)
        return 0;
    sl_seq_seed.magic = 0;
    return sl_seq_seed.seq;
}

void board_init(void)
{
    MCUSR = 0;
    wdt_disable();
    /* LED */
    DDRB |= _BV(PB7);
    PORTB &= (uint8_t)~_BV(PB7);
    /* PWM at zero before the bridge is enabled */
    DDRH |= _BV(PH3) | _BV(PH4) | _BV(PH5);
    PORTH &= (uint8_t)~(_BV(PH3) | _BV(PH4) | _BV(PH5));
    OCR4A = 0;
    OCR4B = 0;
    ICR4 = SL_PWM_TOP;
    TCCR4A = _BV(WGM41);                               /* fast PWM, TOP = ICR4, */
                                                       /* both outputs low (PORTH) */
    TCCR4B = _BV(WGM43) | _BV(WGM42) | _BV(CS40);      /* no prescaler */
    PORTH |= _BV(PH5);                                 /* bridge enable */
    /* encoder inputs with pull-ups, interrupt on any change */
    DDRE &= (uint8_t)~(_BV(PE4) | _BV(PE5));
    PORTE |= _BV(PE4) | _BV(PE5);
    enc_state = (uint8_t)((((PINE >> 4) & 1) << 1) | ((PINE >> 5) & 1));
    EICRB = _BV(ISC40) | _BV(ISC50);
    EIFR = _BV(INTF4) | _BV(INTF5);
    EIMSK |= _BV(INT4) | _BV(INT5);
    /* Timer1: CTC at the period, 2 MHz */
    TCCR1A = 0;
    TCNT1 = 0;
    OCR1A = TIMER1_TOP;
    TCCR1B = _BV(WGM12) | _BV(CS11);
    TIMSK1 = _BV(OCIE1A);
    /* USART0, 8N1, double speed */
    UBRR0 = (uint16_t)(F_CPU / (8ul * SL_BAUD) - 1ul);
    UCSR0A = _BV(U2X0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
    set_sleep_mode(SLEEP_MODE_IDLE);
    /* a hung main loop (no tick handled for 120 ms) resets the chip: PWM off at reset */
    wdt_enable(WDTO_120MS);
    sei();
}
