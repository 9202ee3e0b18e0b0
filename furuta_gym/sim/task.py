"""The task layer between a policy and the physics, for a batch of `n` rigs.

`FurutaTask` owns everything the real rig's hardware and controller loop add to the physics: the
amplifier and motor (`actuator`), the encoders and velocity estimator (`sensors`), the reward
(`rewards`), and the episode rules (start state, termination, success). It never touches MuJoCo: the
single environment (n = 1, one MjData: `plant.Plant`) and the batched simulator (n rigs, `mujoco.batch`:
`plant.BatchPlant`) step the physics, one period step written once (`plant`), and pass the state in, so
the two run the same code and cannot drift apart.

Each control period costs two calls of compiled (numba) kernels over the n rigs: `actuate`
(`actuator.drive`) before the physics, and `finish_period` after it, one kernel that runs the encoders
and estimator (`sensors.read_and_estimate`), builds the observations and applies the reward and the
episode rules. So the realism costs a few microseconds per step at n = 1 and vectorizes at any n.
The state they update lives in arrays owned by this object, its `actuation` (`plant.Actuation`: the
motor constants, deadband and delay line) and its `encoders`, which the kernels receive as ready-made
argument tuples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Sequence

import numpy as np
from gymnasium import spaces

from .actuator import ACTUATOR_COLUMNS, TORQUE, AmplifierConfig, drive, split_delay
from .compiled import kernel
from .params import FurutaParams
from .plant import Actuation
from .randomization import DomainRandomization, RigVariation
from .rewards import RewardConfig, half_tolerance_scalar, reward_terms_scalar, wrap_angle
from .sensors import Encoders, SensorConfig, estimate_from_counts, read_and_estimate

#: The controller's rate [Hz]: the seed's 100 Hz loop, every env's default `control_freq`.
CONTROL_FREQ = 100.0
#: The true-state entries of every environment's info, in this order.
STATE_KEYS = ("theta", "alpha", "theta_dot", "alpha_dot", "time")
#: The observation's columns for each `observation` mode: built from the encoder readings
#: (theta, alpha [rad]) and the velocity estimates (theta_dot, alpha_dot [rad/s]) only.
OBS_COLUMNS = {
    "trig": ("cos_theta", "sin_theta", "cos_alpha", "sin_alpha", "theta_dot", "alpha_dot"),
    "angles": ("theta", "alpha", "theta_dot", "alpha_dot"),
}  # alpha wrapped to [-pi, pi)
#: The column `observe_command` (Furuta-v1) appends: the previous clipped action.
COMMAND_COLUMN = "prev_action"
#: How each column changes under the rig's mirror symmetry (theta, alpha and the command to their
#: negatives maps a solution of the seed's equations onto another; tests/test_augment.py checks it):
#: +1 where it stays, -1 where it changes sign. The action's sign changes too.
MIRROR_SIGNS = {
    "cos_theta": 1.0,
    "sin_theta": -1.0,
    "cos_alpha": 1.0,
    "sin_alpha": -1.0,
    "theta": -1.0,
    "alpha": -1.0,
    "theta_dot": -1.0,
    "alpha_dot": -1.0,
    COMMAND_COLUMN: -1.0,
}
_OBS_HIGH = {
    "cos_theta": 1.0,
    "sin_theta": 1.0,
    "cos_alpha": 1.0,
    "sin_alpha": 1.0,
    "theta": np.inf,
    "alpha": np.pi,
    "theta_dot": np.inf,
    "alpha_dot": np.inf,
    COMMAND_COLUMN: 1.0,
}
#: Columns of `FurutaTask.actuate`'s result (`actuator.drive`'s output).
_ACTION, _VOLTAGE, _CURRENT = (ACTUATOR_COLUMNS.index(k) for k in ("action", "voltage", "current"))
#: Columns of `FurutaTask.finish_period`'s values: the step reward (penalty included), then info entries:
#: the true state (STATE_KEYS but time), the actuator's output (ACTUATOR_COLUMNS but the action), the
#: reward terms and the time upright [s].
VALUE_COLUMNS = (
    "step_reward",
    *STATE_KEYS[:4],
    *ACTUATOR_COLUMNS[1:],
    "upright",
    "centered",
    "small_control",
    "small_velocity",
    "reward",
    "upright_time",
)
#: Columns of `FurutaTask.finish_period`'s flags: terminated, truncated, then the info entries.
FLAG_COLUMNS = ("terminated", "truncated", "out_of_limit", "fallen", "is_success")
#: The episode rules and reward constants `_evaluate` reads (`FurutaTask._rules`, floats).
RULE_COLUMNS = (
    "max_steps",
    "success_steps",
    "period",
    "theta_limit",
    "fall_alpha",
    "balance",
    "success_alpha",
    "theta_margin",
    "velocity_margin",
    "limit_penalty",
    "precision_margin",
    "change_margin",
    "observe_command",
)
# their positions, by name (module globals are compile-time constants in the kernels)
_R_MAX_STEPS, _R_SUCCESS_STEPS, _R_PERIOD, _R_THETA_LIMIT, _R_FALL_ALPHA = (
    RULE_COLUMNS.index(k) for k in ("max_steps", "success_steps", "period", "theta_limit", "fall_alpha")
)
_R_BALANCE, _R_SUCCESS_ALPHA, _R_THETA_MARGIN, _R_VELOCITY_MARGIN, _R_LIMIT_PENALTY = (
    RULE_COLUMNS.index(k) for k in ("balance", "success_alpha", "theta_margin", "velocity_margin", "limit_penalty")
)
_R_PRECISION_MARGIN, _R_CHANGE_MARGIN, _R_OBSERVE_COMMAND = (
    RULE_COLUMNS.index(k) for k in ("precision_margin", "change_margin", "observe_command")
)
_V_STEP_REWARD, _V_THETA, _V_ALPHA, _V_THETA_DOT, _V_ALPHA_DOT, _V_VOLTAGE, _V_CURRENT, _V_TORQUE = (
    VALUE_COLUMNS.index(k)
    for k in ("step_reward", "theta", "alpha", "theta_dot", "alpha_dot", "voltage", "current", "torque")
)
_V_UPRIGHT, _V_CENTERED, _V_SMALL_CONTROL, _V_SMALL_VELOCITY, _V_REWARD, _V_UPRIGHT_TIME = (
    VALUE_COLUMNS.index(k) for k in ("upright", "centered", "small_control", "small_velocity", "reward", "upright_time")
)
_F_TERMINATED, _F_TRUNCATED, _F_OUT_OF_LIMIT, _F_FALLEN, _F_IS_SUCCESS = (
    FLAG_COLUMNS.index(k) for k in ("terminated", "truncated", "out_of_limit", "fallen", "is_success")
)
#: Where the info entries start among those columns (after the step reward; after terminated, truncated).
INFO_VALUE_START, INFO_FLAG_START = 1, 2
INFO_VALUE_COLUMNS, INFO_FLAG_COLUMNS = VALUE_COLUMNS[INFO_VALUE_START:], FLAG_COLUMNS[INFO_FLAG_START:]
#: A step's info entries from `finish_period`'s values and flags, in this order (`step_info`; time apart).
INFO_KEYS = (*INFO_VALUE_COLUMNS, *INFO_FLAG_COLUMNS)

_KERNEL_FLOATS = frozenset((np.dtype(np.float64), np.dtype(np.float32)))  # action dtypes the kernels take as they are


def state_info(qpos: np.ndarray, qvel: np.ndarray, time: Any) -> dict[str, Any]:
    """The true-state info entries (STATE_KEYS) from qpos and qvel [..., 2] and time [s] (views, not copies)."""
    return {
        "theta": qpos[..., 0],
        "alpha": qpos[..., 1],
        "theta_dot": qvel[..., 0],
        "alpha_dot": qvel[..., 1],
        "time": time,
    }


def step_info(values: np.ndarray, flags: np.ndarray) -> tuple[float, bool, bool, dict[str, Any]]:
    """(step reward, terminated, truncated, info) of a single rig (n = 1) from `FurutaTask.finish_period`'s
    (or `finish_period_counts`') values and flags: the info entries INFO_KEYS as Python scalars (no time)."""
    (v,), (f,) = values.tolist(), flags.tolist()
    return v[0], f[0], f[1], dict(zip(INFO_KEYS, v[INFO_VALUE_START:] + f[INFO_FLAG_START:]))


def observation_space(observation: str = "trig", observe_command: bool = False) -> spaces.Box:
    """The observation space of an `observation` mode (columns OBS_COLUMNS[observation], then COMMAND_COLUMN
    with `observe_command`), float32."""
    if observation not in OBS_COLUMNS:
        raise ValueError(f"observation must be 'trig' or 'angles', got {observation!r}")
    columns = OBS_COLUMNS[observation] + (COMMAND_COLUMN,) * observe_command
    high = np.array([_OBS_HIGH[c] for c in columns], dtype=np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


def action_space() -> spaces.Box:
    """The action space: the normalized amplifier command a in [-1, 1] (V_in = a V_cmd_max)."""
    return spaces.Box(-1.0, 1.0, (1,), np.float32)


@dataclass(frozen=True)
class TaskConfig:
    """Episode rules.

    start: "hanging" (swing-up) or "upright" (balance).
    init_alpha_range: half-width of the uniform start offset of alpha [rad]; init_noise_std: std of
        the start arm angle and of both velocities [rad, rad/s].
    episode_seconds: time limit [s] (truncation).
    theta_limit: arm angle limit [rad] (a cable); leaving it terminates with a penalty.
    fall_alpha: |alpha| beyond which the episode terminates [rad] (None: never; balance uses 0.35).
    success_alpha: |alpha| threshold of the success criterion [rad].
    success_seconds: success needs |alpha| < success_alpha continuously over the last this many seconds.
    observe_command: append the previous clipped action (the command the policy sent one control
        period before, 0 at the start) to the observation (Furuta-v1).
    """

    start: str = "hanging"
    init_alpha_range: float = 0.05
    init_noise_std: float = 0.01
    episode_seconds: float = 10.0
    theta_limit: float = np.pi
    fall_alpha: float | None = None
    success_alpha: float = 0.1
    success_seconds: float = 2.0
    observe_command: bool = False

    def __post_init__(self) -> None:
        if self.start not in ("hanging", "upright"):
            raise ValueError(f"start must be 'hanging' or 'upright', got {self.start!r}")
        for name in ("init_alpha_range", "init_noise_std"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("episode_seconds", "theta_limit", "success_alpha"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.success_seconds <= self.episode_seconds:
            raise ValueError(f"success_seconds must be in [0, episode_seconds], got {self.success_seconds!r}")
        if self.fall_alpha is not None and not self.fall_alpha > 0:
            raise ValueError(f"fall_alpha must be > 0 or None, got {self.fall_alpha!r}")


class Episode(NamedTuple):
    """One rig's start, from `FurutaTask.start`: the plant writes `params` into its model (if randomized)
    and `qpos`, `qvel` into its state; `obs` is the first observation (float32)."""

    params: FurutaParams
    qpos: np.ndarray
    qvel: np.ndarray
    obs: np.ndarray


class FurutaTask:
    """Actuator, sensors, reward and episode bookkeeping for `num_envs` rigs at one control period.

    `randomization` (default: none) and `nominal` (default `FurutaParams()`) are what `start` draws from;
    `max_latency` [control periods] sizes the command delay line (default: the most `randomization` draws).
    """

    def __init__(
        self,
        num_envs: int,
        control_period: float,
        task: TaskConfig,
        amplifier: AmplifierConfig,
        sensors: SensorConfig,
        reward: RewardConfig,
        observation: str = "trig",
        max_latency: int | None = None,
        randomization: DomainRandomization | None = None,
        nominal: FurutaParams | None = None,
    ) -> None:
        if observation not in OBS_COLUMNS:
            raise ValueError(f"observation must be 'trig' or 'angles', got {observation!r}")
        self.n = num_envs
        self.period = control_period
        self.task, self.amplifier, self.sensor_config, self.reward_config = task, amplifier, sensors, reward
        self.observation = observation
        self.max_steps = int(round(task.episode_seconds / control_period))
        self.success_steps = int(round(task.success_seconds / control_period))
        self.randomization = DomainRandomization() if randomization is None else randomization
        self.nominal = FurutaParams() if nominal is None else nominal
        if max_latency is None:
            max_latency = (
                self.randomization.max_latency(amplifier.latency)
                + split_delay(self.randomization.max_delay(self.nominal), control_period)[0]
            )
        #: the actuator state (`plant.Actuation`: motor constants, deadband, delay line, fractional delay)
        self.actuation = Actuation(num_envs, control_period, amplifier, max_latency)
        self.delay, self.motor, self.deadband = self.actuation.delay, self.actuation.motor, self.actuation.deadband
        self.delay_fraction = self.actuation.delay_fraction
        self.encoders = Encoders(num_envs, sensors, control_period)
        self.steps = np.zeros(num_envs, dtype=np.int64)
        self.upright_steps = np.zeros(num_envs, dtype=np.int64)
        self._trig = observation == "trig"
        self.obs_columns = OBS_COLUMNS[observation] + (COMMAND_COLUMN,) * task.observe_command
        self._obs_dim = len(self.obs_columns)
        self.prev_action = np.zeros(num_envs)  # the clipped action of the previous control period
        self._action_shape = (num_envs,)
        # the episode rules and reward constants (RULE_COLUMNS)
        rules = dict(
            max_steps=self.max_steps,
            success_steps=self.success_steps,
            period=control_period,
            theta_limit=task.theta_limit,
            fall_alpha=np.inf if task.fall_alpha is None else task.fall_alpha,
            balance=task.fall_alpha is not None,
            success_alpha=task.success_alpha,
            theta_margin=reward.theta_margin,
            velocity_margin=reward.velocity_margin,
            limit_penalty=reward.limit_penalty,
            precision_margin=reward.precision_margin,
            change_margin=reward.change_margin,
            observe_command=task.observe_command,
        )
        self._rules = np.array([rules[k] for k in RULE_COLUMNS], dtype=float)
        #: the kernels' state arguments (arrays only ever updated in place)
        self._drive_args = self.actuation.args
        self._rule_args = (self.steps, self.upright_steps, self.prev_action, self._rules)

    # ------------------------------------------------------------------ episode start
    def initial_state(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) of one rig's start state, drawn from `rng`."""
        t = self.task
        alpha0 = np.pi if t.start == "hanging" else 0.0
        qpos = np.array(
            [rng.normal(0.0, t.init_noise_std), alpha0 + rng.uniform(-t.init_alpha_range, t.init_alpha_range)]
        )
        qvel = rng.normal(0.0, t.init_noise_std, 2)
        return qpos, qvel

    def start(self, index: int, rng: np.random.Generator) -> Episode:
        """Start rig `index` on a new episode, every draw from `rng` in the fixed order every plant uses:
        the rig (`randomization.sample` of `nominal`), the start state (`initial_state`), then the first
        encoder reading's noise (`reset`)."""
        params, variation = self.randomization.sample(self.nominal, rng, self.base_variation())
        qpos, qvel = self.initial_state(rng)
        return Episode(params, qpos, qvel, self.reset(index, params, qpos, qvel, rng, variation))

    def base_variation(self) -> RigVariation:
        """The configured (not randomized) latency, deadband and noise levels."""
        return RigVariation(
            self.amplifier.latency,
            self.amplifier.deadband,
            (0.0, 0.0),
            self.sensor_config.angle_noise_std,
            self.sensor_config.velocity_noise_std,
        )

    def reset(
        self,
        index: int,
        params: FurutaParams,
        qpos: np.ndarray,
        qvel: np.ndarray,
        rng: np.random.Generator,
        variation: RigVariation | None = None,
    ) -> np.ndarray:
        """Start rig `index` on `params`; return its first observation."""
        v = variation or self.base_variation()
        # the env's amplifier options act in series with the rig's own deadband and delay (FurutaParams)
        self.actuation.reset(index, params, v.latency, v.deadband)
        self.encoders.reset(
            index,
            qpos,
            qvel,
            params.encoder_cpr,
            np.asarray(v.encoder_offset),
            v.angle_noise_std,
            v.velocity_noise_std,
            rng,
        )
        self.steps[index] = 0
        self.upright_steps[index] = 0
        self.prev_action[index] = 0.0
        return self.observations(np.array([index]))[0]

    # ------------------------------------------------------------------ actuator
    @property
    def fractional(self) -> bool:
        """Whether any rig's delay ends inside a period (`Actuation.pieces` splits the physics)."""
        return self.actuation.fractional

    def actuate(self, action: Any, theta_dot: np.ndarray) -> np.ndarray:
        """Action (n,) -> (n, 4) [clipped action, delayed amplifier input V, current A, torque N m]
        (ACTUATOR_COLUMNS), from the arm speeds theta_dot (n,) [rad/s] at the start of the period.

        Raises ValueError on a NaN or inf action before anything changes.
        """
        a = np.asarray(action)
        if a.dtype not in _KERNEL_FLOATS:
            a = a.astype(float)
        if a.shape != self._action_shape:
            a = a.reshape(self.n)
        out = np.empty((self.n, 4))
        if not drive(a, theta_dot, *self._drive_args, out):
            raise ValueError(f"action must be finite, got {np.asarray(action).tolist()}")
        return out

    # ------------------------------------------------------------------ sensing and reward
    def finish_period(
        self, qpos: np.ndarray, qvel: np.ndarray, act: np.ndarray, rngs: Sequence[np.random.Generator]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """After the physics of a control period: read the encoders, then apply the reward and the rules.

        qpos, qvel (n, 2) the true state; act (n, 4) this period's `actuate` result; encoder noise for
        env i comes from rngs[i]. Returns (observations (n, obs_dim) float32, values (n, 14) float,
        flags (n, 5) bool): VALUE_COLUMNS (the step reward, the true state, the actuator, the reward
        terms, upright_time [s]) and FLAG_COLUMNS (terminated, truncated, out_of_limit, fallen,
        is_success); `terms` makes the info entries of the last two a dict.
        """
        e = self.encoders
        e.draw_noise(rngs)
        obs, values, flags = self._outputs()
        _finish_period(qpos, qvel, act, *e.kernel_args, self._trig, obs, *self._rule_args, values, flags)
        return obs, values, flags

    def _outputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fresh (observations, values, flags) arrays of a period, filled by the kernels."""
        obs = np.empty((self.n, self._obs_dim), np.float32)
        return obs, np.empty((self.n, len(VALUE_COLUMNS))), np.empty((self.n, len(FLAG_COLUMNS)), bool)

    # ------------------------------------------------------------------ a real rig's encoder counts
    def reset_counts(self, index: int, counts: np.ndarray, resolution: np.ndarray, zero: np.ndarray) -> np.ndarray:
        """Start rig `index` at rest from a real rig's encoder counts [theta, alpha] (2,); return its first
        observation. resolution (2,) [rad/count]; zero (2,) the angles of count 0 [rad]."""
        self.encoders.start(index, zero + np.asarray(counts) * resolution, np.zeros(2))
        self.steps[index] = 0
        self.upright_steps[index] = 0
        self.prev_action[index] = 0.0
        return self.observations(np.array([index]))[0]

    def finish_period_counts(
        self, counts: np.ndarray, resolution: np.ndarray, zero: np.ndarray, act: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`finish_period` for real encoders: counts (n, 2) int of [theta, alpha] instead of the true state.

        The readings are zero + counts * resolution [rad] (see `finish_period` for the rest); the estimator
        is the same, without simulated noise; the reward and the episode rules see the measured angles and
        estimated velocities in place of the true state (values' state columns hold them).
        """
        e = self.encoders
        estimate_from_counts(
            np.asarray(counts, dtype=np.int64).reshape(self.n, 2),
            np.asarray(resolution, float),
            np.asarray(zero, float),
            e.period,
            e.Ad,
            e.Bd,
            e.C,
            e.angle,
            e._x,
            e.velocity,
        )
        obs, values, flags = self._outputs()
        _observe(e.angle, e.velocity, self._trig, obs)
        _evaluate(e.angle, e.velocity, act, *self._rule_args, values, flags)
        _observe_command(self.prev_action, self._rules, obs)
        return obs, values, flags

    def observations(self, index: np.ndarray) -> np.ndarray:
        """Observations (len(index), obs_dim) float32 of rigs `index` from their last encoder readings."""
        e = self.encoders
        obs = np.empty((len(index), self._obs_dim), np.float32)
        _observe(e.angle[index], e.velocity[index], self._trig, obs)
        _observe_command(self.prev_action[index], self._rules, obs)
        return obs


class TaskOwner:
    """Views of the rig facts a plant's `task` owns, for the plants (single env, batched env)."""

    task: FurutaTask

    @property
    def nominal_params(self) -> FurutaParams:
        """The rig before randomization (the task's `nominal`)."""
        return self.task.nominal

    @property
    def randomization(self) -> DomainRandomization:
        """The domain randomization drawn at each reset (the task's)."""
        return self.task.randomization


def terms(values: np.ndarray, flags: np.ndarray) -> dict[str, np.ndarray]:
    """The info entries of `FurutaTask.finish_period`'s values and flags as a dict of (n,) columns (views)."""
    out = {name: values[:, INFO_VALUE_START + j] for j, name in enumerate(INFO_VALUE_COLUMNS)}
    out.update({name: flags[:, INFO_FLAG_START + j] for j, name in enumerate(INFO_FLAG_COLUMNS)})
    return out


@kernel
def _observe(angle: np.ndarray, velocity: np.ndarray, trig: bool, obs: np.ndarray) -> None:
    """Observations from the encoder readings and estimates (n, 2), into obs (n, 6 | 4) float32 (OBS_COLUMNS)."""
    for k in range(angle.shape[0]):
        if trig:
            obs[k, 0], obs[k, 1] = np.cos(angle[k, 0]), np.sin(angle[k, 0])
            obs[k, 2], obs[k, 3] = np.cos(angle[k, 1]), np.sin(angle[k, 1])
            obs[k, 4], obs[k, 5] = velocity[k, 0], velocity[k, 1]
        else:
            obs[k, 0], obs[k, 1] = angle[k, 0], wrap_angle(angle[k, 1])
            obs[k, 2], obs[k, 3] = velocity[k, 0], velocity[k, 1]


@kernel
def _finish_period(
    qpos: np.ndarray,
    qvel: np.ndarray,
    act: np.ndarray,
    noise: np.ndarray,
    offset: np.ndarray,
    cpr: np.ndarray,
    period: float,
    Ad: np.ndarray,
    Bd: np.ndarray,
    C: np.ndarray,
    angle: np.ndarray,
    x: np.ndarray,
    velocity: np.ndarray,
    trig: bool,
    obs: np.ndarray,
    steps: np.ndarray,
    upright_steps: np.ndarray,
    prev_action: np.ndarray,
    rules: np.ndarray,
    values: np.ndarray,
    flags: np.ndarray,
) -> None:
    """`FurutaTask.finish_period` in one call: encoders and estimator, observations, reward and rules."""
    read_and_estimate(qpos, noise, offset, cpr, period, Ad, Bd, C, angle, x, velocity)
    _observe(angle, velocity, trig, obs)
    _evaluate(qpos, qvel, act, steps, upright_steps, prev_action, rules, values, flags)
    _observe_command(prev_action, rules, obs)


@kernel
def _observe_command(prev_action: np.ndarray, rules: np.ndarray, obs: np.ndarray) -> None:
    """With observe_command (Furuta-v1): this period's action, the next observation's previous command, last."""
    if rules[_R_OBSERVE_COMMAND] != 0.0:
        for k in range(obs.shape[0]):
            obs[k, obs.shape[1] - 1] = prev_action[k]


@kernel
def _evaluate(
    qpos: np.ndarray,
    qvel: np.ndarray,
    act: np.ndarray,
    steps: np.ndarray,
    upright_steps: np.ndarray,
    prev_action: np.ndarray,
    rules: np.ndarray,
    values: np.ndarray,
    flags: np.ndarray,
) -> None:
    """The episode rules and reward of n rigs after a control period (see `FurutaTask.finish_period`), in place."""
    max_steps, success_steps, period = rules[_R_MAX_STEPS], rules[_R_SUCCESS_STEPS], rules[_R_PERIOD]
    theta_limit, fall_alpha, balance = rules[_R_THETA_LIMIT], rules[_R_FALL_ALPHA], rules[_R_BALANCE] != 0.0
    success_alpha, theta_margin = rules[_R_SUCCESS_ALPHA], rules[_R_THETA_MARGIN]
    velocity_margin, limit_penalty = rules[_R_VELOCITY_MARGIN], rules[_R_LIMIT_PENALTY]
    precision_margin, change_margin = rules[_R_PRECISION_MARGIN], rules[_R_CHANGE_MARGIN]
    for k in range(qpos.shape[0]):
        steps[k] += 1
        alpha = wrap_angle(qpos[k, 1])
        upright, centered, small_control, small_velocity, reward = reward_terms_scalar(
            qpos[k, 0], alpha, qvel[k, 1], act[k, _ACTION], theta_margin, velocity_margin
        )
        if change_margin != 0.0 or precision_margin != 0.0:  # Furuta-v1's factors (v0: the reward untouched)
            reward = (
                reward
                * half_tolerance_scalar(alpha, precision_margin)
                * half_tolerance_scalar(act[k, _ACTION] - prev_action[k], change_margin)
            )
        prev_action[k] = act[k, _ACTION]
        abs_alpha = abs(alpha)
        upright_steps[k] = upright_steps[k] + 1 if abs_alpha < success_alpha else 0
        out_of_limit = abs(qpos[k, 0]) > theta_limit
        fallen = abs_alpha > fall_alpha
        terminated = out_of_limit or fallen
        truncated = steps[k] >= max_steps and not terminated
        # balance: success is lasting the episode; swing-up: upright over the last success_seconds
        success = truncated if balance else truncated and upright_steps[k] >= success_steps
        values[k, _V_STEP_REWARD] = -limit_penalty if out_of_limit else reward
        values[k, _V_THETA], values[k, _V_ALPHA] = qpos[k, 0], qpos[k, 1]
        values[k, _V_THETA_DOT], values[k, _V_ALPHA_DOT] = qvel[k, 0], qvel[k, 1]
        values[k, _V_VOLTAGE], values[k, _V_CURRENT], values[k, _V_TORQUE] = (
            act[k, _VOLTAGE],
            act[k, _CURRENT],
            act[k, TORQUE],
        )
        values[k, _V_UPRIGHT], values[k, _V_CENTERED] = upright, centered
        values[k, _V_SMALL_CONTROL], values[k, _V_SMALL_VELOCITY] = small_control, small_velocity
        values[k, _V_REWARD], values[k, _V_UPRIGHT_TIME] = reward, upright_steps[k] * period
        flags[k, _F_TERMINATED], flags[k, _F_TRUNCATED] = terminated, truncated
        flags[k, _F_OUT_OF_LIMIT], flags[k, _F_FALLEN], flags[k, _F_IS_SUCCESS] = out_of_limit, fallen, success
