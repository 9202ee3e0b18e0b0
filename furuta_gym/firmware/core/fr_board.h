/* The board layer: the handful of functions a board provides to the firmware (fr_app.c).
 * Implementations: boards/teensy41 (the reference board), boards/host_stub (tests on the host).
 */
#ifndef FR_BOARD_H
#define FR_BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Set up clock, encoders, output stage and host link; leaves the amplifier disabled at 0 V. */
void board_init(void);
/* Free-running microsecond clock (wraps at 2^32). */
uint32_t board_micros(void);
/* Raw quadrature counts (4 per encoder line) since power-up. */
int32_t board_theta_count(void);
int32_t board_alpha_count(void);
/* Drive the amplifier command input with mV (clamped to the stage's range) and its enable line;
 * enable false must force the amplifier off whatever mV says. */
void board_write_output(int16_t mV, bool enable);
/* Non-blocking host link: copy up to cap received bytes / queue up to n bytes; return how many. */
size_t board_serial_read(uint8_t *buf, size_t cap);
size_t board_serial_write(const uint8_t *buf, size_t n);

#ifdef __cplusplus
}
#endif

#endif /* FR_BOARD_H */
