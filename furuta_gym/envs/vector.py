"""The batched simulator: `num_envs` Furuta rigs stepped together by `mujoco.batch`.

`make_vec(env_id, num_envs, **kwargs)` returns a `FurutaVecEnv`, which has Stable-Baselines3's `VecEnv`
interface without needing SB3 (same-step autoreset; `terminal_observation`, `TimeLimit.truncated` and `is_success` in the info of
an env whose episode ended). `FurutaVecEnv.as_gymnasium()` (or `make_vec(..., api="gymnasium")`)
wraps it as a Gymnasium `VectorEnv` in `AutoresetMode.SAME_STEP`, with the infos
`gymnasium.vector.SyncVectorEnv` would give. Where SB3 is installed, `furuta_gym.make_vec` (and
`furuta_gym.rl.vecenv.FurutaSB3VecEnv`) give the same class as an instance of SB3's `VecEnv`.

Semantics are the single env's, env by env: env i has its own `np.random.Generator`, seeded as
`gymnasium.Env.reset(seed)` seeds it (`seed + i` for an int seed), and draws from it in exactly the
order `FurutaEnv` does (`FurutaTask.start`: the rig, the start state, the first encoder reading; the
per-step perturbation, the sensor noise). The actuator, sensor and reward code is `FurutaTask`'s,
run once over the whole batch. With the same seeds and actions, env i gives bitwise the single
`Furuta-v0`'s observations, rewards and terminations (tests/test_vector.py).

Physics: one `mujoco.batch.Batch`. With randomized physical parameters every sim runs on its own
MjModel copy (`Batch.set_models`), edited in place by `model.apply_params` at that env's reset, as
the single env edits its model, so the dynamics are the same by construction and no XML is
recompiled; a copy costs ~0.3 MB (mostly the floor texture). Without parameter randomization all
sims share one model, and control-period jitter uses a per-sim `opt.timestep`. `mujoco.batch`
results do not depend on the thread count.
"""

from __future__ import annotations

import copy
import os
from typing import Any, Iterable, Sequence, cast

import mujoco
import mujoco.batch
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from furuta_gym.sim.model import build_model
from furuta_gym.sim.params import FurutaParams
from furuta_gym.sim.plant import BatchPlant
from furuta_gym.sim.task import STATE_KEYS, TaskOwner, action_space, observation_space, state_info, terms

from .base import build_task, env_class


def available_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


#: Which envs a per-env VecEnv call addresses: all (None), one index, or several.
VecEnvIndices = None | int | Iterable[int]


class VecEnvInterface:
    """Stable-Baselines3's `VecEnv` interface (reset / step_async / step_wait, seed, set_options, the
    attribute plumbing) for a batch that steps itself, with no SB3 import; the same attribute names, so a
    subclass that also derives from SB3's `VecEnv` is one (`furuta_gym.rl.vecenv`)."""

    def __init__(self, num_envs: int, observation_space: Any, action_space: Any) -> None:
        self.num_envs = num_envs
        self.observation_space = observation_space
        self.action_space = action_space
        self.reset_infos: list[dict[str, Any]] = [{} for _ in range(num_envs)]
        self._seeds: list[int | None] = [None] * num_envs
        self._options: list[dict[str, Any]] = [{} for _ in range(num_envs)]
        self.render_mode: str | None = None
        self.metadata: dict[str, Any] = {"render_modes": []}

    def _reset_seeds(self) -> None:
        self._seeds = [None] * self.num_envs

    def _reset_options(self) -> None:
        self._options = [{} for _ in range(self.num_envs)]

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every env with `actions` (step_async, then step_wait)."""
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions: np.ndarray) -> None:
        raise NotImplementedError

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        raise NotImplementedError

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        raise NotImplementedError

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next `reset()`: env i gets `seed + i` (None: a random one)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [seed + i for i in range(self.num_envs)]
        return self._seeds

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Reset options for the next `reset()` (one dict for all envs, or one per env)."""
        if options is None:
            options = {}
        self._options = copy.deepcopy(options if isinstance(options, list) else [options] * self.num_envs)

    def has_attr(self, attr_name: str) -> bool:
        try:
            self.get_attr(attr_name)
            return True
        except AttributeError:
            return False

    def render(self, mode: str | None = None) -> np.ndarray | None:
        return None

    @property
    def unwrapped(self) -> Any:
        return self

    def getattr_depth_check(self, name: str, already_found: bool) -> str | None:
        return f"{type(self).__module__}.{type(self).__name__}" if hasattr(self, name) and already_found else None


def _count(value: Any, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
    return int(value)


class FurutaVecEnv(TaskOwner, VecEnvInterface):
    """`num_envs` rigs of `env_id` in one `mujoco.batch.Batch`, with Stable-Baselines3's `VecEnv` interface.

    num_threads: physics threads (default: every core this process may use); results do not
        depend on it.
    infos: "minimal" (default, fastest): a step's info dict of env i is empty unless its episode
        ended, then it holds `terminal_observation`, `TimeLimit.truncated` and `is_success`;
        "full": also every key of the single env's step info, as Python scalars.
    Other keyword arguments are the single env's (`furuta_gym.envs.default_config()`), except
    `render_mode` (render one rig with `get_model(i)` and `get_data(i)`).

    After every step, `step_info` holds the single env's info quantities as (num_envs,) arrays,
    taken before the autoreset; `last_terminated`, `last_truncated` the flags.
    """

    def __init__(
        self,
        env_id: str = "Furuta-v0",
        num_envs: int = 1,
        num_threads: int | None = None,
        infos: str = "minimal",
        **kwargs: Any,
    ) -> None:
        n = _count(num_envs, "num_envs")
        threads = available_cores() if num_threads is None else _count(num_threads, "num_threads")
        if infos not in ("minimal", "full"):
            raise ValueError(f"infos must be 'minimal' or 'full', got {infos!r}")
        cls, registered = env_class(env_id)
        cfg = cls.config(**{**registered, **kwargs})  # as the single env configures itself
        if cfg["render"]["render_mode"] is not None:
            raise ValueError(
                "render_mode is not supported by the batched simulator; render one rig with "
                "mujoco.Renderer on get_model(i) and get_data(i)"
            )
        self.env_id, self.infos_mode = env_id, infos
        self.timestep, self.frame_skip = cfg["timestep"], cfg["frame_skip"]
        self.control_period = self.timestep * self.frame_skip
        self.task = build_task(cfg, n)
        self.model = build_model(self.nominal_params, self.timestep, cfg["integrator"])
        #: the physics (`sim.plant`: the single env's period, over `mujoco.batch`)
        self.plant = BatchPlant(
            self.model, n, threads, self.frame_skip, self.timestep, self.randomization, self.control_period
        )
        self.batch = self.plant.batch
        self.qpos, self.qvel, self.ctrl, self.time = self.plant.qpos, self.plant.qvel, self.plant.ctrl, self.plant.time
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n)]
        self.params: list[FurutaParams] = [self.nominal_params] * n
        self._per_step = self.randomization.per_step  # read every step: looked up once
        single_observation_space = observation_space(cfg["observation"], cfg["task"].observe_command)
        obs_dim = len(self.task.obs_columns)
        self._obs = np.zeros((n, obs_dim), np.float32)
        self._actions: np.ndarray | None = None
        self.step_info: dict[str, np.ndarray] = {}
        self.last_terminated = np.zeros(n, dtype=bool)
        self.last_truncated = np.zeros(n, dtype=bool)
        self.last_done_ids = np.zeros(0, dtype=int)
        self.last_terminal_obs = np.zeros((0, obs_dim), np.float32)
        VecEnvInterface.__init__(self, n, single_observation_space, action_space())

    # ------------------------------------------------------------------ resets
    def _reset_envs(self, ids: np.ndarray, seeds: Sequence[int | None] | None = None) -> None:
        """Reset sims `ids` as `FurutaEnv.reset(seed)` resets its one rig; writes their rows of `_obs`."""
        self.plant.reset(ids)
        for k, i in enumerate(ids):
            seed = None if seeds is None else seeds[k]
            if seed is not None:
                self.rngs[i] = seeding.np_random(int(seed))[0]
            params, qpos, qvel, self._obs[i] = self.task.start(int(i), self.rngs[i])
            self.plant.start(int(i), params, qpos, qvel)
            self.params[i] = params
            self.reset_infos[i] = {**self._state_info(i), "params": params}
        self.plant.started()

    def _state_info(self, i: int) -> dict[str, float]:
        return {k: float(v) for k, v in state_info(self.qpos[i], self.qvel[i], self.time[i]).items()}

    def reset(self) -> np.ndarray:
        """Reset every env, with the seeds given to `seed()` (once); return observations (n, obs_dim)."""
        self._obs = np.zeros_like(self._obs)
        seeds = list(self._seeds)
        self._reset_envs(np.arange(self.num_envs), seeds)
        self._reset_seeds()
        self._reset_options()
        return self._obs

    # ------------------------------------------------------------------ stepping
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every env one control period; reset the ones whose episode ended (same step)."""
        n = self.num_envs
        a = np.asarray(self._actions, dtype=float)
        if a.shape not in ((n,), (n, 1)):
            raise ValueError(f"actions must have shape ({n}, 1) or ({n},), got {a.shape}")
        act = self.task.actuate(a.reshape(n), self.qvel[:, 0])  # raises on NaN before anything changes
        if self._per_step:
            self.plant.perturb(self.rngs)
        self.plant.period(act, self.task.actuation)
        obs, values, flags = self.task.finish_period(self.qpos, self.qvel, act, self.rngs)
        reward, terminated, truncated = values[:, 0], flags[:, 0], flags[:, 1]
        info = terms(values, flags)
        info["time"] = self.time.copy()
        self.step_info, self.last_terminated, self.last_truncated = info, terminated, truncated
        dones = terminated | truncated
        infos: list[dict[str, Any]]
        if self.infos_mode == "full":
            infos = [{k: v[i].item() for k, v in info.items()} for i in range(n)]
        else:
            infos = [{} for _ in range(n)]
        done_ids = np.flatnonzero(dones)
        self._obs = obs
        self.last_done_ids, self.last_terminal_obs = done_ids, obs[done_ids]
        if done_ids.size:
            for k, i in enumerate(done_ids):
                infos[i]["terminal_observation"] = self.last_terminal_obs[k]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i]["is_success"] = bool(info["is_success"][i])
            self._reset_envs(done_ids)
        return self._obs, reward, dones, infos

    # ------------------------------------------------------------------ inspection
    def true_state(self) -> np.ndarray:
        """[theta, theta_dot, alpha, alpha_dot] of every rig's physics, (n, 4)."""
        return np.column_stack([self.qpos[:, 0], self.qvel[:, 0], self.qpos[:, 1], self.qvel[:, 1]])

    def get_model(self, i: int) -> mujoco.MjModel:
        """A copy of rig i's MjModel (for rendering or any mujoco function)."""
        return self.batch.get_model(i)

    def get_data(self, i: int) -> mujoco.MjData:
        """Rig i's state as an MjData, with mj_forward run on it."""
        model, data = self.get_model(i), self.batch.get_data(i)
        mujoco.mj_forward(model, data)
        return data

    def as_gymnasium(self) -> "FurutaVectorEnv":
        """This batch as a Gymnasium `VectorEnv` (same-step autoreset)."""
        return FurutaVectorEnv(self)

    # ------------------------------------------------------------------ VecEnv plumbing
    _PER_ENV_ATTRS = {"params": "params", "np_random": "rngs"}

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per-env attributes: `params`, `np_random`, `render_mode`; otherwise this object's attribute."""
        ids = self._get_indices(indices)
        if attr_name == "render_mode":
            return [None for _ in ids]
        if attr_name in self._PER_ENV_ATTRS:
            values = getattr(self, self._PER_ENV_ATTRS[attr_name])
            return [values[i] for i in ids]
        if attr_name.startswith("_") or not hasattr(self, attr_name):
            raise AttributeError(f"the batched Furuta env has no attribute {attr_name!r}")
        return [getattr(self, attr_name) for _ in ids]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"the batched Furuta env does not support setting {attr_name!r} per env")

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        raise AttributeError(f"the batched Furuta env has no per-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return indices

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]

    def close(self) -> None:
        pass


class FurutaVectorEnv(VectorEnv):
    """A `FurutaVecEnv` as a Gymnasium `VectorEnv` with `AutoresetMode.SAME_STEP`.

    Infos are those of `gymnasium.vector.SyncVectorEnv(..., autoreset_mode=SAME_STEP)` over single
    Furuta envs: each key with its `_key` mask; an env whose episode ended this step reports its
    reset info (true state, `params`) with `final_obs` and `final_info` (its last step's info).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, venv: FurutaVecEnv) -> None:
        if not isinstance(venv, FurutaVecEnv):
            raise ValueError(f"FurutaVectorEnv wraps a FurutaVecEnv, got {type(venv).__name__}")
        self.venv = venv
        self.num_envs = venv.num_envs
        self.single_observation_space, self.single_action_space = venv.observation_space, venv.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self.spec = None

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env; an int seed gives env i the seed `seed + i`, a list one seed per env."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(cast(Sequence[int | None], seed))
            if len(seeds) != n:
                raise ValueError(f"seed must be an int, None or a list of {n} seeds, got {len(seeds)} seeds")
        if options:
            raise ValueError(f"the Furuta environments take no reset options, got {sorted(options)}")
        self.venv._seeds = seeds
        obs = self.venv.reset().copy()
        mask = np.ones(n, dtype=bool)
        infos = self._state_infos(np.arange(n), {}, mask)
        infos["params"], infos["_params"] = self._objects([self.venv.params[i] for i in range(n)], mask), mask.copy()
        return obs, infos

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        v, n = self.venv, self.num_envs
        obs, reward, _, _ = cast(tuple[np.ndarray, np.ndarray, Any, Any], v.step(np.asarray(actions)))
        done = np.zeros(n, dtype=bool)
        done[v.last_done_ids] = True
        infos: dict[str, Any] = {}
        step = v.step_info
        if done.any():
            final = [None] * n
            for k, i in enumerate(v.last_done_ids):
                final[i] = v.last_terminal_obs[k].copy()
            infos["final_obs"] = self._objects(final, done)
            infos["_final_obs"] = done.copy()
            infos["final_info"] = self._masked(step, step.keys(), done)
            infos["_final_info"] = done.copy()
        if not done.all():
            infos.update(self._masked(step, STATE_KEYS, ~done))
        if done.any():
            infos = self._state_infos(np.flatnonzero(done), infos, done)
        if not done.all():
            infos.update(self._masked(step, [k for k in step if k not in STATE_KEYS], ~done))
        if done.any():
            infos["params"] = self._objects([v.params[i] if done[i] else None for i in range(n)], done)
            infos["_params"] = done.copy()
        return obs.copy(), reward.copy(), v.last_terminated.copy(), v.last_truncated.copy(), infos

    def _state_infos(self, ids: np.ndarray, infos: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
        """Add the post-reset true state of envs `ids` to `infos` (values and masks)."""
        v = self.venv
        values = state_info(v.qpos[ids], v.qvel[ids], v.time[ids])
        for key in STATE_KEYS:
            array = infos.get(key, np.zeros(self.num_envs))
            array[ids] = values[key]
            infos[key] = array
            infos[f"_{key}"] = infos.get(f"_{key}", np.zeros(self.num_envs, dtype=bool)) | mask
        return infos

    def _masked(self, source: dict[str, np.ndarray], keys: Iterable[str], mask: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key in keys:
            values = np.asarray(source[key])
            out[key] = np.where(mask, values, np.zeros((), values.dtype))
            out[f"_{key}"] = mask.copy()
        return out

    def _objects(self, values: list[Any], mask: np.ndarray) -> np.ndarray:
        array = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(mask):
            array[i] = values[i]
        return array

    def close_extras(self, **kwargs: Any) -> None:
        self.venv.close()


def make_vec(
    env_id: str = "Furuta-v0", num_envs: int = 1, api: str = "sb3", **kwargs: Any
) -> FurutaVecEnv | FurutaVectorEnv:
    """`num_envs` batched rigs of a Furuta environment id.

    api: "sb3" (`FurutaVecEnv`, with SB3's `VecEnv` interface; an SB3 `VecEnv` instance through
    `furuta_gym.make_vec` where SB3 is installed) or "gymnasium" (a Gymnasium
    `VectorEnv`, `FurutaVectorEnv`). Keyword arguments: `num_threads`, `infos` and the single env's
    (see `FurutaVecEnv`).
    """
    if api not in ("sb3", "gymnasium"):
        raise ValueError(f"api must be 'sb3' or 'gymnasium', got {api!r}")
    venv = FurutaVecEnv(env_id, num_envs, **kwargs)
    return venv if api == "sb3" else venv.as_gymnasium()
