"""The rig's own amplifier deadband and input delay (FurutaParams.deadband, .delay) in the actuator and env."""

import gymnasium as gym
import numpy as np
import pytest

from furuta_gym import as_params
from furuta_gym.sim.actuator import amplifier_input, deadband_voltage, split_delay


def test_deadband_voltage_is_the_amplifiers_deadband():
    V = np.linspace(-1.0, 1.0, 41)
    a = V / 10.0
    assert np.array_equal(deadband_voltage(a * 10.0, 0.05), amplifier_input(a, 10.0, None, 0.05))
    assert np.allclose(deadband_voltage(deadband_voltage(V, 0.05), 0.1), deadband_voltage(V, 0.15), rtol=0, atol=1e-15)
    assert np.all(deadband_voltage(V, 0.25)[np.abs(V) <= 0.25] == 0.0)


def test_split_delay():
    assert split_delay(1e-3, 2e-3) == (0, pytest.approx(0.5))
    assert split_delay(4e-3, 2e-3) == (2, 0.0)
    assert split_delay(0.024, 0.01) == (2, pytest.approx(0.4))
    for bad in (-1e-3, float("nan")):
        with pytest.raises(ValueError, match="delay must be >= 0"):
            split_delay(bad, 0.01)
    with pytest.raises(ValueError, match="delay must be >= 0"):
        as_params("qube-servo-2").replace(delay=-1e-3)
    with pytest.raises(ValueError, match="deadband must be >= 0"):
        as_params("qube-servo-2").replace(deadband=-0.1)


def test_env_applies_the_rigs_deadband_in_series_and_its_delay(tmp_path):
    """A calibrated YAML's deadband acts in series with the env's option and its delay delays the
    command: whole control periods through the delay line, the rest inside the period (the previous
    torque for that part of the physics steps); zero by default, so the default env is untouched."""
    rig = as_params("qube-servo-2").replace(deadband=0.05, delay=0.012)
    path = tmp_path / "rig.yaml"
    rig.to_yaml(path)
    env = gym.make("FurutaBalance-v0", params=str(path), deadband=0.02).unwrapped
    env.reset(seed=0)
    assert env.task.deadband[0] == pytest.approx(0.07) and env.task.delay.latency[0] == 1
    assert env.task.delay_fraction[0] == pytest.approx(0.2) and env.task.fractional
    out = [env.step(np.array([a], np.float32))[4]["voltage"] for a in (0.2, 0.0, 0.0)]
    assert out[0] == 0.0 and out[1] == pytest.approx(0.2 * rig.V_cmd_max - 0.07)
    plain = gym.make("FurutaBalance-v0", params="qube-servo-2").unwrapped
    plain.reset(seed=0)
    assert plain.task.deadband[0] == 0.0 and plain.task.delay.latency[0] == 0 and not plain.task.fractional


def _arm_speed_gain(params, vector: bool) -> float:
    """Arm speed after one period of a full command from rest, in the single or the batched env."""
    import furuta_gym

    kw = dict(params=params, init_noise_std=0.0, init_alpha_range=0.0)
    if vector:
        venv = furuta_gym.make_vec("FurutaBalance-v0", 2, **kw)
        venv.seed(0)
        venv.reset()
        venv.step_async(np.ones((2, 1), np.float32))
        venv.step_wait()
        speed = float(venv.qvel[0, 0])
        venv.close()
        return speed
    env = gym.make("FurutaBalance-v0", **kw).unwrapped
    env.reset(seed=0)
    env.step(np.ones(1, np.float32))
    return float(env.data.qvel[0])


@pytest.mark.parametrize("vector", [False, True])
def test_a_fractional_delay_holds_the_previous_torque_for_that_part_of_the_period(vector):
    """Half a period (5 ms at 100 Hz) of delay: the first period's full command acts over its second
    half only, about half the arm speed of the undelayed rig; the single and the batched env alike."""
    base = as_params("qube-servo-2")
    full = _arm_speed_gain(base, vector)
    half = _arm_speed_gain(base.replace(delay=0.005), vector)
    assert full > 0 and 0.4 < half / full < 0.6, (half, full)


def test_the_virtual_rigs_plant_applies_the_rigs_deadband_and_delay():
    """The virtual rig's plant: the rig's deadband adds to the amplifier option's; a delay of 1.5 ticks
    is one tick of the delay line plus the previous torque over half of the next tick."""
    from furuta_gym.rig.virtual import Plant

    base = as_params("qube-servo-2")
    plain = Plant(base, 1e-3)
    late = Plant(base.replace(delay=1.5e-3, deadband=0.05), 1e-3, deadband=0.02)
    act = late.actuation
    assert act.deadband[0] == pytest.approx(0.07) and act.delay.latency[0] == 1
    assert act.fractional and np.rint(act.delay_fraction[0] * late.nsub) == 1
    speeds = []
    for plant in (plain, late):
        for _ in range(3):
            plant.step(3000)
        speeds.append(plant.state()[2])
    # 3 ticks of 3 V from rest: the delayed plant has the torque for 1.5 of them
    assert speeds[0] > 0 and 0.4 < speeds[1] / speeds[0] < 0.6, speeds


def _env_and_virtual_rig_trajectories(rig, deadband: float, latency: int, mV: np.ndarray) -> tuple:
    """(qpos, qvel) per tick of the env at the tick rate and of the virtual rig's plant, under the same
    commands mV [mV] from rest at (0, pi), both with the amplifier options `deadband` [V], `latency` [ticks]."""
    from furuta_gym.rig.virtual import Plant

    env = gym.make(
        "Furuta-v0",
        params=rig,
        control_freq=1000.0,
        init_noise_std=0.0,
        init_alpha_range=0.0,
        deadband=deadband,
        latency=latency,
    ).unwrapped
    env.reset(seed=0)
    plant = Plant(rig, 1e-3, deadband=deadband, latency=latency)
    out = []
    for sim, step in ((env, lambda m: env.step(np.array([m * 1e-3 / rig.V_cmd_max]))), (plant, plant.step)):
        states = []
        for m in mV.tolist():
            step(m)
            states.append(np.concatenate([sim.data.qpos, sim.data.qvel]))
        out.append(np.array(states))
    return tuple(out)


def test_the_virtual_rig_and_the_env_step_the_same_plant_with_the_rigs_deadband_and_delay():
    """One plant step: the env (at the tick rate) and the virtual rig's plant, on a rig with a deadband and
    a delay of 2.4 ticks and amplifier options in series (0.02 V, 1 tick), give bitwise the same trajectory
    under the same commands; the deadband and delay change it (against the same rig without them)."""
    rig = as_params("qube-servo-2").replace(deadband=0.05, delay=2.4e-3)
    rng = np.random.default_rng(3)
    mV = np.repeat(rng.integers(-3000, 3000, 40), 5)  # 200 ticks, a new level every 5
    env, virtual = _env_and_virtual_rig_trajectories(rig, 0.02, 1, mV)
    assert np.array_equal(env, virtual)
    assert np.abs(env[:, 0]).max() > 0.01  # the arm moved
    plain, _ = _env_and_virtual_rig_trajectories(rig.replace(deadband=0.0, delay=0.0), 0.02, 1, mV)
    assert np.abs(plain - env).max() > 1e-3


def test_actuation_pieces_split_the_period_where_each_rigs_delay_ends():
    """`Actuation.pieces`: rig 0 without a fractional delay gets this period's torque throughout, rig 1
    (0.4 of a 20-step period) the previous period's over the first 8 steps, rig 2 (0.25) over the first 5."""
    from furuta_gym.sim.actuator import AmplifierConfig
    from furuta_gym.sim.plant import Actuation

    base = as_params("qube-servo-2")
    act = Actuation(3, 0.01, AmplifierConfig(), 2)
    for i, delay in enumerate((0.0, 0.014, 0.0025)):
        act.reset(i, base.replace(delay=delay), 0, 0.0)
    assert act.fractional and act.delay.latency.tolist() == [0, 1, 0]
    assert act.pieces(np.array([1.0, 2.0, 3.0]), 20)[0][1].tolist() == [1.0, 0.0, 0.0]  # none held yet
    pieces = act.pieces(np.array([4.0, 5.0, 6.0]), 20)
    assert [s for s, _ in pieces] == [5, 3, 12]
    assert [t.tolist() for _, t in pieces] == [[4.0, 2.0, 3.0], [4.0, 2.0, 6.0], [4.0, 5.0, 6.0]]
    plain = Actuation(1, 0.01, AmplifierConfig(), 0)
    plain.reset(0, base, 0, 0.0)
    assert not plain.fractional and [s for s, _ in plain.pieces(np.array([1.0]), 20)] == [20]


def test_step_info_decodes_a_step_as_terms_does():
    """`task.step_info` (the env's and FurutaReal-v0's info decoding): the same entries as `terms`, as scalars."""
    from furuta_gym.sim.task import INFO_KEYS, step_info, terms

    env = gym.make("Furuta-v0").unwrapped
    env.reset(seed=0)
    act = env.task.actuate(np.array([0.4]), env.plant.theta_dot)
    env.plant.period(act, env.task.actuation)
    _, values, flags = env.task.finish_period(env.plant.qpos, env.plant.qvel, act, (env.np_random,))
    reward, terminated, truncated, info = step_info(values, flags)
    assert tuple(info) == INFO_KEYS and reward == values[0, 0] and (terminated, truncated) == (False, False)
    assert all(info[k] == v[0] and type(info[k]) in (float, bool) for k, v in terms(values, flags).items())
