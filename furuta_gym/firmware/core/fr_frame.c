/* furuta-gym rig wire protocol v2: framing, CRC-32C and payload packing. */
#include "fr_frame.h"

#include <string.h>

int fr_payload_size(uint8_t type, unsigned accept)
{
    if (accept & FR_ACCEPT_HOST) {
        switch (type) {
        case FR_HELLO: return (int)FR_HELLO_SIZE;
        case FR_COMMAND: return (int)FR_COMMAND_SIZE;
        case FR_SET_WATCHDOG: return (int)FR_SET_WATCHDOG_SIZE;
        case FR_CTRL_CHECK: return (int)FR_CTRL_CHECK_SIZE;
        case FR_RUN_CONTROLLER: return (int)FR_RUN_CONTROLLER_SIZE;
        case FR_CTRL_LOAD_BEGIN: return (int)FR_CTRL_LOAD_BEGIN_SIZE;
        case FR_CTRL_LOAD_CHUNK: return (int)FR_CTRL_LOAD_CHUNK_SIZE;
        case FR_CTRL_LOAD_END: return (int)FR_CTRL_LOAD_END_SIZE;
        case FR_STOP_CONTROLLER:
        case FR_ENABLE:
        case FR_DISABLE:
        case FR_ZERO:
        case FR_CLEAR_FAULT:
        case FR_POLL: return 0;
        default: break;
        }
    }
    if (accept & FR_ACCEPT_RIG) {
        switch (type) {
        case FR_HELLO_REPLY: return (int)FR_HELLO_REPLY_SIZE;
        case FR_STATE: return (int)FR_STATE_SIZE;
        case FR_FAULT: return (int)FR_FAULT_SIZE;
        case FR_NACK: return (int)FR_NACK_SIZE;
        case FR_CTRL_INFO: return (int)FR_CTRL_INFO_SIZE;
        case FR_TELEMETRY: return (int)FR_TELEMETRY_SIZE;
        case FR_CTRL_LOAD_ACK: return (int)FR_CTRL_LOAD_ACK_SIZE;
        default: break;
        }
    }
    return -1;
}

/* CRC-32C, reflected, one nibble at a time (a 64-byte table: small on a board, fast enough on the host). */
static const uint32_t CRC32C_NIBBLE[16] = {
    0x00000000u, 0x105EC76Fu, 0x20BD8EDEu, 0x30E349B1u, 0x417B1DBCu, 0x5125DAD3u, 0x61C69362u, 0x7198540Du,
    0x82F63B78u, 0x92A8FC17u, 0xA24BB5A6u, 0xB21572C9u, 0xC38D26C4u, 0xD3D3E1ABu, 0xE330A81Au, 0xF36E6F75u};

uint32_t fr_crc32c(const uint8_t *data, size_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        crc ^= data[i];
        crc = (crc >> 4) ^ CRC32C_NIBBLE[crc & 0x0Fu];
        crc = (crc >> 4) ^ CRC32C_NIBBLE[crc & 0x0Fu];
    }
    return crc ^ 0xFFFFFFFFu;
}

/* CRC-32 (zlib's), reflected, one nibble at a time. */
static const uint32_t CRC32_NIBBLE[16] = {
    0x00000000u, 0x1DB71064u, 0x3B6E20C8u, 0x26D930ACu, 0x76DC4190u, 0x6B6B51F4u, 0x4DB26158u, 0x5005713Cu,
    0xEDB88320u, 0xF00F9344u, 0xD6D6A3E8u, 0xCB61B38Cu, 0x9B64C2B0u, 0x86D3D2D4u, 0xA00AE278u, 0xBDBDF21Cu};

uint32_t fr_crc32(const uint8_t *data, size_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        crc ^= data[i];
        crc = (crc >> 4) ^ CRC32_NIBBLE[crc & 0x0Fu];
        crc = (crc >> 4) ^ CRC32_NIBBLE[crc & 0x0Fu];
    }
    return crc ^ 0xFFFFFFFFu;
}

uint16_t fr_crc16(const uint8_t *data, size_t n)
{
    uint32_t crc = 0xFFFFu;
    for (size_t i = 0; i < n; ++i) {
        crc ^= (uint32_t)data[i] << 8;
        for (int b = 0; b < 8; ++b)
            crc = (crc & 0x8000u) ? ((crc << 1) ^ 0x1021u) & 0xFFFFu : (crc << 1) & 0xFFFFu;
    }
    return (uint16_t)crc;
}

void fr_v1_nack_encode(uint8_t out[FR_V1_NACK_FRAME], uint16_t seq, uint8_t refused_type, uint8_t reason)
{
    out[0] = FR_SYNC0;
    out[1] = FR_SYNC1;
    out[2] = 2u;
    out[3] = FR_NACK;
    fr_put_u16(out + 4, seq);
    out[6] = refused_type;
    out[7] = reason;
    fr_put_u16(out + 8, fr_crc16(out + 2, 6u));
}

void fr_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

void fr_put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; ++i)
        p[i] = (uint8_t)((v >> (8 * i)) & 0xFFu);
}

uint16_t fr_get_u16(const uint8_t *p) { return (uint16_t)((uint32_t)p[0] | ((uint32_t)p[1] << 8)); }

uint32_t fr_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

int32_t fr_i32_from_u32(uint32_t u)
{
    return u <= (uint32_t)INT32_MAX ? (int32_t)u : -(int32_t)(~u) - 1;
}

int16_t fr_i16_from_u16(uint16_t u)
{
    return u <= (uint16_t)INT16_MAX ? (int16_t)u : (int16_t)(-(int16_t)(uint16_t)~u - 1);
}

int16_t fr_get_i16(const uint8_t *p) { return fr_i16_from_u16(fr_get_u16(p)); }

size_t fr_frame_encode(uint8_t *out, size_t cap, uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len)
{
    size_t size = FR_HEADER_SIZE + (size_t)len + FR_CRC_SIZE;
    if (len > FR_MAX_PAYLOAD || cap < size)
        return 0;
    out[0] = FR_SYNC0;
    out[1] = FR_SYNC1;
    out[2] = len;
    out[3] = type;
    fr_put_u16(out + 4, seq);
    if (len)
        memcpy(out + FR_HEADER_SIZE, payload, len);
    fr_put_u32(out + FR_HEADER_SIZE + len, fr_crc32c(out + 2, FR_HEADER_SIZE - 2u + len));
    return size;
}

void fr_parser_init(fr_parser *p, unsigned accept)
{
    memset(p, 0, sizeof *p);
    p->accept = (uint8_t)accept;
}

enum { SCAN_NEED_MORE, SCAN_GARBAGE, SCAN_CRC_ERROR, SCAN_BAD_FRAME, SCAN_FRAME, SCAN_V1_HELLO };

/* The fuzz harness's power check builds the parser with a weakened check (fewer CRC bits compared); the
 * firmware and every other build compare all 32. */
#ifndef FR_CRC_CHECK_MASK
#define FR_CRC_CHECK_MASK 0xFFFFFFFFu
#endif

/* A protocol v1 HELLO of version 1 (LEN 2, TYPE 1, CRC-16 good) at the start of the buffer. */
static int is_v1_hello(const uint8_t *b)
{
    return b[2] == 2u && b[3] == FR_HELLO && fr_get_u16(b + 6) == 1u && fr_crc16(b + 2, 6u) == fr_get_u16(b + 8);
}

/* Classify the bytes at the start of the buffer. */
static int scan(const fr_parser *p)
{
    const uint8_t *b = p->buf;
    if (b[0] != FR_SYNC0)
        return SCAN_GARBAGE;
    if (p->n < 2)
        return SCAN_NEED_MORE;
    if (b[1] != FR_SYNC1)
        return SCAN_GARBAGE;
    if (p->n < 3)
        return SCAN_NEED_MORE;
    if (b[2] > FR_MAX_PAYLOAD)
        return SCAN_BAD_FRAME;
    if (p->accept == FR_ACCEPT_HOST && p->n >= FR_V1_HELLO_FRAME && is_v1_hello(b))
        return SCAN_V1_HELLO;
    size_t size = FR_HEADER_SIZE + (size_t)b[2] + FR_CRC_SIZE;
    if (p->n < size)
        return SCAN_NEED_MORE;
    if (((fr_crc32c(b + 2, size - 2u - FR_CRC_SIZE) ^ fr_get_u32(b + size - FR_CRC_SIZE)) & FR_CRC_CHECK_MASK) != 0u)
        return SCAN_CRC_ERROR;
    if (fr_payload_size(b[3], p->accept) != (int)b[2])
        return SCAN_BAD_FRAME;
    return SCAN_FRAME;
}

static void drop(fr_parser *p, size_t k)
{
    memmove(p->buf, p->buf + k, p->n - k);
    p->n = (uint8_t)(p->n - k);
}

/* Scan the held bytes until they are used up or a frame needs more bytes. */
static void scan_held(fr_parser *p, fr_frame_handler handler, void *ctx)
{
    while (p->n > 0) {
        int r = scan(p);
        if (r == SCAN_NEED_MORE)
            break;
        if (r == SCAN_FRAME) {
            fr_frame f;
            f.type = p->buf[3];
            f.len = p->buf[2];
            f.seq = fr_get_u16(p->buf + 4);
            f.payload = p->buf + FR_HEADER_SIZE;
            ++p->frames;
            handler(ctx, &f);
            drop(p, FR_HEADER_SIZE + (size_t)f.len + FR_CRC_SIZE);
            continue;
        }
        if (r == SCAN_V1_HELLO) {
            fr_frame f;
            f.type = FR_V1_HELLO;
            f.len = 0;
            f.seq = fr_get_u16(p->buf + 4);
            f.payload = NULL;
            ++p->v1_hellos;
            handler(ctx, &f);
            drop(p, FR_V1_HELLO_FRAME);
            continue;
        }
        if (r == SCAN_GARBAGE)
            ++p->garbage_bytes;
        else if (r == SCAN_CRC_ERROR)
            ++p->crc_errors;
        else
            ++p->bad_frames;
        drop(p, 1); /* rescan from the byte after this frame's first SYNC byte */
    }
}

void fr_parser_feed(fr_parser *p, const uint8_t *bytes, size_t n, fr_frame_handler handler, void *ctx)
{
    for (size_t i = 0; i < n; ++i) {
        p->buf[p->n++] = bytes[i];
        scan_held(p, handler, ctx);
    }
}

void fr_parser_flush(fr_parser *p, fr_frame_handler handler, void *ctx)
{
    if (p->n == 0)
        return;
    if (p->n >= 2)
        ++p->bad_frames;
    else
        ++p->garbage_bytes;
    drop(p, 1);
    scan_held(p, handler, ctx);
}

void fr_pack_hello_reply(uint8_t out[FR_HELLO_REPLY_SIZE], const fr_hello_reply *m)
{
    fr_put_u16(out + 0, m->protocol_version);
    fr_put_u16(out + 2, m->firmware_version);
    fr_put_u32(out + 4, m->theta_cpr);
    fr_put_u32(out + 8, m->alpha_cpr);
    fr_put_u16(out + 12, (uint16_t)m->cmd_limit_mV);
    fr_put_u32(out + 14, (uint32_t)m->arm_limit_counts);
    fr_put_u16(out + 18, m->watchdog_ms);
    fr_put_u16(out + 20, m->tick_us);
    fr_put_u16(out + 22, m->next_seq);
    out[24] = m->flags;
}

void fr_pack_state(uint8_t out[FR_STATE_SIZE], const fr_state_msg *m)
{
    fr_put_u16(out + 0, m->echo_seq);
    fr_put_u32(out + 2, m->t_us);
    fr_put_u32(out + 6, (uint32_t)m->theta_count);
    fr_put_u32(out + 10, (uint32_t)m->alpha_count);
    fr_put_u16(out + 14, (uint16_t)m->applied_mV);
    out[16] = m->mode;
    out[17] = m->faults;
    fr_put_u16(out + 18, m->crc_errors);
    fr_put_u16(out + 20, m->bad_frames);
    fr_put_u16(out + 22, m->stale_frames);
    out[24] = m->flags;
}

void fr_pack_fault(uint8_t out[FR_FAULT_SIZE], uint8_t faults, uint32_t t_us)
{
    out[0] = faults;
    fr_put_u32(out + 1, t_us);
}

void fr_pack_nack(uint8_t out[FR_NACK_SIZE], uint8_t refused_type, uint8_t reason)
{
    out[0] = refused_type;
    out[1] = reason;
}

uint32_t fr_f32_bits(float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    return u;
}

float fr_f32_from_bits(uint32_t u)
{
    float v;
    memcpy(&v, &u, sizeof v);
    return v;
}

void fr_get_ctrl_id(const uint8_t in[FR_CTRL_CHECK_SIZE], fr_ctrl_id *id)
{
    id->period_us = fr_get_u32(in + 0);
    id->theta_cpr = fr_get_u32(in + 4);
    id->alpha_cpr = fr_get_u32(in + 8);
    id->weights_bytes = fr_get_u32(in + 12);
    id->weights_crc32 = fr_get_u32(in + 16);
}

void fr_pack_ctrl_id(uint8_t out[FR_CTRL_CHECK_SIZE], const fr_ctrl_id *id)
{
    fr_put_u32(out + 0, id->period_us);
    fr_put_u32(out + 4, id->theta_cpr);
    fr_put_u32(out + 8, id->alpha_cpr);
    fr_put_u32(out + 12, id->weights_bytes);
    fr_put_u32(out + 16, id->weights_crc32);
}

void fr_pack_ctrl_info(uint8_t out[FR_CTRL_INFO_SIZE], const fr_ctrl_info *m)
{
    out[0] = m->verdict;
    fr_pack_ctrl_id(out + 1, &m->id);
    fr_put_u32(out + 21, m->capacity_bytes);
    fr_put_u32(out + 25, fr_f32_bits(m->selftest_error));
}

void fr_pack_telemetry(uint8_t out[FR_TELEMETRY_SIZE], const fr_telemetry *m)
{
    fr_put_u32(out + 0, m->t_us);
    fr_put_u32(out + 4, (uint32_t)m->theta_count);
    fr_put_u32(out + 8, (uint32_t)m->alpha_count);
    fr_put_u16(out + 12, (uint16_t)m->applied_mV);
    fr_put_u16(out + 14, m->compute_us);
    out[16] = m->mode;
    out[17] = m->faults;
    fr_put_u16(out + 18, m->ctrl_tick);
    for (unsigned i = 0; i < FR_TELEMETRY_OBS; ++i)
        fr_put_u32(out + 20 + 4 * i, fr_f32_bits(m->obs[i]));
}
