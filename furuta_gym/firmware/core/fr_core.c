/* furuta-gym reference firmware core (see fr_core.h and firmware/PROTOCOL.md). */
#include "fr_core.h"

#include <string.h>

size_t fr_core_size(void) { return sizeof(fr_core); }
size_t fr_config_size(void) { return sizeof(fr_config); }
size_t fr_counters_size(void) { return sizeof(fr_counters); }

static bool ticks_ok(uint32_t ms, uint16_t tick_us) { return 1000u * ms >= 2u * (uint32_t)tick_us; }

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
        || !ticks_ok(cfg->watchdog_ms, cfg->tick_us))
        return FR_BAD_WATCHDOG;
    if (cfg->brake_mV <= 0 || cfg->brake_mV > cfg->cmd_limit_mV || cfg->brake_decel <= 0
        || !ticks_ok(cfg->stop_timeout_ms, cfg->tick_us))
        return FR_BAD_BRAKE;
    if (cfg->stop_cps <= 0 || cfg->brake_lin_cps <= cfg->stop_cps || cfg->overspeed_cps <= cfg->brake_lin_cps
        || cfg->alpha_max_cps <= 0)
        return FR_BAD_SPEED;
    if (cfg->enc_check_mV <= 0 || cfg->enc_check_mV > cfg->cmd_limit_mV || !ticks_ok(cfg->enc_frozen_ms, cfg->tick_us))
        return FR_BAD_ENCODER_CHECK;
    if (cfg->probe_mV <= 0 || cfg->probe_mV > cfg->cmd_limit_mV || cfg->probe_counts == 0u
        || !ticks_ok(cfg->probe_ms, cfg->tick_us))
        return FR_BAD_PROBE;
    return FR_OK;
}

int fr_init(fr_core *c, const fr_config *cfg)
{
    memset(c, 0, sizeof *c);
    c->cfg = *cfg;
    fr_parser_init(&c->parser, FR_ACCEPT_HOST);
    c->watchdog_ms = cfg->watchdog_ms;
    c->source = FR_SOURCE_HOST;
    int err = check_config(cfg);
    c->config_ok = (err == FR_OK);
    c->mode = c->config_ok ? FR_MODE_DISABLED : FR_MODE_FAULT;
    c->faults = c->config_ok ? 0u : FR_FAULT_CONFIG;
    return err;
}

static void queue_reply(fr_core *c, uint8_t type, uint8_t refused_type, uint8_t reason, uint16_t seq)
{
    if (type == FR_NACK || type == FR_V1_HELLO)
        ++c->counters.nacks;
    if (c->n_replies >= FR_REPLY_QUEUE) {
        ++c->counters.tx_dropped;
        return;
    }
    fr_reply *r = &c->replies[c->n_replies++];
    r->type = type;
    r->refused_type = refused_type;
    r->reason = reason;
    r->seq = seq;
}

static void nack(fr_core *c, uint8_t refused_type, uint8_t reason) { queue_reply(c, FR_NACK, refused_type, reason, 0); }
static void reply_state(fr_core *c) { queue_reply(c, FR_STATE, 0, 0, 0); }

static int32_t abs32(int32_t v) { return v < 0 ? (v == INT32_MIN ? INT32_MAX : -v) : v; }

static bool beyond_arm_limit(const fr_core *c)
{
    int64_t theta = c->theta_count, limit = c->cfg.arm_limit_counts;
    return theta > limit || theta < -limit;
}

int64_t fr_stopping_counts(const fr_core *c, int32_t cps)
{
    int64_t v = abs32(cps), lin = c->cfg.brake_lin_cps;
    int64_t lag_us = (int64_t)(FR_VEL_TICKS / 2u + 2u) * (int64_t)c->cfg.tick_us;
    return (v * v + lin * lin) / (2 * (int64_t)c->cfg.brake_decel) + v * lag_us / 1000000;
}

/* Moving towards a limit that the quick stop, started now, would not stop short of. */
static bool stop_would_pass_limit(const fr_core *c)
{
    if (abs32(c->theta_cps) <= c->cfg.stop_cps)
        return false;
    int64_t end = (int64_t)c->theta_count
                  + (c->theta_cps > 0 ? fr_stopping_counts(c, c->theta_cps) : -fr_stopping_counts(c, c->theta_cps));
    return end > (int64_t)c->cfg.arm_limit_counts || end < -(int64_t)c->cfg.arm_limit_counts;
}

static bool moving(const fr_core *c) { return abs32(c->theta_cps) > c->cfg.stop_cps; }

static void to_host(fr_core *c)
{
    c->source = FR_SOURCE_HOST;
    c->ctrl_started = false;
}

static void start_stop(fr_core *c)
{
    to_host(c);
    c->mode = FR_MODE_STOPPING;
    c->stop_t0_us = c->now_us;
    c->stop_cps0 = abs32(c->theta_cps);
    c->stop_dir = c->theta_cps >= 0 ? (int8_t)1 : (int8_t)-1;
    c->still_ticks = 0;
    c->open_loop = false;
    c->probing = false;
    c->commanded_mV = 0;
    ++c->counters.quick_stops;
}

/* DISABLE, HELLO: a moving arm is braked to standstill first (then DISABLED), a still one disabled at once. */
static void go_disabled(fr_core *c)
{
    to_host(c);
    if (c->mode == FR_MODE_ENABLED) {
        if (moving(c))
            start_stop(c);
        else
            c->mode = FR_MODE_DISABLED;
    }
    c->probing = false;
    c->commanded_mV = 0;
}

#define CUT_FAULTS (FR_FAULT_ENCODER | FR_FAULT_POLARITY | FR_FAULT_BRAKE | FR_FAULT_CONFIG)

/* Latch fault bits. With the output on and the arm moving, a fault that leaves the brake usable starts
 * the quick stop (FAULT at standstill); the others, or a still arm, cut the output now. */
static void trip(fr_core *c, uint8_t bits)
{
    to_host(c);
    c->faults |= bits;
    c->fault_to_report |= bits;
    c->commanded_mV = 0;
    c->probing = false;
    if (bits & CUT_FAULTS) {
        c->mode = FR_MODE_FAULT;
        c->open_loop = false;
    }
    else if (c->mode == FR_MODE_ENABLED && moving(c))
        start_stop(c);
    else if (c->mode != FR_MODE_STOPPING)
        c->mode = FR_MODE_FAULT;
}

/* Replays: a frame whose SEQ is not newer than the last accepted one (int16 window) is stale. HELLO is
 * exempt (a connecting host does not know the rig's counter) and does not move the window; a DISABLE is
 * always acted on, and moves the window only when it is newer. */
static bool accept_seq(fr_core *c, const fr_frame *f)
{
    if (f->type == FR_HELLO || f->type == FR_V1_HELLO)
        return true;
    bool newer = !c->have_seq || fr_i16_from_u16((uint16_t)(f->seq - c->last_seq)) > 0;
    if (!newer) {
        if (f->type == FR_DISABLE)
            return true;
        ++c->counters.stale_frames;
        return false;
    }
    c->have_seq = true;
    c->last_seq = f->seq;
    return true;
}

/* The command clamp, one path for the host's COMMAND and the board's controller. */
static int16_t clamp_command(fr_core *c, int32_t v)
{
    int32_t lim = c->cfg.cmd_limit_mV;
    if (v > lim || v < -lim) {
        ++c->counters.clamped;
        v = v > lim ? lim : -lim;
    }
    return (int16_t)v;
}

static void on_command(fr_core *c, const fr_frame *f)
{
    ++c->counters.commands;
    c->echo_seq = f->seq;
    if (c->mode != FR_MODE_ENABLED)
        return; /* sequenced, but the output stays 0 (or the brake's) */
    c->commanded_mV = clamp_command(c, fr_get_i16(f->payload));
    c->last_cmd_us = c->now_us;
}

/* CTRL_CHECK: the host's controller against the board's (PROTOCOL.md, "On-board control"). */
static uint8_t ctrl_verdict(const fr_core *c, const fr_ctrl_id *want)
{
    const fr_onboard *k = c->ctrl;
    if (k == NULL || k->begin == NULL || k->step == NULL || k->obs_dim > FR_TELEMETRY_OBS)
        return FR_NACK_NO_CONTROLLER;
    if (want->weights_bytes > c->ctrl_capacity || k->id.weights_bytes > c->ctrl_capacity)
        return FR_NACK_CTRL_TOO_BIG;
    if (want->period_us != k->id.period_us || k->id.period_us == 0u || k->id.period_us % c->cfg.tick_us != 0u
        || k->id.period_us / c->cfg.tick_us > 0xFFFFu)
        return FR_NACK_CTRL_PERIOD;
    if (want->theta_cpr != c->cfg.theta_cpr || want->alpha_cpr != c->cfg.alpha_cpr
        || k->id.theta_cpr != c->cfg.theta_cpr || k->id.alpha_cpr != c->cfg.alpha_cpr)
        return FR_NACK_CTRL_RESOLUTION;
    if (want->weights_bytes != k->id.weights_bytes || want->weights_crc32 != k->id.weights_crc32)
        return FR_NACK_CTRL_WEIGHTS;
    return 0;
}

static void on_ctrl_check(fr_core *c, const fr_frame *f)
{
    fr_ctrl_id want;
    fr_get_ctrl_id(f->payload, &want);
    uint8_t verdict = ctrl_verdict(c, &want);
    c->selftest_error = 0.0f;
    if (verdict == 0u) {
        float err = c->ctrl->selftest != NULL ? c->ctrl->selftest() : 1.0f;
        if (!(err <= FR_CTRL_SELFTEST_TOL))
            verdict = FR_NACK_CTRL_SELFTEST;
        c->selftest_error = err;
    }
    c->ctrl_checked = verdict == 0u;
    queue_reply(c, FR_CTRL_INFO, FR_CTRL_CHECK, verdict, 0);
}

/* CTRL_LOAD_BEGIN / _CHUNK / _END (PROTOCOL.md, "Loading a controller"). Only while the board's controller
 * does not run and the rig is not enabled; a BEGIN forgets the board's controller. */
static bool load_refused(fr_core *c, uint8_t type)
{
    if (c->source == FR_SOURCE_BOARD) {
        nack(c, type, FR_NACK_CTRL_RUNNING);
        return true;
    }
    if (c->mode == FR_MODE_ENABLED || c->mode == FR_MODE_STOPPING) {
        nack(c, type, FR_NACK_NOT_WHILE_ENABLED);
        return true;
    }
    if (c->loader == NULL) {
        nack(c, type, FR_NACK_NO_CONTROLLER);
        return true;
    }
    return false;
}

static void on_load_begin(fr_core *c, const fr_frame *f)
{
    uint32_t n = fr_get_u32(f->payload);
    if (load_refused(c, FR_CTRL_LOAD_BEGIN))
        return;
    c->ctrl = NULL;
    c->ctrl_checked = false;
    c->loading = false;
    c->ctrl_capacity = c->loader->capacity; /* the board's controller is now the loader's */
    if (n > c->loader->capacity) {
        nack(c, FR_CTRL_LOAD_BEGIN, FR_NACK_CTRL_TOO_BIG);
        return;
    }
    if (n == 0u) {
        nack(c, FR_CTRL_LOAD_BEGIN, FR_NACK_BAD_VALUE);
        return;
    }
    c->loading = true;
    c->load_total = n;
    c->load_received = 0;
    queue_reply(c, FR_CTRL_LOAD_ACK, 0, 0, 0);
}

/* A chunk at an offset up to the bytes received so far is written (a resent one rewrites the same bytes);
 * one beyond is not (a lost chunk before it); either way the ACK says how far the blob has arrived. */
static void on_load_chunk(fr_core *c, const fr_frame *f)
{
    uint32_t off = fr_get_u32(f->payload);
    if (load_refused(c, FR_CTRL_LOAD_CHUNK))
        return;
    if (!c->loading || off >= c->load_total) {
        nack(c, FR_CTRL_LOAD_CHUNK, FR_NACK_CTRL_LOAD_ORDER);
        return;
    }
    if (off <= c->load_received) {
        uint32_t n = c->load_total - off < FR_CHUNK_DATA ? c->load_total - off : FR_CHUNK_DATA;
        memcpy(c->loader->buffer + off, f->payload + 4, n);
        if (off + n > c->load_received)
            c->load_received = off + n;
    }
    queue_reply(c, FR_CTRL_LOAD_ACK, 0, 0, 0);
}

static void on_load_end(fr_core *c, const fr_frame *f)
{
    uint32_t crc = fr_get_u32(f->payload);
    if (load_refused(c, FR_CTRL_LOAD_END))
        return;
    if (!c->loading || c->load_received != c->load_total) {
        nack(c, FR_CTRL_LOAD_END, FR_NACK_CTRL_LOAD_ORDER);
        return;
    }
    c->loading = false;
    c->selftest_error = 0.0f;
    uint8_t verdict = 0;
    const fr_onboard *k = NULL;
    if (fr_crc32(c->loader->buffer, c->load_total) != crc)
        verdict = FR_NACK_CTRL_CRC;
    else if ((k = c->loader->install(c->load_total, crc)) == NULL || k->begin == NULL || k->step == NULL
             || k->obs_dim > FR_TELEMETRY_OBS)
        verdict = FR_NACK_CTRL_FORMAT;
    else if (k->id.period_us != c->loader->period_us || k->id.period_us % c->cfg.tick_us != 0u
             || k->id.period_us / c->cfg.tick_us > 0xFFFFu)
        verdict = FR_NACK_CTRL_PERIOD;
    else if (k->id.theta_cpr != c->cfg.theta_cpr || k->id.alpha_cpr != c->cfg.alpha_cpr)
        verdict = FR_NACK_CTRL_RESOLUTION;
    else {
        float err = k->selftest != NULL ? k->selftest() : 1.0f;
        c->selftest_error = err;
        verdict = err <= FR_CTRL_SELFTEST_TOL ? (uint8_t)0u : (uint8_t)FR_NACK_CTRL_SELFTEST; /* NaN fails */
    }
    c->ctrl = verdict == 0u ? k : NULL;
    queue_reply(c, FR_CTRL_INFO, FR_CTRL_LOAD_END, verdict, 0);
}

static void on_run_controller(fr_core *c, const fr_frame *f)
{
    uint16_t ms = fr_get_u16(f->payload);
    if (c->mode == FR_MODE_FAULT) {
        nack(c, FR_RUN_CONTROLLER, FR_NACK_FAULTED);
        return;
    }
    if (c->mode != FR_MODE_ENABLED || c->probing) {
        nack(c, FR_RUN_CONTROLLER, FR_NACK_NOT_ENABLED);
        return;
    }
    if (!c->ctrl_checked) {
        nack(c, FR_RUN_CONTROLLER, FR_NACK_CTRL_NOT_CHECKED);
        return;
    }
    if (ms < FR_SUPERVISION_MIN_MS || ms > FR_SUPERVISION_MAX_MS || !ticks_ok(ms, c->cfg.tick_us)) {
        nack(c, FR_RUN_CONTROLLER, FR_NACK_BAD_VALUE);
        return;
    }
    if (c->source != FR_SOURCE_BOARD) {
        c->source = FR_SOURCE_BOARD;
        c->ctrl_started = false;
        c->ctrl_phase = 0;
        c->ctrl_tick = 0;
        c->ctrl_every = c->ctrl->id.period_us / c->cfg.tick_us;
        c->commanded_mV = 0;
    }
    c->supervision_ms = ms;
    c->last_cmd_us = c->now_us;
    reply_state(c);
}

static void on_enable(fr_core *c)
{
    if (!c->config_ok || c->mode == FR_MODE_FAULT) {
        nack(c, FR_ENABLE, FR_NACK_FAULTED);
        return;
    }
    if (c->mode == FR_MODE_STOPPING) {
        nack(c, FR_ENABLE, FR_NACK_NOT_WHILE_ENABLED);
        return;
    }
    if (!c->homed) {
        nack(c, FR_ENABLE, FR_NACK_NOT_HOMED);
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
        c->frozen_sign = 0;
        c->mean_on = false;
        c->mean_ema = 0;
        if (!c->polarity_ok) { /* the first ENABLE since power-up: the polarity check */
            c->probing = true;
            c->probe_t0_us = c->now_us;
            c->probe_theta0 = c->theta_count;
        }
    }
    reply_state(c);
}

static void on_zero(fr_core *c)
{
    if (c->mode == FR_MODE_ENABLED || c->mode == FR_MODE_STOPPING)
        nack(c, FR_ZERO, FR_NACK_NOT_WHILE_ENABLED);
    else if (c->mode == FR_MODE_FAULT)
        nack(c, FR_ZERO, FR_NACK_FAULTED);
    else if (beyond_arm_limit(c))
        nack(c, FR_ZERO, FR_NACK_ARM_LIMIT);
    else {
        c->zero_pending = true; /* applied at the next tick, before anything else */
        c->homed = true;
        reply_state(c);
    }
}

static bool needs_session(uint8_t type)
{
    return type != FR_HELLO && type != FR_DISABLE && type != FR_POLL && type != FR_V1_HELLO;
}

#ifdef FR_FUZZ_HOOK
/* The fuzz harness's oracle sees every frame the core acts on (tests/fuzz_core.c); not in a firmware build. */
void fr_fuzz_frame_hook(const fr_frame *f);
#endif

static void on_frame(void *ctx, const fr_frame *f)
{
    fr_core *c = (fr_core *)ctx;
    ++c->counters.rx_frames;
    if (!accept_seq(c, f))
        return;
#ifdef FR_FUZZ_HOOK
    if (f->type != FR_V1_HELLO)
        fr_fuzz_frame_hook(f);
#endif
    if (needs_session(f->type) && !c->session) {
        nack(c, f->type, FR_NACK_NO_SESSION);
        return;
    }
    if (c->source == FR_SOURCE_BOARD)
        c->last_cmd_us = c->now_us; /* on board, any accepted host frame shows the host is alive */
    switch (f->type) {
    case FR_V1_HELLO: /* a protocol v1 host: refused in v1 framing, which it can read; nothing else changes */
        queue_reply(c, FR_V1_HELLO, FR_HELLO, FR_NACK_VERSION, f->seq);
        return;
    case FR_HELLO:
        go_disabled(c); /* a (re)connecting host starts from a disabled (or stopping) rig */
        c->loading = false; /* and a load in progress is abandoned */
        if (fr_get_u16(f->payload) != FR_PROTOCOL_VERSION) {
            c->session = false;
            c->ctrl_checked = false;
            nack(c, FR_HELLO, FR_NACK_VERSION);
            return;
        }
        c->session = true;
        c->ctrl_checked = false;
        queue_reply(c, FR_HELLO_REPLY, 0, 0, 0);
        return;
    case FR_ENABLE:
        on_enable(c);
        return;
    case FR_DISABLE:
        go_disabled(c);
        reply_state(c);
        return;
    case FR_COMMAND:
        if (c->source == FR_SOURCE_BOARD) {
            c->echo_seq = f->seq;
            nack(c, FR_COMMAND, FR_NACK_CTRL_RUNNING);
            return;
        }
        on_command(c, f);
        reply_state(c);
        return;
    case FR_CTRL_CHECK:
        if (c->source == FR_SOURCE_BOARD) { /* the running controller's check stands */
            nack(c, FR_CTRL_CHECK, FR_NACK_CTRL_RUNNING);
            return;
        }
        on_ctrl_check(c, f);
        return;
    case FR_RUN_CONTROLLER:
        on_run_controller(c, f);
        return;
    case FR_CTRL_LOAD_BEGIN:
        on_load_begin(c, f);
        return;
    case FR_CTRL_LOAD_CHUNK:
        on_load_chunk(c, f);
        return;
    case FR_CTRL_LOAD_END:
        on_load_end(c, f);
        return;
    case FR_STOP_CONTROLLER:
        if (c->source == FR_SOURCE_BOARD) { /* back to host commands: output 0, the watchdog from now */
            to_host(c);
            c->commanded_mV = 0;
            c->last_cmd_us = c->now_us;
        }
        reply_state(c);
        return;
    case FR_ZERO:
        on_zero(c);
        return;
    case FR_SET_WATCHDOG: {
        uint16_t ms = fr_get_u16(f->payload);
        if (c->mode == FR_MODE_ENABLED || c->mode == FR_MODE_STOPPING) {
            nack(c, FR_SET_WATCHDOG, FR_NACK_NOT_WHILE_ENABLED);
            return;
        }
        if (ms < FR_WATCHDOG_MIN_MS || ms > FR_WATCHDOG_MAX_MS || !ticks_ok(ms, c->cfg.tick_us)) {
            nack(c, FR_SET_WATCHDOG, FR_NACK_BAD_VALUE);
            return;
        }
        c->watchdog_ms = ms;
        reply_state(c);
        return;
    }
    case FR_CLEAR_FAULT:
        if (c->mode == FR_MODE_STOPPING) {
            nack(c, FR_CLEAR_FAULT, FR_NACK_NOT_WHILE_ENABLED);
            return;
        }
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
    c->counters.v1_hellos = c->parser.v1_hellos;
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
    if (r->type == FR_V1_HELLO) {
        if (FR_TX_CAP - c->tx_len < FR_V1_NACK_FRAME) {
            ++c->counters.tx_dropped;
            return;
        }
        fr_v1_nack_encode(c->tx + c->tx_len, c->tx_seq++, r->refused_type, r->reason);
        c->tx_len += FR_V1_NACK_FRAME;
    } else if (r->type == FR_HELLO_REPLY) {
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
        m.flags = fr_flags(c);
        fr_pack_hello_reply(p, &m);
        emit(c, FR_HELLO_REPLY, p, FR_HELLO_REPLY_SIZE);
    } else if (r->type == FR_CTRL_INFO) {
        fr_ctrl_info m;
        memset(&m, 0, sizeof m);
        m.verdict = r->reason;
        if (c->ctrl != NULL) {
            m.id = c->ctrl->id;
        } else if (c->loader != NULL) { /* what a loaded controller must match */
            m.id.period_us = c->loader->period_us;
            m.id.theta_cpr = c->cfg.theta_cpr;
            m.id.alpha_cpr = c->cfg.alpha_cpr;
        }
        m.capacity_bytes = c->ctrl_capacity;
        m.selftest_error = c->selftest_error;
        fr_pack_ctrl_info(p, &m);
        emit(c, FR_CTRL_INFO, p, FR_CTRL_INFO_SIZE);
    } else if (r->type == FR_CTRL_LOAD_ACK) {
        fr_put_u32(p, c->load_received);
        fr_put_u32(p + 4, c->load_total);
        emit(c, FR_CTRL_LOAD_ACK, p, FR_CTRL_LOAD_ACK_SIZE);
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
        m.flags = fr_flags(c);
        fr_pack_state(p, &m);
        emit(c, FR_STATE, p, FR_STATE_SIZE);
    }
}

/* Arm speed over the last FR_VEL_TICKS ticks, and the encoders' plausibility (a count step beyond the
 * physical speed: ENCODER). Raw counts, so a ZERO does not disturb them. */
static void update_encoders(fr_core *c, uint32_t raw_theta, uint32_t raw_alpha, uint32_t now_us)
{
    if (c->have_raw) {
        uint32_t dt_us = now_us - c->vel_ring_t[(c->vel_i + FR_VEL_TICKS - 1u) % FR_VEL_TICKS];
        int64_t theta_max = 2 * (int64_t)c->cfg.overspeed_cps * (int64_t)dt_us / 1000000 + 2;
        int64_t alpha_max = (int64_t)c->cfg.alpha_max_cps * (int64_t)dt_us / 1000000 + 2;
        int64_t d_theta = fr_i32_from_u32(raw_theta - c->raw_theta), d_alpha = fr_i32_from_u32(raw_alpha - c->raw_alpha);
        c->theta_step = (int32_t)(d_theta > 1000000 ? 1000000 : d_theta < -1000000 ? -1000000 : d_theta);
        if (d_theta > theta_max || d_theta < -theta_max || d_alpha > alpha_max || d_alpha < -alpha_max)
            trip(c, FR_FAULT_ENCODER);
    }
    c->have_raw = true;
    c->raw_theta = raw_theta;
    c->raw_alpha = raw_alpha;
    if (c->vel_n > 0u) {
        uint8_t oldest = c->vel_n < FR_VEL_TICKS ? 0u : c->vel_i;
        uint32_t dt_us = now_us - c->vel_ring_t[oldest];
        int64_t d = fr_i32_from_u32(raw_theta - c->vel_ring[oldest]);
        int64_t cps = dt_us > 0u ? d * 1000000 / (int64_t)dt_us : 0;
        c->theta_cps = cps > INT32_MAX ? INT32_MAX : cps < -INT32_MAX ? -INT32_MAX : (int32_t)cps;
    } else {
        c->theta_cps = 0;
    }
    c->vel_ring[c->vel_i] = raw_theta;
    c->vel_ring_t[c->vel_i] = now_us;
    c->vel_i = (uint8_t)((c->vel_i + 1u) % FR_VEL_TICKS);
    if (c->vel_n < FR_VEL_TICKS)
        ++c->vel_n;
}

/* An ENCODER fault from counts that froze while the arm was moving at frozen_cps: the arm is braked
 * open loop (brake_mV against that motion, for the time the guaranteed deceleration would take to
 * remove half of that speed: never long enough to turn it round), then FAULT. A still arm: FAULT now. */
static void trip_frozen(fr_core *c, uint32_t now_us)
{
    trip(c, FR_FAULT_ENCODER);
    int64_t v = abs32(c->frozen_cps);
    if (v <= c->cfg.stop_cps)
        return;
    int64_t t_us = v * 500000 / (int64_t)c->cfg.brake_decel, t_max = 1000 * (int64_t)c->cfg.stop_timeout_ms;
    c->mode = FR_MODE_STOPPING;
    c->open_loop = true;
    c->stop_dir = c->frozen_cps > 0 ? (int8_t)1 : (int8_t)-1;
    c->stop_t0_us = now_us;
    c->open_loop_us = (uint32_t)(t_us < t_max ? t_us : t_max);
    ++c->counters.quick_stops;
}

/* Counts that stay still while the output drives hard one way for enc_frozen_ms: a frozen or slipping
 * arm encoder (or a stalled arm). */
static void check_frozen(fr_core *c, uint32_t now_us)
{
    int16_t out = c->applied_mV;
    int8_t sign = out >= c->cfg.enc_check_mV ? (int8_t)1 : out <= -c->cfg.enc_check_mV ? (int8_t)-1 : (int8_t)0;
    int32_t moved = fr_i32_from_u32(c->raw_theta - c->frozen_theta);
    if (sign != 0 && sign == c->frozen_sign && moved <= 1 && moved >= -1) {
        if (fr_i32_from_u32(now_us - c->frozen_t0_us) > 1000 * (int32_t)c->cfg.enc_frozen_ms)
            trip_frozen(c, now_us);
        return;
    }
    c->frozen_sign = sign;
    c->frozen_theta = c->raw_theta;
    c->frozen_t0_us = now_us;
    c->frozen_cps = c->theta_cps; /* the speed while the counts still moved */
}

/* The slow form: theta within +-1 count for 4 x enc_frozen_ms while the output's recent mean (a
 * first-order low-pass, time constant 2 x enc_frozen_ms) is at least enc_check_mV / 3 (above a seed
 * rig's breakaway) of one sign: an output that oscillates (a policy balancing the pendulum on an arm
 * whose encoder froze while it turned) but pushes one way on average. */
static void check_frozen_mean(fr_core *c, uint32_t now_us)
{
    int64_t tau_us = 2000 * (int64_t)c->cfg.enc_frozen_ms, out = 256 * (int64_t)c->applied_mV;
    int64_t dt_us = c->mean_on ? (int64_t)(now_us - c->mean_last_us) : tau_us;
    c->mean_ema = (int32_t)(c->mean_ema + (out - c->mean_ema) * (dt_us < tau_us ? dt_us : tau_us) / tau_us);
    c->mean_last_us = now_us;
    int32_t moved = fr_i32_from_u32(c->raw_theta - c->mean_theta);
    if (!c->mean_on || moved > 1 || moved < -1) {
        c->mean_on = true;
        c->mean_theta = c->raw_theta;
        c->mean_t0_us = now_us;
        c->mean_cps = c->theta_cps;
        return;
    }
    if (fr_i32_from_u32(now_us - c->mean_t0_us) > 4000 * (int32_t)c->cfg.enc_frozen_ms
        && (3 * (int64_t)c->mean_ema >= 256 * (int64_t)c->cfg.enc_check_mV
            || 3 * (int64_t)c->mean_ema <= -256 * (int64_t)c->cfg.enc_check_mV)) {
        c->frozen_cps = c->mean_cps;
        trip_frozen(c, now_us);
    }
}

static void check_probe(fr_core *c, uint32_t now_us)
{
    int64_t moved = (int64_t)c->theta_count - (int64_t)c->probe_theta0;
    if (moved >= (int64_t)c->cfg.probe_counts) {
        c->probing = false;
        c->polarity_ok = true;
        c->commanded_mV = 0;
        c->last_cmd_us = now_us; /* the watchdog starts now */
    } else if (moved <= -(int64_t)c->cfg.probe_counts) {
        trip(c, FR_FAULT_POLARITY);
    } else if (fr_i32_from_u32(now_us - c->probe_t0_us) > 1000 * (int32_t)c->cfg.probe_ms) {
        trip(c, FR_FAULT_ENCODER); /* no motion: a dead encoder, or no motor power */
    }
}

static void check_enabled(fr_core *c, uint32_t now_us)
{
    if (c->probing) {
        check_probe(c, now_us);
    } else {
        int32_t since_cmd = fr_i32_from_u32(now_us - c->last_cmd_us);
        if (since_cmd < 0) { /* bytes stamped after this tick, or a clock that stepped back: count from now */
            c->last_cmd_us = now_us;
            since_cmd = 0;
        }
        if (c->source == FR_SOURCE_BOARD) {
            if (since_cmd > 1000 * (int32_t)c->supervision_ms)
                trip(c, FR_FAULT_SUPERVISION);
        } else if (since_cmd > 1000 * (int32_t)c->watchdog_ms) {
            trip(c, FR_FAULT_WATCHDOG);
        }
        if (c->mode == FR_MODE_ENABLED)
            check_frozen(c, now_us);
        if (c->mode == FR_MODE_ENABLED)
            check_frozen_mean(c, now_us);
    }
    if (c->mode != FR_MODE_ENABLED && c->mode != FR_MODE_STOPPING)
        return;
    if (beyond_arm_limit(c) || stop_would_pass_limit(c))
        trip(c, FR_FAULT_ARM_LIMIT);
    if (abs32(c->theta_cps) > c->cfg.overspeed_cps)
        trip(c, FR_FAULT_OVERSPEED);
}

/* The quick stop: brake against the direction the arm moved in when it began, then FAULT (faults
 * latched) or DISABLED at standstill: the speed at most stop_cps for two ticks, or a count step back
 * (the arm has turned round); cut if the brake speeds the arm up or takes longer than stop_timeout_ms.
 * Returns the brake's output [mV]. */
static int16_t quick_stop(fr_core *c, uint32_t now_us, int32_t step)
{
    if (c->open_loop) { /* no encoder to brake on: a timed brake, then FAULT */
        if (now_us - c->stop_t0_us >= c->open_loop_us) {
            c->mode = FR_MODE_FAULT;
            c->open_loop = false;
            return 0;
        }
        return (int16_t)(c->stop_dir > 0 ? -c->cfg.brake_mV : c->cfg.brake_mV);
    }
    int32_t speed = abs32(c->theta_cps);
    if ((int64_t)step * c->stop_dir < 0 || (int64_t)c->theta_cps * c->stop_dir <= 0) {
        c->mode = c->faults ? FR_MODE_FAULT : FR_MODE_DISABLED; /* turned round: standstill passed */
        return 0;
    }
    if (speed > c->stop_cps0 + c->stop_cps0 / 2 + c->cfg.brake_lin_cps
        || fr_i32_from_u32(now_us - c->stop_t0_us) > 1000 * (int32_t)c->cfg.stop_timeout_ms) {
        trip(c, FR_FAULT_BRAKE);
        return 0;
    }
    if (speed <= c->cfg.stop_cps) {
        if (++c->still_ticks >= 2u) {
            c->mode = c->faults ? FR_MODE_FAULT : FR_MODE_DISABLED;
            return 0;
        }
    } else {
        c->still_ticks = 0;
    }
    int64_t v = (int64_t)c->cfg.brake_mV * (int64_t)speed / (int64_t)c->cfg.brake_lin_cps;
    v = v > c->cfg.brake_mV ? c->cfg.brake_mV : v;
    return (int16_t)(c->stop_dir > 0 ? -v : v);
}

/* The on-board loop: at every ctrl_every-th tick since RUN_CONTROLLER (after this tick's safety checks),
 * the controller reads the zeroed counts and its command goes through the host's clamp; the tick's
 * TELEMETRY is queued. */
static void run_controller(fr_core *c, uint32_t now_us)
{
    if (c->ctrl_phase > 0u) { /* ticks left until the next control tick */
        --c->ctrl_phase;
        return;
    }
    c->ctrl_phase = c->ctrl_every - 1u;
    const fr_onboard *k = c->ctrl;
    fr_telemetry *t = &c->telemetry;
    memset(t, 0, sizeof *t);
    uint32_t t0 = k->clock_us != NULL ? k->clock_us() : 0u;
    int32_t mV = c->ctrl_started ? k->step(k->state, c->theta_count, c->alpha_count, c->cfg.cmd_limit_mV, t->obs)
                                 : k->begin(k->state, c->theta_count, c->alpha_count, c->cfg.cmd_limit_mV, t->obs);
    uint32_t dt = k->clock_us != NULL ? k->clock_us() - t0 : 0u;
    c->ctrl_started = true;
    c->commanded_mV = clamp_command(c, mV);
    ++c->counters.ctrl_ticks;
    if (dt > c->cfg.tick_us)
        ++c->counters.ctrl_overruns;
    t->t_us = now_us;
    t->theta_count = c->theta_count;
    t->alpha_count = c->alpha_count;
    t->compute_us = sat16(dt);
    t->ctrl_tick = c->ctrl_tick++;
    c->telemetry_due = true;
}

int16_t fr_tick(fr_core *c, int32_t theta_count, int32_t alpha_count, uint32_t now_us)
{
    ++c->counters.ticks;
    c->now_us = now_us;
    if (c->parser.n > 0 && fr_i32_from_u32(now_us - c->last_rx_us) > (int32_t)FR_RX_IDLE_US) {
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
    if (c->config_ok)
        update_encoders(c, (uint32_t)theta_count, (uint32_t)alpha_count, now_us);
    if (c->mode == FR_MODE_ENABLED)
        check_enabled(c, now_us);
    if (c->mode == FR_MODE_ENABLED && c->source == FR_SOURCE_BOARD)
        run_controller(c, now_us);
    int16_t out = 0;
    if (c->mode == FR_MODE_STOPPING)
        out = quick_stop(c, now_us, c->theta_step);
    else if (c->mode == FR_MODE_ENABLED)
        out = c->probing ? c->cfg.probe_mV : c->commanded_mV;
    c->applied_mV = out;
    if (c->fault_to_report) {
        uint8_t p[FR_FAULT_SIZE];
        fr_pack_fault(p, c->fault_to_report, now_us);
        emit(c, FR_FAULT, p, FR_FAULT_SIZE);
        c->fault_to_report = 0;
    }
    if (c->telemetry_due) {
        c->telemetry.applied_mV = c->applied_mV;
        c->telemetry.mode = c->mode;
        c->telemetry.faults = c->faults;
        uint8_t p[FR_TELEMETRY_SIZE];
        fr_pack_telemetry(p, &c->telemetry);
        emit(c, FR_TELEMETRY, p, FR_TELEMETRY_SIZE);
        c->telemetry_due = false;
    }
    for (uint8_t i = 0; i < c->n_replies; ++i)
        emit_reply(c, &c->replies[i], now_us);
    c->n_replies = 0;
    return c->applied_mV;
}

void fr_encoder_resync(fr_core *c)
{
    c->have_raw = false;
    c->theta_step = 0;
    c->vel_n = 0;
    c->vel_i = 0;
    c->theta_cps = 0;
}

size_t fr_transmit(fr_core *c, uint8_t *out, size_t cap)
{
    size_t n = c->tx_len < cap ? c->tx_len : cap;
    memcpy(out, c->tx, n);
    memmove(c->tx, c->tx + n, c->tx_len - n);
    c->tx_len -= n;
    return n;
}

void fr_set_controller(fr_core *c, const fr_onboard *ctrl, uint32_t capacity_bytes)
{
    to_host(c);
    c->ctrl = ctrl;
    c->ctrl_capacity = capacity_bytes;
    c->ctrl_checked = false;
    if (c->mode == FR_MODE_ENABLED)
        c->commanded_mV = 0;
}

void fr_set_loader(fr_core *c, const fr_loader *loader)
{
    c->loader = loader;
    c->loading = false;
    if (loader != NULL && c->ctrl == NULL) /* the buffer a controller would be loaded into */
        c->ctrl_capacity = loader->capacity;
}

uint8_t fr_source(const fr_core *c) { return c->source; }
uint8_t fr_mode(const fr_core *c) { return c->mode; }
uint8_t fr_faults(const fr_core *c) { return c->faults; }
int16_t fr_applied_mV(const fr_core *c) { return c->applied_mV; }
int16_t fr_commanded_mV(const fr_core *c) { return c->commanded_mV; }
uint16_t fr_watchdog_ms(const fr_core *c) { return c->watchdog_ms; }
bool fr_output_enabled(const fr_core *c) { return c->mode == FR_MODE_ENABLED || c->mode == FR_MODE_STOPPING; }
uint8_t fr_flags(const fr_core *c)
{
    return (uint8_t)((c->session ? FR_FLAG_SESSION : 0u) | (c->homed ? FR_FLAG_HOMED : 0u)
                     | (c->polarity_ok ? FR_FLAG_POLARITY_OK : 0u) | (c->probing ? FR_FLAG_PROBING : 0u)
                     | (c->source == FR_SOURCE_BOARD ? FR_FLAG_ON_BOARD : 0u));
}
int32_t fr_theta_cps(const fr_core *c) { return c->theta_cps; }
int32_t fr_theta_count(const fr_core *c) { return c->theta_count; }
int32_t fr_alpha_count(const fr_core *c) { return c->alpha_count; }
void fr_get_counters(const fr_core *c, fr_counters *out) { *out = c->counters; }
