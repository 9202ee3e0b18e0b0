"""Shared machinery of the Furuta environments: MuJoCo physics plus the `FurutaTask` layer."""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.envs.registration import load_env_creator
from gymnasium.utils import EzPickle

from furuta_gym.sim.actuator import AmplifierConfig
from furuta_gym.sim.model import ASSET_PATH, DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP, build_model, substeps
from furuta_gym.sim.params import FurutaParams, as_params
from furuta_gym.sim.plant import Plant
from furuta_gym.sim.randomization import as_randomization
from furuta_gym.sim.rewards import RewardConfig
from furuta_gym.sim.sensors import SensorConfig
from furuta_gym.sim.task import (
    CONTROL_FREQ,
    FurutaTask,
    TaskConfig,
    TaskOwner,
    action_space,
    observation_space,
    state_info,
    step_info,
)

_CONFIGS = {"amplifier": AmplifierConfig, "sensors": SensorConfig, "task": TaskConfig, "reward": RewardConfig}


def default_config() -> dict[str, Any]:
    """Every constructor argument of the Furuta environments with its default (Furuta-v0's).

    The amplifier, sensor, task and reward defaults are those of their config dataclasses.
    """
    return dict(
        params="seed-rig",
        control_freq=CONTROL_FREQ,
        timestep=DEFAULT_TIMESTEP,
        integrator=DEFAULT_INTEGRATOR,
        **{k: v for cls in _CONFIGS.values() for k, v in asdict(cls()).items()},
        observation="trig",
        randomization=None,
        render_mode=None,
        width=640,
        height=480,
        camera_name="rig",
    )


def split_config(config: dict[str, Any]) -> dict[str, Any]:
    """Group flat keyword arguments into the task layer's config objects (validated)."""
    unknown = sorted(set(config) - set(default_config()))
    if unknown:
        raise ValueError(f"unknown Furuta environment argument(s) {unknown}")
    c = {**default_config(), **config}
    if not c["control_freq"] > 0:
        raise ValueError(f"control_freq must be > 0 Hz, got {c['control_freq']!r}")
    frame_skip = substeps(1.0 / c["control_freq"], c["timestep"])
    groups = {name: cls(**{f.name: c[f.name] for f in fields(cls)}) for name, cls in _CONFIGS.items()}
    return dict(
        params=as_params(c["params"]),
        timestep=c["timestep"],
        integrator=c["integrator"],
        frame_skip=frame_skip,
        **groups,
        observation=c["observation"],
        randomization=as_randomization(c["randomization"]),
        render=dict(render_mode=c["render_mode"], width=c["width"], height=c["height"], camera_name=c["camera_name"]),
    )


def build_task(cfg: dict[str, Any], num_envs: int) -> FurutaTask:
    """The task layer of `num_envs` rigs for a `split_config` result (the single env and the batched one)."""
    period = cfg["timestep"] * cfg["frame_skip"]
    return FurutaTask(
        num_envs,
        period,
        cfg["task"],
        cfg["amplifier"],
        cfg["sensors"],
        cfg["reward"],
        cfg["observation"],
        randomization=cfg["randomization"],
        nominal=cfg["params"],
    )


class FurutaEnv(TaskOwner, MujocoEnv, EzPickle):
    """Base class; see `FurutaSwingUpEnv` (Furuta-v0) and `FurutaBalanceEnv` (FurutaBalance-v0)."""

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 100}
    _TASK_DEFAULTS: dict[str, Any] = {}

    @classmethod
    def config(cls, **kwargs: Any) -> dict[str, Any]:
        """This env's `split_config` of keyword arguments: its own defaults (episode rules), then `kwargs`."""
        return split_config({**cls._TASK_DEFAULTS, **kwargs})

    def __init__(self, **kwargs: Any) -> None:
        EzPickle.__init__(self, **kwargs)
        cfg = self.config(**kwargs)
        self.task = build_task(cfg, 1)
        self.params: FurutaParams = self.nominal_params
        self._per_step = self.randomization.per_step  # read every step: looked up once
        self._timestep, self._integrator = cfg["timestep"], cfg["integrator"]
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.task.period))}
        MujocoEnv.__init__(
            self,
            str(ASSET_PATH),
            cfg["frame_skip"],
            observation_space(cfg["observation"], cfg["task"].observe_command),
            **cfg["render"],
        )
        #: the physics of a control period (`sim.plant`: the batched simulator's and the virtual rig's too)
        self.plant = Plant(self.model, self.data, self.frame_skip, self._timestep, self.randomization, self.task.period)
        self.plant.params = self.params
        self._qpos, self._qvel, self._theta_dot = self.plant.qpos, self.plant.qvel, self.plant.theta_dot

    # ----------------------------------------------------------------- MujocoEnv hooks
    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        model = build_model(self.nominal_params, self._timestep, self._integrator)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, mujoco.MjData(model)

    def _set_action_space(self) -> spaces.Box:
        self.action_space = action_space()
        return self.action_space

    # ----------------------------------------------------------------- named physics accessors
    def arm_angle(self) -> float:
        """True arm angle theta [rad] (unwrapped)."""
        return float(self.data.qpos[0])

    def pendulum_angle(self) -> float:
        """True pendulum angle alpha [rad], 0 upright (unwrapped)."""
        return float(self.data.qpos[1])

    def arm_velocity(self) -> float:
        return float(self.data.qvel[0])

    def pendulum_velocity(self) -> float:
        return float(self.data.qvel[1])

    def true_state(self) -> np.ndarray:
        """[theta, theta_dot, alpha, alpha_dot] of the physics (not what the policy sees)."""
        return np.array([self.data.qpos[0], self.data.qvel[0], self.data.qpos[1], self.data.qvel[1]])

    # ----------------------------------------------------------------- Gymnasium API
    def reset_model(self) -> np.ndarray:
        self.params, qpos, qvel, obs = self.task.start(0, self.np_random)
        # the process noise restarts stationary; the model is edited in place where the rig is randomized
        self.plant.start(qpos, qvel, self.params if self.randomization.params else None)
        self.plant.params = self.params
        return obs

    def _get_reset_info(self) -> dict[str, Any]:
        return {**self._state_info(), "params": self.params}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        act = self.task.actuate(action, self._theta_dot)  # raises on NaN before anything changes
        if self._per_step:
            self.plant.perturb(self.np_random)
        self.plant.period(act, self.task.actuation)
        obs, values, flags = self.task.finish_period(self._qpos, self._qvel, act, (self.np_random,))
        reward, terminated, truncated, info = self._get_rew(values, flags)
        if self.render_mode == "human":
            self.render()
        return obs[0], reward, terminated, truncated, info

    def _get_rew(self, values: np.ndarray, flags: np.ndarray) -> tuple[float, bool, bool, dict[str, Any]]:
        """(reward, terminated, truncated, info) from `FurutaTask.finish_period`'s values and flags."""
        reward, terminated, truncated, info = step_info(values, flags)
        info["time"] = self.data.time
        return reward, terminated, truncated, info

    def _state_info(self) -> dict[str, float]:
        return {k: float(v) for k, v in state_info(self.data.qpos, self.data.qvel, self.data.time).items()}


def env_class(env_id: str) -> tuple[type[FurutaEnv], dict[str, Any]]:
    """(environment class, registered kwargs) of a registered Furuta environment id."""
    if not isinstance(env_id, str):
        raise ValueError(f"env_id must be a registered environment id string, got {env_id!r}")
    try:
        spec = gymnasium.spec(env_id)
    except gymnasium.error.Error as exc:
        raise ValueError(f"unknown environment id {env_id!r}: {exc}") from None
    creator = load_env_creator(spec.entry_point) if isinstance(spec.entry_point, str) else spec.entry_point
    if not (isinstance(creator, type) and issubclass(creator, FurutaEnv)):
        raise ValueError(f"{env_id!r} is not a Furuta environment (a simulated FurutaEnv subclass)")
    return creator, dict(spec.kwargs)
