/* furuta-gym rig wire protocol v2: framing, CRC-32C and payload layouts (see firmware/PROTOCOL.md).
 *
 * Frame: A5 5A | LEN u8 | TYPE u8 | SEQ u16 | PAYLOAD[LEN] | CRC u32, all little-endian.
 * CRC-32C (Castagnoli) over LEN..PAYLOAD. Portable C11, no dynamic allocation.
 */
#ifndef FR_FRAME_H
#define FR_FRAME_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FR_PROTOCOL_VERSION 2u
#define FR_SYNC0 0xA5u
#define FR_SYNC1 0x5Au
#define FR_HEADER_SIZE 6u
#define FR_CRC_SIZE 4u
#define FR_MAX_PAYLOAD 48u
#define FR_MAX_FRAME (FR_HEADER_SIZE + FR_MAX_PAYLOAD + FR_CRC_SIZE)

/* Frame types: host -> rig 0x01..0x0E, rig -> host 0x81..0x87. */
enum {
    FR_HELLO = 0x01,
    FR_ENABLE = 0x02,
    FR_DISABLE = 0x03,
    FR_COMMAND = 0x04,
    FR_ZERO = 0x05,
    FR_SET_WATCHDOG = 0x06,
    FR_CLEAR_FAULT = 0x07,
    FR_POLL = 0x08,
    FR_CTRL_CHECK = 0x09,
    FR_RUN_CONTROLLER = 0x0A,
    FR_STOP_CONTROLLER = 0x0B,
    FR_CTRL_LOAD_BEGIN = 0x0C,
    FR_CTRL_LOAD_CHUNK = 0x0D,
    FR_CTRL_LOAD_END = 0x0E,
    FR_HELLO_REPLY = 0x81,
    FR_STATE = 0x82,
    FR_FAULT = 0x83,
    FR_NACK = 0x84,
    FR_CTRL_INFO = 0x85,
    FR_TELEMETRY = 0x86,
    FR_CTRL_LOAD_ACK = 0x87
};

/* Payload sizes [bytes]. */
#define FR_HELLO_SIZE 2u
#define FR_COMMAND_SIZE 2u
#define FR_SET_WATCHDOG_SIZE 2u
#define FR_HELLO_REPLY_SIZE 25u
#define FR_STATE_SIZE 25u
#define FR_FAULT_SIZE 5u
#define FR_NACK_SIZE 2u
#define FR_CTRL_CHECK_SIZE 20u
#define FR_RUN_CONTROLLER_SIZE 2u
#define FR_CTRL_INFO_SIZE 29u
#define FR_TELEMETRY_SIZE 48u
#define FR_TELEMETRY_OBS 7u
#define FR_CTRL_LOAD_BEGIN_SIZE 4u  /* total_bytes u32 */
#define FR_CHUNK_DATA 40u           /* blob bytes in a CTRL_LOAD_CHUNK (the last one zero-padded) */
#define FR_CTRL_LOAD_CHUNK_SIZE 44u /* offset u32, data[FR_CHUNK_DATA] */
#define FR_CTRL_LOAD_END_SIZE 4u    /* crc32 u32: zlib's CRC-32 of the whole blob */
#define FR_CTRL_LOAD_ACK_SIZE 8u    /* received u32, total_bytes u32 */ /* observation floats in a TELEMETRY frame (unused ones 0) */

/* Which directions a parser accepts (a known type of the other direction counts as a bad frame). */
#define FR_ACCEPT_HOST 1u /* host -> rig types (the firmware) */
#define FR_ACCEPT_RIG 2u  /* rig -> host types (a host-side decoder) */

/* Payload size of `type`, or -1 if `type` is not a type of the accepted directions. */
int fr_payload_size(uint8_t type, unsigned accept);

/* CRC-32C (Castagnoli: poly 0x1EDC6F41 reflected, init and xorout 0xFFFFFFFF) of n bytes.
 * Check value: "123456789" -> 0xE3069283. */
uint32_t fr_crc32c(const uint8_t *data, size_t n);
/* CRC-32 (zlib's, IEEE 802.3: poly 0x04C11DB7 reflected, init and xorout 0xFFFFFFFF) of n bytes: the
 * controller blob's check (CTRL_LOAD_END). Check value: "123456789" -> 0xCBF43926. */
uint32_t fr_crc32(const uint8_t *data, size_t n);
/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF): protocol v1's frame check, used only to recognise a
 * v1 host's HELLO and refuse it in v1 framing (PROTOCOL.md, "Version 1 hosts"). */
uint16_t fr_crc16(const uint8_t *data, size_t n);

/* Protocol v1's frame sizes: a v1 HELLO is 10 bytes, a v1 NACK 10 bytes. */
#define FR_V1_HELLO_FRAME 10u
#define FR_V1_NACK_FRAME 10u
/* A v1-framed NACK(refused_type, reason) with sequence number seq (10 bytes into out). */
void fr_v1_nack_encode(uint8_t out[FR_V1_NACK_FRAME], uint16_t seq, uint8_t refused_type, uint8_t reason);

/* Write one frame into out; returns its size, or 0 if cap is too small or len > FR_MAX_PAYLOAD. */
size_t fr_frame_encode(uint8_t *out, size_t cap, uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len);

/* A decoded frame; payload points into the parser's buffer, valid during the callback only. */
typedef struct {
    uint8_t type;
    uint8_t len;
    uint16_t seq;
    const uint8_t *payload;
} fr_frame;

typedef void (*fr_frame_handler)(void *ctx, const fr_frame *frame);

/* Streaming frame parser. It hunts for SYNC; a frame with LEN > 48, a bad CRC, an unknown type or a
 * LEN that does not match its type is counted and dropped, and the bytes after its first SYNC byte
 * are scanned again, so a good frame that follows a truncated one is not lost. */
typedef struct {
    uint8_t buf[FR_MAX_FRAME];
    uint8_t n;
    uint8_t accept;
    uint32_t frames;        /* good frames handed to the handler */
    uint32_t crc_errors;    /* complete frames whose CRC did not match */
    uint32_t bad_frames;    /* LEN > 48, unknown type, or LEN != the type's payload size (CRC good) */
    uint32_t garbage_bytes; /* bytes skipped while hunting for SYNC */
    uint32_t v1_hellos;     /* protocol v1 HELLO frames (host parser only), handed over as type FR_V1_HELLO */
} fr_parser;

/* The type a parser hands to its handler for a protocol-v1 HELLO (len 0, payload NULL). */
#define FR_V1_HELLO 0xF1u

void fr_parser_init(fr_parser *p, unsigned accept);
void fr_parser_feed(fr_parser *p, const uint8_t *bytes, size_t n, fr_frame_handler handler, void *ctx);
/* The link went idle with a partial frame held: count it (bad_frames once SYNC was seen, else
 * garbage_bytes), drop its first byte and scan the rest again, which may complete good frames that
 * the partial one had swallowed. */
void fr_parser_flush(fr_parser *p, fr_frame_handler handler, void *ctx);

/* Little-endian field access. */
void fr_put_u16(uint8_t *p, uint16_t v);
void fr_put_u32(uint8_t *p, uint32_t v);
uint16_t fr_get_u16(const uint8_t *p);
uint32_t fr_get_u32(const uint8_t *p);
int16_t fr_get_i16(const uint8_t *p);
/* Two's-complement conversions without implementation-defined behaviour. */
int32_t fr_i32_from_u32(uint32_t u);
int16_t fr_i16_from_u16(uint16_t u);

/* Rig -> host payloads. */
typedef struct {
    uint16_t protocol_version;
    uint16_t firmware_version; /* major << 8 | minor */
    uint32_t theta_cpr;
    uint32_t alpha_cpr;
    int16_t cmd_limit_mV;
    int32_t arm_limit_counts;
    uint16_t watchdog_ms;
    uint16_t tick_us;
    uint16_t next_seq; /* the smallest host SEQ the rig accepts next (0 after power-up: any) */
    uint8_t flags;     /* FR_FLAG_* (fr_core.h) */
} fr_hello_reply;

typedef struct {
    uint16_t echo_seq;
    uint32_t t_us;
    int32_t theta_count;
    int32_t alpha_count;
    int16_t applied_mV;
    uint8_t mode;
    uint8_t faults;
    uint16_t crc_errors;
    uint16_t bad_frames;
    uint16_t stale_frames;
    uint8_t flags; /* FR_FLAG_* (fr_core.h) */
} fr_state_msg;

/* The controller a host asks for (CTRL_CHECK) and the one a board holds (CTRL_INFO). */
typedef struct {
    uint32_t period_us;
    uint32_t theta_cpr;
    uint32_t alpha_cpr;
    uint32_t weights_bytes;
    uint32_t weights_crc32; /* CRC-32 (zlib's) of the exported weights blob */
} fr_ctrl_id;

typedef struct {
    uint8_t verdict;         /* 0: CTRL_CHECK passed, else the FR_NACK_* reason it failed */
    fr_ctrl_id id;           /* the board's controller (zeros if none) */
    uint32_t capacity_bytes; /* the board's controller buffer */
    float selftest_error;    /* the largest |action - expected| of the controller's self-test on the board */
} fr_ctrl_info;

typedef struct {
    uint32_t t_us;       /* rig clock at the control tick */
    int32_t theta_count; /* zeroed counts the controller read */
    int32_t alpha_count;
    int16_t applied_mV;  /* what the output stage drives from that tick on */
    uint16_t compute_us; /* the controller's compute time at that tick (saturating) */
    uint8_t mode;
    uint8_t faults;
    uint16_t ctrl_tick;  /* control ticks since RUN_CONTROLLER (wraps) */
    float obs[FR_TELEMETRY_OBS];
} fr_telemetry;

void fr_get_ctrl_id(const uint8_t in[FR_CTRL_CHECK_SIZE], fr_ctrl_id *id);
void fr_pack_ctrl_id(uint8_t out[FR_CTRL_CHECK_SIZE], const fr_ctrl_id *id);
void fr_pack_ctrl_info(uint8_t out[FR_CTRL_INFO_SIZE], const fr_ctrl_info *m);
void fr_pack_telemetry(uint8_t out[FR_TELEMETRY_SIZE], const fr_telemetry *m);
/* IEEE-754 binary32 bits of a float, and back (the wire's floats). */
uint32_t fr_f32_bits(float v);
float fr_f32_from_bits(uint32_t u);

void fr_pack_hello_reply(uint8_t out[FR_HELLO_REPLY_SIZE], const fr_hello_reply *m);
void fr_pack_state(uint8_t out[FR_STATE_SIZE], const fr_state_msg *m);
void fr_pack_fault(uint8_t out[FR_FAULT_SIZE], uint8_t faults, uint32_t t_us);
void fr_pack_nack(uint8_t out[FR_NACK_SIZE], uint8_t refused_type, uint8_t reason);

#ifdef __cplusplus
}
#endif

#endif /* FR_FRAME_H */
