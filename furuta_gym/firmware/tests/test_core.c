/* Unit tests of the firmware core and its main loop on the host stub board.
 * Build and run (tests/test_firmware.py does this):
 *   cd firmware && cc -std=c11 -Wall -Wextra -Werror -pedantic -Icore -Iboards/host_stub -Itests
 *      core/fr_frame.c core/fr_core.c core/fr_app.c boards/host_stub/board_stub.c tests/test_core.c
 *      -o test_core && ./test_core
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "board_stub.h"
#include "fr_app.h"
#include "fr_core.h"
#include "fr_frame.h"
#include "vectors.h"

static int failures, checks;

#define CHECK(cond)                                                                                 \
    do {                                                                                            \
        ++checks;                                                                                   \
        if (!(cond)) {                                                                              \
            ++failures;                                                                             \
            fprintf(stderr, "%s:%d: %s: CHECK(%s) failed\n", __FILE__, __LINE__, __func__, #cond); \
        }                                                                                           \
    } while (0)

#define CHECK_EQ(a, b)                                                                                   \
    do {                                                                                                 \
        long long a_ = (long long)(a), b_ = (long long)(b);                                              \
        ++checks;                                                                                        \
        if (a_ != b_) {                                                                                  \
            ++failures;                                                                                  \
            fprintf(stderr, "%s:%d: %s: %s == %lld, expected %s == %lld\n", __FILE__, __LINE__, __func__, \
                    #a, a_, #b, b_);                                                                     \
        }                                                                                                \
    } while (0)

/* ------------------------------------------------------------------------------------ helpers */

static uint32_t rng_state;
static uint32_t rnd(void) /* xorshift32 */
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

static const fr_config CFG = {4096u, 4096u, 10000, 2560, 50u, 1000u};

typedef struct {
    uint8_t type;
    uint16_t seq;
    uint8_t len;
    uint8_t payload[FR_MAX_PAYLOAD];
} frame_copy;

typedef struct {
    frame_copy f[64];
    size_t n;
} frame_list;

static void collect(void *ctx, const fr_frame *f)
{
    frame_list *l = (frame_list *)ctx;
    if (l->n < sizeof l->f / sizeof l->f[0]) {
        frame_copy *c = &l->f[l->n++];
        c->type = f->type;
        c->seq = f->seq;
        c->len = f->len;
        memcpy(c->payload, f->payload, f->len);
    }
}

/* Everything the core transmitted since the last call, parsed as a host would. */
static frame_list drain(fr_core *c)
{
    static uint8_t buf[4096];
    frame_list l;
    l.n = 0;
    fr_parser p;
    fr_parser_init(&p, FR_ACCEPT_RIG);
    size_t n = fr_transmit(c, buf, sizeof buf);
    fr_parser_feed(&p, buf, n, collect, &l);
    CHECK_EQ(p.crc_errors + p.bad_frames + p.garbage_bytes + p.n, 0);
    return l;
}

static uint16_t host_seq;

static void send(fr_core *c, uint8_t type, const uint8_t *payload, uint8_t len, uint32_t now)
{
    uint8_t buf[FR_MAX_FRAME];
    size_t n = fr_frame_encode(buf, sizeof buf, type, host_seq++, payload, len);
    fr_receive(c, buf, n, now);
}

static void send0(fr_core *c, uint8_t type, uint32_t now) { send(c, type, NULL, 0, now); }

static void send_u16(fr_core *c, uint8_t type, uint16_t v, uint32_t now)
{
    uint8_t p[2];
    fr_put_u16(p, v);
    send(c, type, p, 2, now);
}

static void send_cmd(fr_core *c, int16_t mV, uint32_t now) { send_u16(c, FR_COMMAND, (uint16_t)mV, now); }

static fr_state_msg unpack_state(const frame_copy *f)
{
    fr_state_msg m;
    const uint8_t *p = f->payload;
    m.echo_seq = fr_get_u16(p);
    m.t_us = fr_get_u32(p + 2);
    m.theta_count = fr_i32_from_u32(fr_get_u32(p + 6));
    m.alpha_count = fr_i32_from_u32(fr_get_u32(p + 10));
    m.applied_mV = fr_get_i16(p + 14);
    m.mode = p[16];
    m.faults = p[17];
    m.crc_errors = fr_get_u16(p + 18);
    m.bad_frames = fr_get_u16(p + 20);
    m.stale_frames = fr_get_u16(p + 22);
    return m;
}

static void start(fr_core *c)
{
    CHECK_EQ(fr_init(c, &CFG), FR_OK);
    host_seq = 100;
}

/* Enabled, commanding mV, at time t. */
static void start_enabled(fr_core *c, int16_t mV, uint32_t t)
{
    start(c);
    fr_tick(c, 0, 0, t);
    send0(c, FR_ENABLE, t);
    send_cmd(c, mV, t);
    fr_tick(c, 0, 0, t + 1000u);
    CHECK_EQ(fr_mode(c), FR_MODE_ENABLED);
    CHECK_EQ(fr_applied_mV(c), mV);
    drain(c);
}

/* ------------------------------------------------------------------------------ shared vectors */

static void test_crc_vectors(void)
{
    for (size_t i = 0; i < sizeof FR_CRC_VECTORS / sizeof FR_CRC_VECTORS[0]; ++i)
        CHECK_EQ(fr_crc16(FR_CRC_VECTORS[i].data, FR_CRC_VECTORS[i].n), FR_CRC_VECTORS[i].crc);
}

static void check_fields(const fr_frame_vector *v, const uint8_t *payload)
{
    uint8_t p[FR_MAX_PAYLOAD];
    const int64_t *x = v->fields;
    switch (v->type) {
    case FR_HELLO:
    case FR_SET_WATCHDOG:
        CHECK_EQ(fr_get_u16(payload), x[0]);
        return;
    case FR_COMMAND:
        CHECK_EQ(fr_get_i16(payload), x[0]);
        return;
    case FR_HELLO_REPLY: {
        fr_hello_reply m = {(uint16_t)x[0], (uint16_t)x[1], (uint32_t)x[2], (uint32_t)x[3], (int16_t)x[4],
                            (int32_t)x[5], (uint16_t)x[6], (uint16_t)x[7], (uint16_t)x[8]};
        fr_pack_hello_reply(p, &m);
        CHECK(memcmp(p, payload, FR_HELLO_REPLY_SIZE) == 0);
        return;
    }
    case FR_STATE: {
        fr_state_msg m = {(uint16_t)x[0], (uint32_t)x[1], (int32_t)x[2], (int32_t)x[3], (int16_t)x[4],
                          (uint8_t)x[5], (uint8_t)x[6], (uint16_t)x[7], (uint16_t)x[8], (uint16_t)x[9]};
        fr_pack_state(p, &m);
        CHECK(memcmp(p, payload, FR_STATE_SIZE) == 0);
        frame_copy f;
        memcpy(f.payload, payload, FR_STATE_SIZE);
        fr_state_msg u = unpack_state(&f);
        CHECK_EQ(u.theta_count, m.theta_count);
        CHECK_EQ(u.alpha_count, m.alpha_count);
        CHECK_EQ(u.applied_mV, m.applied_mV);
        return;
    }
    case FR_FAULT:
        fr_pack_fault(p, (uint8_t)x[0], (uint32_t)x[1]);
        CHECK(memcmp(p, payload, FR_FAULT_SIZE) == 0);
        return;
    case FR_NACK:
        fr_pack_nack(p, (uint8_t)x[0], (uint8_t)x[1]);
        CHECK(memcmp(p, payload, FR_NACK_SIZE) == 0);
        return;
    default:
        CHECK_EQ(v->n_fields, 0);
    }
}

static void test_frame_vectors(void)
{
    for (size_t i = 0; i < sizeof FR_FRAME_VECTORS / sizeof FR_FRAME_VECTORS[0]; ++i) {
        const fr_frame_vector *v = &FR_FRAME_VECTORS[i];
        const uint8_t *payload = v->frame + FR_HEADER_SIZE;
        uint8_t len = (uint8_t)(v->n - FR_HEADER_SIZE - FR_CRC_SIZE);
        CHECK_EQ(fr_payload_size(v->type, FR_ACCEPT_HOST | FR_ACCEPT_RIG), len);
        uint8_t out[FR_MAX_FRAME];
        CHECK_EQ(fr_frame_encode(out, sizeof out, v->type, v->seq, payload, len), v->n);
        CHECK(memcmp(out, v->frame, v->n) == 0);
        fr_parser p;
        fr_parser_init(&p, FR_ACCEPT_HOST | FR_ACCEPT_RIG);
        frame_list l = {.n = 0};
        fr_parser_feed(&p, v->frame, v->n, collect, &l);
        CHECK_EQ(l.n, 1);
        CHECK_EQ(l.f[0].type, v->type);
        CHECK_EQ(l.f[0].seq, v->seq);
        CHECK_EQ(l.f[0].len, len);
        check_fields(v, payload);
        if (failures)
            fprintf(stderr, "  (vector %s)\n", v->name);
    }
}

static void check_stream(const fr_stream_vector *v, size_t chunk)
{
    fr_parser p;
    fr_parser_init(&p, v->accept);
    frame_list l = {.n = 0};
    for (size_t i = 0; i < v->n; i += chunk)
        fr_parser_feed(&p, v->data + i, v->n - i < chunk ? v->n - i : chunk, collect, &l);
    if (v->flush)
        fr_parser_flush(&p, collect, &l);
    int before = failures;
    CHECK_EQ(l.n, v->n_frames);
    for (size_t k = 0; k < l.n && k < v->n_frames; ++k) {
        CHECK_EQ(l.f[k].type, v->types[k]);
        CHECK_EQ(l.f[k].seq, v->seqs[k]);
    }
    CHECK_EQ(p.crc_errors, v->crc_errors);
    CHECK_EQ(p.bad_frames, v->bad_frames);
    CHECK_EQ(p.garbage_bytes, v->garbage_bytes);
    CHECK_EQ(p.frames, v->n_frames);
    if (failures != before)
        fprintf(stderr, "  (stream %s, chunk %zu)\n", v->name, chunk);
}

static void test_stream_vectors(void)
{
    for (size_t i = 0; i < sizeof FR_STREAM_VECTORS / sizeof FR_STREAM_VECTORS[0]; ++i)
        for (size_t chunk = 1; chunk <= FR_STREAM_VECTORS[i].n; chunk += 3)
            check_stream(&FR_STREAM_VECTORS[i], chunk);
}

/* ----------------------------------------------------------------------------- state machine */

static void test_init_and_config(void)
{
    fr_core c;
    CHECK_EQ(fr_init(&c, &CFG), FR_OK);
    CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
    CHECK_EQ(fr_tick(&c, 5, 5, 1000), 0);
    CHECK(!fr_output_enabled(&c));
    fr_config bad[] = {CFG, CFG, CFG, CFG, CFG, CFG};
    bad[0].theta_cpr = 0;
    bad[1].cmd_limit_mV = 0;
    bad[2].arm_limit_counts = -1;
    bad[3].watchdog_ms = 4;
    bad[4].tick_us = 20000;
    bad[5].watchdog_ms = 5;
    bad[5].tick_us = 5000; /* watchdog shorter than two ticks */
    int codes[] = {FR_BAD_CPR, FR_BAD_CMD_LIMIT, FR_BAD_ARM_LIMIT, FR_BAD_WATCHDOG, FR_BAD_TICK, FR_BAD_WATCHDOG};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; ++i) {
        CHECK_EQ(fr_init(&c, &bad[i]), codes[i]);
        CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
        CHECK_EQ(fr_faults(&c), FR_FAULT_CONFIG);
        host_seq = 0;
        send0(&c, FR_CLEAR_FAULT, 0);
        send0(&c, FR_ENABLE, 0);
        send_cmd(&c, 1000, 0);
        CHECK_EQ(fr_tick(&c, 0, 0, 1000), 0);
        CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
        frame_list l = drain(&c);
        CHECK_EQ(l.n, 3);
        CHECK_EQ(l.f[1].type, FR_NACK);
        CHECK_EQ(l.f[1].payload[1], FR_NACK_FAULTED);
    }
}

static void test_hello(void)
{
    fr_core c;
    start(&c);
    send_u16(&c, FR_HELLO, 1, 10);
    send_u16(&c, FR_HELLO, 2, 20);
    CHECK_EQ(fr_transmit(&c, (uint8_t[8]){0}, 8), 0); /* replies wait for the tick */
    fr_tick(&c, 0, 0, 1000);
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 2);
    CHECK_EQ(l.f[0].type, FR_HELLO_REPLY);
    CHECK_EQ(l.f[0].seq, 0);
    const uint8_t *p = l.f[0].payload;
    CHECK_EQ(fr_get_u16(p), FR_PROTOCOL_VERSION);
    CHECK_EQ(fr_get_u16(p + 2), FR_FIRMWARE_VERSION);
    CHECK_EQ(fr_get_u32(p + 4), CFG.theta_cpr);
    CHECK_EQ(fr_get_u32(p + 8), CFG.alpha_cpr);
    CHECK_EQ(fr_get_i16(p + 12), CFG.cmd_limit_mV);
    CHECK_EQ(fr_i32_from_u32(fr_get_u32(p + 14)), CFG.arm_limit_counts);
    CHECK_EQ(fr_get_u16(p + 18), CFG.watchdog_ms);
    CHECK_EQ(fr_get_u16(p + 20), CFG.tick_us);
    CHECK_EQ(fr_get_u16(p + 22), 0); /* nothing accepted yet */
    CHECK_EQ(l.f[1].type, FR_NACK);
    CHECK_EQ(l.f[1].seq, 1);
    CHECK_EQ(l.f[1].payload[0], FR_HELLO);
    CHECK_EQ(l.f[1].payload[1], FR_NACK_VERSION);
    /* HELLO disables, reports next_seq, and does not move the window */
    send0(&c, FR_ENABLE, 1100);
    send_cmd(&c, 700, 1200);
    fr_tick(&c, 0, 0, 2000);
    CHECK_EQ(fr_applied_mV(&c), 700);
    uint16_t next = host_seq;
    host_seq = 7;
    send_u16(&c, FR_HELLO, 1, 2100);
    fr_tick(&c, 0, 0, 3000);
    CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
    CHECK_EQ(fr_applied_mV(&c), 0);
    l = drain(&c);
    CHECK_EQ(l.n, 3);
    CHECK_EQ(l.f[2].type, FR_HELLO_REPLY);
    CHECK_EQ(fr_get_u16(l.f[2].payload + 22), next);
    send0(&c, FR_ENABLE, 3100); /* seq 8: stale */
    fr_tick(&c, 0, 0, 4000);
    CHECK_EQ(drain(&c).n, 0);
    CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
    host_seq = next;
    send0(&c, FR_ENABLE, 4100);
    fr_tick(&c, 0, 0, 5000);
    CHECK_EQ(fr_mode(&c), FR_MODE_ENABLED);
}

static void test_command_and_clamp(void)
{
    fr_core c;
    start(&c);
    send_cmd(&c, 3000, 0); /* while disabled: sequenced, output 0 */
    fr_tick(&c, 0, 0, 1000);
    CHECK_EQ(fr_applied_mV(&c), 0);
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 1);
    CHECK_EQ(unpack_state(&l.f[0]).echo_seq, host_seq - 1);
    CHECK_EQ(unpack_state(&l.f[0]).applied_mV, 0);
    send0(&c, FR_ENABLE, 1100);
    fr_tick(&c, 0, 0, 2000);
    CHECK_EQ(fr_applied_mV(&c), 0); /* enable starts from 0, not from the earlier command */
    drain(&c);
    const int16_t in[] = {12000, -12000, 32767, -32768, 10000, -10000, 123, -1};
    const int16_t out[] = {10000, -10000, 10000, -10000, 10000, -10000, 123, -1};
    for (size_t i = 0; i < sizeof in / sizeof in[0]; ++i) {
        send_cmd(&c, in[i], 2000u + 1000u * (uint32_t)i + 100u);
        CHECK_EQ(fr_tick(&c, 0, 0, 3000u + 1000u * (uint32_t)i), out[i]);
        l = drain(&c);
        CHECK_EQ(l.n, 1);
        CHECK_EQ(unpack_state(&l.f[0]).applied_mV, out[i]);
        CHECK_EQ(unpack_state(&l.f[0]).mode, FR_MODE_ENABLED);
    }
    fr_counters k;
    fr_get_counters(&c, &k);
    CHECK_EQ(k.clamped, 4);
    send0(&c, FR_DISABLE, 20000);
    CHECK_EQ(fr_tick(&c, 0, 0, 21000), 0);
    CHECK(!fr_output_enabled(&c));
}

/* The host stops at t_last: the output must be 0 within watchdog + one tick, not before the watchdog. */
static void check_watchdog(uint32_t t0, uint16_t watchdog_ms)
{
    fr_core c;
    start_enabled(&c, 2500, t0);
    if (watchdog_ms != CFG.watchdog_ms) {
        send_u16(&c, FR_SET_WATCHDOG, watchdog_ms, t0 + 1500u);
        fr_tick(&c, 0, 0, t0 + 2000u);
        CHECK_EQ(fr_watchdog_ms(&c), watchdog_ms);
        drain(&c);
    }
    uint32_t t = t0 + 2000u, t_last = 0;
    for (int i = 0; i < 30; ++i) { /* commands at a jittery ~3 ms period keep it alive */
        t_last = t + 300u + rnd() % 2000u;
        send_cmd(&c, (int16_t)(1000 + i), t_last);
        t += 3000u;
        CHECK_EQ(fr_tick(&c, 10, 20, t), 1000 + i);
    }
    drain(&c);
    uint32_t t_zero = 0;
    for (int i = 0; i < 2000 && !t_zero; ++i) {
        t += CFG.tick_us;
        if (fr_tick(&c, 10, 20, t) == 0)
            t_zero = t;
    }
    uint32_t dead = t_zero - t_last;
    CHECK(t_zero != 0);
    CHECK(dead > 1000u * watchdog_ms);
    CHECK(dead <= 1000u * watchdog_ms + CFG.tick_us);
    CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
    CHECK_EQ(fr_faults(&c), FR_FAULT_WATCHDOG);
    CHECK(!fr_output_enabled(&c));
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 1);
    CHECK_EQ(l.f[0].type, FR_FAULT);
    CHECK_EQ(l.f[0].payload[0], FR_FAULT_WATCHDOG);
    CHECK_EQ(fr_get_u32(l.f[0].payload + 1), t_zero);
    /* latched: commands and ENABLE do nothing until CLEAR_FAULT */
    for (int i = 0; i < 5; ++i) {
        send0(&c, FR_ENABLE, t + 100u);
        send_cmd(&c, 4000, t + 200u);
        t += CFG.tick_us;
        CHECK_EQ(fr_tick(&c, 10, 20, t), 0);
        l = drain(&c);
        CHECK_EQ(l.n, 2);
        CHECK_EQ(l.f[0].type, FR_NACK);
        CHECK_EQ(l.f[0].payload[0], FR_ENABLE);
        CHECK_EQ(l.f[0].payload[1], FR_NACK_FAULTED);
        CHECK_EQ(unpack_state(&l.f[1]).mode, FR_MODE_FAULT);
        CHECK_EQ(unpack_state(&l.f[1]).faults, FR_FAULT_WATCHDOG);
        CHECK_EQ(unpack_state(&l.f[1]).applied_mV, 0);
    }
    send0(&c, FR_CLEAR_FAULT, t + 100u);
    send0(&c, FR_ENABLE, t + 200u);
    send_cmd(&c, 4000, t + 300u);
    t += CFG.tick_us;
    CHECK_EQ(fr_tick(&c, 10, 20, t), 4000);
    CHECK_EQ(fr_faults(&c), 0);
}

static void test_watchdog(void)
{
    rng_state = 12345u;
    check_watchdog(0u, 50u);
    check_watchdog(0xFFFFFFFFu - 40000u, 50u); /* across the clock wrap */
    check_watchdog(777u, 5u);
    check_watchdog(777u, 1000u);
    /* POLL and other frames do not feed it */
    fr_core c;
    start_enabled(&c, 500, 0);
    uint32_t t = 1000;
    int zero_at = -1;
    for (int i = 1; i <= 60 && zero_at < 0; ++i) {
        send0(&c, FR_POLL, t + 500u);
        send0(&c, FR_ENABLE, t + 600u); /* re-enable while enabled is a no-op, not a watchdog feed */
        t += 1000u;
        if (fr_tick(&c, 0, 0, t) == 0)
            zero_at = i;
    }
    CHECK_EQ(zero_at, 50); /* last command at t=0, tick i at 1000 + 1000 i: 51 ms > 50 ms at i = 50 */
    CHECK_EQ(fr_faults(&c), FR_FAULT_WATCHDOG);
    /* a clock that steps back does not blind the watchdog: it counts from the first tick after the step */
    start_enabled(&c, 500, 20000000u);
    send_cmd(&c, 600, 20001500u);
    t = 10000000u;
    zero_at = -1;
    for (int i = 0; i <= 60 && zero_at < 0; ++i, t += 1000u)
        if (fr_tick(&c, 0, 0, t) == 0)
            zero_at = i;
    CHECK_EQ(zero_at, 51);
    /* SET_WATCHDOG range */
    start(&c);
    send_u16(&c, FR_SET_WATCHDOG, 4, 0);
    send_u16(&c, FR_SET_WATCHDOG, 1001, 0);
    send_u16(&c, FR_SET_WATCHDOG, 1000, 0);
    fr_tick(&c, 0, 0, 1000);
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 3);
    CHECK_EQ(l.f[0].type, FR_NACK);
    CHECK_EQ(l.f[0].payload[1], FR_NACK_BAD_VALUE);
    CHECK_EQ(l.f[1].type, FR_NACK);
    CHECK_EQ(l.f[2].type, FR_STATE);
    CHECK_EQ(fr_watchdog_ms(&c), 1000);
}

static void test_arm_limit(void)
{
    const int32_t lim = CFG.arm_limit_counts;
    for (int side = -1; side <= 1; side += 2) {
        fr_core c;
        start_enabled(&c, -3000, 0);
        uint32_t t = 1000;
        for (int32_t k = 0; k <= lim; k += 64) { /* sweep to the limit: still running */
            send_cmd(&c, -3000, t + 100u);
            t += 1000u;
            CHECK_EQ(fr_tick(&c, side * k, 0, t), -3000);
        }
        send_cmd(&c, -3000, t + 100u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, side * lim, 0, t), -3000);
        drain(&c);
        send_cmd(&c, -3000, t + 100u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, side * (lim + 1), 0, t), 0); /* the first tick beyond: output 0 */
        CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
        CHECK_EQ(fr_faults(&c), FR_FAULT_ARM_LIMIT);
        frame_list l = drain(&c);
        CHECK_EQ(l.n, 2);
        CHECK_EQ(l.f[0].type, FR_FAULT);
        CHECK_EQ(l.f[0].payload[0], FR_FAULT_ARM_LIMIT);
        CHECK_EQ(unpack_state(&l.f[1]).applied_mV, 0);
        CHECK_EQ(unpack_state(&l.f[1]).theta_count, side * (lim + 1));
        /* cleared while still beyond: ENABLE refused with reason 5; back inside: accepted */
        send0(&c, FR_CLEAR_FAULT, t + 100u);
        t += 1000u;
        fr_tick(&c, side * (lim + 5), 0, t);
        CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
        send0(&c, FR_ENABLE, t + 100u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, side * (lim + 5), 0, t), 0);
        l = drain(&c);
        CHECK_EQ(l.f[l.n - 1].type, FR_NACK);
        CHECK_EQ(l.f[l.n - 1].payload[1], FR_NACK_ARM_LIMIT);
        CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
        t += 1000u;
        fr_tick(&c, side * (lim - 5), 0, t);
        send0(&c, FR_ENABLE, t + 100u);
        send_cmd(&c, 100, t + 200u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, side * (lim - 5), 0, t), 100);
    }
}

static void test_zero(void)
{
    fr_core c;
    start(&c);
    fr_tick(&c, 1000, -2000, 1000);
    CHECK_EQ(fr_theta_count(&c), 1000);
    send0(&c, FR_ZERO, 1100);
    fr_tick(&c, 1003, -2001, 2000);
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 1);
    CHECK_EQ(unpack_state(&l.f[0]).theta_count, 0);
    CHECK_EQ(unpack_state(&l.f[0]).alpha_count, 0);
    fr_tick(&c, 1013, -2031, 3000);
    CHECK_EQ(fr_theta_count(&c), 10);
    CHECK_EQ(fr_alpha_count(&c), -30);
    fr_tick(&c, INT32_MIN, INT32_MAX, 4000); /* raw counter wrap: differences stay right */
    CHECK_EQ(fr_theta_count(&c), fr_i32_from_u32((uint32_t)INT32_MIN - 1003u));
    fr_tick(&c, 1003, -2001, 4050);
    send0(&c, FR_ENABLE, 4100);
    fr_tick(&c, 1003, -2001, 5000);
    send0(&c, FR_ZERO, 5100);
    send_cmd(&c, 0, 5200);
    fr_tick(&c, 1010, -2001, 6000);
    l = drain(&c);
    CHECK_EQ(l.n, 3);
    CHECK_EQ(l.f[1].type, FR_NACK);
    CHECK_EQ(l.f[1].payload[1], FR_NACK_NOT_WHILE_ENABLED);
    CHECK_EQ(fr_theta_count(&c), 7);
}

static void test_replay(void)
{
    fr_core c;
    start_enabled(&c, 1000, 0);
    uint16_t s_old = (uint16_t)(host_seq - 1); /* the accepted command */
    uint8_t frame[FR_MAX_FRAME], p[2];
    uint32_t t = 1000;
    fr_counters k0, k1;
    fr_get_counters(&c, &k0);
    size_t replies = 0;
    for (int i = 0; i < 2000; ++i) { /* replayed or older SEQ, new value: never applied */
        fr_put_u16(p, (uint16_t)(-2000 - i));
        uint16_t seq = (uint16_t)(s_old - (uint16_t)(rnd() % 32768u));
        size_t n = fr_frame_encode(frame, sizeof frame, FR_COMMAND, seq, p, 2);
        fr_receive(&c, frame, n, t + 10u);
        if (i % 20 == 0) {
            send_cmd(&c, 1000, t + 20u); /* the live host keeps it fed */
            s_old = (uint16_t)(host_seq - 1);
            t += 1000u;
            CHECK_EQ(fr_tick(&c, 0, 0, t), 1000);
            frame_list l = drain(&c);
            CHECK_EQ(l.n, 1); /* stale frames get no reply */
            replies += l.n;
            CHECK_EQ(unpack_state(&l.f[0]).stale_frames, k0.stale_frames + (uint32_t)i + 1u);
        }
    }
    fr_get_counters(&c, &k1);
    CHECK_EQ(k1.stale_frames - k0.stale_frames, 2000);
    CHECK_EQ(k1.commands - k0.commands, 100);
    CHECK_EQ(replies, 100);
    /* a replayed ENABLE after DISABLE stays disabled */
    uint16_t s_enable = host_seq;
    send0(&c, FR_DISABLE, t + 100u);
    host_seq = s_enable; /* same SEQ as the DISABLE: stale */
    send0(&c, FR_ENABLE, t + 200u);
    host_seq = (uint16_t)(s_enable - 5u);
    send0(&c, FR_ENABLE, t + 300u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, 0, 0, t), 0);
    CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
    /* the window wraps: 0xFFFF -> 0 is newer */
    start(&c);
    host_seq = 0xFFFFu;
    send0(&c, FR_ENABLE, 0);
    send_cmd(&c, 50, 10); /* seq 0 */
    CHECK_EQ(fr_tick(&c, 0, 0, 1000), 50);
}

/* Random bytes, bogus headers, truncated frames and flipped bits between good commands: counted, never applied, and the
 * next good command is applied within a few ticks (at once unless a bogus header held it until the idle
 * flush). */
static void test_fuzz(void)
{
    rng_state = 20261215u;
    fr_core c;
    start_enabled(&c, 0, 0);
    uint32_t t = 2000;
    int16_t last_good = 0;
    int late = 0;
    for (int i = 0; i < 5000; ++i) {
        uint8_t junk[FR_MAX_FRAME * 2], p[2];
        size_t n = 0;
        int kind = (int)(rnd() % 4u);
        fr_put_u16(p, (uint16_t)(int16_t)(1 + 2 * (int)(rnd() % 4000u))); /* odd: never a good value */
        if (kind == 0 || kind == 3) {
            n = 1u + rnd() % sizeof junk;
            for (size_t j = 0; j < n; ++j)
                junk[j] = (uint8_t)rnd();
            if (kind == 3) { /* a bogus header (LEN 0..63) from line noise, then random bytes */
                junk[0] = FR_SYNC0;
                junk[1] = FR_SYNC1;
                junk[2] = (uint8_t)(rnd() % 64u);
                n = n < 3u ? 3u : n;
            }
        } else {
            n = fr_frame_encode(junk, sizeof junk, FR_COMMAND, host_seq++, p, 2);
            if (kind == 1) { /* truncated */
                size_t whole = n;
                n = 1u + rnd() % (n - 1u);
                /* Cut bytes that equal the next frame's first bytes (its SYNC) leave the whole frame:
                 * e.g. a CRC ending in A5 cut by one byte. Not a corruption, so not a case here. */
                uint8_t next_sync[2] = {FR_SYNC0, FR_SYNC1};
                while (whole - n <= 2u && memcmp(junk + n, next_sync, whole - n) == 0)
                    --n;
            }
            else
                junk[2u + rnd() % (n - 2u)] ^= (uint8_t)(1u << (rnd() % 8u)); /* one flipped bit after SYNC */
        }
        fr_counters k0, k1;
        fr_get_counters(&c, &k0);
        fr_receive(&c, junk, n, t);
        fr_get_counters(&c, &k1);
        CHECK_EQ(k1.commands, k0.commands);
        CHECK_EQ(fr_commanded_mV(&c), last_good);
        last_good = (int16_t)(2 * (int)(rnd() % 4000u) - 4000); /* even */
        send_cmd(&c, last_good, t + 100u);
        int ticks = 0;
        do {
            t += 1000u;
            int16_t out = fr_tick(&c, 0, 0, t);
            CHECK(out % 2 == 0);
            ++ticks;
        } while (fr_applied_mV(&c) != last_good && ticks < 10);
        CHECK_EQ(fr_applied_mV(&c), last_good);
        late += ticks > 1;
        fr_get_counters(&c, &k1);
        CHECK(k1.crc_errors + k1.bad_frames + k1.garbage_bytes > k0.crc_errors + k0.bad_frames + k0.garbage_bytes);
        drain(&c);
    }
    CHECK_EQ(fr_mode(&c), FR_MODE_ENABLED);
    fr_counters k;
    fr_get_counters(&c, &k);
    printf("fuzz: 5000 injections, crc_errors %u, bad_frames %u, garbage_bytes %u, %d commands held to the idle flush\n",
           (unsigned)k.crc_errors, (unsigned)k.bad_frames, (unsigned)k.garbage_bytes, late);
}

static void test_tx_overflow(void)
{
    fr_core c;
    start(&c);
    for (int i = 0; i < 20; ++i)
        send0(&c, FR_POLL, 10);
    fr_tick(&c, 0, 0, 1000);
    fr_counters k;
    fr_get_counters(&c, &k);
    CHECK_EQ(k.tx_dropped, 20 - (int)FR_REPLY_QUEUE);
    CHECK_EQ(drain(&c).n, FR_REPLY_QUEUE);
}

/* ---------------------------------------------------------------------- main loop on the stub */

static void stub_send(uint8_t type, const uint8_t *payload, uint8_t len)
{
    uint8_t buf[FR_MAX_FRAME];
    size_t n = fr_frame_encode(buf, sizeof buf, type, host_seq++, payload, len);
    stub_host_send(buf, n);
}

static void test_app_loop(void)
{
    static fr_app a;
    stub_reset();
    STUB.micros = 5000;
    CHECK_EQ(fr_app_init(&a, &CFG), FR_OK);
    CHECK_EQ(STUB.inits, 1);
    CHECK_EQ(STUB.out_mV, 0);
    CHECK(!STUB.out_enable);
    host_seq = 0;
    uint8_t p[2];
    fr_put_u16(p, 1);
    stub_send(FR_HELLO, p, 2);
    stub_send(FR_ENABLE, NULL, 0);
    fr_put_u16(p, (uint16_t)-1500);
    stub_send(FR_COMMAND, p, 2);
    STUB.tx_room = 7; /* a slow link: replies go out in pieces */
    int ticks = 0;
    for (int i = 0; i < 400; ++i) { /* 4 ms of polling every 10 us */
        STUB.micros += 10u;
        ticks += fr_app_poll(&a);
    }
    CHECK_EQ(ticks, 4);
    CHECK_EQ(STUB.out_mV, -1500);
    CHECK(STUB.out_enable);
    fr_parser hp;
    fr_parser_init(&hp, FR_ACCEPT_RIG);
    frame_list l = {.n = 0};
    fr_parser_feed(&hp, STUB.tx, STUB.tx_len, collect, &l);
    CHECK_EQ(l.n, 3);
    CHECK_EQ(l.f[0].type, FR_HELLO_REPLY);
    CHECK_EQ(l.f[2].type, FR_STATE);
    /* the host goes silent: output off within watchdog + one tick of the command */
    uint32_t t_cmd = 5010u;
    while (STUB.out_enable && STUB.micros - t_cmd < 200000u) {
        STUB.micros += 10u;
        fr_app_poll(&a);
    }
    CHECK(!STUB.out_enable);
    CHECK_EQ(STUB.out_mV, 0);
    CHECK(STUB.micros - t_cmd <= 1000u * CFG.watchdog_ms + CFG.tick_us);
    CHECK_EQ(fr_faults(&a.core), FR_FAULT_WATCHDOG);
    /* a stalled loop: the late tick runs at once and the grid re-anchors */
    STUB.micros += 5500u;
    CHECK(fr_app_poll(&a));
    CHECK_EQ(a.late_ticks, 1);
    CHECK(!fr_app_poll(&a));
}

int main(void)
{
    test_crc_vectors();
    test_frame_vectors();
    test_stream_vectors();
    test_init_and_config();
    test_hello();
    test_command_and_clamp();
    test_watchdog();
    test_arm_limit();
    test_zero();
    test_replay();
    test_fuzz();
    test_tx_overflow();
    test_app_loop();
    printf("%d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
