"""Export a policy or a built-in controller to a self-contained C11 module: `furuta-gym export POLICY --c DIR`.

DIR gets the controller runtime (`fr_ctrl.h`, `fr_ctrl.c`, from furuta_gym/firmware/controller/) and the
generated module `PREFIX.h` / `PREFIX.c` (default prefix `fr_policy`): no malloc, fixed sizes, the weights
as `static const float` arrays, and

- the observation pipeline exactly as the environment computes it from encoder counts: reading = zero +
  count * 2 pi / cpr [rad] (the rig's count 0: arm at power-up, pendulum hanging, `COUNT_ZERO`), the backward
  difference at the control period, the env's low-pass filter and its state, the trig (or angle) features,
  the previous clipped action for Furuta-v1 policies (`PREFIX_reset`, `PREFIX_observe`);
- the actor as trained (SAC / TQC of Stable-Baselines3, SAC of Stable-Baselines-JAX: the dense layers and
  their activation, the tanh squashing, the action-space rescaling; VecNormalize statistics folded in), or
  the LQR balance / energy swing-up of `furuta_gym.sim.controllers` built as `ControllerPolicy` builds them
  (`PREFIX_act`), and both in one call per period (`PREFIX_step`);
- the action-to-command scaling of `FurutaReal-v0` (`PREFIX_command_mV`) and a self-test of a few
  observations whose expected actions come from the policy's own `predict` (`PREFIX_selftest`);
- constants: the env id, the control period, the encoder resolution it expects, V_cmd_max, the multiply-add
  count, and a SHA-256 digest and CRC-32 of the weights blob (`PREFIX_weights.bin`, also written);
- for an MLP actor, the controller blob a board loads over the wire (`PREFIX_controller.bin`,
  `controller_blob`: the same numbers, the self-test vector, the digest; firmware/PROTOCOL.md).

`manifest.json` records the same. Build with `-std=c11 -ffp-contract=off` (no -ffast-math), link `-lm`.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from furuta_gym.benchmark.policies import SB3Policy, policy_env, resolve_shipped, vecnormalize_beside
from furuta_gym.envs.base import build_task, env_class
from furuta_gym.envs.furuta_real_v0 import COUNT_ZERO
from furuta_gym.sim import controllers
from furuta_gym.sim.params import FurutaParams
from furuta_gym.sim.sensors import count_resolution

#: The runtime every exported module compiles with, copied beside it.
RUNTIME_DIR = Path(__file__).resolve().parents[1] / "firmware" / "controller"
RUNTIME_FILES = ("fr_ctrl.h", "fr_ctrl.c")
#: Algorithms whose actor `actor_spec` reads (a squashed-Gaussian MLP).
ACTOR_ALGOS = ("sac", "tqc", "sbx_sac")
_ACTIVATIONS = {"identity": "FR_ACT_IDENTITY", "relu": "FR_ACT_RELU", "tanh": "FR_ACT_TANH", "elu": "FR_ACT_ELU"}
#: The env a built-in controller is exported for unless told.
CONTROLLER_ENVS = {"lqr": "FurutaBalance-v0", "energy": "Furuta-v0"}


@dataclass(frozen=True)
class Dense:
    """One layer y = activation(weight x + bias): weight (n_out, n_in) float32, bias (n_out,) float32."""

    weight: np.ndarray
    bias: np.ndarray
    activation: str


@dataclass(frozen=True)
class ActorSpec:
    """A deterministic actor: normalization (mean, std, clip) or None, the layers (the last one tanh for
    squashed SAC), then the action-space rescaling low + (a + 1) (high - low) / 2."""

    layers: tuple[Dense, ...]
    normalizer: tuple[np.ndarray, np.ndarray, float] | None
    action_low: float
    action_high: float
    algo: str

    @property
    def macs(self) -> int:
        """Multiply-adds per call: the layers' weights (plus one per normalized input)."""
        n = sum(layer.weight.size for layer in self.layers)
        return n + (len(self.layers[0].weight[0]) if self.normalizer is not None else 0)


@dataclass(frozen=True)
class ObservationSpec:
    """The env's observation pipeline from counts (see the module docstring)."""

    env_id: str
    period: float
    observation: str
    observe_command: bool
    columns: tuple[str, ...]
    filter_order: int
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    x_unit: np.ndarray
    cpr: tuple[int, int]
    zero: tuple[float, float]
    params: FurutaParams

    @property
    def resolution(self) -> np.ndarray:
        """[rad/count] of theta, alpha, computed as FurutaRealEnv computes it."""
        return count_resolution(self.cpr)


def observation_spec(
    env_id: str,
    env_kwargs: dict[str, Any] | None = None,
    cpr: tuple[int, int] | None = None,
    zero: Sequence[float] = tuple(COUNT_ZERO),
) -> ObservationSpec:
    """The observation pipeline of `env_id` configured with `env_kwargs`, as `FurutaRealEnv` builds it.

    cpr: (theta, alpha) encoder counts per revolution (default: the env's params' encoder_cpr, both axes);
    zero: the angles of count 0 [rad].
    """
    cls, registered = env_class(env_id)
    cfg = cls.config(**{**registered, **(env_kwargs or {})})
    task = build_task(cfg, 1)
    params: FurutaParams = cfg["params"]
    counts = (params.encoder_cpr, params.encoder_cpr) if cpr is None else tuple(int(c) for c in cpr)
    if len(counts) != 2 or min(counts) < 1:
        raise ValueError(f"cpr must be two encoder resolutions >= 1 count/rev, got {cpr!r}")
    z = tuple(float(v) for v in zero)
    if len(z) != 2 or not np.all(np.isfinite(z)):
        raise ValueError(f"zero must be two finite angles [rad], got {zero!r}")
    e = task.encoders
    return ObservationSpec(
        env_id=env_id,
        period=float(task.period),
        observation=task.observation,
        observe_command=bool(task.task.observe_command),
        columns=tuple(task.obs_columns),
        filter_order=task.sensor_config.filter_order,
        Ad=np.array(e.Ad, float),
        Bd=np.array(e.Bd, float),
        C=np.array(e.C, float),
        x_unit=np.array(e._x_unit, float),
        cpr=(int(counts[0]), int(counts[1])),
        zero=(z[0], z[1]),
        params=params,
    )


# ---------------------------------------------------------------------------------------------- actors
def _jax_activation(fn: Any) -> str:
    name = getattr(fn, "__name__", "") or getattr(getattr(fn, "fun", None), "__name__", "")
    if name not in _ACTIVATIONS:
        raise ValueError(f"C export: unsupported activation {name!r} (use one of {sorted(_ACTIVATIONS)})")
    return name


def _torch_activation(module: Any) -> str:
    import torch

    if isinstance(module, torch.nn.ReLU):
        return "relu"
    if isinstance(module, torch.nn.Tanh):
        return "tanh"
    if isinstance(module, torch.nn.ELU) and module.alpha == 1.0:
        return "elu"
    if isinstance(module, torch.nn.Identity):
        return "identity"
    raise ValueError(f"C export: unsupported activation module {module!r} (ReLU, Tanh, ELU(alpha=1), Identity)")


def actor_spec(policy: SB3Policy) -> ActorSpec:
    """The deterministic actor of a loaded SAC / TQC (SB3) or SAC (SBX) policy."""
    model = policy.model
    if policy.algo not in ACTOR_ALGOS:
        raise ValueError(f"C export supports the actors of {ACTOR_ALGOS}, not {policy.algo!r}")
    space = model.action_space
    if space.shape != (1,):
        raise ValueError(f"C export needs a one-dimensional action, got shape {space.shape}")
    if len(model.observation_space.shape) != 1:
        raise ValueError(f"C export needs a flat observation, got shape {model.observation_space.shape}")
    layers: list[Dense] = []
    if policy.algo == "sbx_sac":
        actor = model.policy.actor
        if type(actor).__name__ != "SquashedGaussianActor":
            raise ValueError(f"C export of an SBX {type(actor).__name__} actor is not supported (SAC's MLP only)")
        activation = _jax_activation(model.policy.activation_fn)
        params = model.policy.actor_state.params["params"]
        n_hidden = len(model.policy.net_arch_pi)
        for i in range(n_hidden + 1):  # hidden layers, then the mean head (Dense_{n+1} is the log-std head)
            kernel, bias = (np.asarray(params[f"Dense_{i}"][k], np.float32) for k in ("kernel", "bias"))
            layers.append(Dense(np.ascontiguousarray(kernel.T), bias.copy(), activation if i < n_hidden else "tanh"))
    else:
        import torch

        actor = model.policy.actor
        if getattr(actor, "use_sde", False):
            raise ValueError("C export of a gSDE actor is not supported (train with use_sde=False)")
        if type(actor.features_extractor).__name__ != "FlattenExtractor":
            raise ValueError(f"C export: unsupported features extractor {type(actor.features_extractor).__name__}")
        modules = list(actor.latent_pi)
        linears = [m for m in modules if isinstance(m, torch.nn.Linear)]
        for k, linear in enumerate(linears):
            following = modules[
                modules.index(linear) + 1 : modules.index(linears[k + 1]) if k + 1 < len(linears) else None
            ]
            if len(following) > 1:
                raise ValueError(f"C export: more than one module after a Linear layer: {following}")
            act = _torch_activation(following[0]) if following else "identity"
            layers.append(Dense(*_torch_linear(linear), act))
        layers.append(Dense(*_torch_linear(actor.mu), "tanh"))
    for k in range(1, len(layers)):
        if layers[k].weight.shape[1] != layers[k - 1].weight.shape[0]:
            raise ValueError(
                f"C export: layer {k} takes {layers[k].weight.shape[1]} inputs, gets {layers[k - 1].weight.shape[0]}"
            )
    if layers[0].weight.shape[1] != model.observation_space.shape[0]:
        raise ValueError("C export: the first layer's width is not the observation's")
    from furuta_gym.rl.export import obs_normalizer

    for layer in layers:
        if not (np.all(np.isfinite(layer.weight)) and np.all(np.isfinite(layer.bias))):
            raise ValueError("C export: the policy has a non-finite weight")
    return ActorSpec(tuple(layers), obs_normalizer(policy), float(space.low[0]), float(space.high[0]), policy.algo)


def _torch_linear(linear: Any) -> tuple[np.ndarray, np.ndarray]:
    w = linear.weight.detach().cpu().numpy().astype(np.float32)
    b = (
        linear.bias.detach().cpu().numpy().astype(np.float32)
        if linear.bias is not None
        else np.zeros(len(w), np.float32)
    )
    return np.ascontiguousarray(w), b


# ---------------------------------------------------------------------------------------------- C text
def _f32(values: Any) -> list[str]:
    """C float literals that round-trip each float32 value exactly."""
    return [np.format_float_scientific(np.float32(v), unique=True) + "f" for v in np.asarray(values).ravel()]


def _f64(v: float) -> str:
    """A C double literal of v exactly (the shortest repr that round-trips)."""
    v = float(v)
    if not np.isfinite(v):
        raise ValueError(f"C export: a non-finite constant {v!r}")
    text = repr(v)
    return text if any(c in text for c in ".en") else text + ".0"


def _array(values: list[str], per_line: int = 8, indent: str = "    ") -> str:
    lines = [", ".join(values[i : i + per_line]) for i in range(0, len(values), per_line)]
    return "{\n" + ",\n".join(indent + line for line in lines) + "\n}"


def _matrix(w: np.ndarray) -> str:
    rows = [_array(_f32(row), indent="        ").replace("\n}", "\n    }") for row in w]
    return "{\n    " + ",\n    ".join(rows) + "\n}"


def _obs_config(spec: ObservationSpec, prefix: str) -> str:
    n = len(spec.Bd)
    pad = lambda vals: [_f64(v) for v in vals] + ["0.0"] * (2 - len(vals))  # noqa: E731
    Ad = [pad(spec.Ad[r]) for r in range(n)] + [["0.0", "0.0"]] * (2 - n)
    mode = "FR_OBS_TRIG" if spec.observation == "trig" else "FR_OBS_ANGLES"
    return (
        f"static const fr_obs_config {prefix}_obs_config = {{\n"
        f"    {_f64(spec.period)}, {_f64(1.0 / spec.period)},\n"
        f"    {{{', '.join(_f64(r) for r in spec.resolution)}}},\n"
        f"    {n},\n"
        f"    {{{{{', '.join(Ad[0])}}}, {{{', '.join(Ad[1])}}}}},\n"
        f"    {{{', '.join(pad(spec.Bd))}}},\n"
        f"    {{{', '.join(pad(spec.C))}}},\n"
        f"    {{{', '.join(pad(spec.x_unit))}}},\n"
        f"    {mode}, {int(spec.observe_command)}, {len(spec.columns)}\n"
        "};\n"
    )


def _blob(arrays: Sequence[np.ndarray]) -> bytes:
    """The weights blob: each array little-endian (float32 or float64) in order."""
    return b"".join(np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<")).tobytes() for a in arrays)


@dataclass(frozen=True)
class _Module:
    """What a controller kind contributes to the generated source."""

    kind: str
    definitions: str  # static const data and helper functions
    act_body: str  # the body of PREFIX_act(s, obs)
    blob: bytes
    macs: int
    layout: list[dict[str, Any]]


def _actor_module(actor: ActorSpec, prefix: str, obs_dim: int) -> _Module:
    defs, arrays, layout = [], [], []
    for i, layer in enumerate(actor.layers):
        n_out, n_in = layer.weight.shape
        defs.append(f"static const float {prefix}_W{i}[{n_out}][{n_in}] = {_matrix(layer.weight)};\n")
        defs.append(f"static const float {prefix}_b{i}[{n_out}] = {_array(_f32(layer.bias))};\n")
        arrays += [layer.weight.astype(np.float32), layer.bias.astype(np.float32)]
        layout.append({"layer": i, "n_in": int(n_in), "n_out": int(n_out), "activation": layer.activation})
    body = [f"    double z[{obs_dim}];"]
    widths = [layer.weight.shape[0] for layer in actor.layers]
    for i, w in enumerate(widths):
        body.append(f"    double h{i}[{w}];")
    body.append("    float a;")
    body.append("    (void)s;")
    if actor.normalizer is not None:
        mean, std, clip = actor.normalizer
        defs.append(f"static const double {prefix}_obs_mean[{obs_dim}] = {_array([_f64(v) for v in mean])};\n")
        defs.append(f"static const double {prefix}_obs_std[{obs_dim}] = {_array([_f64(v) for v in std])};\n")
        clip = min(clip, 1e30)
        arrays += [np.asarray(mean, np.float64), np.asarray(std, np.float64), np.array([clip], np.float64)]
        body += [
            f"    for (int i = 0; i < {obs_dim}; ++i) {{ /* SB3Policy.normalize, in double */",
            f"        double v = ((double)obs[i] - {prefix}_obs_mean[i]) / {prefix}_obs_std[i];",
            f"        v = v < -{_f64(clip)} ? -{_f64(clip)} : (v > {_f64(clip)} ? {_f64(clip)} : v);",
            "        z[i] = (double)(float)v; /* normalize's float32 result */",
            "    }",
        ]
    else:
        body.append(f"    for (int i = 0; i < {obs_dim}; ++i) {{ z[i] = (double)obs[i]; }}")
    x = "z"
    for i, layer in enumerate(actor.layers):
        n_out, n_in = layer.weight.shape
        body.append(
            f"    fr_dense(&{prefix}_W{i}[0][0], {prefix}_b{i}, {x}, h{i}, {n_in}, {n_out}, {_ACTIVATIONS[layer.activation]});"
        )
        x = f"h{i}"
    low, high = np.float32(actor.action_low), np.float32(actor.action_high)
    body += [
        f"    a = (float){x}[0];",
        "    a = a < -1.0f ? -1.0f : (a > 1.0f ? 1.0f : a);",
        f"    return ({_f32(low)[0]}) + 0.5f * (a + 1.0f) * ({_f32(high - low)[0]}); /* low + (a + 1) (high - low) / 2 */",
    ]
    return _Module("mlp", "\n".join(defs), "\n".join(body), _blob(arrays), actor.macs, layout)


def _drive_config(p: FurutaParams, prefix: str) -> tuple[str, list[float]]:
    values = [p.K_T * p.K_A * p.V_cmd_max, p.R, p.K_T, p.K_A * p.V_cmd_max]
    drive = "FR_DRIVE_CURRENT" if p.drive == "current" else "FR_DRIVE_VOLTAGE"
    text = f"static const fr_drive_config {prefix}_drive = {{{drive}, {', '.join(_f64(v) for v in values)}}};\n"
    return text, [float(p.drive != "current"), *values]


def _lqr_values(lqr: controllers.LQRBalance) -> list[float]:
    clip = lqr.theta_clip
    return [*np.asarray(lqr.K, float).reshape(4), float(clip is not None), 0.0 if clip is None else float(clip)]


def _lqr_literal(values: list[float]) -> str:
    K, clip_on, clip = values[:4], int(values[4]), values[5]
    return f"{{{{{', '.join(_f64(k) for k in K)}}}, {clip_on}, {_f64(clip)}}}"


def _controller_module(name: str, ctrl: Any, spec: ObservationSpec, prefix: str) -> _Module:
    drive_text, drive_values = _drive_config(ctrl.params, prefix)
    obs_mode = "FR_OBS_TRIG" if spec.observation == "trig" else "FR_OBS_ANGLES"
    if name == "lqr":
        values = _lqr_values(ctrl)
        defs = drive_text + f"static const fr_lqr_config {prefix}_lqr = {_lqr_literal(values)};\n"
        body = (
            "    double x[4];\n"
            f"    fr_track(s, {obs_mode}, obs, x);\n"
            f"    return fr_torque_to_action(&{prefix}_drive, fr_lqr_torque(&{prefix}_lqr, x), x[1]);"
        )
        macs = 4
    else:
        p, g = ctrl.params, ctrl.gains
        values = _lqr_values(ctrl.lqr)
        M11_0 = p.m1 * p.l11**2 + p.I1zz + p.J + p.m2 * p.l1**2  # the mass_matrix's constant part, in its order
        u_pump = g.pump_fraction * ctrl.u_max
        energy = [
            float(g.reduced),
            M11_0,
            p.m2 * p.l21**2 + p.I2zz,
            p.I2yy,
            p.C2,
            p.C3,
            p.C4,
            2 * p.C4,
            g.k_energy * u_pump,
            g.energy_ref,
            u_pump,
            ctrl.u_max,
            g.k_theta,
            g.k_theta_dot,
            g.theta_soft,
            g.lookahead,
            g.catch_alpha,
            g.release_alpha,
        ]
        defs = drive_text + (
            f"static const fr_energy_config {prefix}_energy = {{\n    {_lqr_literal(values)},\n"
            f"    {int(energy[0])}, {', '.join(_f64(v) for v in energy[1:])}\n}};\n"
        )
        values = values + energy
        body = (
            "    double x[4];\n"
            f"    fr_track(s, {obs_mode}, obs, x);\n"
            f"    return fr_torque_to_action(&{prefix}_drive, fr_energy_torque(&{prefix}_energy, s, x), x[1]);"
        )
        macs = 20
    blob = _blob([np.asarray(drive_values + values, np.float64)])
    return _Module(name, defs, body, blob, macs, [{"controller": name, "constants": len(drive_values + values)}])


def _selftest(prefix: str, obs: np.ndarray, expected: np.ndarray) -> str:
    n, dim = obs.shape
    return (
        f"static const float {prefix}_selftest_obs[{n}][{dim}] = {_matrix(obs)};\n"
        f"static const float {prefix}_selftest_action[{n}] = {_array(_f32(expected))};\n"
        "\n"
        f"float {prefix}_selftest(void)\n"
        "{\n"
        "    fr_ctrl_state s;\n"
        "    float worst = 0.0f;\n"
        f"    {prefix}_reset(&s, 0, 0, {prefix.upper()}_THETA_ZERO, {prefix.upper()}_ALPHA_ZERO, 0.0, 0.0, 0);\n"
        f"    for (int k = 0; k < {n}; ++k) {{\n"
        f"        const float e = fabsf({prefix}_act(&s, {prefix}_selftest_obs[k]) - {prefix}_selftest_action[k]);\n"
        "        worst = e > worst || e != e ? e : worst;\n"
        "    }\n"
        "    return worst;\n"
        "}\n"
    )


def _header(prefix: str, spec: ObservationSpec, constants: dict[str, str]) -> str:
    P = prefix.upper()
    lines = "\n".join(f"#define {P}_{k} {v}" for k, v in constants.items())
    return f"""/* {prefix}: generated by `furuta-gym export ... --c` (furuta_gym.rl.export_c); do not edit.
 * The controller of {constants["NAME"]} for {spec.env_id}; see fr_ctrl.h for the runtime. Per control period:
 * read the counts, a = {prefix}_step(&s, theta_count, alpha_count, NULL), drive {prefix}_command_mV(a, limit).
 */
#ifndef {P}_H
#define {P}_H

#include <stdint.h>

#include "fr_ctrl.h"

#ifdef __cplusplus
extern "C" {{
#endif

{lines}

/* Start an episode from counts: zero [rad] the angles of count 0 ({P}_THETA_ZERO, {P}_ALPHA_ZERO on the rig),
 * theta_dot, alpha_dot [rad/s] the rates the filter starts at (0 at rest); obs (may be NULL) gets the first
 * observation. */
void {prefix}_reset(fr_ctrl_state *s, int32_t theta_count, int32_t alpha_count, double theta_zero, double alpha_zero,
    double theta_dot, double alpha_dot, float *obs);
/* reset, then the first action (remembered as the next observation's previous command): an episode's start. */
float {prefix}_begin(fr_ctrl_state *s, int32_t theta_count, int32_t alpha_count, double theta_zero, double alpha_zero,
    double theta_dot, double alpha_dot, float *obs);
/* One period's counts through the estimator; obs ({P}_OBS_DIM floats) gets the observation. */
void {prefix}_observe(fr_ctrl_state *s, int32_t theta_count, int32_t alpha_count, float *obs);
/* The action (normalized, [-1, 1]) of an observation, as the policy's predict gives it. */
float {prefix}_act(fr_ctrl_state *s, const float *obs);
/* observe, act, and remember the clipped action as the next observation's previous command; obs may be NULL. */
float {prefix}_step(fr_ctrl_state *s, int32_t theta_count, int32_t alpha_count, float *obs);
/* Amplifier command [mV] of an action: round(a V_cmd_max 1000) clamped to +-cmd_limit_mV (FurutaReal-v0). */
int32_t {prefix}_command_mV(float action, int32_t cmd_limit_mV);
/* The largest |act - expected| over {P}_SELFTEST_N observations whose expected actions are the policy's own. */
float {prefix}_selftest(void);

extern const fr_controller {prefix}_controller;

#ifdef __cplusplus
}}
#endif

#endif
"""


def _source(prefix: str, spec: ObservationSpec, module: _Module, selftest: str) -> str:
    return f"""/* {prefix}: generated by `furuta-gym export ... --c` (furuta_gym.rl.export_c); do not edit. */
#include "{prefix}.h"

#include <math.h>
#include <stddef.h>

{_obs_config(spec, prefix)}
{module.definitions}
void {prefix}_reset(fr_ctrl_state *s, int32_t theta_count, int32_t alpha_count, double theta_zero, double alpha_zero,
    double theta_dot, double alpha_dot, float *obs)
{{
    fr_obs_start(&{prefix}_obs_config, &s->obs, theta_count, alpha_count, theta_zero, alpha_zero, theta_dot, alpha_dot);
    s->theta = 0.0;
    s->tracking = 0;
    s->mode = FR_MODE_PUMP;
    if (obs != NULL) {{
        fr_obs_features(&{prefix}_obs_config, &s->obs, obs);
    }}
}}

/* The action of observation o; it becomes the previous action (clipped), and o is copied to obs (if not NULL). */
static float {prefix}_act_on(fr_ctrl_state *s, const float *o, float *obs)
{{
    float a = {prefix}_act(s, o);
    s->obs.prev_action = a < -1.0f ? -1.0f : (a > 1.0f ? 1.0f : a);
    if (obs != NULL) {{
        for (int i = 0; i < {len(spec.columns)}; ++i) {{
            obs[i] = o[i];
        }}
    }}
    return a;
}}

float {prefix}_begin(fr_ctrl_state *s, int32_t theta_count, int32_t alpha_count, double theta_zero, double alpha_zero,
    double theta_dot, double alpha_dot, float *obs)
{{
    float o[{len(spec.columns)}];
    {prefix}_reset(s, theta_count, alpha_count, theta_zero, alpha_zero, theta_dot, alpha_dot, o);
    return {prefix}_act_on(s, o, obs);
}}

void {prefix}_observe(fr_ctrl_state *s, int32_t theta_count, int32_t alpha_count, float *obs)
{{
    fr_obs_update(&{prefix}_obs_config, &s->obs, theta_count, alpha_count);
    fr_obs_features(&{prefix}_obs_config, &s->obs, obs);
}}

float {prefix}_act(fr_ctrl_state *s, const float *obs)
{{
{module.act_body}
}}

float {prefix}_step(fr_ctrl_state *s, int32_t theta_count, int32_t alpha_count, float *obs)
{{
    float o[{len(spec.columns)}];
    {prefix}_observe(s, theta_count, alpha_count, o);
    return {prefix}_act_on(s, o, obs);
}}

int32_t {prefix}_command_mV(float action, int32_t cmd_limit_mV)
{{
    return fr_command_mV(action, {prefix.upper()}_V_CMD_MAX, cmd_limit_mV);
}}

{selftest}
const fr_controller {prefix}_controller = {{
    {prefix.upper()}_NAME, {prefix.upper()}_ENV_ID, {prefix.upper()}_OBS_DIM, {prefix.upper()}_PERIOD_S,
    {prefix.upper()}_THETA_CPR, {prefix.upper()}_ALPHA_CPR,
    {prefix}_reset, {prefix}_begin, {prefix}_observe, {prefix}_act, {prefix}_step, {prefix}_command_mV, {prefix}_selftest
}};
"""


# ---------------------------------------------------------------------------------------------- the blob
#: The controller blob a board loads over the wire (firmware/PROTOCOL.md, "The controller blob"; evaluated by
#: firmware/controller/fr_mlp.c): magic, header size, layer-table entry size, the env id's field size.
BLOB_MAGIC, BLOB_HEADER_BYTES, BLOB_LAYER_BYTES, BLOB_ENV_ID_BYTES = b"FRC1", 248, 8, 32
_ACT_CODES = {"identity": 0, "relu": 1, "tanh": 2, "elu": 3}


def controller_blob(
    actor: ActorSpec, spec: ObservationSpec, selftest_obs: np.ndarray, expected: np.ndarray, digest: str
) -> bytes:
    """The controller blob of an MLP actor and its observation pipeline: the same numbers the generated module
    holds (obs config, normalizer, layers, action rescaling, V_cmd_max), its self-test vector and the SHA-256
    `digest` of the module's weights blob. Little-endian, float64 / float32 as the module declares them."""
    import struct

    obs_dim = len(spec.columns)
    n = len(spec.Bd)
    if not 1 <= n <= 2 or obs_dim > 7:
        raise ValueError(f"controller blob: filter order {spec.filter_order} / {obs_dim} observations not supported")
    pad = lambda vals: [float(v) for v in vals] + [0.0] * (2 - len(vals))  # noqa: E731
    Ad = [pad(spec.Ad[r]) for r in range(n)] + [[0.0, 0.0]] * (2 - n)
    res = spec.resolution
    doubles = [spec.period, 1.0 / spec.period, res[0], res[1], *Ad[0], *Ad[1], *pad(spec.Bd), *pad(spec.C)]
    doubles += [*pad(spec.x_unit), spec.zero[0], spec.zero[1]]
    env = spec.env_id.encode("ascii")
    if len(env) > BLOB_ENV_ID_BYTES:
        raise ValueError(f"controller blob: env id {spec.env_id!r} longer than {BLOB_ENV_ID_BYTES} bytes")
    clip = min(actor.normalizer[2], 1e30) if actor.normalizer is not None else 0.0
    obs = np.asarray(selftest_obs, np.float32)
    if obs.ndim != 2 or obs.shape[1] != obs_dim or not 1 <= len(obs) <= 64:
        raise ValueError(f"controller blob: self-test observations of shape {obs.shape}, need (1..64, {obs_dim})")
    header = struct.pack(
        "<4sIfIII32sBBBBBBBB16dddff32s",
        BLOB_MAGIC,
        0,  # the total size, patched below
        1.0,
        int(round(spec.period * 1e6)),
        spec.cpr[0],
        spec.cpr[1],
        env,
        0 if spec.observation == "trig" else 1,
        int(spec.observe_command),
        max(spec.filter_order, 1),
        obs_dim,
        len(actor.layers),
        int(actor.normalizer is not None),
        len(obs),
        0,
        *(float(v) for v in doubles),
        float(spec.params.V_cmd_max),
        float(clip),
        float(np.float32(actor.action_low)),
        float(np.float32(actor.action_high)),
        bytes.fromhex(digest),
    )
    assert len(header) == BLOB_HEADER_BYTES, len(header)
    parts = [header]
    for layer in actor.layers:
        n_out, n_in = layer.weight.shape
        parts.append(struct.pack("<HHB3x", n_in, n_out, _ACT_CODES[layer.activation]))
    if actor.normalizer is not None:
        mean, std, _ = actor.normalizer
        parts.append(_blob([np.asarray(mean, np.float64), np.asarray(std, np.float64)]))
    parts.append(_blob([obs, np.asarray(expected, np.float32)]))
    for layer in actor.layers:
        parts.append(_blob([layer.weight.astype(np.float32), layer.bias.astype(np.float32)]))
    blob = bytearray(b"".join(parts))
    struct.pack_into("<I", blob, 4, len(blob))
    return bytes(blob)


# ---------------------------------------------------------------------------------------------- export
def _c_string(text: str) -> str:
    if not all(32 <= ord(c) < 127 and c not in '"\\' for c in text):
        raise ValueError(f"C export: {text!r} cannot be a plain C string")
    return f'"{text}"'


def reference_controller(name: str, spec: ObservationSpec) -> Any:
    """The Python controller `ControllerPolicy` builds for the env of `spec` (nominal rig, its period)."""
    return controllers.make_controller(name, spec.params, spec.period, observation=spec.observation)


def export_c(
    policy: str | Path,
    out_dir: str | Path,
    *,
    env_id: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
    algo: str | None = None,
    vecnormalize: str | Path | None = None,
    prefix: str = "fr_policy",
    cpr: tuple[int, int] | None = None,
    zero: Sequence[float] = tuple(COUNT_ZERO),
    n_selftest: int = 4,
    seed: int = 0,
) -> dict[str, Any]:
    """Write the C module of `policy` (an SB3/SBX zip, "shipped[:NAME]", "lqr" or "energy") into `out_dir`.

    env_id: the env it runs in (default: the policy's training env, `policy_env`; lqr: FurutaBalance-v0,
    energy: Furuta-v0); env_kwargs: that env's settings (sensors, control_freq, params...). vecnormalize: the
    statistics to fold in (default: beside the zip). Returns the manifest (also `out_dir/manifest.json`).
    """
    if not re.fullmatch(r"[a-z_][a-z0-9_]{0,30}", prefix):
        raise ValueError(f"prefix must be a lower-case C identifier of at most 31 characters, got {prefix!r}")
    if prefix == "fr_ctrl":
        raise ValueError("prefix 'fr_ctrl' is the runtime's own name")
    if not (isinstance(n_selftest, int) and 1 <= n_selftest <= 64):
        raise ValueError(f"n_selftest must be 1..64, got {n_selftest!r}")
    name = str(policy)
    from furuta_gym.rl.export import sample_observations

    if name in controllers.CONTROLLERS:
        spec = observation_spec(env_id or CONTROLLER_ENVS[name], env_kwargs, cpr, zero)
        module = _controller_module(name, reference_controller(name, spec), spec, prefix)
        reference = reference_controller(name, spec)
        obs = sample_observations(n_selftest, min(len(spec.columns), 6), seed)
        if spec.observe_command:
            obs = np.column_stack([obs, np.zeros(len(obs))]).astype(np.float32)
        expected = np.array([reference(o[:6])[0] for o in obs], np.float32)
        source: dict[str, Any] = {"kind": "controller", "name": name}
        actor = None
    else:
        path, shipped = resolve_shipped(name)
        if not Path(path).is_file():
            raise ValueError(f"policy file {path} does not exist")
        if vecnormalize is None:
            vecnormalize = vecnormalize_beside(path)
        elif not Path(vecnormalize).is_file():
            raise ValueError(f"VecNormalize statistics file {vecnormalize} does not exist")
        sb3 = SB3Policy(path, algo, vecnormalize)
        spec = observation_spec(env_id or policy_env(name), env_kwargs, cpr, zero)
        obs_dim = sb3.model.observation_space.shape[0]
        if obs_dim != len(spec.columns):
            raise ValueError(
                f"the policy takes {obs_dim} observations, {spec.env_id} gives {len(spec.columns)} {spec.columns}"
            )
        actor = actor_spec(sb3)
        module = _actor_module(actor, prefix, obs_dim)
        obs = sample_observations(n_selftest, min(obs_dim, 6), seed)
        if spec.observe_command:  # the previous command, last
            obs = np.column_stack([obs, np.random.default_rng(seed).uniform(-1, 1, len(obs))]).astype(np.float32)
        expected = sb3.act_batch(obs)[:, 0]
        source = {"kind": "sb3", "name": shipped or name, "path": str(path), "algo": sb3.algo}
        source["vecnormalize"] = None if vecnormalize is None else str(vecnormalize)
    digest = hashlib.sha256(module.blob).hexdigest()
    crc = zlib.crc32(module.blob) & 0xFFFFFFFF
    period_us = int(round(spec.period * 1e6))
    constants = {
        "NAME": _c_string(source["name"]),
        "KIND": _c_string(module.kind),
        "ENV_ID": _c_string(spec.env_id),
        "PERIOD_S": _f64(spec.period),
        "PERIOD_US": f"{period_us}",
        "THETA_CPR": f"{spec.cpr[0]}",
        "ALPHA_CPR": f"{spec.cpr[1]}",
        "THETA_ZERO": _f64(spec.zero[0]),
        "ALPHA_ZERO": _f64(spec.zero[1]),
        "V_CMD_MAX": _f64(spec.params.V_cmd_max),
        "OBS_DIM": f"{len(spec.columns)}",
        "OBSERVE_COMMAND": f"{int(spec.observe_command)}",
        "FILTER_ORDER": f"{spec.filter_order}",
        "MACS": f"{module.macs}",
        "WEIGHTS_BYTES": f"{len(module.blob)}",
        "WEIGHTS_SHA256": _c_string(digest),
        "WEIGHTS_CRC32": f"0x{crc:08x}u",
        "SELFTEST_N": f"{len(obs)}",
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for f in RUNTIME_FILES:
        shutil.copyfile(RUNTIME_DIR / f, out / f)
    (out / f"{prefix}.h").write_text(_header(prefix, spec, constants))
    (out / f"{prefix}.c").write_text(_source(prefix, spec, module, _selftest(prefix, obs, expected)))
    (out / f"{prefix}_weights.bin").write_bytes(module.blob)
    files = [*RUNTIME_FILES, f"{prefix}.h", f"{prefix}.c", f"{prefix}_weights.bin"]
    blob_info = None
    if actor is not None:  # an MLP: also the blob a board loads over the wire (deploy --on-board)
        blob = controller_blob(actor, spec, obs, expected, digest)
        (out / f"{prefix}_controller.bin").write_bytes(blob)
        files.append(f"{prefix}_controller.bin")
        blob_info = {"file": f"{prefix}_controller.bin", "bytes": len(blob), "crc32": f"0x{zlib.crc32(blob):08x}"}
    manifest = {
        **source,
        "prefix": prefix,
        "files": files,
        "env_id": spec.env_id,
        "env_kwargs": env_kwargs or {},
        "period_s": spec.period,
        "observation": list(spec.columns),
        "filter_order": spec.filter_order,
        "cpr": list(spec.cpr),
        "zero": list(spec.zero),
        "V_cmd_max": spec.params.V_cmd_max,
        "macs": module.macs,
        "layout": module.layout,
        "weights_bytes": len(module.blob),
        "weights_sha256": digest,
        "weights_crc32": f"0x{crc:08x}",
        "blob": blob_info,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


# ---------------------------------------------------------------------------------------------- building
#: The flags every build of an exported module uses: C11, warnings as errors, no FP contraction (the double
#: arithmetic must round as the Python reference does).
CFLAGS = ("-std=c11", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Werror")
#: The Teensy 4.1's Cortex-M7 with its double-precision FPU.
M7_FLAGS = ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-mthumb")


def _run(cmd: list[str]) -> str:
    import subprocess

    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stdout}{done.stderr}")
    return done.stdout


def _sources(module_dir: Path, prefix: str) -> list[str]:
    return [str(module_dir / f"{prefix}.c"), str(module_dir / "fr_ctrl.c")]


def build_harness(
    module_dir: str | Path,
    prefix: str = "fr_policy",
    out: str | Path | None = None,
    cc: str = "cc",
    extra: Sequence[str] = (),
) -> Path:
    """Compile the test harness (`firmware/controller/fr_ctrl_harness.c`) with an exported module; its path."""
    d = Path(module_dir)
    exe = Path(out) if out is not None else d / f"{prefix}_harness"
    harness = d / "fr_ctrl_harness.c"  # beside the module, so that it includes the module's own fr_ctrl.h
    shutil.copyfile(RUNTIME_DIR / harness.name, harness)
    _run(
        [
            cc,
            *CFLAGS,
            *extra,
            f"-I{d}",
            f"-DFR_CONTROLLER={prefix}_controller",
            str(harness),
            *_sources(d, prefix),
            "-lm",
            "-o",
            str(exe),
        ]
    )
    return exe


def build_shared(module_dir: str | Path, prefix: str = "fr_policy", cc: str = "cc") -> Path:
    """Compile an exported module as a shared library (for ctypes); its path."""
    d = Path(module_dir)
    lib = d / f"lib{prefix}.so"
    _run([cc, *CFLAGS, "-fPIC", "-shared", f"-I{d}", *_sources(d, prefix), "-lm", "-o", str(lib)])
    return lib


def build_m7(module_dir: str | Path, prefix: str = "fr_policy", cc: str = "arm-none-eabi-gcc") -> dict[str, Any]:
    """Cross-compile an exported module into a bare-metal Cortex-M7 image (`fr_ctrl_m7.c`); its
    `arm-none-eabi-size` figures {text, data, bss [bytes], flash = text + data, ram = data + bss, elf}."""
    d = Path(module_dir)
    elf = d / f"{prefix}_m7.elf"
    main = d / "fr_ctrl_m7.c"
    shutil.copyfile(RUNTIME_DIR / main.name, main)
    _run(
        [
            cc,
            *M7_FLAGS,
            *CFLAGS,
            "--specs=nosys.specs",
            f"-I{d}",
            f"-DFR_CONTROLLER={prefix}_controller",
            str(main),
            *_sources(d, prefix),
            "-lm",
            "-o",
            str(elf),
        ]
    )
    size_tool = cc[: -len("gcc")] + "size" if cc.endswith("gcc") else "arm-none-eabi-size"
    text, data, bss = (int(v) for v in _run([size_tool, str(elf)]).splitlines()[1].split()[:3])
    return {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss, "elf": str(elf)}


class CController:
    """An exported module built as a shared library (`build_shared`), called through ctypes: the Python
    side of the parity tests and of a host loop that runs the same C as the board."""

    def __init__(self, lib: str | Path, prefix: str = "fr_policy", obs_dim: int | None = None) -> None:
        import ctypes

        self._ct = ctypes
        self.lib = ctypes.CDLL(str(lib))
        i32, f64, fptr, vp = ctypes.c_int32, ctypes.c_double, ctypes.POINTER(ctypes.c_float), ctypes.c_void_p
        self.lib.fr_ctrl_state_size.restype = ctypes.c_ulong
        self.state = ctypes.create_string_buffer(int(self.lib.fr_ctrl_state_size()))
        fns = {
            "reset": (None, [vp, i32, i32, f64, f64, f64, f64, fptr]),
            "begin": (ctypes.c_float, [vp, i32, i32, f64, f64, f64, f64, fptr]),
            "observe": (None, [vp, i32, i32, fptr]),
            "act": (ctypes.c_float, [vp, fptr]),
            "step": (ctypes.c_float, [vp, i32, i32, fptr]),
            "command_mV": (i32, [ctypes.c_float, i32]),
            "selftest": (ctypes.c_float, []),
        }
        self._fn: dict[str, Any] = {}
        for name, (restype, argtypes) in fns.items():
            fn = getattr(self.lib, f"{prefix}_{name}")
            fn.restype, fn.argtypes = restype, argtypes
            self._fn[name] = fn
        self.obs_dim = obs_dim if obs_dim is not None else FR_CTRL_MAX_OBS
        self.obs = np.zeros(FR_CTRL_MAX_OBS, np.float32)
        self._obs_ptr = self.obs.ctypes.data_as(fptr)

    def begin(self, counts: Sequence[int], zero: Sequence[float], rates: Sequence[float] = (0.0, 0.0)) -> float:
        """Start an episode from counts (theta, alpha); the first action. `self.obs` holds the observation."""
        return float(
            self._fn["begin"](
                self.state, int(counts[0]), int(counts[1]), *map(float, zero), *map(float, rates), self._obs_ptr
            )
        )

    def step(self, counts: Sequence[int]) -> float:
        """One period: the action of these counts. `self.obs` holds the observation."""
        return float(self._fn["step"](self.state, int(counts[0]), int(counts[1]), self._obs_ptr))

    def act(self, obs: np.ndarray) -> float:
        """The action of one observation (float32)."""
        o = np.ascontiguousarray(obs, np.float32)
        return float(self._fn["act"](self.state, o.ctypes.data_as(self._ct.POINTER(self._ct.c_float))))

    def command_mV(self, action: float, cmd_limit_mV: int) -> int:
        return int(self._fn["command_mV"](float(action), int(cmd_limit_mV)))

    def selftest(self) -> float:
        return float(self._fn["selftest"]())


#: The largest observation the runtime holds (fr_ctrl.h FR_CTRL_MAX_OBS).
FR_CTRL_MAX_OBS = 8
