"""The task layer between a policy and the physics, for a batch of `n` rigs.

`FurutaTask` owns everything the real rig's hardware and controller loop add to the physics: the
amplifier and motor (`actuator`), the encoders and velocity estimator (`sensors`), the reward
(`rewards`), and the episode rules (start state, termination, success). It never touches MuJoCo: the
single environment (n = 1, one MjData) and the batched simulator (n rigs, `mujoco.batch`) step the
physics themselves and pass the state in, so the two run the same code and cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .actuator import AmplifierConfig, CommandDelay, MotorConstants, amplifier_input, clip_action, motor_torque
from .params import FurutaParams
from .rewards import RewardConfig, reward_terms, wrap_angle
from .sensors import Encoders, SensorConfig


#: The true-state entries of every environment's info, in this order.
STATE_KEYS = ("theta", "alpha", "theta_dot", "alpha_dot", "time")


def state_info(qpos: np.ndarray, qvel: np.ndarray, time: Any) -> dict[str, Any]:
    """The true-state info entries (STATE_KEYS) from qpos and qvel [..., 2] and time [s] (views, not copies)."""
    return {"theta": qpos[..., 0], "alpha": qpos[..., 1], "theta_dot": qvel[..., 0], "alpha_dot": qvel[..., 1],
            "time": time}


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
    """

    start: str = "hanging"
    init_alpha_range: float = 0.05
    init_noise_std: float = 0.01
    episode_seconds: float = 10.0
    theta_limit: float = np.pi
    fall_alpha: float | None = None
    success_alpha: float = 0.1
    success_seconds: float = 2.0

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


@dataclass
class RigVariation:
    """What a domain-randomized reset draws besides the physical params (per rig)."""

    latency: int = 0  # control periods
    deadband: float = 0.0  # [V]
    encoder_offset: tuple[float, float] = (0.0, 0.0)  # [rad]
    angle_noise_std: float = 0.0  # [rad]
    velocity_noise_std: float = 0.0  # [rad/s]


class FurutaTask:
    """Actuator, sensors, reward and episode bookkeeping for `num_envs` rigs at one control period."""

    def __init__(self, num_envs: int, control_period: float, task: TaskConfig, amplifier: AmplifierConfig,
                 sensors: SensorConfig, reward: RewardConfig, observation: str = "trig",
                 max_latency: int | None = None) -> None:
        if observation not in ("trig", "angles"):
            raise ValueError(f"observation must be 'trig' or 'angles', got {observation!r}")
        self.n = num_envs
        self.period = control_period
        self.task, self.amplifier, self.sensor_config, self.reward_config = task, amplifier, sensors, reward
        self.observation = observation
        self.max_steps = int(round(task.episode_seconds / control_period))
        self.success_steps = int(round(task.success_seconds / control_period))
        self.delay = CommandDelay(num_envs, amplifier.latency if max_latency is None else max_latency)
        self.encoders = Encoders(num_envs, sensors, control_period)
        self.motor = MotorConstants.from_params([FurutaParams()] * num_envs)
        self.deadband = np.full(num_envs, amplifier.deadband)
        self.angle_noise = np.full(num_envs, sensors.angle_noise_std)
        self.velocity_noise = np.full(num_envs, sensors.velocity_noise_std)
        self.steps = np.zeros(num_envs, dtype=int)
        self.upright_steps = np.zeros(num_envs, dtype=int)

    # ------------------------------------------------------------------ episode start
    def initial_state(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) of one rig's start state, drawn from `rng`."""
        t = self.task
        alpha0 = np.pi if t.start == "hanging" else 0.0
        qpos = np.array([rng.normal(0.0, t.init_noise_std), alpha0 + rng.uniform(-t.init_alpha_range, t.init_alpha_range)])
        qvel = rng.normal(0.0, t.init_noise_std, 2)
        return qpos, qvel

    def draw_episode(self, randomization: Any, nominal: FurutaParams, rng: np.random.Generator
                     ) -> tuple[FurutaParams, RigVariation | None, np.ndarray, np.ndarray]:
        """One reset's draws from `rng`, in the fixed order every environment uses.

        (rig params, variation, qpos, qvel): `randomization.sample` (a `DomainRandomization`), then
        `initial_state`. The encoder noise of the first reading is drawn later, by `reset`.
        """
        params, variation = randomization.sample(nominal, rng, self.base_variation())
        qpos, qvel = self.initial_state(rng)
        return params, variation, qpos, qvel

    def base_variation(self) -> RigVariation:
        """The configured (not randomized) latency, deadband and noise levels."""
        return RigVariation(self.amplifier.latency, self.amplifier.deadband, (0.0, 0.0),
                            self.sensor_config.angle_noise_std, self.sensor_config.velocity_noise_std)

    def reset(self, index: int, params: FurutaParams, qpos: np.ndarray, qvel: np.ndarray,
              rng: np.random.Generator, variation: RigVariation | None = None) -> np.ndarray:
        """Start rig `index` on `params`; return its first observation."""
        v = variation or self.base_variation()
        for name, value in vars(MotorConstants.from_params(params)).items():
            getattr(self.motor, name)[index] = value[0]
        self.deadband[index] = v.deadband
        self.angle_noise[index], self.velocity_noise[index] = v.angle_noise_std, v.velocity_noise_std
        self.delay.reset(index, v.latency)
        self.encoders.reset(index, qpos, qvel, params.encoder_cpr, np.asarray(v.encoder_offset),
                            self.angle_noise[index], rng)
        self.steps[index] = 0
        self.upright_steps[index] = 0
        return self._obs(np.array([index]))[0]

    # ------------------------------------------------------------------ actuator
    def actuate(self, action: Any, theta_dot: np.ndarray) -> dict[str, np.ndarray]:
        """Action (n,) -> command volts, delayed amplifier input, current and torque, each (n,).

        Raises ValueError on a NaN or inf action before anything changes.
        """
        a = clip_action(action).reshape(self.n)
        V_cmd = amplifier_input(a, self.motor.V_cmd_max, self.amplifier.pwm_bits, self.deadband)
        V_in = self.delay.push(V_cmd)
        current, torque = motor_torque(V_in, theta_dot, self.motor)
        return {"action": a, "voltage": V_in, "current": current, "torque": torque}

    # ------------------------------------------------------------------ sensing and reward
    def sense(self, qpos: np.ndarray, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        """Read the encoders after a control period; return observations (n, obs_dim) float32."""
        self.encoders.update(qpos, rngs, self.angle_noise, self.velocity_noise)
        return self._obs(slice(None))

    def _obs(self, index: Any) -> np.ndarray:
        angle, vel = self.encoders.angle[index], self.encoders.velocity[index]
        if self.observation == "angles":
            obs = np.empty((len(angle), 4), np.float32)
            obs[:, 0], obs[:, 1], obs[:, 2:] = angle[:, 0], wrap_angle(angle[:, 1]), vel
        else:
            obs = np.empty((len(angle), 6), np.float32)
            obs[:, 0:4:2], obs[:, 1:4:2], obs[:, 4:] = np.cos(angle), np.sin(angle), vel
        return obs

    def evaluate(self, qpos: np.ndarray, qvel: np.ndarray, action: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """(reward, terminated, truncated, terms) after a control period, from the true state."""
        t = self.task
        self.steps += 1
        alpha = wrap_angle(qpos[:, 1])
        terms = reward_terms(qpos[:, 0], alpha, qvel[:, 1], action, self.reward_config)
        abs_alpha = np.abs(alpha)
        self.upright_steps = (self.upright_steps + 1) * (abs_alpha < t.success_alpha)
        out_of_limit = np.abs(qpos[:, 0]) > t.theta_limit
        fallen = abs_alpha > t.fall_alpha if t.fall_alpha is not None else np.zeros(self.n, dtype=bool)
        terminated = out_of_limit | fallen
        truncated = (self.steps >= self.max_steps) & ~terminated
        reward = terms["reward"]
        if out_of_limit.any():
            reward = np.where(out_of_limit, -self.reward_config.limit_penalty, reward)
        if t.fall_alpha is not None:  # balance: success is lasting the episode
            success = truncated.copy()
        else:
            success = truncated & (self.upright_steps >= self.success_steps)
        terms.update(out_of_limit=out_of_limit, fallen=fallen, is_success=success,
                     upright_time=self.upright_steps * self.period)
        return reward, terminated, truncated, terms
