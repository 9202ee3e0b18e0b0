/* The firmware main loop over the board layer (fr_board.h): portable, polled, single context.
 *
 * fr_app_poll is called from the board's loop() as often as it can be. It reads the host link and
 * feeds the core, runs fr_tick when a tick is due (from the microsecond clock: no timer interrupt, so
 * the core is never touched from two contexts), writes the output, and sends the replies. A late tick
 * is run at once and counted; the tick grid is re-anchored when more than one tick late.
 */
#ifndef FR_APP_H
#define FR_APP_H

#include "fr_board.h"
#include "fr_core.h"

#ifdef __cplusplus
extern "C" {
#endif

#define FR_APP_RX_CHUNK 64u

typedef struct {
    fr_core core;
    uint32_t next_tick_us;
    uint32_t late_ticks;      /* ticks run more than one tick_us late (grid re-anchored) */
    uint8_t tx[FR_TX_CAP];    /* bytes taken from the core, not yet accepted by the link */
    size_t tx_len, tx_pos;
} fr_app;

/* board_init, output off, fr_init; returns fr_init's code (on error the core stays faulted). */
int fr_app_init(fr_app *a, const fr_config *cfg);
/* One pass of the main loop; returns true if a tick ran. */
bool fr_app_poll(fr_app *a);

#ifdef __cplusplus
}
#endif

#endif /* FR_APP_H */
