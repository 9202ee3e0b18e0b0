/* The firmware main loop over the board layer (see fr_app.h). */
#include "fr_app.h"

int fr_app_init(fr_app *a, const fr_config *cfg)
{
    board_init();
    board_write_output(0, false);
    int err = fr_init(&a->core, cfg);
    a->next_tick_us = board_micros() + cfg->tick_us;
    a->late_ticks = 0;
    a->tx_len = a->tx_pos = 0;
    return err;
}

static void pump_tx(fr_app *a)
{
    if (a->tx_pos == a->tx_len) {
        a->tx_pos = 0;
        a->tx_len = fr_transmit(&a->core, a->tx, sizeof a->tx);
    }
    if (a->tx_pos < a->tx_len)
        a->tx_pos += board_serial_write(a->tx + a->tx_pos, a->tx_len - a->tx_pos);
}

bool fr_app_poll(fr_app *a)
{
    uint8_t rx[FR_APP_RX_CHUNK];
    size_t n = board_serial_read(rx, sizeof rx);
    if (n)
        fr_receive(&a->core, rx, n, board_micros());
    uint32_t now = board_micros();
    int32_t late = fr_i32_from_u32(now - a->next_tick_us);
    bool ticked = late >= 0;
    if (ticked) {
        int16_t mV = fr_tick(&a->core, board_theta_count(), board_alpha_count(), now);
        board_write_output(mV, fr_output_enabled(&a->core));
        if (late >= (int32_t)a->core.cfg.tick_us) {
            ++a->late_ticks;
            a->next_tick_us = now + a->core.cfg.tick_us;
        } else {
            a->next_tick_us += a->core.cfg.tick_us;
        }
    }
    pump_tx(a);
    return ticked;
}
