/* furuta-gym reference firmware core: protocol handling (sessions, replays), the
 * disabled/enabled/stopping/fault state machine, the command watchdog, the arm limits (position and
 * stopping distance), the quick stop, overspeed, encoder plausibility, homing and the polarity check,
 * the command clamp and the link counters.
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

#define FR_FIRMWARE_VERSION 0x0200u /* 2.0 */

/* Modes (STATE.mode). STOPPING: the quick stop (CiA 402 "quick stop active" / "fault reaction
 * active"): the output brakes the arm to standstill, then the core goes to FAULT (a fault latched) or
 * DISABLED (a DISABLE or HELLO while the arm moved). */
enum { FR_MODE_DISABLED = 0, FR_MODE_ENABLED = 1, FR_MODE_FAULT = 2, FR_MODE_STOPPING = 3 };

/* Who writes the command while ENABLED: the host (COMMAND frames), or the board's own controller
 * (RUN_CONTROLLER: the on-board loop, at the controller's period from the tick). */
enum { FR_SOURCE_HOST = 0, FR_SOURCE_BOARD = 1 };

/* Fault bits (STATE.faults, FAULT.faults). Latched until CLEAR_FAULT (config: never). */
#define FR_FAULT_WATCHDOG 0x01u  /* no COMMAND for watchdog_ms while enabled: quick stop */
#define FR_FAULT_ARM_LIMIT 0x02u /* |theta| beyond the limit, or its stopping distance would reach it: quick stop */
#define FR_FAULT_SUPERVISION 0x04u /* on-board control: no host frame for supervision_ms: quick stop */
#define FR_FAULT_ENCODER 0x08u   /* counts jumped beyond physical speed, froze under a large command, or did
                                    not move in the polarity check: output cut (counts frozen while the arm
                                    moved: a timed open-loop brake first) */
#define FR_FAULT_CONFIG 0x10u    /* fr_init got an invalid configuration; cannot be cleared */
#define FR_FAULT_OVERSPEED 0x20u /* |theta speed| > overspeed_cps: quick stop */
#define FR_FAULT_POLARITY 0x40u  /* the polarity check moved the arm the wrong way: output cut at once */
#define FR_FAULT_BRAKE 0x80u     /* the quick stop sped the arm up or timed out: output cut */

/* STATE.flags / HELLO_REPLY.flags. */
#define FR_FLAG_SESSION 0x01u     /* a HELLO of this protocol version opened a session */
#define FR_FLAG_HOMED 0x02u       /* a ZERO was accepted since power-up (ENABLE needs it) */
#define FR_FLAG_POLARITY_OK 0x04u /* the polarity check passed since power-up */
#define FR_FLAG_PROBING 0x08u     /* the polarity check is running (ENABLED, the output is probe_mV) */
#define FR_FLAG_ON_BOARD 0x10u    /* the board's controller writes the command (RUN_CONTROLLER) */

/* NACK reasons. */
enum {
    FR_NACK_FAULTED = 1,
    FR_NACK_BAD_VALUE = 2,
    FR_NACK_NOT_WHILE_ENABLED = 3, /* enabled or stopping */
    FR_NACK_VERSION = 4,
    FR_NACK_ARM_LIMIT = 5,
    FR_NACK_NO_SESSION = 6,
    FR_NACK_NOT_HOMED = 7,
    /* the on-board controller (CTRL_CHECK's verdict, RUN_CONTROLLER, and a COMMAND while it runs) */
    FR_NACK_NO_CONTROLLER = 8,   /* this firmware holds no controller */
    FR_NACK_CTRL_PERIOD = 9,     /* the period differs from the board's controller, or is not a whole number of ticks */
    FR_NACK_CTRL_RESOLUTION = 10, /* the encoder resolution differs from the board's */
    FR_NACK_CTRL_TOO_BIG = 11,   /* the weights exceed the board's controller buffer */
    FR_NACK_CTRL_WEIGHTS = 12,   /* the weights (size, CRC-32) differ from the board's controller */
    FR_NACK_CTRL_SELFTEST = 13,  /* the board's self-test error exceeds FR_CTRL_SELFTEST_TOL */
    FR_NACK_CTRL_RUNNING = 14,   /* COMMAND or CTRL_CHECK refused: the board's controller runs */
    FR_NACK_CTRL_NOT_CHECKED = 15, /* RUN_CONTROLLER before a passing CTRL_CHECK in this session */
    FR_NACK_NOT_ENABLED = 16,    /* RUN_CONTROLLER outside ENABLED, or during the polarity check */
    /* loading a controller over the wire (CTRL_LOAD_BEGIN / _CHUNK / _END) */
    FR_NACK_CTRL_LOAD_ORDER = 17, /* a chunk or END with no load in progress, a chunk past the blob, END early */
    FR_NACK_CTRL_CRC = 18,       /* the blob's CRC-32 is not the one END names */
    FR_NACK_CTRL_FORMAT = 19     /* the blob is not a controller this firmware evaluates (magic, sizes, layers) */
};

/* fr_init return codes. */
enum {
    FR_OK = 0,
    FR_BAD_CPR = 1,
    FR_BAD_CMD_LIMIT = 2,
    FR_BAD_ARM_LIMIT = 3,
    FR_BAD_WATCHDOG = 4,
    FR_BAD_TICK = 5,
    FR_BAD_BRAKE = 6,
    FR_BAD_SPEED = 7,
    FR_BAD_ENCODER_CHECK = 8,
    FR_BAD_PROBE = 9
};

#define FR_WATCHDOG_MIN_MS 10u
#define FR_WATCHDOG_MAX_MS 100u
#define FR_TICK_MIN_US 50u
#define FR_TICK_MAX_US 10000u
#define FR_RX_IDLE_US 2000u /* a partial frame held this long with no new byte is flushed (at a tick) */
#define FR_REPLY_QUEUE 8u
#define FR_TX_CAP 384u /* a full reply queue of STATEs (8 x 35 bytes), a FAULT (15), a v1 NACK (10), a TELEMETRY (58) */
#define FR_VEL_TICKS 8u /* the arm speed is the count difference over this many ticks */
#define FR_SUPERVISION_MIN_MS 10u /* RUN_CONTROLLER's supervision timeout bounds */
#define FR_SUPERVISION_MAX_MS 1000u
#define FR_CTRL_SELFTEST_TOL 1e-5f /* the largest self-test error CTRL_CHECK passes (of full scale 1) */

/* An on-board controller as the board links it (firmware/controller/fr_onboard.c adapts an exported
 * module to this). All calls run inside fr_tick (or fr_receive for selftest), in the core's context. */
typedef struct {
    fr_ctrl_id id;        /* its period, the encoder resolution it expects, its weights' size and CRC-32 */
    uint8_t obs_dim;      /* observation floats it writes (<= FR_TELEMETRY_OBS) */
    void *state;          /* its state, owned by the board */
    /* Start at these zeroed counts (the rig at rest) and return the first command [mV] within
     * +-cmd_limit_mV; obs gets the observation. */
    int32_t (*begin)(void *state, int32_t theta_count, int32_t alpha_count, int16_t cmd_limit_mV, float *obs);
    /* One period's counts: the command [mV]; obs gets the observation. */
    int32_t (*step)(void *state, int32_t theta_count, int32_t alpha_count, int16_t cmd_limit_mV, float *obs);
    float (*selftest)(void); /* the largest |action - expected| over the module's self-test vector */
    uint32_t (*clock_us)(void); /* a microsecond clock for the compute time (NULL: reported as 0) */
} fr_onboard;

/* A board's controller loader (firmware/controller/fr_mlp.c): CTRL_LOAD_CHUNK writes the blob into buffer,
 * CTRL_LOAD_END checks its CRC-32 and has install parse it. */
typedef struct {
    uint8_t *buffer;    /* the board's controller buffer (static) */
    uint32_t capacity;  /* its size [bytes] */
    uint32_t period_us; /* the board's control period: a loaded controller must have it */
    /* The controller the n-byte blob in buffer describes (its id filled in: period, encoder resolution,
     * n, crc32), or NULL if it is not one this firmware evaluates (FR_NACK_CTRL_FORMAT). */
    const fr_onboard *(*install)(uint32_t n, uint32_t crc32);
} fr_loader;

typedef struct {
    uint32_t theta_cpr;       /* arm encoder counts per revolution (quadrature) */
    uint32_t alpha_cpr;       /* pendulum encoder counts per revolution (quadrature) */
    int16_t cmd_limit_mV;     /* commands are clamped to +-cmd_limit_mV, 1..32767 */
    int32_t arm_limit_counts; /* limit on |theta count| (and on where the quick stop may end), > 0 */
    uint16_t watchdog_ms;     /* FR_WATCHDOG_MIN_MS..FR_WATCHDOG_MAX_MS, >= 2 ticks */
    uint16_t tick_us;         /* the control tick, FR_TICK_MIN_US..FR_TICK_MAX_US */
    int16_t brake_mV;         /* the quick stop's output bound, 1..cmd_limit_mV */
    int32_t brake_decel;      /* deceleration the brake guarantees at brake_mV [counts/s^2], > 0 */
    int32_t brake_lin_cps;    /* below this arm speed the brake is linear in speed [counts/s], > stop_cps */
    int32_t stop_cps;         /* standstill: |speed| at most this [counts/s], > 0 */
    uint16_t stop_timeout_ms; /* the longest quick stop, >= 2 ticks */
    int32_t overspeed_cps;    /* |arm speed| beyond this latches OVERSPEED [counts/s], > brake_lin_cps */
    int32_t alpha_max_cps;    /* a pendulum count step beyond this speed is an ENCODER fault [counts/s], > 0 */
    int16_t enc_check_mV;     /* |output| at least this, one sign, for enc_frozen_ms with theta still: ENCODER */
    uint16_t enc_frozen_ms;   /* >= 2 ticks */
    int16_t probe_mV;         /* the polarity check's output, 1..cmd_limit_mV */
    uint16_t probe_counts;    /* the arm must move this far, forwards, >= 1 */
    uint16_t probe_ms;        /* within this, >= 2 ticks */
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
    uint32_t v1_hellos;     /* protocol v1 HELLOs refused (v1-framed NACK) */
    uint32_t quick_stops;   /* quick stops started */
    uint32_t ctrl_ticks;    /* on-board control ticks run */
    uint32_t ctrl_overruns; /* on-board control ticks whose compute time exceeded tick_us */
} fr_counters;

typedef struct {
    uint8_t type;   /* FR_HELLO_REPLY, FR_STATE, FR_NACK or FR_V1_HELLO (a v1-framed NACK) */
    uint8_t refused_type;
    uint8_t reason;
    uint16_t seq;   /* the v1 HELLO's SEQ (FR_V1_HELLO only) */
} fr_reply;

typedef struct {
    fr_config cfg;
    bool config_ok;
    fr_parser parser;
    uint32_t now_us;        /* timestamp of the bytes being handled (fr_receive) */
    uint32_t last_rx_us;    /* when the last bytes arrived */
    uint8_t mode;
    uint8_t source;         /* FR_SOURCE_* (the command's writer in ENABLED) */
    uint8_t faults;
    uint8_t fault_to_report; /* fault bits latched since the last tick, for a FAULT frame */
    bool session;           /* a HELLO of this version opened a session */
    bool homed;             /* a ZERO since power-up */
    bool polarity_ok;       /* the polarity check passed since power-up */
    bool probing;           /* the polarity check runs (in ENABLED) */
    uint32_t probe_t0_us;
    int32_t probe_theta0;   /* zeroed theta count at the probe's start */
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
    /* arm speed and encoder plausibility */
    bool have_raw;
    uint32_t raw_theta, raw_alpha;       /* raw counts at the last tick */
    uint32_t vel_ring[FR_VEL_TICKS];     /* raw theta of the last FR_VEL_TICKS ticks */
    uint32_t vel_ring_t[FR_VEL_TICKS];   /* and their times [us] */
    uint8_t vel_n, vel_i;
    int32_t theta_cps;                   /* arm speed [counts/s] over FR_VEL_TICKS ticks */
    uint32_t frozen_t0_us;               /* since when |output| >= enc_check_mV, one sign, theta still */
    uint32_t frozen_theta;
    int8_t frozen_sign;
    int32_t frozen_cps;                  /* the arm speed when the counts last moved */
    bool mean_on;                        /* the slow frozen check: running since the ENABLE */
    uint32_t mean_t0_us, mean_theta;     /* theta's last step (more than 1 count): its time and count */
    uint32_t mean_last_us;               /* the low-pass's last update */
    int32_t mean_ema;                    /* the output's low-pass [mV / 256] */
    int32_t mean_cps;                    /* the arm speed at theta's last step */
    /* quick stop */
    uint32_t stop_t0_us;
    int32_t stop_cps0;                   /* |speed| when the stop began */
    int8_t stop_dir;                     /* the direction it moved in then: +1 or -1 */
    int32_t theta_step;                  /* raw theta count change at the last tick */
    bool open_loop;                      /* a timed brake (the encoder froze): open_loop_us from stop_t0_us */
    uint32_t open_loop_us;
    uint8_t still_ticks;                 /* consecutive ticks at standstill */
    /* on-board control */
    const fr_onboard *ctrl;              /* the linked controller, or NULL */
    uint32_t ctrl_capacity;              /* the board's controller buffer [bytes] */
    bool ctrl_checked;                   /* a CTRL_CHECK passed in this session */
    bool ctrl_started;                   /* the controller's begin ran since RUN_CONTROLLER */
    uint16_t supervision_ms;             /* host silence that stops the on-board loop */
    uint32_t ctrl_every;                 /* ticks per control period */
    float selftest_error;                /* the last CTRL_CHECK's self-test error */
    bool telemetry_due;                  /* a TELEMETRY for this tick */
    fr_telemetry telemetry;
    uint32_t ctrl_phase;                 /* ticks left until the next control tick */
    uint16_t ctrl_tick;
    const fr_loader *loader;             /* NULL: controllers cannot be loaded */
    bool loading;                        /* a CTRL_LOAD_BEGIN was accepted, no END yet */
    uint32_t load_total, load_received;  /* the blob's size and the contiguous bytes received [bytes] */
    fr_reply replies[FR_REPLY_QUEUE];
    uint8_t n_replies;
    uint8_t tx[FR_TX_CAP];
    size_t tx_len;
    fr_counters counters;
} fr_core;

size_t fr_core_size(void);
size_t fr_config_size(void);
size_t fr_counters_size(void);

/* Start disabled with output 0, no session, not homed. Returns FR_OK, or an FR_BAD_* code: the core
 * then stays in FAULT (FR_FAULT_CONFIG) with output 0 and refuses ENABLE. */
int fr_init(fr_core *c, const fr_config *cfg);
/* Feed bytes received from the host at now_us. Replies are queued for the next tick. */
void fr_receive(fr_core *c, const uint8_t *bytes, size_t n, uint32_t now_us);
/* One control tick with the board's raw encoder counts: applies ZERO, checks the encoders, the
 * watchdog, the arm limits and the speed, runs the polarity check and the quick stop, queues the
 * replies (with these counts), and returns the output to drive [mV]. */
int16_t fr_tick(fr_core *c, int32_t theta_count, int32_t alpha_count, uint32_t now_us);
/* Copy up to cap queued tx bytes into out; returns how many. */
size_t fr_transmit(fr_core *c, uint8_t *out, size_t cap);
/* Forget the last raw counts (the next tick checks no jump). Only for a simulated rig whose plant an
 * operator request moved at once (a board's encoders never jump by design). */
void fr_encoder_resync(fr_core *c);

uint8_t fr_mode(const fr_core *c);
uint8_t fr_faults(const fr_core *c);
uint8_t fr_flags(const fr_core *c);
int16_t fr_applied_mV(const fr_core *c);
int16_t fr_commanded_mV(const fr_core *c);
uint16_t fr_watchdog_ms(const fr_core *c);
bool fr_output_enabled(const fr_core *c);
int32_t fr_theta_count(const fr_core *c);
int32_t fr_alpha_count(const fr_core *c);
int32_t fr_theta_cps(const fr_core *c);
/* The quick stop's predicted travel [counts] at speed cps: (cps^2 + brake_lin^2) / (2 brake_decel)
 * plus the speed's lag (FR_VEL_TICKS / 2 + 2 ticks of travel). */
int64_t fr_stopping_counts(const fr_core *c, int32_t cps);
void fr_get_counters(const fr_core *c, fr_counters *out);
/* Link an on-board controller (after fr_init; NULL: none) whose weights take weights_bytes of a board
 * buffer of capacity_bytes. CTRL_CHECK compares the host's request with it; RUN_CONTROLLER runs it. */
void fr_set_controller(fr_core *c, const fr_onboard *ctrl, uint32_t capacity_bytes);
uint8_t fr_source(const fr_core *c);
/* Let the host load controllers into the loader's buffer (after fr_init; NULL: not). A load replaces the
 * linked controller (fr_set_controller) until the next fr_set_controller; CTRL_INFO's capacity_bytes is the
 * linked controller's buffer until then, else the loader's. */
void fr_set_loader(fr_core *c, const fr_loader *loader);

#ifdef __cplusplus
}
#endif

#endif /* FR_CORE_H */
