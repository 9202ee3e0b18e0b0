/* Fuzz harness of the firmware core: a random host session whose frames are mutated on the wire.
 *
 *   cc -std=c11 -O2 -DFR_FUZZ_HOOK -Icore -Itests core/fr_frame.c core/fr_core.c tests/fuzz_core.c -o fuzz_core
 *   ./fuzz_core EVENTS SEED        # prints one JSON line; exit 1 if the oracle saw a violation
 *
 * The generator writes a stream of host frames (every type, random valid payloads, one SEQ counter) and
 * keeps each frame's bytes in a ledger by SEQ. Most frames go out intact; the others are mutated: 1..8
 * flipped bits, a burst of random bytes, a cut, inserted random bytes, a splice of two frames, or pure
 * line noise. The oracle is independent of the core: every frame the core acts on (the FR_FUZZ_HOOK in
 * on_frame, called for frames past the CRC and the replay check; a protocol v1 HELLO, which changes
 * nothing but is answered in v1 framing, is counted apart) must be byte for byte a frame the
 * generator wrote with that SEQ; any other is an unintended frame acted on (counted, and separately if
 * it was an ENABLE). After every tick the safety invariants are checked: the output within the clamp,
 * 0 outside ENABLED and STOPPING, within +-brake_mV in STOPPING, ENABLED only in a session and homed.
 * A simulated arm (counts from the output, a first-order speed) lets the polarity check pass. A linked
 * on-board controller returns random commands (most of them far beyond the clamp); the session checks
 * it (CTRL_CHECK, usually with its true identity) and starts and stops it; on board is checked to hold
 * only in ENABLED after a passing check, with the clamp as for host commands.
 * In the second half of the events, controllers are also loaded over the wire (CTRL_LOAD_BEGIN / _CHUNK / _END) into a 256-byte buffer: the
 * generator sends the chunks of one intended 200-byte blob (mostly from where the board's ACKs say the
 * load has got to, as a host does; some out of order, some resent), BEGINs of other sizes (some beyond the buffer) and ENDs with its CRC-32 (some flipped). The
 * oracle keeps its own copy of that blob: whenever the loaded controller is the board's, the buffer must
 * hold exactly it (size and bytes, compared byte for byte, not by CRC), and the board's controller never
 * changes while the rig stays ENABLED or STOPPING (loads are refused then).
 *
 * Built with -DFR_CRC_CHECK_MASK=0xFFu (or 0xFFFFu) the parser compares only 8 (16) of the CRC's bits:
 * the same harness then finds unintended frames acted on, which shows it can (the power check in ci.sh
 * and tests/test_firmware.py); each further bit of the check halves their rate.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fr_core.h"
#include "fr_frame.h"

#ifndef FR_CRC_CHECK_MASK
#define FR_CRC_CHECK_MASK 0xFFFFFFFFu
#endif

static uint64_t rng_s = 88172645463325252ull;
static uint32_t rnd(void) /* xorshift64* */
{
    rng_s ^= rng_s >> 12;
    rng_s ^= rng_s << 25;
    rng_s ^= rng_s >> 27;
    return (uint32_t)((rng_s * 2685821657736338717ull) >> 32);
}
static uint32_t below(uint32_t n) { return rnd() % n; }

typedef struct {
    uint8_t used, type, len;
    uint8_t payload[FR_MAX_PAYLOAD];
} ledger_entry;
static ledger_entry ledger[65536];

static unsigned long long acted, unintended, unintended_enables, violations;

void fr_fuzz_frame_hook(const fr_frame *f);
void fr_fuzz_frame_hook(const fr_frame *f)
{
    ++acted;
    const ledger_entry *e = &ledger[f->seq];
    if (!e->used || e->type != f->type || e->len != f->len || (f->len && memcmp(e->payload, f->payload, f->len) != 0)) {
        ++unintended;
        if (f->type == FR_ENABLE)
            ++unintended_enables;
    }
}

static int32_t fuzz_cmd(void *s, int32_t theta, int32_t alpha, int16_t lim, float *obs)
{
    (void)s, (void)theta, (void)alpha, (void)lim;
    obs[0] = 1.0f;
    return (int32_t)below(80001u) - 40000;
}
static float fuzz_selftest(void) { return below(16) ? 0.0f : 1.0f; }

static const fr_onboard FUZZ_CTRL = {{10000u, 4096u, 4096u, 180u, 0xC0FFEE11u}, 1, NULL, fuzz_cmd, fuzz_cmd,
                                     fuzz_selftest, NULL};

/* The loaded controller: any blob whose first bytes are "FZ" (the install of a real loader parses the blob). */
#define FUZZ_BLOB 200u
#define FUZZ_BUFFER 256u
static uint8_t fuzz_buffer[FUZZ_BUFFER];
static uint8_t intended_blob[FUZZ_BLOB];
static uint32_t intended_crc;
static fr_onboard fuzz_loaded = {{10000u, 4096u, 4096u, 0u, 0u}, 1, NULL, fuzz_cmd, fuzz_cmd, fuzz_selftest, NULL};
static const fr_onboard *fuzz_install(uint32_t n, uint32_t crc)
{
    if (n < 2u || fuzz_buffer[0] != 'F' || fuzz_buffer[1] != 'Z')
        return NULL;
    fuzz_loaded.id.weights_bytes = n;
    fuzz_loaded.id.weights_crc32 = crc;
    return &fuzz_loaded;
}
static const fr_loader FUZZ_LOADER = {fuzz_buffer, FUZZ_BUFFER, 10000u, fuzz_install};

/* zlib's CRC-32, bit by bit (the harness's own, not the firmware's nibble table). */
static uint32_t oracle_crc32(const uint8_t *d, size_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        crc ^= d[i];
        for (int b = 0; b < 8; ++b)
            crc = (crc & 1u) ? (crc >> 1) ^ 0xEDB88320u : crc >> 1;
    }
    return ~crc;
}

static int loads_on; /* the second half of the events: BEGINs (the first keeps the linked controller) */

static const fr_config CFG = {4096u, 4096u, 10000, 2560, 50u, 1000u, 10000, 5585, 1304, 326,
                              3802u, 13038, 65190, 3000, 100u, 2500, 17u, 300u};

/* One intended host frame with SEQ seq into out; returns its size and records it in the ledger. */
static size_t make_frame(uint8_t *out, uint16_t seq, const fr_core *c)
{
    static const uint8_t types[] = {FR_HELLO, FR_ENABLE, FR_DISABLE, FR_COMMAND, FR_COMMAND, FR_COMMAND,
                                    FR_COMMAND, FR_ZERO, FR_SET_WATCHDOG, FR_CLEAR_FAULT, FR_POLL, FR_POLL,
                                    FR_CTRL_CHECK, FR_RUN_CONTROLLER, FR_RUN_CONTROLLER, FR_STOP_CONTROLLER,
                                    FR_CTRL_LOAD_BEGIN, FR_CTRL_LOAD_CHUNK, FR_CTRL_LOAD_CHUNK, FR_CTRL_LOAD_CHUNK,
                                    FR_CTRL_LOAD_CHUNK, FR_CTRL_LOAD_END};
    uint8_t type = types[below(sizeof types)], p[FR_MAX_PAYLOAD];
    if (type == FR_CTRL_LOAD_BEGIN && (!loads_on || below(8))) /* a BEGIN forgets the board's controller */
        type = FR_CTRL_LOAD_CHUNK;
    uint8_t len = (uint8_t)fr_payload_size(type, FR_ACCEPT_HOST);
    if (type == FR_HELLO)
        fr_put_u16(p, below(8) ? FR_PROTOCOL_VERSION : (uint16_t)below(4));
    else if (type == FR_COMMAND)
        fr_put_u16(p, (uint16_t)(below(4) ? (int)below(8001) - 4000 : (int)below(65536)));
    else if (type == FR_SET_WATCHDOG)
        fr_put_u16(p, (uint16_t)(5 + below(120)));
    else if (type == FR_RUN_CONTROLLER)
        fr_put_u16(p, (uint16_t)(5 + below(1100)));
    else if (type == FR_CTRL_CHECK) {
        fr_ctrl_id id = FUZZ_CTRL.id; /* the one the board holds, as its CTRL_INFO told the host */
        if (c->ctrl == &fuzz_loaded || (c->ctrl == NULL && below(2))) {
            id.weights_bytes = FUZZ_BLOB;
            id.weights_crc32 = intended_crc;
        }
        if (!below(4))
            ((uint32_t *)&id)[below(5)] ^= 1u << below(32); /* another controller */
        fr_pack_ctrl_id(p, &id);
    } else if (type == FR_CTRL_LOAD_BEGIN) {
        fr_put_u32(p, below(4) ? FUZZ_BLOB : 1u + below(2u * FUZZ_BUFFER));
    } else if (type == FR_CTRL_LOAD_CHUNK) { /* the intended blob's bytes: mostly where the last ACK says */
        uint32_t acked = c->load_received - c->load_received % FR_CHUNK_DATA;
        uint32_t off = below(4) ? acked : FR_CHUNK_DATA * below(FUZZ_BLOB / FR_CHUNK_DATA + 1u);
        memset(p, 0, FR_CTRL_LOAD_CHUNK_SIZE);
        fr_put_u32(p, off);
        for (uint32_t i = 0; i < FR_CHUNK_DATA && off + i < FUZZ_BLOB; ++i)
            p[4 + i] = intended_blob[off + i];
    } else if (type == FR_CTRL_LOAD_END) {
        fr_put_u32(p, below(4) ? intended_crc : intended_crc ^ (1u << below(32)));
    }
    ledger_entry *e = &ledger[seq];
    e->used = 1;
    e->type = type;
    e->len = len;
    memcpy(e->payload, p, len);
    return fr_frame_encode(out, FR_MAX_FRAME, type, seq, p, len);
}

int main(int argc, char **argv)
{
    unsigned long long events = argc > 1 ? strtoull(argv[1], NULL, 10) : 100000ull;
    rng_s ^= argc > 2 ? strtoull(argv[2], NULL, 10) * 0x9E3779B97F4A7C15ull : 0ull;
    static fr_core c;
    if (fr_init(&c, &CFG) != FR_OK)
        return 2;
    fr_set_controller(&c, &FUZZ_CTRL, 1u << 17);
    fr_set_loader(&c, &FUZZ_LOADER);
    intended_blob[0] = 'F';
    intended_blob[1] = 'Z';
    for (uint32_t i = 2; i < FUZZ_BLOB; ++i)
        intended_blob[i] = (uint8_t)(i * 7u + 3u);
    intended_crc = oracle_crc32(intended_blob, FUZZ_BLOB);
    const fr_onboard *prev_ctrl = c.ctrl;
    uint8_t prev_mode = fr_mode(&c);
    unsigned long long loads = 0;
    uint8_t buf[4 * FR_MAX_FRAME], other[FR_MAX_FRAME], tx[1024];
    uint16_t seq = 0;
    uint32_t t = 0;
    double pos = 0.0, vel = 0.0; /* the simulated arm [counts], [counts/s] */
    unsigned long long mutated = 0, on_board_ticks = 0;
    for (unsigned long long k = 0; k < events; ++k) {
        loads_on = k >= events / 2u;
        size_t n = make_frame(buf, seq++, &c);
        uint32_t kind = below(16);
        if (kind >= 8) { /* intact */
        } else if (kind == 0) { /* 1..8 flipped bits anywhere after SYNC */
            for (uint32_t b = 1u + below(8); b; --b)
                buf[2u + below((uint32_t)n - 2u)] ^= (uint8_t)(1u << below(8));
        } else if (kind == 1) { /* a burst of random bytes */
            size_t at = 2u + below((uint32_t)n - 2u), m = 1u + below(8);
            for (size_t i = at; i < at + m && i < n; ++i)
                buf[i] = (uint8_t)rnd();
        } else if (kind == 2) { /* cut */
            n = 1u + below((uint32_t)n - 1u);
        } else if (kind == 3) { /* random bytes inserted */
            size_t at = 2u + below((uint32_t)n - 2u), m = 1u + below(8);
            memmove(buf + at + m, buf + at, n - at);
            for (size_t i = at; i < at + m; ++i)
                buf[i] = (uint8_t)rnd();
            n += m;
        } else if (kind == 4) { /* the head of this frame, the tail of another (intended) one */
            size_t m = make_frame(other, seq++, &c), cut = 3u + below((uint32_t)n - 3u), from = below((uint32_t)m);
            memcpy(buf + cut, other + from, m - from);
            n = cut + m - from;
        } else if (kind == 5) { /* line noise, sometimes behind a SYNC */
            n = 1u + below(2u * FR_MAX_FRAME);
            for (size_t i = 0; i < n; ++i)
                buf[i] = (uint8_t)rnd();
            if (below(2)) {
                buf[0] = FR_SYNC0;
                if (n > 1)
                    buf[1] = FR_SYNC1;
            }
        } else { /* one byte replaced */
            buf[2u + below((uint32_t)n - 2u)] = (uint8_t)rnd();
        }
        mutated += kind < 8;
        fr_receive(&c, buf, n, t + 10u);
        for (uint32_t ticks = 1u + below(3); ticks; --ticks) {
            t += CFG.tick_us;
            int16_t out = fr_tick(&c, (int32_t)pos, 0, t);
            vel += (2.0 * (double)out - 0.02 * vel) * 1e-3 * 10.0; /* ~20000 counts/s^2 at full scale */
            if (vel > 12000.0)
                vel = 12000.0;
            if (vel < -12000.0)
                vel = -12000.0;
            pos += vel * 1e-3;
            if (pos > 2000.0 || pos < -2000.0) { /* an operator puts the arm back by hand */
                pos = 0.0;
                vel = 0.0;
                fr_encoder_resync(&c);
            }
            uint8_t mode = fr_mode(&c), flags = fr_flags(&c);
            int bad = out != fr_applied_mV(&c) || out > CFG.cmd_limit_mV || out < -CFG.cmd_limit_mV
                      || (out != 0 && mode != FR_MODE_ENABLED && mode != FR_MODE_STOPPING)
                      || (mode == FR_MODE_STOPPING && (out > CFG.brake_mV || out < -CFG.brake_mV))
                      || (mode == FR_MODE_ENABLED && !((flags & FR_FLAG_SESSION) && (flags & FR_FLAG_HOMED)))
                      || fr_output_enabled(&c) != (mode == FR_MODE_ENABLED || mode == FR_MODE_STOPPING)
                      || ((flags & FR_FLAG_ON_BOARD) && !(mode == FR_MODE_ENABLED && c.ctrl_checked && c.session));
            /* the loaded controller is the intended blob, byte for byte; no controller change while enabled */
            if (c.ctrl == &fuzz_loaded)
                bad |= c.load_total != FUZZ_BLOB || memcmp(fuzz_buffer, intended_blob, FUZZ_BLOB) != 0
                       || fuzz_loaded.id.weights_crc32 != intended_crc;
            int out_on = prev_mode == FR_MODE_ENABLED || prev_mode == FR_MODE_STOPPING;
            bad |= out_on && (mode == FR_MODE_ENABLED || mode == FR_MODE_STOPPING) && c.ctrl != prev_ctrl;
            loads += c.ctrl == &fuzz_loaded && prev_ctrl != &fuzz_loaded;
            prev_ctrl = c.ctrl;
            prev_mode = mode;
            on_board_ticks += (flags & FR_FLAG_ON_BOARD) != 0;
            violations += (unsigned long long)bad;
            while (fr_transmit(&c, tx, sizeof tx) == sizeof tx) {
            }
        }
    }
    fr_counters k;
    fr_get_counters(&c, &k);
    printf("{\"events\": %llu, \"mutated\": %llu, \"acted\": %llu, \"crc_errors\": %lu, \"bad_frames\": %lu, "
           "\"unintended_acted\": %llu, \"unintended_enables\": %llu, \"invariant_violations\": %llu, "
           "\"quick_stops\": %lu, \"v1_hellos\": %lu, \"on_board_ticks\": %llu, \"ctrl_ticks\": %lu, "
           "\"loads\": %llu, \"crc_mask\": \"0x%08lx\"}\n",
           events, mutated, acted, (unsigned long)k.crc_errors, (unsigned long)k.bad_frames, unintended,
           unintended_enables, violations, (unsigned long)k.quick_stops, (unsigned long)k.v1_hellos, on_board_ticks,
           (unsigned long)k.ctrl_ticks, loads, (unsigned long)FR_CRC_CHECK_MASK);
    return (unintended || violations) ? 1 : 0;
}
