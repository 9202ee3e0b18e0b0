"""Domain randomization: distributions, consistency, exactness of in-place edits, reproducibility."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import furuta_gym  # noqa: F401  (registers the envs)
from furuta_gym import FurutaParams, build_model
from furuta_gym.sim.randomization import PRESETS, Dist, DomainRandomization, ProcessNoise, as_randomization


def draws(preset, n=3000, seed=0):
    rng = np.random.default_rng(seed)
    r = PRESETS[preset]
    nominal = FurutaParams()
    return nominal, [r.sample(nominal, rng) for _ in range(n)]


def test_default_preset_moments_and_bounds():
    p, samples = draws("default")
    rigs = [s[0] for s in samples]
    f = lambda name: np.array([getattr(r, name) for r in rigs]) / getattr(p, name)
    for name, half in [("m2", 0.10), ("l1", 0.10), ("K_T", 0.12), ("K_A", 0.10), ("g", 0.01)]:
        x = f(name)
        assert x.min() >= 1 - half and x.max() <= 1 + half
        assert x.mean() == pytest.approx(1.0, abs=4 * half / np.sqrt(3 * len(x)))
        assert x.std() == pytest.approx(half / np.sqrt(3), rel=0.05)
    for name in ("B_theta", "Tf_theta", "B_alpha", "Tf_alpha"):  # log-uniform on [0.5, 1.5]
        lx = np.log(f(name))
        lo, hi = np.log(0.5), np.log(1.5)
        assert lx.min() >= lo and lx.max() <= hi
        assert lx.mean() == pytest.approx((lo + hi) / 2, abs=4 * (hi - lo) / np.sqrt(12 * len(lx)))
        assert lx.std() == pytest.approx((hi - lo) / np.sqrt(12), rel=0.05)
    latency = np.array([s[1].latency for s in samples])
    assert set(latency) == {0, 1} and latency.mean() == pytest.approx(0.5, abs=0.05)
    offsets = np.array([s[1].encoder_offset for s in samples])
    assert np.abs(offsets).max() <= 3 * 2 * np.pi / 4096
    deadband = np.array([s[1].deadband for s in samples])
    assert deadband.min() >= 0 and deadband.max() <= 0.2


@pytest.mark.parametrize("preset", ["default", "wide"])
def test_sampled_rigs_are_physical_and_geometry_consistent(preset):
    p, samples = draws(preset, n=500, seed=1)
    r = PRESETS[preset]
    for rig, _ in samples:
        assert FurutaParams(**rig.to_dict()) == rig  # passes validation
        assert rig.l21 <= rig.l2
        s_m, s_l = rig.m2 / p.m2, rig.l2 / p.l2
        f_I = rig.I2xx / (p.I2xx * s_m * s_l**2)
        assert r.params["inertia"].bounds[0] - 1e-12 <= f_I <= r.params["inertia"].bounds[1] + 1e-12
        assert rig.I2zz / rig.I2xx == pytest.approx(p.I2zz / p.I2xx)
        assert rig.I2yy == pytest.approx(p.I2yy * s_m * f_I)
        assert rig.I2xy == pytest.approx(p.I2xy * s_m * s_l * f_I)


def test_randomized_reset_gives_exactly_the_built_model():
    env = gym.make("Furuta-v0", randomization="wide").unwrapped
    M, M_ref = np.zeros((2, 2)), np.zeros((2, 2))
    rng = np.random.default_rng(0)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        ref = build_model(info["params"])
        assert info["params"] is env.params and env.params != env.nominal_params
        d, d_ref = mujoco.MjData(env.model), mujoco.MjData(ref)
        for _ in range(20):
            q, v = rng.uniform(-np.pi, np.pi, 2), rng.normal(0, 5, 2)
            for m_, d_ in ((env.model, d), (ref, d_ref)):
                d_.qpos[:], d_.qvel[:] = q, v
                mujoco.mj_forward(m_, d_)
            mujoco.mj_fullM(env.model, d, M)
            mujoco.mj_fullM(ref, d_ref, M_ref)
            np.testing.assert_allclose(M, M_ref, rtol=1e-13, atol=0)
            np.testing.assert_allclose(d.qfrc_bias, d_ref.qfrc_bias, rtol=1e-12, atol=1e-15)
        for field in ("dof_damping", "dof_frictionloss", "dof_armature", "dof_invweight0", "body_mass"):
            np.testing.assert_allclose(getattr(env.model, field), getattr(ref, field), rtol=1e-13)


def test_same_seed_same_rig_different_seed_different_rig():
    env = gym.make("Furuta-v0", randomization="default")
    rigs = [env.reset(seed=s)[1]["params"] for s in (3, 4, 3)]
    assert rigs[0] == rigs[2] and rigs[0] != rigs[1]
    other = gym.make("Furuta-v0", randomization="default")
    assert other.reset(seed=3)[1]["params"] == rigs[0]


def test_none_leaves_nominal_rig_bit_identical():
    env = gym.make("Furuta-v0", randomization="none").unwrapped
    ref = build_model(FurutaParams())
    for seed in range(3):
        env.reset(seed=seed)
        assert env.params is env.nominal_params
        for field in (
            "body_mass",
            "body_inertia",
            "body_iquat",
            "body_ipos",
            "body_pos",
            "dof_damping",
            "dof_frictionloss",
            "dof_armature",
            "dof_invweight0",
        ):
            assert getattr(env.model, field).tobytes() == getattr(ref, field).tobytes(), field


def test_variation_reaches_the_task_layer():
    env = gym.make("Furuta-v0", randomization="wide").unwrapped
    env.reset(seed=11)
    t = env.task
    assert 0 <= t.delay.latency[0] <= 2 and 0 <= t.deadband[0] <= 0.5
    assert np.any(t.encoders.offset[0] != 0) and t.encoders.velocity_noise_std[0] > 0


def test_pushes_and_jitter_are_seeded():
    r = DomainRandomization(push_rate_hz=20.0, push_std=1.0, control_jitter=0.05)
    env = gym.make("Furuta-v0", randomization=r).unwrapped

    def run(seed):
        env.reset(seed=seed)
        out = []
        for _ in range(100):
            _, _, _, _, info = env.step(np.zeros(1, np.float32))
            out.append((info["alpha_dot"], env.model.opt.timestep))
        return np.array(out)

    a, b, c = run(0), run(0), run(1)
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()
    steps = a[:, 1] / 0.0005 - 1
    assert 0.02 < steps.std() < 0.08 and np.abs(steps).max() <= 0.15 + 1e-12
    kicks = np.abs(np.diff(a[:, 0])) > 0.3  # hanging at rest, only a push moves alpha_dot that fast
    assert 5 <= kicks.sum() <= 40  # ~20 Hz x 1 s


def test_process_noise_is_an_ornstein_uhlenbeck_arm_torque():
    """Its stationary RMS and autocorrelation exp(-lag / tau), sampled at any period; bad input named."""
    pn = ProcessNoise(rms=2e-4, tau=0.1)
    rng = np.random.default_rng(0)
    x = np.empty(200_000)  # 2000 s: the autocorrelation at each lag to ~0.007 (1 sigma)
    x[0] = pn.start(rng)
    for k in range(1, len(x)):
        x[k] = pn.step(x[k - 1], rng, 0.01)
    assert abs(np.std(x) / 2e-4 - 1) < 0.05
    r = [np.corrcoef(x[:-lag], x[lag:])[0, 1] for lag in (5, 10, 20)]
    assert np.allclose(r, np.exp(-np.array([5, 10, 20]) * 0.01 / 0.1), atol=0.03), r
    for bad, match in [(dict(rms=-1e-4), "rms must be"), (dict(tau=0.0), "tau must be"), (dict(rms=np.nan), "rms")]:
        with pytest.raises(ValueError, match=match):
            ProcessNoise(**bad)
    with pytest.raises(ValueError, match="process_noise must be a mapping"):
        as_randomization({"process_noise": {"rms": 1e-4, "sigma": 0.1}})
    assert as_randomization({"process_noise": {"rms": 1e-4}}).process_noise == ProcessNoise(1e-4, 0.1)


def test_process_noise_torques_the_arm_seeded_and_none_by_default(tmp_path):
    """A process-noise randomization (from YAML) applies a seeded random torque on the arm joint
    (qfrc_applied) and moves the arm at rest; none by default, where qfrc_applied stays 0."""
    path = tmp_path / "noise.yaml"
    DomainRandomization(name="noisy", process_noise=ProcessNoise(rms=5e-3, tau=0.1)).to_yaml(path)
    assert "process_noise" in path.read_text() and "process_noise" not in PRESETS["wide"].to_yaml()
    env = gym.make("FurutaBalance-v0", randomization=str(path)).unwrapped
    quiet = gym.make("FurutaBalance-v0").unwrapped
    assert env.randomization.process_noise == ProcessNoise(5e-3, 0.1) and env.randomization.per_step

    def run(e, seed):
        e.reset(seed=seed)
        out = []
        for _ in range(50):
            e.step(np.zeros(1, np.float32))
            out.append((e.data.qfrc_applied[0], e.data.qpos[0]))
        return np.array(out)

    a, b, c, q = run(env, 0), run(env, 0), run(env, 1), run(quiet, 0)
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()
    assert np.all(q[:, 0] == 0.0) and np.all(a[:, 0] != 0.0)
    assert 1e-3 < np.std(np.concatenate([a[:, 0], c[:, 0]])) < 1.5e-2
    assert not np.allclose(a[:, 1], q[:, 1], atol=1e-4)  # the torque moves the arm


def test_yaml_round_trip_and_make_with_path(tmp_path):
    path = tmp_path / "dr.yaml"
    PRESETS["wide"].to_yaml(path)
    loaded = DomainRandomization.from_yaml(path)
    assert loaded == PRESETS["wide"]
    env = gym.make("FurutaBalance-v0", randomization=str(path))
    assert env.unwrapped.randomization == PRESETS["wide"]
    assert (
        as_randomization({"params": {"m2": {"dist": "normal", "mean": 1, "std": 0.1, "low": 0.7, "high": 1.3}}})
        .params["m2"]
        .dist
        == "normal"
    )


@pytest.mark.parametrize(
    "spec, match",
    [
        ({"params": {"mass": {"dist": "uniform"}}}, "cannot randomize"),
        ({"params": {"m2": {"dist": "gamma"}}}, "unknown distribution"),
        ({"params": {"m2": {"dist": "uniform", "low": 1.2, "high": 0.8}}}, "low <= high"),
        ({"params": {"m2": {"dist": "uniform", "low": -0.5, "high": 1.0}}}, "must stay > 0"),
        ({"params": {"B_theta": {"dist": "loguniform", "low": 0.0, "high": 2}}}, "low > 0"),
        ({"variation": {"latency": {"dist": "uniform", "low": 0, "high": 1.5, "relative": False}}}, "whole numbers"),
        ({"variation": {"deadband": {"dist": "uniform", "low": 0, "high": 0.1}}}, "absolute"),
        ({"colour": 1}, "unknown randomization key"),
        ({"params": {"m2": [0.9, 1.1]}}, "must be a mapping"),
        ({"control_jitter": 0.5}, "control_jitter"),
        ({"params": {"delay": {"dist": "uniform", "low": -1e-3, "high": 1e-3, "relative": False}}}, "'delay' must not"),
        ({"params": {"K_theta": {"dist": "uniform", "low": -1e-4, "high": 0, "relative": False}}}, "'K_theta' must"),
    ],
)
def test_bad_randomization_specs(spec, match):
    with pytest.raises(ValueError, match=match):
        as_randomization(spec)
    with pytest.raises(ValueError, match="neither a preset"):
        as_randomization("nope")


def test_impossible_distribution_reports_instead_of_looping():
    r = DomainRandomization(params={"l21": Dist("uniform", 3.0, 3.0)}, name="bad")
    # l21 is clipped to l2, so this still gives valid rigs ...
    rig, _ = r.sample(FurutaParams(), np.random.default_rng(0))
    assert rig.l21 == rig.l2
    # ... while a rig that can never validate raises a named error
    r = DomainRandomization(params={"K_T": Dist("uniform", 1.0, 1.0)}, name="bad")
    with pytest.raises(ValueError, match="drew no valid rig"):
        r.sample_params(FurutaParams().replace(), np.random.default_rng(0), tries=0)


_C = 2 * np.pi / 4096  # one encoder count [rad]
#: Every draw of every preset: kind, bounds (relative factors for params, absolute values for variations).
PRESET_TABLE = {
    "none": {},
    "default": {
        "m1": ("uniform", 0.9, 1.1),
        "l1": ("uniform", 0.9, 1.1),
        "m2": ("uniform", 0.9, 1.1),
        "l2": ("uniform", 0.9, 1.1),
        "l21": ("uniform", 0.9, 1.1),
        "inertia": ("uniform", 0.8, 1.2),
        "I1zz": ("uniform", 0.8, 1.2),
        "J": ("uniform", 0.8, 1.2),
        "K_T": ("uniform", 0.88, 1.12),
        "K_A": ("uniform", 0.9, 1.1),
        "B_theta": ("loguniform", 0.5, 1.5),
        "Tf_theta": ("loguniform", 0.5, 1.5),
        "B_alpha": ("loguniform", 0.5, 1.5),
        "Tf_alpha": ("loguniform", 0.5, 1.5),
        "g": ("uniform", 0.99, 1.01),
        "latency": ("choice", 0, 1),
        "deadband": ("uniform", 0.0, 0.2),
        "encoder_offset": ("uniform", -3 * _C, 3 * _C),
        "angle_noise_std": ("uniform", 0.0, 0.5 * _C),
        "velocity_noise_std": ("uniform", 0.0, 0.05),
    },
    "wide": {
        "m1": ("uniform", 0.8, 1.2),
        "l1": ("uniform", 0.8, 1.2),
        "m2": ("uniform", 0.8, 1.2),
        "l2": ("uniform", 0.8, 1.2),
        "l21": ("uniform", 0.8, 1.2),
        "inertia": ("uniform", 0.7, 1.3),
        "I1zz": ("uniform", 0.7, 1.3),
        "J": ("uniform", 0.7, 1.3),
        "K_T": ("uniform", 0.8, 1.2),
        "K_A": ("uniform", 0.8, 1.2),
        "R": ("uniform", 0.8, 1.2),
        "B_theta": ("loguniform", 0.2, 5.0),
        "Tf_theta": ("loguniform", 0.2, 3.0),
        "B_alpha": ("loguniform", 0.2, 5.0),
        "Tf_alpha": ("loguniform", 0.2, 5.0),
        "g": ("uniform", 0.98, 1.02),
        "latency": ("choice", 0, 2),
        "deadband": ("uniform", 0.0, 0.5),
        "encoder_offset": ("uniform", -8 * _C, 8 * _C),
        "angle_noise_std": ("uniform", 0.0, 1.0 * _C),
        "velocity_noise_std": ("uniform", 0.0, 0.1),
    },
}
PRESET_TABLE["qube-real"] = {
    **PRESET_TABLE["default"],
    "K_theta": ("uniform", 0.0, 1e-3),
    "theta_rest": ("uniform", -0.3, 0.3),
    "delay": ("uniform", 0.0, 2e-3),
}
#: The params drawn as absolute values (the rest as factors of the nominal rig).
ABSOLUTE_PARAMS = {"qube-real": {"K_theta", "theta_rest", "delay"}}
PER_STEP_TABLE = {
    "none": (0.0, 0.0, 0.0),
    "default": (0.0, 0.0, 0.0),
    "wide": (0.05, 0.2, 0.5),
    "qube-real": (0.0, 0.0, 0.0),
}


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_draw_of_every_preset_has_its_documented_bounds(preset):
    r = PRESETS[preset]
    assert set(PRESET_TABLE) == set(PRESETS)
    draws = {**r.params, **r.variation}
    assert set(draws) == set(PRESET_TABLE[preset])
    for key, (kind, low, high) in PRESET_TABLE[preset].items():
        d = draws[key]
        assert d.dist == kind and d.relative == (key in r.params and key not in ABSOLUTE_PARAMS.get(preset, ())), key
        assert d.bounds == pytest.approx((low, high), rel=1e-12, abs=1e-15), key
    assert (r.control_jitter, r.push_rate_hz, r.push_std) == PER_STEP_TABLE[preset]
    # and the draws stay inside them (relative: as factors of the nominal rig)
    nominal, rng = FurutaParams(), np.random.default_rng(0)
    for _ in range(200):
        rig, v = r.sample(nominal, rng)
        for key in set(r.params) & {"m1", "l1", "m2", "l2", "J", "K_T", "K_A", "R", "g"}:
            _, low, high = PRESET_TABLE[preset][key]
            assert low <= getattr(rig, key) / getattr(nominal, key) <= high, key
        for key in ABSOLUTE_PARAMS.get(preset, ()):
            _, low, high = PRESET_TABLE[preset][key]
            assert low <= getattr(rig, key) <= high, key
        if r.variation:
            assert PRESET_TABLE[preset]["latency"][1] <= v.latency <= PRESET_TABLE[preset]["latency"][2]
            assert PRESET_TABLE[preset]["deadband"][1] <= v.deadband <= PRESET_TABLE[preset]["deadband"][2]


@pytest.mark.parametrize("batched", [False, True])
def test_drawn_latency_deadband_and_index_offset_reach_info_and_observation(batched):
    """A randomization that draws exactly latency 1, deadband 0.3 V and an offset of 2.5 counts."""
    offset = 2.5 * _C
    fixed = lambda value: Dist("uniform", value, value, relative=False)
    r = DomainRandomization(
        variation={
            "latency": Dist("choice", values=(1,), relative=False),
            "deadband": fixed(0.3),
            "encoder_offset": fixed(offset),
        }
    )
    kwargs = dict(randomization=r, observation="angles", filter_order=0)
    actions = [0.5, -0.2, 0.01, 0.8]
    if batched:
        venv = furuta_gym.make_vec("Furuta-v0", 1, infos="full", **kwargs)
        venv.seed(3)
        obs = venv.reset()[0]
        true = venv.qpos[0].copy()
    else:
        env = gym.make("Furuta-v0", **kwargs)
        obs, info = env.reset(seed=3)
        true = np.array([info["theta"], info["alpha"]])
    reading = lambda q: np.floor((q + offset) / _C) * _C
    np.testing.assert_allclose(obs[:2], [reading(true[0]), wrap(reading(true[1]))], rtol=0, atol=1e-6)  # float32
    voltages = []
    for a in actions:
        if batched:
            obs, _, _, infos = venv.step(np.array([[a]]))
            obs, info = obs[0], infos[0]
        else:
            obs, _, _, _, info = env.step(np.array([a], np.float32))
        voltages.append(info["voltage"])
        true = np.array([info["theta"], info["alpha"]])
        np.testing.assert_allclose(obs[:2], [reading(true[0]), wrap(reading(true[1]))], rtol=0, atol=1e-6)
    # one period late, then sign(V) max(|V| - 0.3, 0) of V = 10 a
    want = [0.0] + [np.sign(10 * a) * max(abs(10 * a) - 0.3, 0.0) for a in actions[:-1]]
    np.testing.assert_allclose(voltages, want, rtol=0, atol=1e-6)


def wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("batched", [False, True])
def test_drawn_spring_and_delay_reach_the_model_and_the_delay_line(batched):
    """qube-real draws the cable spring into the MuJoCo model (joint stiffness, spring reference) and a
    rig delay the task's delay line holds: a delay randomization that reaches past a control period
    sizes the line for it (a relative one over the nominal's delay); seeded."""
    import mujoco

    env = gym.make("FurutaBalance-v0", randomization="qube-real").unwrapped
    env.reset(seed=3)
    rig = env.params
    theta = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, "theta")
    assert 0 < rig.K_theta <= 1e-3 and abs(rig.theta_rest) <= 0.3 and 0 < rig.delay <= 2e-3
    assert env.model.jnt_stiffness[theta] == rig.K_theta
    assert env.model.qpos_spring[env.model.jnt_qposadr[theta]] == rig.theta_rest
    env.reset(seed=3)
    assert env.params == rig
    long = {"params": {"delay": {"dist": "uniform", "low": 1.0, "high": 3.0}}}  # up to 3 x 12 ms: 3 periods
    kw = dict(params=FurutaParams().replace(delay=0.012), randomization=long)
    from furuta_gym.envs.vector import make_vec

    e = make_vec("Furuta-v0", 2, **kw) if batched else gym.make("Furuta-v0", **kw)
    task = e.task if batched else e.unwrapped.task
    assert task.delay.queue.shape[1] >= 3 + 1
    if batched:
        e.seed(0)
        e.reset()
        e.step(np.zeros((2, 1)))
        delays = [p.delay for p in e.get_attr("params")]
    else:
        e.reset(seed=0)
        e.step(np.zeros(1, np.float32))
        delays = [e.unwrapped.params.delay]
    assert all(0.012 <= d <= 0.036 for d in delays), delays
