/* The generic MLP controller loaded over the wire (see fr_mlp.h). Each step mirrors the generated module's
 * (furuta_gym.rl.export_c): reset, act (normalize in double, rounded to float; the dense layers; the tanh
 * head clipped and rescaled to the action space in float), the previous action, the command. */
#if defined(FR_MLP_POSIX_CLOCK) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 199309L
#endif

#include "fr_mlp.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "fr_ctrl.h"

typedef struct {
    const float *W; /* [n_out][n_in], in the buffer */
    const float *b; /* [n_out] */
    int n_in, n_out, activation;
} mlp_layer;

typedef struct {
    fr_obs_config obs;
    double zero[2];
    double V_cmd_max;
    int normalize;
    double mean[FR_CTRL_MAX_OBS], std[FR_CTRL_MAX_OBS], clip;
    float low, high;
    int n_layers;
    mlp_layer layers[FR_MLP_MAX_LAYERS];
    int n_selftest;
    const float *selftest_obs;    /* [n_selftest][obs_dim] */
    const float *selftest_action; /* [n_selftest] */
    char env_id[FR_BLOB_ENV_ID_BYTES + 1];
    uint8_t digest[32];
} mlp_model;

static float mlp_buffer[FR_MLP_BUFFER_BYTES / sizeof(float)]; /* float: the weights are read in place */
static mlp_model model;
static fr_obs_state mlp_state;
static fr_onboard mlp_onboard;
static fr_loader mlp_loader;
static double mlp_h[2][FR_MLP_MAX_WIDTH];

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | p[1] << 8); }
static double get_f64(const uint8_t *p)
{
    double v;
    memcpy(&v, p, sizeof v); /* little-endian on the board and the host: checked by the header's 1.0f */
    return v;
}
static float get_f32(const uint8_t *p)
{
    float v;
    memcpy(&v, p, sizeof v);
    return v;
}

/* The controller's action for an observation: the generated PREFIX_act of an MLP. */
static float mlp_act(const float *obs)
{
    const int dim = model.obs.obs_dim;
    double z[FR_CTRL_MAX_OBS];
    for (int i = 0; i < dim; ++i) {
        if (model.normalize) { /* SB3Policy.normalize, in double, then its float32 result */
            double v = ((double)obs[i] - model.mean[i]) / model.std[i];
            v = v < -model.clip ? -model.clip : (v > model.clip ? model.clip : v);
            z[i] = (double)(float)v;
        } else {
            z[i] = (double)obs[i];
        }
    }
    const double *x = z;
    for (int k = 0; k < model.n_layers; ++k) {
        const mlp_layer *l = &model.layers[k];
        fr_dense(l->W, l->b, x, mlp_h[k & 1], l->n_in, l->n_out, l->activation);
        x = mlp_h[k & 1];
    }
    float a = (float)x[0];
    a = a < -1.0f ? -1.0f : (a > 1.0f ? 1.0f : a);
    return model.low + 0.5f * (a + 1.0f) * (model.high - model.low);
}

static void mlp_reset(fr_obs_state *s, int32_t theta_count, int32_t alpha_count, float *obs)
{
    fr_obs_start(&model.obs, s, theta_count, alpha_count, model.zero[0], model.zero[1], 0.0, 0.0);
    if (obs != NULL)
        fr_obs_features(&model.obs, s, obs);
}

/* The action of observation o, remembered (clipped) as the next observation's previous command. */
static float mlp_act_on(fr_obs_state *s, const float *o)
{
    float a = mlp_act(o);
    s->prev_action = a < -1.0f ? -1.0f : (a > 1.0f ? 1.0f : a);
    return a;
}

static int32_t mlp_begin(void *state, int32_t theta_count, int32_t alpha_count, int16_t cmd_limit_mV, float *obs)
{
    fr_obs_state *s = (fr_obs_state *)state;
    mlp_reset(s, theta_count, alpha_count, obs);
    return fr_command_mV(mlp_act_on(s, obs), model.V_cmd_max, cmd_limit_mV);
}

static int32_t mlp_step(void *state, int32_t theta_count, int32_t alpha_count, int16_t cmd_limit_mV, float *obs)
{
    fr_obs_state *s = (fr_obs_state *)state;
    fr_obs_update(&model.obs, s, theta_count, alpha_count);
    fr_obs_features(&model.obs, s, obs);
    return fr_command_mV(mlp_act_on(s, obs), model.V_cmd_max, cmd_limit_mV);
}

/* The generated PREFIX_selftest: the largest |act - expected| over the blob's vector (NaN: NaN). */
static float mlp_selftest(void)
{
    float worst = 0.0f;
    for (int k = 0; k < model.n_selftest; ++k) {
        const float e = fabsf(mlp_act(model.selftest_obs + (ptrdiff_t)k * model.obs.obs_dim) - model.selftest_action[k]);
        worst = e > worst || e != e ? e : worst;
    }
    return worst;
}

static int finite_all(const double *v, int n)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

int fr_mlp_parse(const uint8_t *blob, uint32_t n)
{
    mlp_model m;
    memset(&m, 0, sizeof m);
    memset(&model, 0, sizeof model);
    if (((uintptr_t)blob & 3u) != 0u || n < FR_BLOB_HEADER_BYTES || memcmp(blob, FR_BLOB_MAGIC, 4) != 0
        || get_u32(blob + 4) != n || get_f32(blob + 8) != 1.0f)
        return FR_NACK_CTRL_FORMAT;
    const int observation = blob[56], observe_command = blob[57], n_states = blob[58], dim = blob[59];
    m.n_layers = blob[60];
    m.normalize = blob[61];
    m.n_selftest = blob[62];
    if (observation > FR_OBS_ANGLES || observe_command > 1 || n_states < 1 || n_states > FR_CTRL_MAX_ORDER
        || dim < 1 || dim > (int)FR_TELEMETRY_OBS || dim != (observation == FR_OBS_TRIG ? 6 : 4) + observe_command
        || m.n_layers < 1 || m.n_layers > (int)FR_MLP_MAX_LAYERS || m.normalize > 1 || m.n_selftest < 1
        || m.n_selftest > (int)FR_MLP_MAX_SELFTEST || blob[63] != 0u)
        return FR_NACK_CTRL_FORMAT;
    memcpy(m.env_id, blob + 24, FR_BLOB_ENV_ID_BYTES);
    m.env_id[FR_BLOB_ENV_ID_BYTES] = '\0';
    double d[16];
    for (int i = 0; i < 16; ++i)
        d[i] = get_f64(blob + 64 + 8 * i);
    fr_obs_config *o = &m.obs;
    o->period = d[0];
    o->inv_period = d[1];
    o->resolution[0] = d[2];
    o->resolution[1] = d[3];
    o->n_states = n_states;
    o->Ad[0][0] = d[4];
    o->Ad[0][1] = d[5];
    o->Ad[1][0] = d[6];
    o->Ad[1][1] = d[7];
    o->Bd[0] = d[8];
    o->Bd[1] = d[9];
    o->C[0] = d[10];
    o->C[1] = d[11];
    o->x_unit[0] = d[12];
    o->x_unit[1] = d[13];
    o->observation = observation;
    o->observe_command = observe_command;
    o->obs_dim = dim;
    m.zero[0] = d[14];
    m.zero[1] = d[15];
    m.V_cmd_max = get_f64(blob + 192);
    m.clip = get_f64(blob + 200);
    m.low = get_f32(blob + 208);
    m.high = get_f32(blob + 212);
    memcpy(m.digest, blob + 216, 32);
    if (!finite_all(d, 16) || !(o->period > 0.0) || !isfinite(m.V_cmd_max) || !(m.V_cmd_max > 0.0)
        || !isfinite(m.clip) || !isfinite(m.low) || !isfinite(m.high) || !(m.low < m.high))
        return FR_NACK_CTRL_FORMAT;
    /* the layer table, the normalizer, the self-test vector, then the weights */
    uint32_t at = FR_BLOB_HEADER_BYTES + FR_BLOB_LAYER_BYTES * (uint32_t)m.n_layers;
    if (at > n)
        return FR_NACK_CTRL_FORMAT;
    for (int k = 0; k < m.n_layers; ++k) {
        const uint8_t *e = blob + FR_BLOB_HEADER_BYTES + FR_BLOB_LAYER_BYTES * (uint32_t)k;
        mlp_layer *l = &m.layers[k];
        l->n_in = get_u16(e);
        l->n_out = get_u16(e + 2);
        l->activation = e[4];
        if (l->n_in < 1 || l->n_out < 1 || l->n_out > (int)FR_MLP_MAX_WIDTH || l->activation > FR_ACT_ELU
            || e[5] != 0u || e[6] != 0u || e[7] != 0u || l->n_in != (k == 0 ? dim : m.layers[k - 1].n_out))
            return FR_NACK_CTRL_FORMAT;
    }
    if (m.layers[m.n_layers - 1].n_out != 1)
        return FR_NACK_CTRL_FORMAT;
    if (m.normalize) {
        if ((uint64_t)at + 16u * (uint64_t)dim > n)
            return FR_NACK_CTRL_FORMAT;
        for (int i = 0; i < dim; ++i) {
            m.mean[i] = get_f64(blob + at + 8u * (uint32_t)i);
            m.std[i] = get_f64(blob + at + 8u * (uint32_t)(dim + i));
            if (!isfinite(m.mean[i]) || !(m.std[i] > 0.0) || !isfinite(m.std[i]))
                return FR_NACK_CTRL_FORMAT;
        }
        at += 16u * (uint32_t)dim;
    }
    uint64_t need = (uint64_t)at + 4u * (uint64_t)m.n_selftest * (uint64_t)(dim + 1);
    if (need > n)
        return FR_NACK_CTRL_FORMAT;
    const float *f = (const float *)(const void *)(blob + at); /* 4-byte aligned: blob and at are */
    m.selftest_obs = f;
    m.selftest_action = f + (ptrdiff_t)m.n_selftest * dim;
    at = (uint32_t)need;
    for (int k = 0; k < m.n_layers; ++k) {
        mlp_layer *l = &m.layers[k];
        need = (uint64_t)at + 4u * ((uint64_t)l->n_out * (uint64_t)l->n_in + (uint64_t)l->n_out);
        if (need > n)
            return FR_NACK_CTRL_FORMAT;
        l->W = (const float *)(const void *)(blob + at);
        l->b = l->W + (ptrdiff_t)l->n_out * l->n_in;
        for (uint32_t i = 0; i < (uint32_t)(l->n_out * (l->n_in + 1)); ++i)
            if (!isfinite(l->W[i]))
                return FR_NACK_CTRL_FORMAT;
        at = (uint32_t)need;
    }
    if (at != n)
        return FR_NACK_CTRL_FORMAT;
    model = m;
    return 0;
}

static const fr_onboard *mlp_install(uint32_t n, uint32_t crc32)
{
    if (fr_mlp_parse((const uint8_t *)mlp_buffer, n) != 0)
        return NULL;
    const uint8_t *blob = (const uint8_t *)mlp_buffer;
    mlp_onboard.id.period_us = get_u32(blob + 12);
    mlp_onboard.id.theta_cpr = get_u32(blob + 16);
    mlp_onboard.id.alpha_cpr = get_u32(blob + 20);
    mlp_onboard.id.weights_bytes = n;
    mlp_onboard.id.weights_crc32 = crc32;
    mlp_onboard.obs_dim = (uint8_t)model.obs.obs_dim;
    mlp_onboard.state = &mlp_state;
    mlp_onboard.begin = mlp_begin;
    mlp_onboard.step = mlp_step;
    mlp_onboard.selftest = mlp_selftest;
    return &mlp_onboard;
}

const fr_loader *fr_mlp_loader(uint32_t capacity_bytes, uint32_t period_us, uint32_t (*clock_us)(void))
{
    mlp_loader.buffer = (uint8_t *)mlp_buffer;
    mlp_loader.capacity = capacity_bytes < (uint32_t)sizeof mlp_buffer ? capacity_bytes : (uint32_t)sizeof mlp_buffer;
    mlp_loader.period_us = period_us;
    mlp_loader.install = mlp_install;
    mlp_onboard.clock_us = clock_us;
    return &mlp_loader;
}

float fr_mlp_action(const float *obs) { return mlp_act(obs); }

const char *fr_mlp_env_id(void) { return model.env_id; }
const uint8_t *fr_mlp_digest(void) { return model.digest; }

#if defined(FR_MLP_POSIX_CLOCK)
#include <time.h>
static uint32_t posix_clock_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)((uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u);
}

const fr_loader *fr_mlp_posix_loader(uint32_t capacity_bytes, uint32_t period_us)
{
    return fr_mlp_loader(capacity_bytes, period_us, posix_clock_us);
}
#endif
