"""The C export (`furuta-gym export POLICY --c DIR`): the C actor, observation pipeline and controllers
against their Python originals, built with the warnings of the firmware (-Wall -Wextra -Wpedantic
-Wconversion -Werror), natively, for the Cortex-M7 and under qemu-arm."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import subprocess
import types
import zlib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import furuta_gym  # noqa: F401  (registers the envs)
from furuta_gym import cli
from furuta_gym.benchmark.policies import ControllerPolicy, SB3Policy, shipped_policy
from furuta_gym.envs.base import build_task, env_class
from furuta_gym.envs.furuta_real_v0 import COUNT_ZERO, FurutaRealEnv
from furuta_gym.rl.export import sample_observations
from furuta_gym.rl.export_c import CController, build_harness, build_m7, build_shared, export_c
from furuta_gym.sim.params import FurutaParams
from furuta_gym.sim.randomization import DomainRandomization, as_randomization
from furuta_gym.sim.rewards import wrap_angle

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="the C export's tests need a C compiler (cc)")

ARM_LINUX_CC, M7_CC, QEMU = "arm-linux-gnueabihf-gcc", "arm-none-eabi-gcc", "qemu-arm"
FULL_SCALE_TOL = 1e-5  # of the normalized action's full scale, 1 (V_cmd_max in volts)


# ------------------------------------------------------------------------------------------- helpers
def parity_observations(n: int, obs_dim: int, seed: int) -> np.ndarray:
    """n observations as the env spreads them, then n // 5 far outside it: rates of 30 to 10^4 rad/s, the
    unit circle's extremes, and (Furuta-v1) previous commands at +-1."""
    rng = np.random.default_rng(seed)
    obs = sample_observations(n, 6, seed)
    far = sample_observations(n // 5, 6, seed + 1)
    far[:, 4:6] = rng.choice([-1.0, 1.0], (len(far), 2)) * 10 ** rng.uniform(1.5, 4.0, (len(far), 2))
    far[: len(far) // 4, :4] = rng.choice([-1.0, 0.0, 1.0], (len(far) // 4, 4))
    if obs_dim == 7:
        obs = np.column_stack([obs, rng.uniform(-1, 1, len(obs))])
        far = np.column_stack([far, rng.choice([-1.0, 1.0], len(far))])
    return np.concatenate([obs, far]).astype(np.float32)


def float64_actor(policy: SB3Policy, obs: np.ndarray) -> np.ndarray:
    """The exported actor's layers evaluated in float64 (numpy) on the normalized observations."""
    from furuta_gym.rl.export_c import actor_spec

    spec = actor_spec(policy)
    x = policy.normalize(obs).astype(np.float64)
    for layer in spec.layers:
        z = x @ layer.weight.astype(np.float64).T + layer.bias
        x = {"relu": lambda v: np.maximum(v, 0), "tanh": np.tanh, "identity": lambda v: v}[layer.activation](z)
    return x[:, 0]


def assert_actor_parity(c: np.ndarray, py: np.ndarray, n_env: int) -> None:
    """The C actions equal the policy's predict within FULL_SCALE_TOL on the env-range observations (the
    first n_env) and on those of the far ones that the policy saturates (|a| >= 0.999): >= 10,000 in all."""
    saturating = np.abs(py) >= 0.999
    saturating[:n_env] = True
    assert saturating.sum() >= 10_000 + 1_000 and (np.abs(py[:n_env]) >= 0.999).any()
    assert np.abs(c - py)[saturating].max() <= FULL_SCALE_TOL


def run_act(harness: Path, obs: np.ndarray, tmp: Path, runner: tuple[str, ...] = ()) -> np.ndarray:
    """The C actions of observations through the harness (`act`), one state across the rows."""
    (tmp / "obs.bin").write_bytes(np.ascontiguousarray(obs, np.float32).tobytes())
    subprocess.run([*runner, str(harness), "act", str(tmp / "obs.bin"), str(tmp / "act.bin")], check=True)
    return np.fromfile(tmp / "act.bin", np.float32)


def run_observe(
    harness: Path, counts: np.ndarray, actions: np.ndarray, zero, obs_dim: int, tmp: Path, runner=()
) -> np.ndarray:
    """The C observations of a count sequence (row 0 starts the episode) through the harness (`observe`)."""
    rows = np.zeros(len(counts), dtype=[("c", "<i4", 2), ("a", "<f4")])
    rows["c"], rows["a"] = counts, actions
    head = np.array([len(counts)], "<i4").tobytes() + np.array([*zero, 0.0, 0.0], "<f8").tobytes()
    (tmp / "counts.bin").write_bytes(head + rows.tobytes())
    subprocess.run([*runner, str(harness), "observe", str(tmp / "counts.bin"), str(tmp / "obs.bin")], check=True)
    return np.fromfile(tmp / "obs.bin", np.float32).reshape(len(counts), obs_dim)


def python_observe(env_id: str, env_kwargs: dict, counts: np.ndarray, actions: np.ndarray, cpr, zero) -> np.ndarray:
    """The observations FurutaRealEnv's task layer (`finish_period_counts`) makes of a count sequence."""
    cls, registered = env_class(env_id)
    cfg = cls.config(**{**registered, **env_kwargs})
    task = build_task(cfg, 1)
    resolution = 2 * np.pi / np.array(cpr, dtype=float)
    out = [task.reset_counts(0, counts[0], resolution, np.asarray(zero))]
    act = np.zeros((1, 4))
    for k in range(1, len(counts)):
        act[0, 0] = float(np.clip(actions[k - 1], -1, 1))
        obs, _, _ = task.finish_period_counts(counts[k : k + 1], resolution, np.asarray(zero), act)
        out.append(obs[0])
    return np.array(out, np.float32)


def recorded_counts(
    env_id: str, seed: int, steps: int, env_kwargs: dict | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A count sequence and its actions from an episode of the energy swing-up on a randomized rig with
    encoder noise, as a board counts them (the pendulum's count 0 hanging)."""
    env = gym.make(env_id, randomization="default", angle_noise_std=0.002, **(env_kwargs or {}))
    u = env.unwrapped
    policy = ControllerPolicy("energy", env)
    obs, _ = env.reset(seed=seed)
    policy.reset()
    half = u.task.encoders.cpr[0] / 2
    counts, actions = [], []
    for _ in range(steps):
        a = policy(obs[:6] if len(obs) == 7 else obs)
        e = u.task.encoders
        counts.append(np.rint(e.angle[0] * e.cpr[0] / (2 * np.pi)) - (0, half))
        actions.append(a[0])
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    env.close()
    return np.array(counts, np.int64), np.array(actions, np.float32)


def sim_counts(env: gym.Env) -> np.ndarray:
    """The simulated encoders' last readings as counts (their count 0 at angle 0)."""
    e = env.unwrapped.task.encoders
    return np.rint(e.angle[0] * e.cpr[0] / (2 * np.pi)).astype(np.int64)


def rig_noise() -> DomainRandomization:
    """The default randomization (rig, latency, deadband, encoder offsets, angle noise) without the simulated
    velocity-estimate noise, which the sim adds after the estimator and a board never sees."""
    default = as_randomization("default")
    variation = {k: v for k, v in default.variation.items() if k != "velocity_noise_std"}
    return dataclasses.replace(default, name="default-counts", variation=variation)


def closed_loop(env_id: str, seed: int, steps: int, python_policy=None, c: CController | None = None, **kwargs):
    """One episode driven by the Python policy or the C controller (fed the counts): its counts (n + 1, 2), the
    actions (n,), the observations the actions came from (n, obs_dim), and the largest |C - env| observation."""
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=seed)
    counts, actions, seen, obs_error = [sim_counts(env)], [], [], 0.0
    if c is not None:
        a = c.begin(counts[0], (0.0, 0.0), env.unwrapped.task.encoders.velocity[0])
        obs_error = max(obs_error, float(np.abs(c.obs[: len(obs)] - obs).max()))
    else:
        python_policy.reset()
    for _ in range(steps):
        action = python_policy(obs) if c is None else np.array([a], np.float32)
        seen.append(obs)
        actions.append(action[0])
        obs, _, term, trunc, _ = env.step(action)
        counts.append(sim_counts(env))
        if term or trunc:
            break
        if c is not None:
            a = c.step(counts[-1])
            obs_error = max(obs_error, float(np.abs(c.obs[: len(obs)] - obs).max()))
    env.close()
    return np.array(counts), np.array(actions, np.float32), np.array(seen, np.float32), obs_error


class UlpUp:
    """A policy's actions moved one float32 ulp towards +inf: what a rounding-sized action difference does."""

    def __init__(self, policy: SB3Policy) -> None:
        self.policy = policy

    def reset(self) -> None:
        self.policy.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.nextafter(self.policy(obs), np.float32(np.inf)).astype(np.float32)


# ------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """The shipped policy (SBX SAC) exported and its harness built: (dir, manifest, harness, policy)."""
    d = tmp_path_factory.mktemp("shipped")
    manifest = export_c("shipped", d)
    return d, manifest, build_harness(d), SB3Policy(shipped_policy())


@pytest.fixture(scope="module")
def v1_sac(tmp_path_factory):
    """An SB3 SAC (torch, tanh hidden layers) for Furuta-v1 with VecNormalize statistics beside it, exported."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    d = tmp_path_factory.mktemp("v1")
    import torch

    env = gym.make("Furuta-v1")
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [24, 16], "activation_fn": torch.nn.Tanh}, seed=3)
    with torch.no_grad():  # weights large enough to saturate the output, as trained actors do
        for p in model.policy.actor.latent_pi.parameters():
            p.mul_(3.0)
        model.policy.actor.mu.weight.mul_(30.0)
    model.save(d / "model.zip")
    stats = VecNormalize(DummyVecEnv([lambda: gym.make("Furuta-v1")]), norm_reward=False, clip_obs=5.0)
    rng = np.random.default_rng(4)
    stats.obs_rms.mean = rng.normal(0, 0.3, 7)
    stats.obs_rms.var = rng.uniform(0.2, 30, 7)
    stats.save(str(d / "vecnormalize.pkl"))
    out = d / "c"
    manifest = export_c(d / "model.zip", out, env_id="Furuta-v1", prefix="v1_sac")
    policy = SB3Policy(d / "model.zip", vecnormalize=d / "vecnormalize.pkl")
    return out, manifest, build_harness(out, "v1_sac"), policy


# ------------------------------------------------------------------------------------------- the actor
def test_shipped_actor_matches_its_predict_on_env_and_saturating_observations(shipped, tmp_path):
    d, manifest, harness, policy = shipped
    obs = parity_observations(10_000, 6, seed=11)
    c, py = run_act(harness, obs, tmp_path), policy.act_batch(obs)[:, 0]
    assert len(c) == len(obs) == 12_000
    assert_actor_parity(c, py, 10_000)
    assert manifest["algo"] == "sbx_sac" and manifest["macs"] == 6 * 128 + 128 * 128 + 128


def test_shipped_actor_equals_a_float64_evaluation_everywhere(shipped, tmp_path):
    """Also where far-out rates do not saturate the output (the network's terms then cancel, and the JAX
    predict itself is up to 4.5e-5 off): the C sums its dot products exactly, in double."""
    d, _, harness, policy = shipped
    obs = parity_observations(10_000, 6, seed=11)
    assert np.abs(run_act(harness, obs, tmp_path) - float64_actor(policy, obs)).max() <= FULL_SCALE_TOL


def test_sb3_sac_zip_with_vecnormalize_and_previous_command_matches_its_predict(v1_sac, tmp_path):
    d, manifest, harness, policy = v1_sac
    obs = parity_observations(10_000, 7, seed=12)
    c, py = run_act(harness, obs, tmp_path), policy.act_batch(obs)[:, 0]
    assert_actor_parity(c, py, 10_000)
    assert np.abs(c - float64_actor(policy, obs)).max() <= FULL_SCALE_TOL
    assert manifest["vecnormalize"].endswith("vecnormalize.pkl") and manifest["observation"][-1] == "prev_action"


def test_shipped_sb3_sac_matches_its_predict(tmp_path):
    d = tmp_path / "c"
    export_c("shipped:furuta-v0-sac", d)
    obs = parity_observations(10_000, 6, seed=13)
    policy = SB3Policy(shipped_policy("furuta-v0-sac"))
    c = run_act(build_harness(d), obs, tmp_path)
    assert_actor_parity(c, policy.act_batch(obs)[:, 0], 10_000)
    assert np.abs(c - float64_actor(policy, obs)).max() <= FULL_SCALE_TOL


def test_selftest_digest_and_constants(shipped):
    d, manifest, harness, policy = shipped
    out = subprocess.run([str(harness), "selftest"], check=True, capture_output=True, text=True).stdout
    assert float(out.split()[1]) <= FULL_SCALE_TOL
    blob = (d / "fr_policy_weights.bin").read_bytes()
    assert manifest["weights_sha256"] == hashlib.sha256(blob).hexdigest()
    assert manifest["weights_crc32"] == f"0x{zlib.crc32(blob):08x}"
    kernel = np.asarray(policy.model.policy.actor_state.params["params"]["Dense_0"]["kernel"], np.float32)
    assert np.array_equal(np.frombuffer(blob, "<f4", kernel.size).reshape(128, 6), kernel.T)
    header = (d / "fr_policy.h").read_text()
    for line in (
        '#define FR_POLICY_ENV_ID "Furuta-v0"',
        "#define FR_POLICY_PERIOD_US 10000",
        "#define FR_POLICY_THETA_CPR 4096",
        f'#define FR_POLICY_WEIGHTS_SHA256 "{manifest["weights_sha256"]}"',
        f"#define FR_POLICY_WEIGHTS_CRC32 {manifest['weights_crc32']}u",
    ):
        assert line in header
    assert "static const float fr_policy_W1[128][128]" in (d / "fr_policy.c").read_text()
    assert json.loads((d / "manifest.json").read_text())["weights_sha256"] == manifest["weights_sha256"]


# ------------------------------------------------------------------------------------------- observations
@pytest.mark.parametrize(
    "env_id, env_kwargs, cpr",
    [
        ("Furuta-v0", {}, (4096, 4096)),
        ("Furuta-v1", {}, (4096, 4096)),
        ("Furuta-v0", {"filter_order": 2, "cutoff_hz": 15.0, "zeta": 0.7, "control_freq": 200.0}, (4096, 4096)),
        ("Furuta-v0", {"filter_order": 0, "observation": "angles"}, (2048, 1024)),
    ],
)
def test_observation_pipeline_equals_the_env_on_recorded_counts(tmp_path, env_id, env_kwargs, cpr):
    d = tmp_path / "c"
    export_c("energy", d, env_id=env_id, env_kwargs=env_kwargs, cpr=cpr)
    harness = build_harness(d)
    dim = json.loads((d / "manifest.json").read_text())["observation"]
    rec_kwargs = {k: v for k, v in env_kwargs.items() if k != "observation"}
    counts, actions = recorded_counts(env_id, seed=5, steps=600, env_kwargs=rec_kwargs)
    rng = np.random.default_rng(6)  # and a count sequence no rig records: jumps, sign changes, int32 extremes
    jumps = np.cumsum(rng.integers(-300, 301, (200, 2)), axis=0)
    jumps[150:] += np.array([2**31 - 10**6, -(2**31) + 10**6])
    counts = np.concatenate([counts, jumps])
    actions = np.concatenate([actions, rng.uniform(-1.5, 1.5, 200).astype(np.float32)])
    for zero in (tuple(COUNT_ZERO), (0.25, -1.0)):
        c = run_observe(harness, counts, actions, zero, len(dim), tmp_path)
        py = python_observe(env_id, env_kwargs, counts, actions, cpr, zero)
        assert np.array_equal(c, py), f"max |diff| {np.abs(c - py).max()} at {np.argwhere(c != py)[:3].tolist()}"


def test_command_mV_is_the_rig_envs_scaling(shipped):
    d, *_ = shipped
    c = CController(build_shared(d))
    params = FurutaParams()
    rng = np.random.default_rng(8)
    halves = (np.arange(-20001, 20002, 2) / 2 / (params.V_cmd_max * 1000)).astype(np.float32)  # x.5 mV ties
    actions = np.concatenate([rng.uniform(-1.3, 1.3, 3000).astype(np.float32), halves, [0.0, -0.0, 1.0, -1.0]])
    for limit in (10000, 6000, 1):
        rig = types.SimpleNamespace(nominal_params=params, _cmd_limit=limit)
        expected = [FurutaRealEnv._mV(rig, float(np.clip(a, -1, 1))) for a in actions]  # type: ignore[arg-type]
        assert [c.command_mV(a, limit) for a in actions] == expected
    assert c.command_mV(float("nan"), 10000) == 0  # fail safe: no command


# ------------------------------------------------------------------------------------------- closed loop
def test_closed_loop_shipped_policy_in_c_tracks_the_python_loop(shipped):
    """The C loop (counts in, action out) against the env driven by the policy's predict, same rig and noise.

    Not the issue's "<= 1 count apart" over the whole episode: the two actors' actions differ by float rounding
    from the first period (<= 1.2e-6 here: predict's float32 sums against the C's double ones) and the swing-up
    amplifies a difference that small into tens of counts, as it does for predict against itself with every
    action moved one float32 ulp (the control, asserted here; seeds 21-23 and the balance env in
    reports/2026-12-22-policy-export-c.md). What is held instead: identical counts for the first 2 s (200
    periods) of the swing-up; over the whole episode, the C pipeline's observation equal to the env's and the
    C action within FULL_SCALE_TOL of predict's on that observation, period for period; both loops upright."""
    d, _, _, policy = shipped
    c = CController(build_shared(d), obs_dim=6)
    kwargs = dict(randomization=rig_noise(), angle_noise_std=0.001)
    py_counts, py_actions, _, _ = closed_loop("Furuta-v0", 21, 1000, python_policy=policy, **kwargs)
    ulp_counts, *_ = closed_loop("Furuta-v0", 21, 1000, python_policy=UlpUp(policy), **kwargs)
    c_counts, c_actions, c_obs, obs_error = closed_loop("Furuta-v0", 21, 1000, c=c, **kwargs)
    assert len(py_counts) == len(c_counts) == len(ulp_counts) == 1001
    assert np.abs(py_counts - ulp_counts).max() > 1  # rounding alone ends more than a count apart
    assert np.array_equal(py_counts[:201], c_counts[:201])
    early = np.abs(py_actions[:200] - c_actions[:200])  # the same observations, the actors' rounding apart
    assert 0.0 < early.max() <= FULL_SCALE_TOL
    assert obs_error == 0.0  # the C pipeline saw exactly the env's observations
    assert np.abs(c_actions - policy.act_batch(c_obs)[:, 0]).max() <= FULL_SCALE_TOL
    for counts in (py_counts, c_counts):  # both swing up and balance (alpha 0 upright)
        assert np.abs(wrap_angle(counts[-200:, 1] * 2 * np.pi / 4096)).max() < 0.1


@pytest.mark.parametrize("name, env_id", [("energy", "Furuta-v0"), ("lqr", "FurutaBalance-v0")])
def test_closed_loop_builtin_controller_in_c_follows_python_within_a_count(tmp_path, name, env_id):
    manifest = export_c(name, tmp_path, env_id=env_id)
    c = CController(build_shared(tmp_path), obs_dim=6)
    kwargs = dict(randomization=rig_noise(), angle_noise_std=0.001)
    probe = gym.make(env_id)
    py, *_ = closed_loop(env_id, 22, 1000, python_policy=ControllerPolicy(name, probe), **kwargs)
    probe.close()
    cc, _, _, obs_error = closed_loop(env_id, 22, 1000, c=c, **kwargs)
    assert len(py) == len(cc) > 400 and obs_error == 0.0
    assert np.abs(py - cc).max() <= 1
    assert manifest["kind"] == "controller" and c.selftest() == 0.0


# ------------------------------------------------------------------------------------------- CLI, errors
def test_cli_writes_the_module(tmp_path, capsys):
    assert cli.main(["export", "lqr", "--c", str(tmp_path / "m"), "--prefix", "lqr_balance"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["env_id"] == "FurutaBalance-v0" and manifest["name"] == "lqr"
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == sorted([*manifest["files"], "manifest.json"])
    build_harness(tmp_path / "m", "lqr_balance")


def test_bad_exports_are_clear_errors(tmp_path, capsys):
    with pytest.raises(ValueError, match="prefix"):
        export_c("lqr", tmp_path, prefix="Bad-Name")
    with pytest.raises(ValueError, match="does not exist"):
        export_c(tmp_path / "missing.zip", tmp_path)
    assert cli.main(["export", "lqr"]) == cli.EXIT_BAD_INPUT
    assert "--onnx PATH and/or --c DIR" in capsys.readouterr().err
    with pytest.raises(ValueError, match="takes 6 observations, Furuta-v1 gives 7"):
        export_c("shipped", tmp_path, env_id="Furuta-v1")


# ------------------------------------------------------------------------------------------- cross builds
@pytest.mark.skipif(shutil.which(M7_CC) is None, reason=f"{M7_CC} is not installed (Debian: gcc-arm-none-eabi)")
def test_shipped_policy_builds_for_the_cortex_m7(shipped):
    d, *_ = shipped
    size = build_m7(d)
    print(f"Cortex-M7 image of the shipped policy: {size}")
    assert size["text"] > 4 * 17_280  # the weights are in flash
    assert size["ram"] < 4096  # and nothing large in RAM (the layers' buffers live on the stack)


@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which(ARM_LINUX_CC) is None or shutil.which(QEMU) is None,
    reason=f"{ARM_LINUX_CC} or {QEMU} is not installed (Debian: gcc-arm-linux-gnueabihf, qemu-user)",
)
def test_parity_vectors_under_qemu_arm(shipped, tmp_path):
    d, _, _, policy = shipped
    harness = build_harness(d, out=tmp_path / "harness_arm", cc=ARM_LINUX_CC, extra=("-static",))
    assert int.from_bytes(harness.read_bytes()[18:20], "little") == 40  # ELF e_machine: EM_ARM
    obs = parity_observations(10_000, 6, seed=14)
    c = run_act(harness, obs, tmp_path, runner=(QEMU,))
    assert_actor_parity(c, policy.act_batch(obs)[:, 0], 10_000)
    assert np.abs(c - float64_actor(policy, obs)).max() <= FULL_SCALE_TOL
    counts, actions = recorded_counts("Furuta-v0", seed=7, steps=600)
    arm = run_observe(harness, counts, actions, tuple(COUNT_ZERO), 6, tmp_path, runner=(QEMU,))
    assert np.array_equal(arm, python_observe("Furuta-v0", {}, counts, actions, (4096, 4096), COUNT_ZERO))
    out = subprocess.run([QEMU, str(harness), "selftest"], check=True, capture_output=True, text=True).stdout
    assert float(out.split()[1]) <= FULL_SCALE_TOL


# ------------------------------------------------------------------------------------------- the blob
def loaded_actions(module_dir: Path, obs: np.ndarray) -> np.ndarray:
    """The actions of the module's controller blob as the firmware's loader evaluates it (controller/fr_mlp.c,
    in the virtual rig's firmware library): parsed from a float-aligned buffer, one call per observation."""
    import ctypes

    from furuta_gym.rig.firmware import controller_blob, load_core

    blob, _ = controller_blob(module_dir)
    lib = load_core()
    buf = (ctypes.c_float * (len(blob) // 4 + 1))()
    ctypes.memmove(buf, blob, len(blob))
    assert lib.fr_mlp_parse(ctypes.cast(buf, ctypes.POINTER(ctypes.c_uint8)), len(blob)) == 0
    rows = np.ascontiguousarray(obs, np.float32)
    ptr = ctypes.POINTER(ctypes.c_float)
    return np.array([lib.fr_mlp_action(row.ctypes.data_as(ptr)) for row in rows], np.float32)


@pytest.mark.parametrize("which", ["shipped", "v1_sac"])
def test_the_loaded_blob_evaluates_as_the_exported_module_and_predict(which, request, tmp_path):
    """The blob the board loads over the wire gives the exported module's actions bit for bit, so the policy's
    predict within FULL_SCALE_TOL on >= 10,000 observations with saturating ones (the shipped SBX actor; an
    SB3 SAC with VecNormalize and the previous command, Furuta-v1)."""
    d, manifest, harness, policy = request.getfixturevalue(which)
    obs = parity_observations(10_000, len(manifest["observation"]), seed=21)
    loaded, c = loaded_actions(d, obs), run_act(harness, obs, tmp_path)
    assert np.array_equal(loaded, c)
    assert_actor_parity(loaded, policy.act_batch(obs)[:, 0], 10_000)
    blob = (d / manifest["blob"]["file"]).read_bytes()
    assert blob[:4] == b"FRC1" and blob[216:248] == bytes.fromhex(manifest["weights_sha256"])
    assert manifest["blob"]["bytes"] == len(blob) and int(manifest["blob"]["crc32"], 16) == zlib.crc32(blob)


def test_a_blob_the_loader_cannot_evaluate_is_refused(shipped):
    """fr_mlp_parse refuses (CTRL_FORMAT) a cut blob, a wrong size field, another byte order, a layer that does
    not fit, a non-finite weight; the blob as written parses."""
    import ctypes
    import struct

    from furuta_gym.rig import protocol as P
    from furuta_gym.rig.firmware import load_core

    lib = load_core()

    def parse(b: bytes) -> int:
        buf = (ctypes.c_float * (len(b) // 4 + 1))()
        ctypes.memmove(buf, b, len(b))
        return lib.fr_mlp_parse(ctypes.cast(buf, ctypes.POINTER(ctypes.c_uint8)), len(b))

    d, manifest, _, _ = shipped
    blob = (d / manifest["blob"]["file"]).read_bytes()
    assert parse(blob) == 0
    n = len(blob)

    def patched(at: int, data: bytes) -> bytes:
        return blob[:at] + data + blob[at + len(data) :]

    bad = {
        "cut": struct.pack("<I", n - 4).join([blob[:4], blob[8 : n - 4]]),
        "size field": patched(4, struct.pack("<I", n + 4)) + b"\0\0\0\0",
        "byte order": patched(8, struct.pack(">f", 1.0)),
        "layer width": patched(248 + 2, struct.pack("<H", 127)),
        "weight": patched(n - 4, struct.pack("<f", float("nan"))),
        "observation kind": patched(56, b"\x07"),
    }
    for what, b in bad.items():
        assert parse(b) == P.NackReason.CTRL_FORMAT, what
