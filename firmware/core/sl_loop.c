/* The main program of the firmware on a microcontroller, over the board interface. */
#include "sl_board.h"
#include "sl_device.h"

static sl_device device;

static void set_output(void *ctx, int16_t mv)
{
    (void)ctx;
    board_set_output_mv(mv);
}

static void write_bytes(void *ctx, const uint8_t *bytes, uint8_t n)
{
    (void)ctx;
    board_uart_write(bytes, n);
}

static void counters(void *ctx, uint16_t out[SL_BOARD_COUNTERS])
{
    (void)ctx;
    board_counters(out);
}

int main(void)
{
    const sl_board board = {set_output, write_bytes, 0, 0, counters};
    board_init();
    sl_init(&device, &board_config, &board, board_seq_start());
    for (;;) {
        uint32_t t;
        int32_t count;
        uint8_t b, busy = 0;
        /* a tick first: its timing matters more than a byte's */
        if (board_tick_due(&t, &count)) {
            sl_tick(&device, t, count);
            busy = 1;
        }
        /* then the received bytes, one frame at most, so that a stream of bytes delays a
         * tick by the decoding of one frame at most */
        while (board_uart_read(&b)) {
            sl_rx(&device, &b, 1, board_micros());
            busy = 1;
            if (b == 0)
                break;
        }
        if (!busy)
            board_idle();
    }
}
