/* A host "board" for tests: the board layer over plain variables and byte queues. */
#ifndef FR_BOARD_STUB_H
#define FR_BOARD_STUB_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define STUB_QUEUE 4096u

typedef struct {
    uint32_t micros;
    int32_t theta, alpha;
    int16_t out_mV;          /* last board_write_output */
    bool out_enable;
    uint32_t writes;         /* board_write_output calls */
    uint32_t inits;
    uint8_t rx[STUB_QUEUE];  /* host -> board */
    size_t rx_len, rx_pos;
    uint8_t tx[STUB_QUEUE];  /* board -> host */
    size_t tx_len;
    size_t tx_room;          /* bytes board_serial_write accepts per call */
} board_stub;

extern board_stub STUB;

void stub_reset(void);
void stub_host_send(const uint8_t *bytes, size_t n);

#endif /* FR_BOARD_STUB_H */
