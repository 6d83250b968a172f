/* servolab-sim: the AVR build itself (build/servolab-avr.elf) run in simavr, with its
 * USART0 on a pseudo-terminal (simavr's uart_pty part) and the exp-1 turntable attached
 * to its pins: the harness reads the bridge's PWM (Timer4's compare registers where its
 * compare outputs drive OC4A/OC4B, else the port bits; the enable on PH5), integrates the plant with the mean voltage duty * supply (an ideal
 * bridge), and drives the encoder's quadrature signals on PE4/PE5 (INT4/INT5) one edge
 * at a time, at most one edge per 10 us.
 *
 *   servolab-sim [--firmware ELF] [--speed 1|0] [--seq-start N] [--supply-mv MV]
 *
 * (ELF defaults to servolab-avr.elf in this program's directory.)
 *
 * --speed 1 (default) paces simulated time by wall time: it sleeps when ahead, and when
 * this process fell behind by more than 2 ms (it was descheduled) the simulated clock
 * goes on from where it was instead of racing to catch up (as servolab-device holds its
 * clock). --speed 0 runs as fast as the host can. At exit (SIGINT/SIGTERM) it prints the simulated and wall
 * time. Stdout's first line names the device: "... device URL /dev/pts/N". */
#define _GNU_SOURCE
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_time.h>
#include <parts/uart_pty.h>

#include "../host/plant.h"

/* ATmega2560 data-space addresses (avr/iom2560.h) */
#define A_TCCR4A 0xA0 /* COM4A1 bit 7, COM4B1 bit 5: the compare output drives the pin */
#define A_ICR4 0xA6
#define A_OCR4A 0xA8
#define A_OCR4B 0xAA
#define A_PORTH 0x102
#define EDGE_US 10
#define PLANT_EVERY 10 /* plant step every 10 edge slots: 100 us */
#define HOLD_AFTER_S 0.002 /* behind wall time by more than this: hold the simulated clock */

static volatile sig_atomic_t stop;
static void on_signal(int sig)
{
    (void)sig;
    stop = 1;
}

static avr_t *avr;
static plant pl;
static double supply_v = 12.0;
static int32_t enc_pos;    /* the count the quadrature lines show */
static uint8_t quad_phase; /* 0..3 along 00 10 11 01 (A leads B for a positive count) */
static avr_irq_t *pin_a, *pin_b;
static unsigned slot;
static unsigned long edges;

static uint16_t reg16(uint16_t a) { return (uint16_t)(avr->data[a] | (avr->data[a + 1] << 8)); }

static double bridge_volts(void)
{
    uint16_t top = reg16(A_ICR4), a = reg16(A_OCR4A), b = reg16(A_OCR4B);
    uint8_t com = avr->data[A_TCCR4A];
    if (!(avr->data[A_PORTH] & (1 << 5)) || top == 0)
        return 0.0; /* bridge disabled */
    if (!(com & 0x80))
        a = (avr->data[A_PORTH] & (1 << 3)) ? top + 1 : 0; /* D6 as a plain port pin */
    if (!(com & 0x20))
        b = (avr->data[A_PORTH] & (1 << 4)) ? top + 1 : 0; /* D7 likewise */
    return ((double)a - (double)b) / (top + 1.0) * supply_v;
}

static void drive_quadrature(void)
{
    static const uint8_t A[4] = {0, 1, 1, 0}, B[4] = {0, 0, 1, 1};
    avr_raise_irq(pin_a, A[quad_phase]);
    avr_raise_irq(pin_b, B[quad_phase]);
}

static avr_cycle_count_t on_slot(avr_t *a, avr_cycle_count_t when, void *param)
{
    int32_t target;
    (void)param;
    if (++slot == PLANT_EVERY) {
        slot = 0;
        plant_step(&pl, bridge_volts(), PLANT_EVERY * EDGE_US * 1e-6);
    }
    target = plant_count(&pl);
    if (target != enc_pos) { /* one edge toward the plant's count */
        int step = target > enc_pos ? 1 : -1;
        enc_pos += step;
        quad_phase = (uint8_t)((quad_phase + (step > 0 ? 1 : 3)) & 3);
        drive_quadrature();
        edges++;
    }
    return when + avr_usec_to_cycles(a, EDGE_US);
}

static void no_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long; /* the harness keeps time itself (main loop) */
}

static double wall(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static uint32_t symbol_addr(elf_firmware_t *f, const char *name)
{
    uint32_t i;
    for (i = 0; i < f->symbolcount; i++)
        if (!strcmp(f->symbol[i]->symbol, name))
            return f->symbol[i]->addr & 0xFFFF; /* data symbols are at 0x800000 + addr */
    return 0;
}

int main(int argc, char **argv)
{
    const char *elf = NULL;
    static char elf_default[4096];
    elf_firmware_t fw;
    uart_pty_t pty;
    int speed = 1, i, have_seq = 0;
    unsigned long long seq_start = 0;
    uint32_t flags = 0;
    double t_wall0, t_start, behind_max = 0.0, held = 0.0;
    unsigned long holds = 0;
    avr_cycle_count_t busy_cycles = 0;
    unsigned long batches = 0;

    for (i = 1; i < argc; i++) {
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        char *end = NULL;
        if (!strcmp(argv[i], "--firmware") && v) {
            elf = v;
            i++;
        } else if (!strcmp(argv[i], "--speed") && v && (!strcmp(v, "0") || !strcmp(v, "1"))) {
            speed = atoi(v);
            i++;
        } else if (!strcmp(argv[i], "--seq-start") && v &&
                   (seq_start = strtoull(v, &end, 10), *v >= '0' && *v <= '9' && !*end &&
                                                            seq_start <= 0xFFFFFFFFull)) {
            have_seq = 1;
            i++;
        } else if (!strcmp(argv[i], "--supply-mv") && v && atoi(v) > 0) {
            supply_v = atoi(v) / 1000.0;
            i++;
        } else {
            fprintf(stderr, "servolab-sim: argument %s %s: allowed --firmware ELF, --speed 0|1, "
                            "--seq-start 0..4294967295, --supply-mv MV\n",
                    argv[i], v ? v : "");
            return 2;
        }
    }
    if (!elf) { /* default: servolab-avr.elf next to this program (firmware/build/) */
        ssize_t n = readlink("/proc/self/exe", elf_default, sizeof elf_default - 32);
        char *slash;
        elf_default[n > 0 ? n : 0] = 0;
        slash = strrchr(elf_default, '/');
        strcpy(slash ? slash + 1 : elf_default, "servolab-avr.elf");
        elf = elf_default;
    }
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "servolab-sim: cannot read %s (run make -C firmware avr)\n", elf);
        return 2;
    }
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) {
        fprintf(stderr, "servolab-sim: simavr has no atmega2560\n");
        return 1;
    }
    avr_init(avr);
    avr->frequency = 16000000;
    avr_load_firmware(avr, &fw);
    avr->sleep = no_sleep;
    avr->log = 1; /* errors only */
    if (have_seq) { /* the firmware's test hook: struct sl_seed in .noinit */
        uint32_t a = symbol_addr(&fw, "sl_seq_seed"), v = (uint32_t)seq_start;
        const uint32_t magic = 0x5EEDC0DEul;
        int k;
        if (!a) {
            fprintf(stderr, "servolab-sim: %s has no sl_seq_seed symbol\n", elf);
            return 2;
        }
        for (k = 0; k < 4; k++) { /* little endian on the AVR */
            avr->data[a + k] = (uint8_t)(magic >> (8 * k));
            avr->data[a + 4 + k] = (uint8_t)(v >> (8 * k));
        }
    }

    plant_exp1(&pl);
    pl.substeps = 1; /* one RK4 step per 100 us */
    pin_a = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('E'), 4);
    pin_b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('E'), 5);
    drive_quadrature();
    avr_cycle_timer_register_usec(avr, EDGE_US, on_slot, NULL);

    uart_pty_init(avr, &pty);
    uart_pty_connect(&pty, '0');
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    printf("servolab-sim: %s on a simulated atmega2560 at 16 MHz (%s); device URL %s\n", elf,
           speed ? "paced by wall time" : "free running", pty.pty.slavename);
    fflush(stdout);

    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    t_wall0 = t_start = wall();
    while (!stop) {
        int k, state = cpu_Running;
        avr_cycle_count_t until = avr->cycle + 16000; /* 1 ms of device time per batch */
        for (k = 0; avr->cycle < until; k++) {
            avr_cycle_count_t c0 = avr->cycle;
            int asleep = avr->state == cpu_Sleeping;
            state = avr_run(avr);
            if (!asleep)
                busy_cycles += avr->cycle - c0; /* the CPU load of the firmware */
            if (state == cpu_Done || state == cpu_Crashed)
                break;
        }
        if (state == cpu_Done || state == cpu_Crashed) {
            fprintf(stderr, "servolab-sim: the AVR stopped (%s) at %.6f s\n",
                    state == cpu_Done ? "done" : "crashed", avr->cycle / 16e6);
            break;
        }
        batches++;
        if (speed) {
            double sim = avr->cycle / 16e6, w = wall() - t_wall0, ahead = sim - w;
            if (ahead > 0.0005) {
                struct timespec ts = {0, (long)(ahead * 1e9)};
                nanosleep(&ts, NULL);
            } else if (ahead < -HOLD_AFTER_S) {
                /* this process was not running (or the simulation is slower than real
                 * time): the simulated clock does not race to catch up, which would run
                 * the device's watchdog on samples the host never had the time to answer;
                 * it goes on from here, as the host build holds its clock */
                held += -ahead;
                holds++;
                if (-ahead > behind_max)
                    behind_max = -ahead;
                t_wall0 += -ahead;
            }
        }
    }
    {
        double sim = avr->cycle / 16e6, w = wall() - t_start;
        fprintf(stderr,
                "servolab-sim: %.3f s of device time in %.3f s wall (%.2fx real time, %s), "
                "AVR CPU busy %.2f%% (asleep the rest), %lu encoder edges; simulated clock "
                "held %lu time(s) for %.1f ms in all (worst %.1f ms) while this process "
                "lagged wall time\n",
                sim, w, w > 0 ? sim / w : 0.0, speed ? "paced" : "free running",
                avr->cycle ? 100.0 * (double)busy_cycles / (double)avr->cycle : 0.0, edges,
                holds, held * 1e3, behind_max * 1e3);
    }
    fflush(stderr);
    _exit(0); /* not uart_pty_stop(): its thread join can hang; the pty closes with us */
}
