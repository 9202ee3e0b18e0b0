/* furuta-gym reference firmware core (see fr_core.h and firmware/PROTOCOL.md). */
#include "fr_core.h"

#include <string.h>

size_t fr_core_size(void) { return sizeof(fr_core); }
size_t fr_config_size(void) { return sizeof(fr_config); }
size_t fr_counters_size(void) { return sizeof(fr_counters); }

static int check_config(const fr_config *cfg)
{
    if (cfg->theta_cpr == 0u || cfg->alpha_cpr == 0u)
        return FR_BAD_CPR;
    if (cfg->cmd_limit_mV <= 0)
        return FR_BAD_CMD_LIMIT;
    if (cfg->arm_limit_counts <= 0)
        return FR_BAD_ARM_LIMIT;
    if (cfg->tick_us < FR_TICK_MIN_US || cfg->tick_us > FR_TICK_MAX_US)
        return FR_BAD_TICK;
    if (cfg->watchdog_ms < FR_WATCHDOG_MIN_MS || cfg->watchdog_ms > FR_WATCHDOG_MAX_MS
        || 1000u * (uint32_t)cfg->watchdog_ms < 2u * (uint32_t)cfg->tick_us)
        return FR_BAD_WATCHDOG;
    return FR_OK;
}

int fr_init(fr_core *c, const fr_config *cfg)
{
    memset(c, 0, sizeof *c);
    c->cfg = *cfg;
    fr_parser_init(&c->parser, FR_ACCEPT_HOST);
    c->watchdog_ms = cfg->watchdog_ms;
    int err = check_config(cfg);
    c->config_ok = (err == FR_OK);
    c->mode = c->config_ok ? FR_MODE_DISABLED : FR_MODE_FAULT;
    c->faults = c->config_ok ? 0u : FR_FAULT_CONFIG;
    return err;
}

static void queue_reply(fr_core *c, uint8_t type, uint8_t refused_type, uint8_t reason)
{
    if (type == FR_NACK)
        ++c->counters.nacks;
    if (c->n_replies >= FR_REPLY_QUEUE) {
        ++c->counters.tx_dropped;
        return;
    }
    fr_reply *r = &c->replies[c->n_replies++];
    r->type = type;
    r->refused_type = refused_type;
    r->reason = reason;
}

static void nack(fr_core *c, uint8_t refused_type, uint8_t reason) { queue_reply(c, FR_NACK, refused_type, reason); }
static void reply_state(fr_core *c) { queue_reply(c, FR_STATE, 0, 0); }

static bool beyond_arm_limit(const fr_core *c)
{
    int64_t theta = c->theta_count, limit = c->cfg.arm_limit_counts;
    return theta > limit || theta < -limit;
}

static void go_disabled(fr_core *c)
{
    if (c->mode == FR_MODE_ENABLED)
        c->mode = FR_MODE_DISABLED;
    c->commanded_mV = 0;
}

static void latch_fault(fr_core *c, uint8_t bits)
{
    c->mode = FR_MODE_FAULT;
    c->faults |= bits;
    c->fault_to_report |= bits;
    c->commanded_mV = 0;
}

/* Replays: a frame whose SEQ is not newer than the last accepted one (int16 window). HELLO is exempt
 * (a host that connects does not know the rig's counter; HELLO_REPLY tells it) and does not move it. */
static bool accept_seq(fr_core *c, const fr_frame *f)
{
    if (f->type == FR_HELLO)
        return true;
    if (c->have_seq && fr_i16_from_u16((uint16_t)(f->seq - c->last_seq)) <= 0) {
        ++c->counters.stale_frames;
        return false;
    }
    c->have_seq = true;
    c->last_seq = f->seq;
    return true;
}

static void on_command(fr_core *c, const fr_frame *f)
{
    ++c->counters.commands;
    c->echo_seq = f->seq;
    if (c->mode != FR_MODE_ENABLED)
        return; /* sequenced, but the output stays 0 */
    int16_t v = fr_get_i16(f->payload), lim = c->cfg.cmd_limit_mV;
    if (v > lim || v < -lim) {
        ++c->counters.clamped;
        v = v > lim ? lim : (int16_t)-lim;
    }
    c->commanded_mV = v;
    c->last_cmd_us = c->now_us;
}

static void on_enable(fr_core *c)
{
    if (!c->config_ok || c->mode == FR_MODE_FAULT) {
        nack(c, FR_ENABLE, FR_NACK_FAULTED);
        return;
    }
    if (beyond_arm_limit(c)) {
        nack(c, FR_ENABLE, FR_NACK_ARM_LIMIT);
        return;
    }
    if (c->mode != FR_MODE_ENABLED) {
        c->mode = FR_MODE_ENABLED;
        c->commanded_mV = 0;
        c->last_cmd_us = c->now_us;
    }
    reply_state(c);
}

static void on_frame(void *ctx, const fr_frame *f)
{
    fr_core *c = (fr_core *)ctx;
    ++c->counters.rx_frames;
    if (!accept_seq(c, f))
        return;
    switch (f->type) {
    case FR_HELLO:
        if (fr_get_u16(f->payload) != FR_PROTOCOL_VERSION) {
            nack(c, FR_HELLO, FR_NACK_VERSION);
            return;
        }
        go_disabled(c); /* a (re)connecting host starts from a disabled rig */
        queue_reply(c, FR_HELLO_REPLY, 0, 0);
        return;
    case FR_ENABLE:
        on_enable(c);
        return;
    case FR_DISABLE:
        go_disabled(c);
        reply_state(c);
        return;
    case FR_COMMAND:
        on_command(c, f);
        reply_state(c);
        return;
    case FR_ZERO:
        if (c->mode == FR_MODE_ENABLED) {
            nack(c, FR_ZERO, FR_NACK_NOT_WHILE_ENABLED);
            return;
        }
        c->zero_pending = true;
        reply_state(c);
        return;
    case FR_SET_WATCHDOG: {
        uint16_t ms = fr_get_u16(f->payload);
        if (ms < FR_WATCHDOG_MIN_MS || ms > FR_WATCHDOG_MAX_MS || 1000u * (uint32_t)ms < 2u * (uint32_t)c->cfg.tick_us) {
            nack(c, FR_SET_WATCHDOG, FR_NACK_BAD_VALUE);
            return;
        }
        c->watchdog_ms = ms;
        reply_state(c);
        return;
    }
    case FR_CLEAR_FAULT:
        if (c->mode == FR_MODE_FAULT && c->config_ok) {
            c->mode = FR_MODE_DISABLED;
            c->faults = 0;
        }
        reply_state(c);
        return;
    case FR_POLL:
        reply_state(c);
        return;
    default:
        return; /* unreachable: the parser only passes host types */
    }
}

static void copy_parser_counters(fr_core *c)
{
    c->counters.crc_errors = c->parser.crc_errors;
    c->counters.bad_frames = c->parser.bad_frames;
    c->counters.garbage_bytes = c->parser.garbage_bytes;
}

void fr_receive(fr_core *c, const uint8_t *bytes, size_t n, uint32_t now_us)
{
    if (n == 0)
        return;
    c->now_us = now_us;
    c->last_rx_us = now_us;
    fr_parser_feed(&c->parser, bytes, n, on_frame, c);
    copy_parser_counters(c);
}

static void emit(fr_core *c, uint8_t type, const uint8_t *payload, uint8_t len)
{
    size_t n = fr_frame_encode(c->tx + c->tx_len, FR_TX_CAP - c->tx_len, type, c->tx_seq, payload, len);
    if (n == 0) {
        ++c->counters.tx_dropped;
        return;
    }
    c->tx_len += n;
    ++c->tx_seq;
}

static uint16_t sat16(uint32_t v) { return v > 0xFFFFu ? (uint16_t)0xFFFFu : (uint16_t)v; }

static void emit_reply(fr_core *c, const fr_reply *r, uint32_t now_us)
{
    uint8_t p[FR_MAX_PAYLOAD];
    if (r->type == FR_HELLO_REPLY) {
        fr_hello_reply m;
        m.protocol_version = FR_PROTOCOL_VERSION;
        m.firmware_version = FR_FIRMWARE_VERSION;
        m.theta_cpr = c->cfg.theta_cpr;
        m.alpha_cpr = c->cfg.alpha_cpr;
        m.cmd_limit_mV = c->cfg.cmd_limit_mV;
        m.arm_limit_counts = c->cfg.arm_limit_counts;
        m.watchdog_ms = c->watchdog_ms;
        m.tick_us = c->cfg.tick_us;
        m.next_seq = c->have_seq ? (uint16_t)(c->last_seq + 1u) : 0u;
        fr_pack_hello_reply(p, &m);
        emit(c, FR_HELLO_REPLY, p, FR_HELLO_REPLY_SIZE);
    } else if (r->type == FR_NACK) {
        fr_pack_nack(p, r->refused_type, r->reason);
        emit(c, FR_NACK, p, FR_NACK_SIZE);
    } else {
        fr_state_msg m;
        m.echo_seq = c->echo_seq;
        m.t_us = now_us;
        m.theta_count = c->theta_count;
        m.alpha_count = c->alpha_count;
        m.applied_mV = c->applied_mV;
        m.mode = c->mode;
        m.faults = c->faults;
        m.crc_errors = sat16(c->counters.crc_errors);
        m.bad_frames = sat16(c->counters.bad_frames);
        m.stale_frames = sat16(c->counters.stale_frames);
        fr_pack_state(p, &m);
        emit(c, FR_STATE, p, FR_STATE_SIZE);
    }
}

int16_t fr_tick(fr_core *c, int32_t theta_count, int32_t alpha_count, uint32_t now_us)
{
    ++c->counters.ticks;
    if (c->parser.n > 0 && fr_i32_from_u32(now_us - c->last_rx_us) > (int32_t)FR_RX_IDLE_US) {
        c->now_us = now_us;
        fr_parser_flush(&c->parser, on_frame, c);
        copy_parser_counters(c);
    }
    if (c->zero_pending) {
        c->theta_offset = (uint32_t)theta_count;
        c->alpha_offset = (uint32_t)alpha_count;
        c->zero_pending = false;
    }
    c->theta_count = fr_i32_from_u32((uint32_t)theta_count - c->theta_offset);
    c->alpha_count = fr_i32_from_u32((uint32_t)alpha_count - c->alpha_offset);
    if (c->mode == FR_MODE_ENABLED) {
        int32_t since_cmd = fr_i32_from_u32(now_us - c->last_cmd_us);
        if (since_cmd < 0) { /* bytes stamped after this tick, or a clock that stepped back: count from now */
            c->last_cmd_us = now_us;
            since_cmd = 0;
        }
        if (since_cmd > 1000 * (int32_t)c->watchdog_ms)
            latch_fault(c, FR_FAULT_WATCHDOG);
        if (beyond_arm_limit(c))
            latch_fault(c, FR_FAULT_ARM_LIMIT);
    }
    c->applied_mV = c->mode == FR_MODE_ENABLED ? c->commanded_mV : (int16_t)0;
    if (c->fault_to_report) {
        uint8_t p[FR_FAULT_SIZE];
        fr_pack_fault(p, c->fault_to_report, now_us);
        emit(c, FR_FAULT, p, FR_FAULT_SIZE);
        c->fault_to_report = 0;
    }
    for (uint8_t i = 0; i < c->n_replies; ++i)
        emit_reply(c, &c->replies[i], now_us);
    c->n_replies = 0;
    return c->applied_mV;
}

size_t fr_transmit(fr_core *c, uint8_t *out, size_t cap)
{
    size_t n = c->tx_len < cap ? c->tx_len : cap;
    memcpy(out, c->tx, n);
    memmove(c->tx, c->tx + n, c->tx_len - n);
    c->tx_len -= n;
    return n;
}

uint8_t fr_mode(const fr_core *c) { return c->mode; }
uint8_t fr_faults(const fr_core *c) { return c->faults; }
int16_t fr_applied_mV(const fr_core *c) { return c->applied_mV; }
int16_t fr_commanded_mV(const fr_core *c) { return c->commanded_mV; }
uint16_t fr_watchdog_ms(const fr_core *c) { return c->watchdog_ms; }
bool fr_output_enabled(const fr_core *c) { return c->mode == FR_MODE_ENABLED; }
int32_t fr_theta_count(const fr_core *c) { return c->theta_count; }
int32_t fr_alpha_count(const fr_core *c) { return c->alpha_count; }
void fr_get_counters(const fr_core *c, fr_counters *out) { *out = c->counters; }
