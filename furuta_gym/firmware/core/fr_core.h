/* furuta-gym reference firmware core: protocol handling, the disabled/enabled/fault state machine,
 * the command watchdog, the arm soft limit, the command clamp and the link counters.
 *
 * Portable C11, no dynamic allocation, all state in one fr_core passed by pointer. The board layer
 * calls fr_receive with the bytes from the host link, fr_tick once every tick_us with the raw encoder
 * counts (it returns the output to drive, in mV of amplifier command), and fr_transmit to drain the
 * replies. fr_output_enabled says whether the amplifier's enable line may be high.
 * The calls are not reentrant: make them all from one context (see firmware/README.md).
 */
#ifndef FR_CORE_H
#define FR_CORE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "fr_frame.h"

#ifdef __cplusplus
extern "C" {
#endif

#define FR_FIRMWARE_VERSION 0x0100u /* 1.0 */

enum { FR_MODE_DISABLED = 0, FR_MODE_ENABLED = 1, FR_MODE_FAULT = 2 };

/* Fault bits (STATE.faults, FAULT.faults). */
#define FR_FAULT_WATCHDOG 0x01u
#define FR_FAULT_ARM_LIMIT 0x02u
#define FR_FAULT_BAD_COMMAND 0x04u /* reserved */
#define FR_FAULT_ENCODER 0x08u     /* reserved */
#define FR_FAULT_CONFIG 0x10u      /* fr_init got an invalid configuration; cannot be cleared */

/* NACK reasons. */
enum {
    FR_NACK_FAULTED = 1,
    FR_NACK_BAD_VALUE = 2,
    FR_NACK_NOT_WHILE_ENABLED = 3,
    FR_NACK_VERSION = 4,
    FR_NACK_ARM_LIMIT = 5
};

/* fr_init return codes. */
enum {
    FR_OK = 0,
    FR_BAD_CPR = 1,
    FR_BAD_CMD_LIMIT = 2,
    FR_BAD_ARM_LIMIT = 3,
    FR_BAD_WATCHDOG = 4,
    FR_BAD_TICK = 5
};

#define FR_WATCHDOG_MIN_MS 5u
#define FR_WATCHDOG_MAX_MS 1000u
#define FR_TICK_MIN_US 50u
#define FR_TICK_MAX_US 10000u
#define FR_RX_IDLE_US 2000u /* a partial frame held this long with no new byte is flushed (at a tick) */
#define FR_REPLY_QUEUE 8u
#define FR_TX_CAP 256u

typedef struct {
    uint32_t theta_cpr; /* arm encoder counts per revolution (quadrature) */
    uint32_t alpha_cpr; /* pendulum encoder counts per revolution (quadrature) */
    int16_t cmd_limit_mV; /* commands are clamped to +-cmd_limit_mV, 1..32767 */
    int32_t arm_limit_counts; /* soft limit on |theta count|, > 0 */
    uint16_t watchdog_ms; /* FR_WATCHDOG_MIN_MS..FR_WATCHDOG_MAX_MS, >= 2 ticks */
    uint16_t tick_us; /* the control tick, FR_TICK_MIN_US..FR_TICK_MAX_US */
} fr_config;

typedef struct {
    uint32_t rx_frames;     /* good frames parsed (stale ones included) */
    uint32_t crc_errors;
    uint32_t bad_frames;
    uint32_t stale_frames;  /* frames whose SEQ was not newer than the last accepted one */
    uint32_t garbage_bytes;
    uint32_t commands;      /* COMMAND frames accepted */
    uint32_t clamped;       /* accepted commands that were clamped */
    uint32_t nacks;         /* NACK replies queued */
    uint32_t tx_dropped;    /* replies dropped because the reply queue or tx buffer was full */
    uint32_t ticks;
} fr_counters;

typedef struct {
    uint8_t type;   /* FR_HELLO_REPLY, FR_STATE or FR_NACK */
    uint8_t refused_type;
    uint8_t reason;
} fr_reply;

typedef struct {
    fr_config cfg;
    bool config_ok;
    fr_parser parser;
    uint32_t now_us;        /* timestamp of the bytes being handled (fr_receive) */
    uint32_t last_rx_us;    /* when the last bytes arrived */
    uint8_t mode;
    uint8_t faults;
    uint8_t fault_to_report; /* fault bits latched since the last tick, for a FAULT frame */
    uint16_t watchdog_ms;
    int16_t commanded_mV;   /* the last accepted command, clamped (0 unless enabled) */
    int16_t applied_mV;     /* what the last tick returned */
    uint32_t last_cmd_us;   /* watchdog reference: the last accepted COMMAND, or ENABLE */
    bool have_seq;
    uint16_t last_seq;      /* the last accepted host SEQ */
    uint16_t echo_seq;      /* SEQ of the last accepted COMMAND */
    uint16_t tx_seq;
    bool zero_pending;
    uint32_t theta_offset, alpha_offset; /* raw counts at the last ZERO */
    int32_t theta_count, alpha_count;    /* zeroed counts at the last tick */
    fr_reply replies[FR_REPLY_QUEUE];
    uint8_t n_replies;
    uint8_t tx[FR_TX_CAP];
    size_t tx_len;
    fr_counters counters;
} fr_core;

size_t fr_core_size(void);
size_t fr_config_size(void);
size_t fr_counters_size(void);

/* Start disabled with output 0. Returns FR_OK, or an FR_BAD_* code: the core then stays in FAULT
 * (FR_FAULT_CONFIG) with output 0 and refuses ENABLE. */
int fr_init(fr_core *c, const fr_config *cfg);
/* Feed bytes received from the host at now_us. Replies are queued for the next tick. */
void fr_receive(fr_core *c, const uint8_t *bytes, size_t n, uint32_t now_us);
/* One control tick with the board's raw encoder counts: applies ZERO, checks the watchdog and the
 * arm soft limit, queues the replies (with these counts), and returns the output to drive [mV]. */
int16_t fr_tick(fr_core *c, int32_t theta_count, int32_t alpha_count, uint32_t now_us);
/* Copy up to cap queued tx bytes into out; returns how many. */
size_t fr_transmit(fr_core *c, uint8_t *out, size_t cap);

uint8_t fr_mode(const fr_core *c);
uint8_t fr_faults(const fr_core *c);
int16_t fr_applied_mV(const fr_core *c);
int16_t fr_commanded_mV(const fr_core *c);
uint16_t fr_watchdog_ms(const fr_core *c);
bool fr_output_enabled(const fr_core *c);
int32_t fr_theta_count(const fr_core *c);
int32_t fr_alpha_count(const fr_core *c);
void fr_get_counters(const fr_core *c, fr_counters *out);

#ifdef __cplusplus
}
#endif

#endif /* FR_CORE_H */
