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
#include "fr_mlp.h"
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

static int32_t abs32(int32_t v) { return v < 0 ? -v : v; }

static uint32_t rng_state;
static uint32_t rnd(void) /* xorshift32 */
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

/* The seed rig's configuration (FirmwareConfig.from_params(FurutaParams()) gives these, rounded). */
static const fr_config CFG = {4096u, 4096u, 10000, 2560, 50u, 1000u, 10000, 8000, 1300, 330,
                              2600u, 13000, 39000, 3000, 100u, 2500, 20u, 300u};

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
        if (f->len)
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
    m.flags = p[24];
    return m;
}

/* Initialised, a session opened (HELLO) and homed (ZERO at raw count 0), at time t + 1000 (two ticks). */
static void start_at(fr_core *c, uint32_t t)
{
    CHECK_EQ(fr_init(c, &CFG), FR_OK);
    host_seq = 100;
    fr_tick(c, 0, 0, t);
    send_u16(c, FR_HELLO, FR_PROTOCOL_VERSION, t + 10u);
    send0(c, FR_ZERO, t + 20u);
    fr_tick(c, 0, 0, t + 1000u);
    CHECK_EQ(fr_flags(c), FR_FLAG_SESSION | FR_FLAG_HOMED);
    drain(c);
}

static void start(fr_core *c) { start_at(c, 0u); }

/* ENABLE, then the polarity check: the arm moves forwards 2 counts a tick until it passes, back to 0 under
 * commands of 0, and stands still until its speed reads 0. Returns the time of the last tick. */
static uint32_t pass_probe(fr_core *c, uint32_t t)
{
    send0(c, FR_ENABLE, t + 10u);
    int32_t theta = 0;
    for (int k = 0; k < 10; ++k) {
        t += 1000u;
        CHECK_EQ(fr_tick(c, theta, 0, t), CFG.probe_mV);
        theta += 2;
    }
    t += 1000u;
    CHECK_EQ(fr_tick(c, theta, 0, t), 0); /* moved 20 counts forwards: passed */
    CHECK(fr_flags(c) & FR_FLAG_POLARITY_OK);
    for (int k = 0; k < 20; ++k) {
        theta = theta > 0 ? theta - 2 : 0;
        send_cmd(c, 0, t + 10u);
        t += 1000u;
        CHECK_EQ(fr_tick(c, theta, 0, t), 0);
    }
    CHECK_EQ(fr_theta_cps(c), 0);
    CHECK_EQ(fr_mode(c), FR_MODE_ENABLED);
    drain(c);
    return t;
}

/* Enabled (polarity checked), commanding mV; returns the time of the last tick (>= t). */
static uint32_t start_enabled_at(fr_core *c, int16_t mV, uint32_t t)
{
    start_at(c, t);
    t = pass_probe(c, t + 1000u);
    send_cmd(c, mV, t + 10u);
    t += 1000u;
    fr_tick(c, 0, 0, t);
    CHECK_EQ(fr_mode(c), FR_MODE_ENABLED);
    CHECK_EQ(fr_applied_mV(c), mV);
    drain(c);
    return t;
}

static uint32_t start_enabled(fr_core *c, int16_t mV) { return start_enabled_at(c, mV, 0u); }

/* ------------------------------------------------------------------------------ shared vectors */

static void test_crc_vectors(void)
{
    for (size_t i = 0; i < sizeof FR_CRC32C_VECTORS / sizeof FR_CRC32C_VECTORS[0]; ++i)
        CHECK_EQ(fr_crc32c(FR_CRC32C_VECTORS[i].data, FR_CRC32C_VECTORS[i].n), FR_CRC32C_VECTORS[i].crc);
    for (size_t i = 0; i < sizeof FR_CRC16_VECTORS / sizeof FR_CRC16_VECTORS[0]; ++i)
        CHECK_EQ(fr_crc16(FR_CRC16_VECTORS[i].data, FR_CRC16_VECTORS[i].n), FR_CRC16_VECTORS[i].crc);
    CHECK_EQ(fr_crc32((const uint8_t *)"123456789", 9), 0xCBF43926u); /* zlib's check value */
    CHECK_EQ(fr_crc32((const uint8_t *)"", 0), 0u);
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
                            (int32_t)x[5], (uint16_t)x[6], (uint16_t)x[7], (uint16_t)x[8], (uint8_t)x[9]};
        fr_pack_hello_reply(p, &m);
        CHECK(memcmp(p, payload, FR_HELLO_REPLY_SIZE) == 0);
        return;
    }
    case FR_STATE: {
        fr_state_msg m = {(uint16_t)x[0], (uint32_t)x[1], (int32_t)x[2], (int32_t)x[3], (int16_t)x[4],
                          (uint8_t)x[5], (uint8_t)x[6], (uint16_t)x[7], (uint16_t)x[8], (uint16_t)x[9],
                          (uint8_t)x[10]};
        fr_pack_state(p, &m);
        CHECK(memcmp(p, payload, FR_STATE_SIZE) == 0);
        frame_copy f;
        memcpy(f.payload, payload, FR_STATE_SIZE);
        fr_state_msg u = unpack_state(&f);
        CHECK_EQ(u.theta_count, m.theta_count);
        CHECK_EQ(u.alpha_count, m.alpha_count);
        CHECK_EQ(u.applied_mV, m.applied_mV);
        CHECK_EQ(u.flags, m.flags);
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
    case FR_CTRL_LOAD_BEGIN:
    case FR_CTRL_LOAD_END:
        CHECK_EQ(fr_get_u32(payload), x[0]);
        return;
    case FR_CTRL_LOAD_ACK:
        CHECK_EQ(fr_get_u32(payload), x[0]);
        CHECK_EQ(fr_get_u32(payload + 4), x[1]);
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
        CHECK_EQ(l.f[k].type == FR_V1_HELLO ? FR_HELLO : l.f[k].type, v->types[k]);
        CHECK_EQ(l.f[k].seq, v->seqs[k]);
    }
    CHECK_EQ(p.crc_errors, v->crc_errors);
    CHECK_EQ(p.bad_frames, v->bad_frames);
    CHECK_EQ(p.garbage_bytes, v->garbage_bytes);
    CHECK_EQ(p.v1_hellos, v->v1_hellos);
    CHECK_EQ(p.frames + p.v1_hellos, v->n_frames);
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
    CHECK_EQ(fr_flags(&c), 0);
    CHECK_EQ(fr_tick(&c, 5, 5, 1000), 0);
    CHECK(!fr_output_enabled(&c));
    enum { N_BAD = 17 };
    fr_config bad[N_BAD];
    for (int i = 0; i < N_BAD; ++i)
        bad[i] = CFG;
    int codes[N_BAD];
    int i = 0;
    bad[i].theta_cpr = 0, codes[i++] = FR_BAD_CPR;
    bad[i].cmd_limit_mV = 0, codes[i++] = FR_BAD_CMD_LIMIT;
    bad[i].arm_limit_counts = -1, codes[i++] = FR_BAD_ARM_LIMIT;
    bad[i].watchdog_ms = 9, codes[i++] = FR_BAD_WATCHDOG;
    bad[i].watchdog_ms = 101, codes[i++] = FR_BAD_WATCHDOG;
    bad[i].tick_us = 20000, codes[i++] = FR_BAD_TICK;
    bad[i].watchdog_ms = 10, bad[i].tick_us = 6000, codes[i++] = FR_BAD_WATCHDOG; /* shorter than two ticks */
    bad[i].brake_mV = 10001, codes[i++] = FR_BAD_BRAKE;
    bad[i].brake_decel = 0, codes[i++] = FR_BAD_BRAKE;
    bad[i].stop_timeout_ms = 1, codes[i++] = FR_BAD_BRAKE;
    bad[i].stop_cps = 0, codes[i++] = FR_BAD_SPEED;
    bad[i].brake_lin_cps = CFG.stop_cps, codes[i++] = FR_BAD_SPEED;
    bad[i].overspeed_cps = CFG.brake_lin_cps, codes[i++] = FR_BAD_SPEED;
    bad[i].alpha_max_cps = 0, codes[i++] = FR_BAD_SPEED;
    bad[i].enc_check_mV = 0, codes[i++] = FR_BAD_ENCODER_CHECK;
    bad[i].probe_counts = 0, codes[i++] = FR_BAD_PROBE;
    bad[i].probe_mV = -5, codes[i++] = FR_BAD_PROBE;
    CHECK_EQ(i, N_BAD);
    for (i = 0; i < N_BAD; ++i) {
        CHECK_EQ(fr_init(&c, &bad[i]), codes[i]);
        CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
        CHECK_EQ(fr_faults(&c), FR_FAULT_CONFIG);
        host_seq = 0;
        send_u16(&c, FR_HELLO, FR_PROTOCOL_VERSION, 0);
        send0(&c, FR_CLEAR_FAULT, 0);
        send0(&c, FR_ENABLE, 0);
        send_cmd(&c, 1000, 0);
        CHECK_EQ(fr_tick(&c, 0, 0, 1000), 0);
        CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
        frame_list l = drain(&c);
        CHECK_EQ(l.n, 4);
        CHECK_EQ(l.f[2].type, FR_NACK);
        CHECK_EQ(l.f[2].payload[1], FR_NACK_FAULTED);
    }
}

static void check_nack(const frame_copy *f, uint8_t refused, uint8_t reason)
{
    CHECK_EQ(f->type, FR_NACK);
    CHECK_EQ(f->payload[0], refused);
    CHECK_EQ(f->payload[1], reason);
}

/* Commands only in a session opened by a HELLO of this version; DISABLE and POLL always answered. */
static void test_session(void)
{
    fr_core c;
    CHECK_EQ(fr_init(&c, &CFG), FR_OK);
    host_seq = 500;
    fr_tick(&c, 0, 0, 0);
    send0(&c, FR_ZERO, 10);
    send0(&c, FR_ENABLE, 20);
    send_cmd(&c, 6000, 30);
    send_u16(&c, FR_SET_WATCHDOG, 20, 40);
    send0(&c, FR_CLEAR_FAULT, 50);
    send0(&c, FR_POLL, 60);
    send0(&c, FR_DISABLE, 70);
    CHECK_EQ(fr_tick(&c, 0, 0, 1000), 0);
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 7);
    const uint8_t refused[] = {FR_ZERO, FR_ENABLE, FR_COMMAND, FR_SET_WATCHDOG, FR_CLEAR_FAULT};
    for (int i = 0; i < 5; ++i)
        check_nack(&l.f[i], refused[i], FR_NACK_NO_SESSION);
    CHECK_EQ(l.f[5].type, FR_STATE);
    CHECK_EQ(l.f[6].type, FR_STATE);
    CHECK_EQ(unpack_state(&l.f[6]).flags, 0);
    /* a HELLO of another version is refused and opens nothing: ENABLE + COMMAND stay refused */
    send_u16(&c, FR_HELLO, FR_PROTOCOL_VERSION + 1u, 1100);
    send0(&c, FR_ZERO, 1110);
    send0(&c, FR_ENABLE, 1120);
    send_cmd(&c, 6000, 1130);
    CHECK_EQ(fr_tick(&c, 0, 0, 2000), 0);
    l = drain(&c);
    CHECK_EQ(l.n, 4);
    check_nack(&l.f[0], FR_HELLO, FR_NACK_VERSION);
    check_nack(&l.f[2], FR_ENABLE, FR_NACK_NO_SESSION);
    /* the right HELLO: HELLO_REPLY with the configuration, next_seq, flags */
    uint16_t hello_seq = host_seq;
    send_u16(&c, FR_HELLO, FR_PROTOCOL_VERSION, 2100);
    CHECK_EQ(fr_transmit(&c, (uint8_t[8]){0}, 8), 0); /* replies wait for the tick */
    fr_tick(&c, 0, 0, 3000);
    l = drain(&c);
    CHECK_EQ(l.n, 1);
    CHECK_EQ(l.f[0].type, FR_HELLO_REPLY);
    const uint8_t *p = l.f[0].payload;
    CHECK_EQ(fr_get_u16(p), FR_PROTOCOL_VERSION);
    CHECK_EQ(fr_get_u16(p + 2), FR_FIRMWARE_VERSION);
    CHECK_EQ(fr_get_u32(p + 4), CFG.theta_cpr);
    CHECK_EQ(fr_get_u32(p + 8), CFG.alpha_cpr);
    CHECK_EQ(fr_get_i16(p + 12), CFG.cmd_limit_mV);
    CHECK_EQ(fr_i32_from_u32(fr_get_u32(p + 14)), CFG.arm_limit_counts);
    CHECK_EQ(fr_get_u16(p + 18), CFG.watchdog_ms);
    CHECK_EQ(fr_get_u16(p + 20), CFG.tick_us);
    CHECK_EQ(fr_get_u16(p + 22), hello_seq); /* the last sequenced frame + 1 (HELLO is exempt) */
    CHECK_EQ(p[24], FR_FLAG_SESSION);
    host_seq = fr_get_u16(p + 22);
    /* in the session: homed, enabled, polarity checked, driving */
    send0(&c, FR_ZERO, 3100);
    fr_tick(&c, 0, 0, 4000);
    drain(&c);
    uint32_t t = pass_probe(&c, 4000);
    send_cmd(&c, 700, t + 10u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, 0, 0, t), 700);
    drain(&c);
    /* a HELLO of another version ends the session: disabled (still arm), COMMANDs refused */
    send_u16(&c, FR_HELLO, 1, t + 10u);
    send_cmd(&c, 800, t + 20u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, 0, 0, t), 0);
    CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
    l = drain(&c);
    CHECK_EQ(l.n, 2);
    check_nack(&l.f[1], FR_COMMAND, FR_NACK_NO_SESSION);
    CHECK_EQ(fr_flags(&c) & FR_FLAG_SESSION, 0);
    /* a protocol v1 host: its HELLO (CRC-16) gets a v1-framed NACK(HELLO, VERSION) it can read */
    send_u16(&c, FR_HELLO, FR_PROTOCOL_VERSION, t + 30u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    drain(&c);
    uint8_t v1[FR_V1_HELLO_FRAME] = {FR_SYNC0, FR_SYNC1, 2, FR_HELLO, 0x34, 0x12, 1, 0, 0, 0};
    fr_put_u16(v1 + 8, fr_crc16(v1 + 2, 6));
    fr_receive(&c, v1, sizeof v1, t + 10u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    uint8_t out[64], want[FR_V1_NACK_FRAME];
    size_t n = fr_transmit(&c, out, sizeof out);
    CHECK_EQ(n, FR_V1_NACK_FRAME);
    fr_v1_nack_encode(want, fr_get_u16(out + 4), FR_HELLO, FR_NACK_VERSION);
    CHECK(memcmp(out, want, FR_V1_NACK_FRAME) == 0);
    CHECK_EQ(fr_crc16(out + 2, 6), fr_get_u16(out + 8));
    CHECK_EQ(fr_flags(&c) & FR_FLAG_SESSION, FR_FLAG_SESSION); /* answered, nothing else changed */
    fr_counters k;
    fr_get_counters(&c, &k);
    CHECK_EQ(k.v1_hellos, 1);
}

static void test_command_and_clamp(void)
{
    fr_core c;
    start(&c);
    send_cmd(&c, 3000, 1100); /* while disabled: sequenced, output 0 */
    fr_tick(&c, 0, 0, 2000);
    CHECK_EQ(fr_applied_mV(&c), 0);
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 1);
    CHECK_EQ(unpack_state(&l.f[0]).echo_seq, host_seq - 1);
    CHECK_EQ(unpack_state(&l.f[0]).applied_mV, 0);
    uint32_t t = pass_probe(&c, 2000);
    CHECK_EQ(fr_applied_mV(&c), 0); /* the probe ends at 0, not at the earlier command */
    const int16_t in[] = {12000, -12000, 32767, -32768, 10000, -10000, 123, -1};
    const int16_t out[] = {10000, -10000, 10000, -10000, 10000, -10000, 123, -1};
    for (size_t i = 0; i < sizeof in / sizeof in[0]; ++i) {
        send_cmd(&c, in[i], t + 100u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, 0, 0, t), out[i]);
        l = drain(&c);
        CHECK_EQ(l.n, 1);
        CHECK_EQ(unpack_state(&l.f[0]).applied_mV, out[i]);
        CHECK_EQ(unpack_state(&l.f[0]).mode, FR_MODE_ENABLED);
    }
    fr_counters k;
    fr_get_counters(&c, &k);
    CHECK_EQ(k.clamped, 4);
    send0(&c, FR_DISABLE, t + 100u);
    CHECK_EQ(fr_tick(&c, 0, 0, t + 1000u), 0);
    CHECK(!fr_output_enabled(&c));
    CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED); /* a still arm is disabled at once */
}

/* The host stops at t_last: the output must be 0 within watchdog + one tick, not before the watchdog. */
static void check_watchdog(uint32_t t0, uint16_t watchdog_ms)
{
    fr_core c;
    start_at(&c, t0);
    uint32_t t = t0 + 1000u;
    if (watchdog_ms != CFG.watchdog_ms) {
        send_u16(&c, FR_SET_WATCHDOG, watchdog_ms, t + 10u);
        t += 1000u;
        fr_tick(&c, 0, 0, t);
        CHECK_EQ(fr_watchdog_ms(&c), watchdog_ms);
        drain(&c);
    }
    t = pass_probe(&c, t);
    uint32_t t_last = 0;
    for (int i = 0; i < 30; ++i) { /* commands at a jittery ~3 ms period keep it alive */
        t_last = t + 300u + rnd() % 2000u;
        send_cmd(&c, (int16_t)(1000 + i), t_last);
        t += 3000u;
        CHECK_EQ(fr_tick(&c, 0, 20, t), 1000 + i);
    }
    drain(&c);
    uint32_t t_zero = 0;
    for (int i = 0; i < 2000 && !t_zero; ++i) {
        t += CFG.tick_us;
        if (fr_tick(&c, 0, 20, t) == 0)
            t_zero = t;
    }
    uint32_t dead = t_zero - t_last;
    CHECK(t_zero != 0);
    CHECK(dead > 1000u * watchdog_ms);
    CHECK(dead <= 1000u * watchdog_ms + CFG.tick_us);
    CHECK_EQ(fr_mode(&c), FR_MODE_FAULT); /* the arm stood still: no quick stop needed */
    CHECK_EQ(fr_faults(&c), FR_FAULT_WATCHDOG);
    CHECK(!fr_output_enabled(&c));
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 1);
    CHECK_EQ(l.f[0].type, FR_FAULT);
    CHECK_EQ(l.f[0].payload[0], FR_FAULT_WATCHDOG);
    CHECK_EQ(fr_get_u32(l.f[0].payload + 1), t_zero);
    /* latched: commands, ENABLE and ZERO do nothing until CLEAR_FAULT */
    for (int i = 0; i < 5; ++i) {
        send0(&c, FR_ENABLE, t + 100u);
        send_cmd(&c, 4000, t + 200u);
        send0(&c, FR_ZERO, t + 300u);
        t += CFG.tick_us;
        CHECK_EQ(fr_tick(&c, 0, 20, t), 0);
        l = drain(&c);
        CHECK_EQ(l.n, 3);
        check_nack(&l.f[0], FR_ENABLE, FR_NACK_FAULTED);
        CHECK_EQ(unpack_state(&l.f[1]).mode, FR_MODE_FAULT);
        CHECK_EQ(unpack_state(&l.f[1]).faults, FR_FAULT_WATCHDOG);
        CHECK_EQ(unpack_state(&l.f[1]).applied_mV, 0);
        check_nack(&l.f[2], FR_ZERO, FR_NACK_FAULTED);
    }
    send0(&c, FR_CLEAR_FAULT, t + 100u);
    send0(&c, FR_ENABLE, t + 200u);
    send_cmd(&c, 2000, t + 300u);
    t += CFG.tick_us;
    CHECK_EQ(fr_tick(&c, 0, 20, t), 2000); /* polarity checked once per power-up */
    CHECK_EQ(fr_faults(&c), 0);
}

static void test_watchdog(void)
{
    rng_state = 12345u;
    check_watchdog(0u, 50u);
    check_watchdog(0xFFFFFFFFu - 40000u, 50u); /* across the clock wrap */
    check_watchdog(777u, 10u);
    check_watchdog(777u, 100u);
    /* POLL and other frames do not feed it */
    fr_core c;
    uint32_t t = start_enabled(&c, 500); /* its COMMAND came at t - 990 */
    int zero_at = -1;
    for (int i = 1; i <= 60 && zero_at < 0; ++i) {
        send0(&c, FR_POLL, t + 500u);
        send0(&c, FR_ENABLE, t + 600u); /* re-enable while enabled is a no-op, not a watchdog feed */
        t += 1000u;
        if (fr_tick(&c, 0, 0, t) == 0)
            zero_at = i;
    }
    CHECK_EQ(zero_at, 50); /* tick i is 1000 i + 990 us after the command: > 50 ms at i = 50 */
    CHECK_EQ(fr_faults(&c), FR_FAULT_WATCHDOG);
    /* a clock that steps back does not blind the watchdog: it counts from the first tick after the step */
    t = start_enabled_at(&c, 500, 20000000u);
    send_cmd(&c, 600, t + 1500u);
    t = 10000000u;
    zero_at = -1;
    for (int i = 0; i <= 60 && zero_at < 0; ++i, t += 1000u)
        if (fr_tick(&c, 0, 0, t) == 0)
            zero_at = i;
    CHECK_EQ(zero_at, 51);
    /* SET_WATCHDOG: 10..100 ms, and never while enabled (the host cannot raise it while driving) */
    start(&c);
    send_u16(&c, FR_SET_WATCHDOG, 9, 1100);
    send_u16(&c, FR_SET_WATCHDOG, 101, 1100);
    send_u16(&c, FR_SET_WATCHDOG, 1000, 1100);
    send_u16(&c, FR_SET_WATCHDOG, 100, 1100);
    fr_tick(&c, 0, 0, 2000);
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 4);
    for (int i = 0; i < 3; ++i)
        check_nack(&l.f[i], FR_SET_WATCHDOG, FR_NACK_BAD_VALUE);
    CHECK_EQ(l.f[3].type, FR_STATE);
    CHECK_EQ(fr_watchdog_ms(&c), 100);
    t = start_enabled(&c, 500);
    send_u16(&c, FR_SET_WATCHDOG, 100, t + 10u);
    send_cmd(&c, 500, t + 20u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    l = drain(&c);
    check_nack(&l.f[0], FR_SET_WATCHDOG, FR_NACK_NOT_WHILE_ENABLED);
    CHECK_EQ(fr_watchdog_ms(&c), CFG.watchdog_ms);
}

/* Put the (disabled) arm at raw count theta at once: a test's hands (fr_encoder_resync). */
static void place2(fr_core *c, int32_t theta, int32_t alpha, uint32_t t)
{
    fr_encoder_resync(c);
    fr_tick(c, theta, alpha, t);
}

static void place(fr_core *c, int32_t theta, uint32_t t) { place2(c, theta, 0, t); }

static void test_arm_limit(void)
{
    const int32_t lim = CFG.arm_limit_counts;
    for (int side = -1; side <= 1; side += 2) {
        fr_core c;
        uint32_t t = start_enabled(&c, -2000);
        send0(&c, FR_DISABLE, t + 10u);
        t += 1000u;
        fr_tick(&c, 0, 0, t);
        place(&c, side * (lim - 40), t += 1000u);
        send0(&c, FR_ENABLE, t + 10u);
        for (int32_t k = lim - 40; k <= lim; ++k) { /* creep to the limit at 250 counts/s: still running */
            for (int j = 0; j < 4; ++j) {
                send_cmd(&c, -2000, t + 100u);
                t += 1000u;
                CHECK_EQ(fr_tick(&c, side * k, 0, t), -2000);
            }
        }
        drain(&c);
        send_cmd(&c, -2000, t + 100u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, side * (lim + 1), 0, t), 0); /* the first tick beyond: output 0 (slow: no brake) */
        CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
        CHECK_EQ(fr_faults(&c), FR_FAULT_ARM_LIMIT);
        frame_list l = drain(&c);
        CHECK_EQ(l.n, 2);
        CHECK_EQ(l.f[0].type, FR_FAULT);
        CHECK_EQ(l.f[0].payload[0], FR_FAULT_ARM_LIMIT);
        CHECK_EQ(unpack_state(&l.f[1]).applied_mV, 0);
        CHECK_EQ(unpack_state(&l.f[1]).theta_count, side * (lim + 1));
        /* cleared while still beyond: ENABLE and ZERO refused with reason 5; back inside: accepted */
        send0(&c, FR_CLEAR_FAULT, t + 100u);
        t += 1000u;
        fr_tick(&c, side * (lim + 1), 0, t);
        CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
        send0(&c, FR_ENABLE, t + 100u);
        send0(&c, FR_ZERO, t + 200u);
        send0(&c, FR_ENABLE, t + 300u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, side * (lim + 1), 0, t), 0);
        l = drain(&c);
        CHECK_EQ(l.n, 4);
        check_nack(&l.f[1], FR_ENABLE, FR_NACK_ARM_LIMIT);
        check_nack(&l.f[2], FR_ZERO, FR_NACK_ARM_LIMIT);
        check_nack(&l.f[3], FR_ENABLE, FR_NACK_ARM_LIMIT);
        CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
        place(&c, side * (lim - 5), t += 1000u);
        send0(&c, FR_ENABLE, t + 100u);
        send_cmd(&c, 100, t + 200u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, side * (lim - 5), 0, t), 100);
    }
}

/* A kinematic arm for the quick-stop tests: it accelerates at accel [counts/s^2] per full-scale mV
 * of output (sign: +1 the right polarity, -1 reversed), from pos [counts] at vel [counts/s]. */
typedef struct {
    double pos, vel, accel;
    int sign;
} arm_model;

static int32_t arm_step(arm_model *m, int16_t out_mV, double extra_accel)
{
    double a = m->sign * m->accel * (double)out_mV / (double)CFG.cmd_limit_mV + extra_accel;
    m->vel += a * 1e-3;
    m->pos += m->vel * 1e-3;
    return (int32_t)(m->pos >= 0 ? (int64_t)m->pos : -(int64_t)(-m->pos) - 1);
}

/* Drive forwards at +10 V from rest with the seed rig's brake (accel = brake_decel / 0.8). The
 * stopping-distance limit trips before the arm limit, the quick stop brakes within +-brake_mV
 * against the motion, and the arm stops inside the limit. */
static void test_quick_stop_at_the_limit(void)
{
    for (int side = -1; side <= 1; side += 2) {
        fr_core c;
        uint32_t t = start_enabled(&c, 0);
        arm_model m = {0.0, 0.0, CFG.brake_decel / 0.8, 1};
        int16_t out = 0;
        int stopping_ticks = 0, tripped = 0;
        int64_t max_travel = 0;
        for (int k = 0; k < 20000 && fr_mode(&c) != FR_MODE_FAULT; ++k) {
            int32_t theta = arm_step(&m, out, 0.0);
            if (fr_mode(&c) == FR_MODE_ENABLED)
                send_cmd(&c, (int16_t)(side * 10000), t + 10u);
            t += 1000u;
            uint8_t before = fr_mode(&c);
            out = fr_tick(&c, theta, 0, t);
            if (before == FR_MODE_ENABLED && fr_mode(&c) == FR_MODE_STOPPING) {
                tripped = 1;
                CHECK_EQ(fr_faults(&c), FR_FAULT_ARM_LIMIT);
                CHECK(side * theta < CFG.arm_limit_counts); /* tripped on the stopping distance, not the position */
                int64_t end = theta + (side > 0 ? 1 : -1) * fr_stopping_counts(&c, fr_theta_cps(&c));
                CHECK(end > CFG.arm_limit_counts || end < -CFG.arm_limit_counts);
            }
            if (fr_mode(&c) == FR_MODE_STOPPING) {
                ++stopping_ticks;
                CHECK(fr_output_enabled(&c));
                CHECK(out <= CFG.brake_mV && out >= -CFG.brake_mV);
                CHECK((int64_t)out * fr_theta_cps(&c) <= 0); /* against the motion */
            }
            int64_t travel = side * (int64_t)theta;
            max_travel = travel > max_travel ? travel : max_travel;
        }
        CHECK(tripped);
        CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
        CHECK_EQ(fr_faults(&c), FR_FAULT_ARM_LIMIT);
        CHECK(!fr_output_enabled(&c));
        CHECK(stopping_ticks > 100);
        CHECK(max_travel <= CFG.arm_limit_counts); /* stopped inside the limit */
        fr_counters k;
        fr_get_counters(&c, &k);
        CHECK_EQ(k.quick_stops, 1);
        printf("quick stop (side %+d): max |theta| %lld counts of a %d-count limit, %d ticks braking\n", side,
               (long long)max_travel, (int)CFG.arm_limit_counts, stopping_ticks);
    }
}

/* Watchdog while moving: braked to standstill, then FAULT; DISABLE while moving: braked, then DISABLED;
 * a brake that speeds the arm up (reversed polarity) or never stops it is cut with BRAKE. */
static void test_quick_stop_paths(void)
{
    for (int path = 0; path < 4; ++path) {
        fr_core c;
        uint32_t t = start_enabled(&c, 0);
        arm_model m = {0.0, 0.0, CFG.brake_decel / 0.8, 1};
        int16_t out = 0;
        for (int k = 0; k < 300; ++k) { /* 0.3 s at +4 V: about 0.7 rad/s... well above standstill */
            send_cmd(&c, 4000, t + 10u);
            t += 1000u;
            out = fr_tick(&c, arm_step(&m, out, 0.0), 0, t);
        }
        CHECK_EQ(fr_mode(&c), FR_MODE_ENABLED);
        CHECK(fr_theta_cps(&c) > 2 * CFG.stop_cps);
        drain(&c);
        if (path == 1)
            send0(&c, FR_DISABLE, t + 10u);
        if (path == 2)
            m.sign = -1; /* the brake drives the arm on */
        double push = path == 3 ? 1.5 * CFG.brake_decel / 0.8 : 0.0; /* something keeps pushing */
        int steps = 0;
        uint8_t first = 0;
        while (fr_output_enabled(&c) && steps < 5000) {
            /* no more COMMANDs: paths 0, 2 and 3 trip the watchdog */
            t += 1000u;
            out = fr_tick(&c, arm_step(&m, out, push), 0, t);
            if (!first && fr_mode(&c) != FR_MODE_ENABLED)
                first = fr_mode(&c);
            ++steps;
        }
        CHECK_EQ(first, FR_MODE_STOPPING);
        CHECK_EQ(out, 0);
        if (path == 0) {
            CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
            CHECK_EQ(fr_faults(&c), FR_FAULT_WATCHDOG);
            CHECK(abs32(fr_theta_cps(&c)) <= CFG.stop_cps);
        } else if (path == 1) {
            CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
            CHECK_EQ(fr_faults(&c), 0);
            CHECK(steps < 200);
        } else if (path == 2) {
            CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
            CHECK_EQ(fr_faults(&c), FR_FAULT_WATCHDOG | FR_FAULT_BRAKE);
        } else {
            CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
            CHECK(fr_faults(&c) & FR_FAULT_BRAKE);
        }
        if (path == 1) { /* ENABLE, CLEAR_FAULT and SET_WATCHDOG are refused while stopping */
            fr_core d;
            t = start_enabled(&d, 0);
            m = (arm_model){0.0, 0.0, CFG.brake_decel / 0.8, 1};
            out = 0;
            for (int k = 0; k < 300; ++k) {
                send_cmd(&d, 4000, t + 10u);
                t += 1000u;
                out = fr_tick(&d, arm_step(&m, out, 0.0), 0, t);
            }
            send0(&d, FR_DISABLE, t + 10u);
            t += 1000u;
            out = fr_tick(&d, arm_step(&m, out, 0.0), 0, t);
            drain(&d);
            send0(&d, FR_ENABLE, t + 10u);
            send0(&d, FR_CLEAR_FAULT, t + 20u);
            send_u16(&d, FR_SET_WATCHDOG, 20, t + 30u);
            send0(&d, FR_ZERO, t + 40u);
            send_cmd(&d, 9000, t + 50u);
            t += 1000u;
            out = fr_tick(&d, arm_step(&m, out, 0.0), 0, t);
            CHECK_EQ(fr_mode(&d), FR_MODE_STOPPING);
            CHECK(out < 0);
            frame_list l = drain(&d);
            CHECK_EQ(l.n, 5);
            check_nack(&l.f[0], FR_ENABLE, FR_NACK_NOT_WHILE_ENABLED);
            check_nack(&l.f[1], FR_CLEAR_FAULT, FR_NACK_NOT_WHILE_ENABLED);
            check_nack(&l.f[2], FR_SET_WATCHDOG, FR_NACK_NOT_WHILE_ENABLED);
            check_nack(&l.f[3], FR_ZERO, FR_NACK_NOT_WHILE_ENABLED);
            CHECK_EQ(unpack_state(&l.f[4]).mode, FR_MODE_STOPPING);
        }
    }
}

static void test_overspeed(void)
{
    fr_config cfg = CFG;
    cfg.arm_limit_counts = 1 << 30; /* a slip-ring arm: only the speed limits it */
    fr_core c;
    CHECK_EQ(fr_init(&c, &cfg), FR_OK);
    host_seq = 1;
    send_u16(&c, FR_HELLO, FR_PROTOCOL_VERSION, 0);
    send0(&c, FR_ZERO, 0);
    fr_tick(&c, 0, 0, 1000);
    uint32_t t = pass_probe(&c, 1000);
    arm_model m = {0.0, 0.0, 20000.0, 1};
    int16_t out = 0;
    int32_t cps_at_trip = 0;
    while (fr_mode(&c) == FR_MODE_ENABLED && t < 10000000u) {
        send_cmd(&c, 10000, t + 10u);
        t += 1000u;
        out = fr_tick(&c, arm_step(&m, out, 0.0), 0, t);
        cps_at_trip = fr_theta_cps(&c);
    }
    CHECK_EQ(fr_mode(&c), FR_MODE_STOPPING);
    CHECK_EQ(fr_faults(&c), FR_FAULT_OVERSPEED);
    CHECK(cps_at_trip > cfg.overspeed_cps);
    CHECK(cps_at_trip < cfg.overspeed_cps + 300); /* the first tick beyond it (20000 counts/s^2: 20 a tick) */
    CHECK(out < 0);
}

static void test_encoder_plausibility(void)
{
    /* a step beyond twice the overspeed in one tick (here 28 counts), theta or alpha, in any mode */
    for (int which = 0; which < 4; ++which) {
        fr_core c;
        uint32_t t = which < 2 ? start_enabled(&c, 1000) : 2000u;
        if (which >= 2)
            start(&c);
        int32_t th = which % 2 == 0 ? 28 : 0, al = which % 2 == 1 ? 41 : 0;
        send_cmd(&c, 1000, t + 10u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, th, al, t), which < 2 ? 1000 : 0); /* at the limit: plausible */
        CHECK_EQ(fr_faults(&c), 0);
        drain(&c);
        send_cmd(&c, 1000, t + 10u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, th + (which % 2 == 0 ? 29 : 0), al + (which % 2 == 1 ? -42 : 0), t), 0);
        CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
        CHECK_EQ(fr_faults(&c), FR_FAULT_ENCODER);
        frame_list l = drain(&c);
        CHECK(l.n >= 1);
        CHECK_EQ(l.f[0].type, FR_FAULT);
    }
    /* counts that do not move under a large command for enc_frozen_ms: ENCODER, output cut */
    int16_t cmds[] = {5000, -3000, 2999};
    for (int i = 0; i < 3; ++i) {
        fr_core c;
        uint32_t t = start_enabled(&c, 0);
        uint32_t t0 = 0;
        int k = 0;
        for (; k < 300 && fr_mode(&c) == FR_MODE_ENABLED; ++k) {
            send_cmd(&c, cmds[i], t + 10u);
            t += 1000u;
            if (fr_tick(&c, 0, 0, t) == cmds[i] && !t0)
                t0 = t;
        }
        if (i < 2) {
            CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
            CHECK_EQ(fr_faults(&c), FR_FAULT_ENCODER);
            CHECK_EQ(fr_applied_mV(&c), 0);
            CHECK(t - t0 > 1000u * CFG.enc_frozen_ms && t - t0 <= 1000u * CFG.enc_frozen_ms + 2u * CFG.tick_us);
        } else { /* below enc_check_mV: no verdict */
            CHECK_EQ(fr_mode(&c), FR_MODE_ENABLED);
        }
    }
    /* the slow form: an output that oscillates but pushes one way on average (mean >= enc_check_mV / 3)
     * with theta still for 4 x enc_frozen_ms: ENCODER; a mean below it: nothing */
    for (int mean = 500; mean <= 1500; mean += 1000) {
        fr_core d;
        uint32_t t = start_enabled(&d, 0);
        uint32_t t0 = 0; /* the tick at which theta last moved (by 2 counts); it stays still after */
        for (int k = 0; k < 1000 && fr_mode(&d) == FR_MODE_ENABLED; ++k) {
            send_cmd(&d, (int16_t)(mean + (k % 2 ? 2900 : -2900)), t + 10u);
            t += 1000u;
            fr_tick(&d, 2, 0, t);
            if (k == 0)
                t0 = t;
        }
        if (mean > 1000) {
            CHECK_EQ(fr_faults(&d), FR_FAULT_ENCODER);
            CHECK(t - t0 > 4000u * CFG.enc_frozen_ms && t - t0 <= 4000u * CFG.enc_frozen_ms + 3000u);
        } else {
            CHECK_EQ(fr_mode(&d), FR_MODE_ENABLED);
        }
    }
    /* ... and a mean that reaches it during the still time: ENCODER once the low-pass (2 x enc_frozen_ms)
     * crosses it: from 0 at the ENABLE, 300 ms at a mean of 500 mV (the low-pass at 500 (1 - e^-1.5) =
     * 388 mV), then 1500 mV: 300 + 200 ln((1500 - 388) / (1500 - 1000)) = 460 ms; a 400 ms window
     * restarted when below the threshold would take 800 ms */
    {
        fr_core d;
        uint32_t t = start_enabled(&d, 0);
        uint32_t t0 = 0;
        for (int k = 0; k < 1000 && fr_mode(&d) == FR_MODE_ENABLED; ++k) {
            int mean = k < 300 ? 500 : 1500;
            send_cmd(&d, (int16_t)(mean + (k % 2 ? 2900 : -2900)), t + 10u);
            t += 1000u;
            fr_tick(&d, 2, 0, t);
            if (k == 0)
                t0 = t;
        }
        CHECK_EQ(fr_faults(&d), FR_FAULT_ENCODER);
        CHECK(t - t0 > 450000u && t - t0 <= 470000u);
    }
    /* a moving arm under the same command is fine */
    fr_core c;
    uint32_t t = start_enabled(&c, 0);
    int k = 0;
    for (; k < 300; ++k) {
        send_cmd(&c, 5000, t + 10u);
        t += 1000u;
        CHECK_EQ(fr_tick(&c, k, 0, t), 5000);
    }
    /* ... until its counts freeze at 1000 counts/s: ENCODER after enc_frozen_ms, then a timed brake against
     * the motion for speed / (2 brake_decel), then FAULT with the output off */
    int32_t frozen = k;
    uint32_t t_freeze = t, t_trip = 0, t_end = 0;
    while (fr_mode(&c) != FR_MODE_FAULT && t - t_freeze < 2000000u) {
        if (fr_mode(&c) == FR_MODE_ENABLED)
            send_cmd(&c, 5000, t + 10u);
        t += 1000u;
        int16_t out = fr_tick(&c, frozen, 0, t);
        if (fr_mode(&c) == FR_MODE_STOPPING) {
            if (!t_trip)
                t_trip = t;
            CHECK_EQ(out, -CFG.brake_mV);
            CHECK_EQ(fr_faults(&c), FR_FAULT_ENCODER);
        }
        if (fr_mode(&c) == FR_MODE_FAULT)
            t_end = t;
    }
    CHECK_EQ(fr_faults(&c), FR_FAULT_ENCODER);
    CHECK_EQ(fr_applied_mV(&c), 0);
    CHECK(t_trip - t_freeze > 1000u * CFG.enc_frozen_ms && t_trip - t_freeze <= 1000u * CFG.enc_frozen_ms + 2000u);
    uint32_t brake_us = (uint32_t)(1000 * 500000 / CFG.brake_decel);
    CHECK(t_end - t_trip + 1000u >= brake_us && t_end - t_trip <= brake_us + 1000u);
}

static void test_zero_and_homing(void)
{
    fr_core c;
    CHECK_EQ(fr_init(&c, &CFG), FR_OK);
    host_seq = 1;
    fr_tick(&c, 0, 0, 0);
    send_u16(&c, FR_HELLO, FR_PROTOCOL_VERSION, 10);
    send0(&c, FR_ENABLE, 20); /* not homed since power-up */
    fr_tick(&c, 0, 0, 1000);
    frame_list l = drain(&c);
    check_nack(&l.f[1], FR_ENABLE, FR_NACK_NOT_HOMED);
    place2(&c, 1000, -2000, 1500);
    fr_tick(&c, 1000, -2000, 2000);
    CHECK_EQ(fr_theta_count(&c), 1000);
    send0(&c, FR_ZERO, 2100);
    fr_tick(&c, 1003, -2001, 3000);
    l = drain(&c);
    CHECK_EQ(l.n, 1);
    CHECK_EQ(unpack_state(&l.f[0]).theta_count, 0);
    CHECK_EQ(unpack_state(&l.f[0]).alpha_count, 0);
    CHECK(unpack_state(&l.f[0]).flags & FR_FLAG_HOMED);
    fr_tick(&c, 1013, -2031, 4000);
    CHECK_EQ(fr_theta_count(&c), 10);
    CHECK_EQ(fr_alpha_count(&c), -30);
    place2(&c, INT32_MIN, -2031, 5000); /* raw counter wrap: differences stay right */
    CHECK_EQ(fr_theta_count(&c), fr_i32_from_u32((uint32_t)INT32_MIN - 1003u));
    fr_tick(&c, INT32_MAX, -2031, 6000); /* and a step of one count across the wrap is not a jump */
    CHECK_EQ(fr_faults(&c), 0);
    /* the audit: the arm at 2700 counts, beyond the 2560 limit: ENABLE refused, ZERO too, so ENABLE stays refused */
    start(&c);
    place(&c, 2700, 2000);
    send0(&c, FR_ENABLE, 2100);
    send0(&c, FR_ZERO, 2200);
    send0(&c, FR_ENABLE, 2300);
    send_cmd(&c, 10000, 2400);
    CHECK_EQ(fr_tick(&c, 2700, 0, 3000), 0);
    l = drain(&c);
    CHECK_EQ(l.n, 4);
    check_nack(&l.f[0], FR_ENABLE, FR_NACK_ARM_LIMIT);
    check_nack(&l.f[1], FR_ZERO, FR_NACK_ARM_LIMIT);
    check_nack(&l.f[2], FR_ENABLE, FR_NACK_ARM_LIMIT);
    CHECK_EQ(unpack_state(&l.f[3]).applied_mV, 0);
    CHECK_EQ(fr_theta_count(&c), 2700);
    /* ZERO while enabled is refused */
    uint32_t t = start_enabled(&c, 0);
    send0(&c, FR_ZERO, t + 100u);
    send_cmd(&c, 0, t + 200u);
    fr_tick(&c, 7, 0, t + 1000u);
    l = drain(&c);
    CHECK_EQ(l.n, 2);
    check_nack(&l.f[0], FR_ZERO, FR_NACK_NOT_WHILE_ENABLED);
    CHECK_EQ(fr_theta_count(&c), 7);
}

/* The first ENABLE since power-up drives probe_mV until the arm has moved probe_counts: forwards passes,
 * backwards is a POLARITY fault, no motion within probe_ms an ENCODER fault; the output is cut at once. */
static void test_polarity_check(void)
{
    for (int way = -1; way <= 1; ++way) {
        fr_core c;
        start(&c);
        send0(&c, FR_ENABLE, 1100);
        uint32_t t = 1000;
        int32_t theta = 0;
        int k = 0;
        for (; k < 1000 && fr_mode(&c) == FR_MODE_ENABLED; ++k) {
            if (k > 1)
                theta += 2 * way;
            send_cmd(&c, -7000, t + 10u); /* ignored while probing; the watchdog waits for its end */
            t += 1000u;
            int16_t out = fr_tick(&c, theta, 0, t);
            if (fr_flags(&c) & FR_FLAG_PROBING)
                CHECK_EQ(out, CFG.probe_mV);
            if (fr_flags(&c) & FR_FLAG_POLARITY_OK)
                break;
        }
        if (way == 1) {
            CHECK_EQ(fr_mode(&c), FR_MODE_ENABLED);
            CHECK(fr_flags(&c) & FR_FLAG_POLARITY_OK);
            CHECK_EQ(fr_applied_mV(&c), 0);
        } else {
            CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
            CHECK_EQ(fr_faults(&c), way < 0 ? FR_FAULT_POLARITY : FR_FAULT_ENCODER);
            CHECK_EQ(fr_applied_mV(&c), 0);
            CHECK(!fr_output_enabled(&c));
            CHECK_EQ(fr_flags(&c) & FR_FLAG_POLARITY_OK, 0);
            if (way < 0)
                CHECK_EQ(theta, -(int32_t)CFG.probe_counts);
            else
                CHECK(k >= (int)CFG.probe_ms && k <= (int)CFG.probe_ms + 2);
        }
    }
}

static void test_replay(void)
{
    fr_core c;
    uint32_t t = start_enabled(&c, 1000);
    uint16_t s_old = (uint16_t)(host_seq - 1); /* the accepted command */
    uint8_t frame[FR_MAX_FRAME], p[2];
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
    /* the audit: one far-ahead SEQ, then a DISABLE with the host's own (now "old") SEQ: still acted on */
    t = start_enabled(&c, 3000);
    uint16_t own = host_seq;
    host_seq = (uint16_t)(own + 30000u);
    send0(&c, FR_POLL, t + 10u); /* moves the window far ahead */
    host_seq = own;
    send0(&c, FR_DISABLE, t + 20u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, 0, 0, t), 0);
    CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
    frame_list l = drain(&c);
    CHECK_EQ(l.n, 2);
    CHECK_EQ(unpack_state(&l.f[1]).mode, FR_MODE_DISABLED);
    /* the window wraps: 0xFFFF -> 0 is newer */
    start(&c); /* the last accepted SEQ is 101 (the ZERO) */
    for (uint32_t s = 0x4065u; s < 0xFFFFu; s += 0x4000u) { /* the window walks up to 0xC065 in steps */
        host_seq = (uint16_t)s;
        send0(&c, FR_POLL, 1100);
    }
    host_seq = 0xFFFFu;
    send_cmd(&c, 50, 1100); /* seq 0xFFFF */
    send_cmd(&c, 60, 1200); /* seq 0: newer than 0xFFFF */
    fr_tick(&c, 0, 0, 2000);
    fr_get_counters(&c, &k1);
    CHECK_EQ(k1.commands, 2);
    CHECK_EQ(k1.stale_frames, 0);
}

/* Random bytes, bogus headers, truncated frames and flipped bits between good commands: counted, never applied, and the
 * next good command is applied within a few ticks (at once unless a bogus header held it until the idle
 * flush). */
static void test_fuzz(void)
{
    rng_state = 20261215u;
    fr_core c;
    uint32_t t = start_enabled(&c, 0);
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
        last_good = (int16_t)(2 * (int)(rnd() % 2999u) - 2998); /* even, below enc_check_mV (arm held still) */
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
    fr_put_u16(p, FR_PROTOCOL_VERSION);
    stub_send(FR_HELLO, p, 2);
    stub_send(FR_ZERO, NULL, 0);
    stub_send(FR_ENABLE, NULL, 0);
    STUB.tx_room = 7; /* a slow link: replies go out in pieces */
    int ticks = 0;
    for (int i = 0; i < 400; ++i) { /* 4 ms of polling every 10 us */
        STUB.micros += 10u;
        ticks += fr_app_poll(&a);
    }
    CHECK_EQ(ticks, 4);
    CHECK_EQ(STUB.out_mV, CFG.probe_mV); /* the polarity check */
    CHECK(STUB.out_enable);
    for (int i = 0; i < 4000 && !(fr_flags(&a.core) & FR_FLAG_POLARITY_OK); ++i) { /* the arm moves forwards */
        STUB.micros += 10u;
        if (fr_app_poll(&a))
            ++STUB.theta;
    }
    CHECK(fr_flags(&a.core) & FR_FLAG_POLARITY_OK);
    for (int i = 0; i < 1500; ++i) { /* and stands still for 15 ms, commanded 0 */
        STUB.micros += 10u;
        if (i % 300 == 0) {
            fr_put_u16(p, 0);
            stub_send(FR_COMMAND, p, 2);
        }
        fr_app_poll(&a);
    }
    fr_put_u16(p, (uint16_t)-1500);
    stub_send(FR_COMMAND, p, 2);
    uint32_t t_cmd = STUB.micros;
    for (int i = 0; i < 200; ++i) {
        STUB.micros += 10u;
        fr_app_poll(&a);
    }
    CHECK_EQ(STUB.out_mV, -1500);
    CHECK(STUB.out_enable);
    fr_parser hp;
    fr_parser_init(&hp, FR_ACCEPT_RIG);
    frame_list l = {.n = 0};
    fr_parser_feed(&hp, STUB.tx, STUB.tx_len, collect, &l);
    CHECK(l.n >= 4);
    CHECK_EQ(l.f[0].type, FR_HELLO_REPLY);
    CHECK_EQ(l.f[l.n - 1].type, FR_STATE);
    CHECK_EQ(hp.crc_errors + hp.bad_frames + hp.garbage_bytes, 0);
    /* the host goes silent: output off within watchdog + one tick of the command */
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

/* ------------------------------------------------------------------------------- on-board control */

/* A test controller: command = gain x theta count (+ offset), observation = the counts as floats; its
 * calls are counted. */
typedef struct {
    int32_t gain, offset;
    int begins, steps;
    float selftest_error;
    uint32_t clock;
} fake_ctrl;

static fake_ctrl fake;

static int32_t fake_cmd(void *s, int32_t theta, int32_t alpha, int16_t lim, float *obs)
{
    fake_ctrl *k = (fake_ctrl *)s;
    (void)lim;
    obs[0] = (float)theta;
    obs[1] = (float)alpha;
    k->clock += 7u; /* 7 us of "compute" between the two clock reads */
    return k->gain * theta + k->offset;
}
static int32_t fake_begin(void *s, int32_t theta, int32_t alpha, int16_t lim, float *obs)
{
    ++((fake_ctrl *)s)->begins;
    return fake_cmd(s, theta, alpha, lim, obs);
}
static int32_t fake_step(void *s, int32_t theta, int32_t alpha, int16_t lim, float *obs)
{
    ++((fake_ctrl *)s)->steps;
    return fake_cmd(s, theta, alpha, lim, obs);
}
static float fake_selftest(void) { return fake.selftest_error; }
static uint32_t fake_clock(void) { return fake.clock; }

static fr_onboard fake_onboard(void)
{
    fr_onboard k;
    memset(&k, 0, sizeof k);
    k.id.period_us = 10000u;
    k.id.theta_cpr = CFG.theta_cpr;
    k.id.alpha_cpr = CFG.alpha_cpr;
    k.id.weights_bytes = 4000u;
    k.id.weights_crc32 = 0x12345678u;
    k.obs_dim = 2;
    k.state = &fake;
    k.begin = fake_begin;
    k.step = fake_step;
    k.selftest = fake_selftest;
    k.clock_us = fake_clock;
    return k;
}

static void send_check(fr_core *c, const fr_ctrl_id *id, uint32_t now)
{
    uint8_t p[FR_CTRL_CHECK_SIZE];
    fr_pack_ctrl_id(p, id);
    send(c, FR_CTRL_CHECK, p, FR_CTRL_CHECK_SIZE, now);
}

/* CTRL_CHECK's verdict on a request (one tick later), and the CTRL_INFO's fields. */
static uint8_t check_verdict(fr_core *c, const fr_ctrl_id *id, uint32_t *t)
{
    send_check(c, id, *t + 10u);
    *t += 1000u;
    fr_tick(c, 0, 0, *t);
    frame_list l = drain(c);
    CHECK_EQ(l.n, 1);
    CHECK_EQ(l.f[0].type, FR_CTRL_INFO);
    CHECK_EQ(l.f[0].len, FR_CTRL_INFO_SIZE);
    return l.f[0].payload[0];
}

static void test_ctrl_check(void)
{
    fr_core c;
    uint32_t t = 1000u;
    fr_onboard k = fake_onboard();
    memset(&fake, 0, sizeof fake);
    start(&c);
    fr_ctrl_id want = k.id;
    CHECK_EQ(check_verdict(&c, &want, &t), FR_NACK_NO_CONTROLLER);
    fr_set_controller(&c, &k, 8192u);
    CHECK_EQ(check_verdict(&c, &want, &t), 0);
    CHECK(c.ctrl_checked);
    /* the CTRL_INFO names the board's controller */
    send_check(&c, &want, t + 10u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    frame_list l = drain(&c);
    CHECK_EQ(fr_get_u32(l.f[0].payload + 1), 10000u);
    CHECK_EQ(fr_get_u32(l.f[0].payload + 13), 4000u);
    CHECK_EQ(fr_get_u32(l.f[0].payload + 17), 0x12345678u);
    CHECK_EQ(fr_get_u32(l.f[0].payload + 21), 8192u);
    /* each refusal has its reason, and clears the check */
    fr_ctrl_id bad = want;
    bad.period_us = 20000u;
    CHECK_EQ(check_verdict(&c, &bad, &t), FR_NACK_CTRL_PERIOD);
    CHECK(!c.ctrl_checked);
    bad = want;
    bad.theta_cpr = 2048u;
    CHECK_EQ(check_verdict(&c, &bad, &t), FR_NACK_CTRL_RESOLUTION);
    bad = want;
    bad.alpha_cpr = 8192u;
    CHECK_EQ(check_verdict(&c, &bad, &t), FR_NACK_CTRL_RESOLUTION);
    bad = want;
    bad.weights_bytes = 9000u;
    CHECK_EQ(check_verdict(&c, &bad, &t), FR_NACK_CTRL_TOO_BIG);
    bad = want;
    bad.weights_crc32 ^= 1u;
    CHECK_EQ(check_verdict(&c, &bad, &t), FR_NACK_CTRL_WEIGHTS);
    fake.selftest_error = 1e-3f;
    CHECK_EQ(check_verdict(&c, &want, &t), FR_NACK_CTRL_SELFTEST);
    fake.selftest_error = 0.0f;
    /* the board's own controller: larger than its buffer, a period of no whole number of ticks, another resolution */
    fr_set_controller(&c, &k, 3999u);
    CHECK_EQ(check_verdict(&c, &want, &t), FR_NACK_CTRL_TOO_BIG);
    k.id.period_us = 10500u;
    want.period_us = 10500u;
    fr_set_controller(&c, &k, 8192u);
    CHECK_EQ(check_verdict(&c, &want, &t), FR_NACK_CTRL_PERIOD);
    k = fake_onboard();
    want = k.id;
    k.id.theta_cpr = 2048u;
    fr_set_controller(&c, &k, 8192u);
    CHECK_EQ(check_verdict(&c, &want, &t), FR_NACK_CTRL_RESOLUTION);
    /* no session: refused, no CTRL_INFO */
    k = fake_onboard();
    fr_set_controller(&c, &k, 8192u);
    send_u16(&c, FR_HELLO, 1, t + 10u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    drain(&c);
    send_check(&c, &want, t + 10u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    l = drain(&c);
    CHECK_EQ(l.n, 1);
    check_nack(&l.f[0], FR_CTRL_CHECK, FR_NACK_NO_SESSION);
}

/* Enabled with a checked fake controller linked; returns the time of the last tick. */
static uint32_t start_checked(fr_core *c, fr_onboard *k)
{
    memset(&fake, 0, sizeof fake);
    *k = fake_onboard();
    uint32_t t = start_enabled(c, 0);
    fr_set_controller(c, k, 8192u);
    fr_ctrl_id want = k->id;
    CHECK_EQ(check_verdict(c, &want, &t), 0);
    return t;
}

static void send_run(fr_core *c, uint16_t supervision_ms, uint32_t now) { send_u16(c, FR_RUN_CONTROLLER, supervision_ms, now); }

static void test_run_controller(void)
{
    fr_core c;
    fr_onboard k;
    /* refusals: not checked, not enabled, bad supervision timeout; no output change */
    memset(&fake, 0, sizeof fake);
    k = fake_onboard();
    uint32_t t = start_enabled(&c, 300);
    fr_set_controller(&c, &k, 8192u);
    send_run(&c, 200u, t + 10u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, 0, 0, t), 0); /* fr_set_controller cleared the host command */
    frame_list l = drain(&c);
    check_nack(&l.f[0], FR_RUN_CONTROLLER, FR_NACK_CTRL_NOT_CHECKED);
    fr_core d;
    start(&d);
    fr_set_controller(&d, &k, 8192u);
    t = 1000u;
    fr_ctrl_id want = k.id;
    CHECK_EQ(check_verdict(&d, &want, &t), 0);
    send_run(&d, 200u, t + 10u);
    t += 1000u;
    fr_tick(&d, 0, 0, t);
    l = drain(&d);
    check_nack(&l.f[0], FR_RUN_CONTROLLER, FR_NACK_NOT_ENABLED);
    CHECK_EQ(l.f[0].type, FR_NACK);
    CHECK_EQ(fr_source(&d), FR_SOURCE_HOST);
    t = start_checked(&c, &k);
    send_run(&c, 5u, t + 10u);
    send_run(&c, 1001u, t + 20u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    l = drain(&c);
    check_nack(&l.f[0], FR_RUN_CONTROLLER, FR_NACK_BAD_VALUE);
    check_nack(&l.f[1], FR_RUN_CONTROLLER, FR_NACK_BAD_VALUE);
    CHECK_EQ(fr_source(&c), FR_SOURCE_HOST);

    /* running: the controller at every 10th tick from the next, its command clamped as a host's, telemetry each */
    fake.gain = 100;
    send_run(&c, 200u, t + 10u);
    int32_t theta = 0;
    uint32_t clamped0 = c.counters.clamped;
    int telemetry = 0;
    for (int i = 0; i < 100; ++i) {
        t += 1000u;
        theta = i / 10 * 3; /* 3 counts per period */
        send0(&c, FR_POLL, t - 500u); /* the host's heartbeat */
        int16_t out = fr_tick(&c, theta, -theta, t);
        int32_t want_mV = 100 * (i / 10 * 3);
        CHECK_EQ(out, want_mV > CFG.cmd_limit_mV ? CFG.cmd_limit_mV : want_mV);
        l = drain(&c);
        for (size_t j = 0; j < l.n; ++j) {
            if (l.f[j].type != FR_TELEMETRY)
                continue;
            const uint8_t *p = l.f[j].payload;
            CHECK_EQ(i % 10, 0);
            CHECK_EQ(fr_get_u32(p), t);
            CHECK_EQ(fr_i32_from_u32(fr_get_u32(p + 4)), theta);
            CHECK_EQ(fr_i32_from_u32(fr_get_u32(p + 8)), -theta);
            CHECK_EQ(fr_get_i16(p + 12), out);
            CHECK_EQ(fr_get_u16(p + 14), 7);
            CHECK_EQ(p[16], FR_MODE_ENABLED);
            CHECK_EQ(fr_get_u16(p + 18), telemetry);
            CHECK(fr_f32_from_bits(fr_get_u32(p + 20)) == (float)theta);
            CHECK(fr_f32_from_bits(fr_get_u32(p + 24)) == (float)-theta);
            ++telemetry;
        }
    }
    CHECK_EQ(telemetry, 10);
    CHECK_EQ(fake.begins, 1);
    CHECK_EQ(fake.steps, 9);
    CHECK_EQ(c.counters.clamped, clamped0); /* 2700 mV at most: inside the clamp (the next test saturates) */
    CHECK(fr_flags(&c) & FR_FLAG_ON_BOARD);
    /* a host COMMAND is refused while it runs */
    send_cmd(&c, 5000, t + 10u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, theta, 0, t), 2700); /* a control tick (the 101st): telemetry, then the NACK */
    l = drain(&c);
    CHECK_EQ(l.n, 2);
    CHECK_EQ(l.f[0].type, FR_TELEMETRY);
    check_nack(&l.f[1], FR_COMMAND, FR_NACK_CTRL_RUNNING);
    CHECK_EQ(l.f[1].type, FR_NACK);
    CHECK_EQ(fr_commanded_mV(&c), 2700);
    /* so is a CTRL_CHECK (the running controller's check stands) */
    fr_ctrl_id other = k.id;
    other.weights_crc32 ^= 1u;
    send_check(&c, &other, t + 10u);
    t += 1000u;
    fr_tick(&c, theta, 0, t);
    l = drain(&c);
    CHECK_EQ(l.n, 1);
    CHECK_EQ(l.f[0].type, FR_NACK);
    check_nack(&l.f[0], FR_CTRL_CHECK, FR_NACK_CTRL_RUNNING);
    CHECK(c.ctrl_checked);
    CHECK_EQ(fr_source(&c), FR_SOURCE_BOARD);
    /* STOP_CONTROLLER: host commands again, output 0, the watchdog from now */
    send0(&c, FR_STOP_CONTROLLER, t + 10u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, theta, 0, t), 0);
    CHECK_EQ(fr_source(&c), FR_SOURCE_HOST);
    CHECK_EQ(fr_mode(&c), FR_MODE_ENABLED);
    send_cmd(&c, 1234, t + 10u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, theta, 0, t), 1234);
}

static void test_run_controller_clamp(void)
{
    fr_core c;
    fr_onboard k;
    uint32_t t = start_checked(&c, &k);
    fake.offset = 1000000; /* far beyond the clamp */
    send_run(&c, 200u, t + 10u);
    uint32_t clamped0 = c.counters.clamped;
    for (int i = 0; i < 30; ++i) {
        t += 1000u;
        send0(&c, FR_POLL, t - 500u);
        CHECK_EQ(fr_tick(&c, 0, 0, t), CFG.cmd_limit_mV);
    }
    CHECK_EQ(c.counters.clamped - clamped0, 3);
    fake.offset = -1000000;
    for (int i = 0; i < 10; ++i) {
        t += 1000u;
        send0(&c, FR_POLL, t - 500u);
        fr_tick(&c, 0, 0, t);
    }
    CHECK_EQ(fr_applied_mV(&c), -CFG.cmd_limit_mV);
}

/* Host silence while on board: the supervision fault at supervision_ms + one tick, FAULT (the arm still). */
static void test_supervision(void)
{
    fr_core c;
    fr_onboard k;
    uint32_t t = start_checked(&c, &k);
    fake.offset = 500;
    send_run(&c, 200u, t + 10u);
    uint32_t t_last = t + 10u;
    for (int i = 0; i < 40; ++i) { /* a heartbeat every 20 ms keeps it running */
        t += 1000u;
        if (i % 20 == 0) {
            t_last = t - 500u;
            send0(&c, FR_POLL, t_last);
        }
        CHECK_EQ(fr_tick(&c, 0, 0, t), 500);
    }
    uint32_t t_zero = 0;
    for (int i = 0; i < 400 && !t_zero; ++i) {
        t += 1000u;
        if (fr_tick(&c, 0, 0, t) == 0)
            t_zero = t;
    }
    CHECK(t_zero - t_last > 200000u);
    CHECK(t_zero - t_last <= 201000u);
    CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
    CHECK_EQ(fr_faults(&c), FR_FAULT_SUPERVISION);
    CHECK_EQ(fr_source(&c), FR_SOURCE_HOST);
    /* stale frames do not feed it */
    t = start_checked(&c, &k);
    fake.offset = 500;
    send_run(&c, 50u, t + 10u);
    uint16_t old = (uint16_t)(host_seq - 10u);
    t_zero = 0;
    for (int i = 0; i < 100 && !t_zero; ++i) {
        t += 1000u;
        uint8_t buf[FR_MAX_FRAME];
        size_t n = fr_frame_encode(buf, sizeof buf, FR_POLL, old, NULL, 0);
        fr_receive(&c, buf, n, t - 500u);
        if (fr_tick(&c, 0, 0, t) == 0 && i > 0)
            t_zero = t;
    }
    CHECK(t_zero != 0);
    CHECK_EQ(fr_faults(&c), FR_FAULT_SUPERVISION);
    /* a moving arm: the quick stop, then FAULT */
    t = start_checked(&c, &k);
    fake.offset = 2000;
    send_run(&c, 20u, t + 10u);
    int32_t theta = 0;
    int stopping = 0;
    for (int i = 0; i < 200; ++i) {
        t += 1000u;
        int16_t out = fr_tick(&c, theta, 0, t);
        if (fr_mode(&c) == FR_MODE_STOPPING) {
            ++stopping;
            CHECK(out <= 0); /* braking against the forward motion */
        }
        theta += fr_mode(&c) == FR_MODE_STOPPING ? (stopping < 5 ? 1 : 0) : 2;
    }
    CHECK(stopping > 0);
    CHECK_EQ(fr_mode(&c), FR_MODE_FAULT);
    CHECK(fr_faults(&c) & FR_FAULT_SUPERVISION);
}

/* The safety checks still apply on board: the arm limit trips, DISABLE and HELLO stop the loop. */
static void test_onboard_safety(void)
{
    fr_core c;
    fr_onboard k;
    uint32_t t = start_checked(&c, &k);
    fake.offset = 3000;
    send_run(&c, 200u, t + 10u);
    int32_t theta = 0;
    for (int i = 0; i < 3000 && fr_mode(&c) == FR_MODE_ENABLED; ++i) {
        t += 1000u;
        send0(&c, FR_POLL, t - 500u);
        fr_tick(&c, theta, 0, t);
        theta += 1;
    }
    CHECK(fr_faults(&c) & FR_FAULT_ARM_LIMIT);
    CHECK(theta < CFG.arm_limit_counts);
    CHECK_EQ(fr_source(&c), FR_SOURCE_HOST);
    /* DISABLE: disabled (the arm still), the controller no longer runs */
    t = start_checked(&c, &k);
    fake.offset = 100;
    send_run(&c, 200u, t + 10u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, 0, 0, t), 100);
    send0(&c, FR_DISABLE, t + 10u);
    int steps = fake.steps + fake.begins;
    for (int i = 0; i < 30; ++i) {
        t += 1000u;
        CHECK_EQ(fr_tick(&c, 0, 0, t), 0);
    }
    CHECK_EQ(fake.steps + fake.begins, steps);
    CHECK_EQ(fr_mode(&c), FR_MODE_DISABLED);
    CHECK_EQ(fr_source(&c), FR_SOURCE_HOST);
    /* RUN after a re-ENABLE needs no new check, a new session does */
    send0(&c, FR_ENABLE, t + 10u);
    send_run(&c, 200u, t + 20u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, 0, 0, t), 100);
    send_u16(&c, FR_HELLO, FR_PROTOCOL_VERSION, t + 10u);
    send0(&c, FR_ENABLE, t + 20u);
    send_run(&c, 200u, t + 30u);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, 0, 0, t), 0);
    frame_list l = drain(&c);
    check_nack(&l.f[l.n - 1], FR_RUN_CONTROLLER, FR_NACK_CTRL_NOT_CHECKED);
}

/* ----------------------------------------------------------------- loading a controller (fr_mlp.c) */
/* check_nack, expanded in the test (a failure names the test). */
#define CHECK_NACK(f, refused, reason)          \
    do {                                        \
        CHECK_EQ((f).type, FR_NACK);            \
        CHECK_EQ((f).payload[0], (refused));    \
        CHECK_EQ((f).payload[1], (reason));     \
    } while (0)

static void put_f64(uint8_t *p, double v) { memcpy(p, &v, sizeof v); }
static void put_f32(uint8_t *p, float v) { memcpy(p, &v, sizeof v); }

/* A controller blob (PROTOCOL.md, "The controller blob") of a 6-3-1 MLP whose weights are all 0 and whose
 * output bias is b1: its action is tanh(b1) whatever it observes. expected: its self-test action. */
#define TEST_BLOB_BYTES 392u
static uint32_t test_blob(uint8_t *b, uint32_t period_us, uint32_t cpr, float b1, float expected)
{
    memset(b, 0, TEST_BLOB_BYTES);
    memcpy(b, "FRC1", 4);
    fr_put_u32(b + 4, TEST_BLOB_BYTES);
    put_f32(b + 8, 1.0f);
    fr_put_u32(b + 12, period_us);
    fr_put_u32(b + 16, cpr);
    fr_put_u32(b + 20, cpr);
    memcpy(b + 24, "Furuta-v0", 9);
    b[56] = 0; /* trig */
    b[57] = 0;
    b[58] = 1;
    b[59] = 6;
    b[60] = 2;
    b[61] = 0;
    b[62] = 1;
    const double d[16] = {0.01, 100.0, 1.5339807878856412e-3, 1.5339807878856412e-3, 0.5, 0.0, 0.0, 0.0,
                          0.5, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, -3.141592653589793};
    for (int i = 0; i < 16; ++i)
        put_f64(b + 64 + 8 * i, d[i]);
    put_f64(b + 192, 10.0); /* V_cmd_max */
    put_f64(b + 200, 10.0);
    put_f32(b + 208, -1.0f);
    put_f32(b + 212, 1.0f);
    fr_put_u16(b + 248, 6); /* layer 0: 6 -> 3 relu */
    fr_put_u16(b + 250, 3);
    b[252] = 1;
    fr_put_u16(b + 256, 3); /* layer 1: 3 -> 1 tanh */
    fr_put_u16(b + 258, 1);
    b[260] = 2;
    put_f32(b + 264 + 24, expected); /* self-test: obs 0 (6 floats), then the expected action */
    put_f32(b + 392 - 4, b1);        /* the last float: layer 1's bias */
    return fr_crc32(b, TEST_BLOB_BYTES);
}

/* One request, one tick; the single reply. */
static frame_copy request(fr_core *c, uint8_t type, const uint8_t *p, uint8_t len, uint32_t *t)
{
    send(c, type, p, len, *t + 10u);
    *t += 1000u;
    fr_tick(c, 0, 0, *t);
    frame_list l = drain(c);
    CHECK_EQ(l.n, 1);
    return l.f[0];
}

static frame_copy send_begin(fr_core *c, uint32_t n, uint32_t *t)
{
    uint8_t p[4];
    fr_put_u32(p, n);
    return request(c, FR_CTRL_LOAD_BEGIN, p, 4, t);
}

static frame_copy send_chunk(fr_core *c, const uint8_t *blob, uint32_t n, uint32_t off, uint32_t *t)
{
    uint8_t p[FR_CTRL_LOAD_CHUNK_SIZE];
    memset(p, 0, sizeof p);
    fr_put_u32(p, off);
    for (uint32_t i = 0; i < FR_CHUNK_DATA && off + i < n; ++i)
        p[4 + i] = blob[off + i];
    return request(c, FR_CTRL_LOAD_CHUNK, p, FR_CTRL_LOAD_CHUNK_SIZE, t);
}

static frame_copy send_end(fr_core *c, uint32_t crc, uint32_t *t)
{
    uint8_t p[4];
    fr_put_u32(p, crc);
    return request(c, FR_CTRL_LOAD_END, p, 4, t);
}

/* BEGIN, every chunk in order (each ACKed with the bytes received), END: the END's reply. */
static frame_copy load_blob(fr_core *c, const uint8_t *blob, uint32_t n, uint32_t crc, uint32_t *t)
{
    frame_copy r = send_begin(c, n, t);
    CHECK_EQ(r.type, FR_CTRL_LOAD_ACK);
    for (uint32_t off = 0; off < n; off += FR_CHUNK_DATA) {
        r = send_chunk(c, blob, n, off, t);
        CHECK_EQ(r.type, FR_CTRL_LOAD_ACK);
        CHECK_EQ(fr_get_u32(r.payload), off + FR_CHUNK_DATA < n ? off + FR_CHUNK_DATA : n);
        CHECK_EQ(fr_get_u32(r.payload + 4), n);
    }
    return send_end(c, crc, t);
}

static void test_ctrl_load(void)
{
    static uint8_t blob[TEST_BLOB_BYTES];
    fr_core c;
    uint32_t t = 1000u;
    /* tanh(0.5) through the action space's rescaling low + (a + 1) (high - low) / 2 in float, [-1, 1] */
    const float a = -1.0f + 0.5f * ((float)0.46211715726000974 + 1.0f) * 2.0f;
    uint32_t crc = test_blob(blob, 10000u, CFG.theta_cpr, 0.5f, a);
    start(&c);
    /* no loader: refused */
    frame_copy r = send_begin(&c, TEST_BLOB_BYTES, &t);
    CHECK_NACK(r, FR_CTRL_LOAD_BEGIN, FR_NACK_NO_CONTROLLER);
    fr_set_loader(&c, fr_mlp_loader(4096u, 10000u, NULL));
    /* larger than the buffer, chunk or END with no load, END before the last byte, a bad CRC */
    r = send_begin(&c, 4097u, &t);
    CHECK_NACK(r, FR_CTRL_LOAD_BEGIN, FR_NACK_CTRL_TOO_BIG);
    r = send_chunk(&c, blob, TEST_BLOB_BYTES, 0u, &t);
    CHECK_NACK(r, FR_CTRL_LOAD_CHUNK, FR_NACK_CTRL_LOAD_ORDER);
    r = send_end(&c, crc, &t);
    CHECK_NACK(r, FR_CTRL_LOAD_END, FR_NACK_CTRL_LOAD_ORDER);
    r = send_begin(&c, TEST_BLOB_BYTES, &t);
    CHECK_EQ(r.type, FR_CTRL_LOAD_ACK);
    CHECK_EQ(fr_get_u32(r.payload), 0u);
    r = send_chunk(&c, blob, TEST_BLOB_BYTES, 80u, &t); /* ahead of the bytes received: not written */
    CHECK_EQ(fr_get_u32(r.payload), 0u);
    r = send_chunk(&c, blob, TEST_BLOB_BYTES, 0u, &t);
    CHECK_EQ(fr_get_u32(r.payload), 40u);
    r = send_chunk(&c, blob, TEST_BLOB_BYTES, 0u, &t); /* resent: the same bytes again */
    CHECK_EQ(fr_get_u32(r.payload), 40u);
    r = send_chunk(&c, blob, TEST_BLOB_BYTES, 400u, &t); /* past the blob */
    CHECK_NACK(r, FR_CTRL_LOAD_CHUNK, FR_NACK_CTRL_LOAD_ORDER);
    r = send_end(&c, crc, &t);
    CHECK_NACK(r, FR_CTRL_LOAD_END, FR_NACK_CTRL_LOAD_ORDER);
    r = load_blob(&c, blob, TEST_BLOB_BYTES, crc ^ 1u, &t);
    CHECK_EQ(r.type, FR_CTRL_INFO);
    CHECK_EQ(r.payload[0], FR_NACK_CTRL_CRC);
    /* the good blob: CTRL_INFO names it, its self-test passed; CTRL_CHECK with its identity passes */
    r = load_blob(&c, blob, TEST_BLOB_BYTES, crc, &t);
    CHECK_EQ(r.type, FR_CTRL_INFO);
    CHECK_EQ(r.payload[0], 0);
    CHECK_EQ(fr_get_u32(r.payload + 1), 10000u);
    CHECK_EQ(fr_get_u32(r.payload + 5), CFG.theta_cpr);
    CHECK_EQ(fr_get_u32(r.payload + 13), TEST_BLOB_BYTES);
    CHECK_EQ(fr_get_u32(r.payload + 17), crc);
    CHECK_EQ(fr_get_u32(r.payload + 21), 4096u);
    CHECK(fr_f32_from_bits(fr_get_u32(r.payload + 25)) == 0.0f);
    fr_ctrl_id id = {10000u, CFG.theta_cpr, CFG.alpha_cpr, TEST_BLOB_BYTES, crc};
    CHECK_EQ(check_verdict(&c, &id, &t), 0);
    /* refusals by name at END: another period, another resolution, not a blob, a failing self-test */
    uint8_t verdicts[5];
    crc = test_blob(blob, 20000u, CFG.theta_cpr, 0.5f, a);
    verdicts[0] = load_blob(&c, blob, TEST_BLOB_BYTES, crc, &t).payload[0];
    CHECK_EQ(check_verdict(&c, &id, &t), FR_NACK_NO_CONTROLLER); /* a failed load leaves no controller */
    crc = test_blob(blob, 10000u, 2048u, 0.5f, a);
    verdicts[1] = load_blob(&c, blob, TEST_BLOB_BYTES, crc, &t).payload[0];
    test_blob(blob, 10000u, CFG.theta_cpr, 0.5f, a);
    blob[0] = 'X';
    verdicts[2] = load_blob(&c, blob, TEST_BLOB_BYTES, fr_crc32(blob, TEST_BLOB_BYTES), &t).payload[0];
    crc = test_blob(blob, 10000u, CFG.theta_cpr, 0.5f, a + 1e-4f);
    verdicts[3] = load_blob(&c, blob, TEST_BLOB_BYTES, crc, &t).payload[0];
    crc = test_blob(blob, 10000u, CFG.theta_cpr, 0.5f, a);
    verdicts[4] = load_blob(&c, blob, TEST_BLOB_BYTES, crc, &t).payload[0];
    CHECK_EQ(verdicts[0], FR_NACK_CTRL_PERIOD);
    CHECK_EQ(verdicts[1], FR_NACK_CTRL_RESOLUTION);
    CHECK_EQ(verdicts[2], FR_NACK_CTRL_FORMAT);
    CHECK_EQ(verdicts[3], FR_NACK_CTRL_SELFTEST);
    CHECK_EQ(verdicts[4], 0);
}

/* The loaded controller runs on board: its command is tanh(0.5) V_cmd_max; loads are refused while
 * enabled and while it runs. */
static void test_ctrl_load_run(void)
{
    static uint8_t blob[TEST_BLOB_BYTES];
    fr_core c;
    const float a = -1.0f + 0.5f * ((float)0.46211715726000974 + 1.0f) * 2.0f;
    uint32_t crc = test_blob(blob, 10000u, CFG.theta_cpr, 0.5f, a);
    uint32_t t = start_enabled(&c, 0);
    fr_set_loader(&c, fr_mlp_loader(4096u, 10000u, NULL));
    frame_copy r = send_begin(&c, TEST_BLOB_BYTES, &t);
    CHECK_NACK(r, FR_CTRL_LOAD_BEGIN, FR_NACK_NOT_WHILE_ENABLED);
    send0(&c, FR_DISABLE, t + 10u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    drain(&c);
    r = load_blob(&c, blob, TEST_BLOB_BYTES, crc, &t);
    CHECK_EQ(r.payload[0], 0);
    fr_ctrl_id id = {10000u, CFG.theta_cpr, CFG.alpha_cpr, TEST_BLOB_BYTES, crc};
    send0(&c, FR_ENABLE, t + 10u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    drain(&c);
    CHECK_EQ(check_verdict(&c, &id, &t), 0);
    send_run(&c, 100u, t + 10u);
    t += 1000u;
    fr_tick(&c, 0, 0, t);
    CHECK_EQ(fr_source(&c), FR_SOURCE_BOARD);
    t += 1000u;
    CHECK_EQ(fr_tick(&c, 0, 0, t), 4621); /* round(0.46211717 * 10 V * 1000) */
    drain(&c);
    r = send_begin(&c, TEST_BLOB_BYTES, &t);
    CHECK_NACK(r, FR_CTRL_LOAD_BEGIN, FR_NACK_CTRL_RUNNING);
    CHECK_EQ(fr_source(&c), FR_SOURCE_BOARD);
}

int main(void)
{
    test_crc_vectors();
    test_frame_vectors();
    test_stream_vectors();
    test_init_and_config();
    test_session();
    test_command_and_clamp();
    test_watchdog();
    test_arm_limit();
    test_quick_stop_at_the_limit();
    test_quick_stop_paths();
    test_overspeed();
    test_encoder_plausibility();
    test_zero_and_homing();
    test_polarity_check();
    test_replay();
    test_fuzz();
    test_tx_overflow();
    test_app_loop();
    test_ctrl_check();
    test_run_controller();
    test_run_controller_clamp();
    test_supervision();
    test_onboard_safety();
    test_ctrl_load();
    test_ctrl_load_run();
    printf("%d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
