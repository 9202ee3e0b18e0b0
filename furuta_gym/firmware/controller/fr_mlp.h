/* The generic MLP controller a host loads over the wire (CTRL_LOAD_BEGIN / _CHUNK / _END): the board's
 * controller buffer holds a controller blob (PROTOCOL.md, "The controller blob"; furuta_gym.rl.export_c
 * writes it), which this module checks and evaluates with the exported modules' runtime (fr_ctrl.c: the
 * observation pipeline from counts, the dense layers, the command scaling).
 *
 * Portable C11, no dynamic allocation: the buffer is a static array of FR_MLP_BUFFER_BYTES (define it
 * to size it for a board). Build with -ffp-contract=off, as the exported modules.
 */
#ifndef FR_MLP_H
#define FR_MLP_H

#include <stdint.h>

#include "fr_core.h"

#ifdef __cplusplus
extern "C" {
#endif

#ifndef FR_MLP_BUFFER_BYTES
#define FR_MLP_BUFFER_BYTES (128u * 1024u) /* the shipped 128 x 128 actor's blob: 70.5 kB */
#endif
#define FR_MLP_MAX_LAYERS 8u
#define FR_MLP_MAX_WIDTH 512u /* the widest layer */
#define FR_MLP_MAX_SELFTEST 64u

/* The blob's fixed header [bytes from its start]; all fields little-endian. */
#define FR_BLOB_MAGIC "FRC1"
#define FR_BLOB_HEADER_BYTES 248u /* then the layer table: FR_BLOB_LAYER_BYTES per layer */
#define FR_BLOB_LAYER_BYTES 8u    /* n_in u16, n_out u16, activation u8, 3 zero bytes */
#define FR_BLOB_ENV_ID_BYTES 32u

/* The loader (fr_set_loader) of a board whose control period is period_us, with a buffer of
 * min(capacity_bytes, FR_MLP_BUFFER_BYTES) bytes. clock_us: the compute time's microsecond clock (NULL:
 * reported as 0). */
const fr_loader *fr_mlp_loader(uint32_t capacity_bytes, uint32_t period_us, uint32_t (*clock_us)(void));

#if defined(FR_MLP_POSIX_CLOCK)
/* fr_mlp_loader with CLOCK_MONOTONIC as the compute time's clock (a host build: the virtual rig). */
const fr_loader *fr_mlp_posix_loader(uint32_t capacity_bytes, uint32_t period_us);
#endif

/* The controller the n-byte blob at blob describes, parsed for fr_mlp_* below; 0, or an FR_NACK_CTRL_FORMAT
 * if it is not one (a host-side check of a blob, and the tests). */
int fr_mlp_parse(const uint8_t *blob, uint32_t n);
/* The parsed controller's action (normalized) for an observation of its obs_dim floats. */
float fr_mlp_action(const float *obs);
/* The parsed controller's env id (NUL-terminated) and its SHA-256 digest of the exported weights. */
const char *fr_mlp_env_id(void);
const uint8_t *fr_mlp_digest(void);

#ifdef __cplusplus
}
#endif

#endif
