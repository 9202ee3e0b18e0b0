/* A host "board" for tests: the board layer over plain variables and byte queues. */
#include "board_stub.h"

#include <string.h>

#include "fr_board.h"

board_stub STUB;

void stub_reset(void)
{
    memset(&STUB, 0, sizeof STUB);
    STUB.tx_room = STUB_QUEUE;
    STUB.out_mV = 12345; /* garbage until board_init / board_write_output */
    STUB.out_enable = true;
}

void stub_host_send(const uint8_t *bytes, size_t n)
{
    if (n > STUB_QUEUE - STUB.rx_len)
        n = STUB_QUEUE - STUB.rx_len;
    memcpy(STUB.rx + STUB.rx_len, bytes, n);
    STUB.rx_len += n;
}

void board_init(void)
{
    ++STUB.inits;
    STUB.out_mV = 0;
    STUB.out_enable = false;
}

uint32_t board_micros(void) { return STUB.micros; }
int32_t board_theta_count(void) { return STUB.theta; }
int32_t board_alpha_count(void) { return STUB.alpha; }

void board_write_output(int16_t mV, bool enable)
{
    ++STUB.writes;
    STUB.out_mV = enable ? mV : 0;
    STUB.out_enable = enable;
}

size_t board_serial_read(uint8_t *buf, size_t cap)
{
    size_t n = STUB.rx_len - STUB.rx_pos;
    if (n > cap)
        n = cap;
    memcpy(buf, STUB.rx + STUB.rx_pos, n);
    STUB.rx_pos += n;
    if (STUB.rx_pos == STUB.rx_len)
        STUB.rx_pos = STUB.rx_len = 0;
    return n;
}

size_t board_serial_write(const uint8_t *buf, size_t n)
{
    if (n > STUB.tx_room)
        n = STUB.tx_room;
    if (n > STUB_QUEUE - STUB.tx_len)
        n = STUB_QUEUE - STUB.tx_len;
    memcpy(STUB.tx + STUB.tx_len, buf, n);
    STUB.tx_len += n;
    return n;
}
