"""bench/bench_onboard_success.py's simulated starts and its intervals."""

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import furuta_gym  # noqa: F401
from furuta_gym.sim.params import FurutaParams
from furuta_gym.sim.randomization import PRESETS

_spec = importlib.util.spec_from_file_location(
    "bench_onboard_success", Path(__file__).parents[1] / "bench" / "bench_onboard_success.py"
)
assert _spec is not None and _spec.loader is not None
B = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(B)


@pytest.mark.parametrize("seed", [0, 28, 40])
def test_still_start_is_the_virtual_rigs_start(seed):
    """`--sim-start still`: hanging still at theta = 0 (the virtual rig's start), whatever the seed; `reset` is not."""
    params = PRESETS["default"].sample_params(FurutaParams(), np.random.default_rng(seed))
    still = gym.make("Furuta-v0", params=params, **B.SIM_STARTS["still"]).unwrapped
    still.reset(seed=seed)
    np.testing.assert_array_equal(still.true_state(), [0.0, 0.0, np.pi, 0.0])
    drawn = gym.make("Furuta-v0", params=params, **B.SIM_STARTS["reset"]).unwrapped
    drawn.reset(seed=seed)
    s = drawn.true_state()
    assert np.all(s != [0.0, 0.0, np.pi, 0.0])
    assert abs(s[2] - np.pi) <= 0.05


def test_sim_success_refuses_an_unknown_start():
    with pytest.raises(ValueError, match="start"):
        B.sim_success(FurutaParams(), 1.0, 0, "upright")


def test_wilson_matches_the_reported_intervals():
    lo, hi = B.wilson(98, 100)
    assert (round(100 * lo, 1), round(100 * hi, 1)) == (93.0, 99.4)
    lo, hi = B.wilson(100, 100)
    assert round(100 * lo, 1) == 96.3 and hi == pytest.approx(1.0)


def test_logged_start_is_the_logs_first_row(tmp_path):
    log = tmp_path / "rig3.csv"
    log.write_text("# source: furuta-gym deploy\nt,voltage,theta,alpha\n0.0,9.8,0.0625,3.14\n0.01,9.8,0.07,3.15\n")
    np.testing.assert_array_equal(B.logged_start(log), [0.0625, 3.14])
    (tmp_path / "empty.csv").write_text("# source: furuta-gym deploy\nt,voltage,theta,alpha\n")
    with pytest.raises(ValueError, match="empty.csv"):
        B.logged_start(tmp_path / "empty.csv")


def test_logged_start_places_the_rig():
    """Started at [0, pi] (`logged`), the episode is the `still` start's; at [0.06, pi - 0.003] it starts there."""
    params = PRESETS["default"].sample_params(FurutaParams(), np.random.default_rng(40))
    still = B.sim_env(params, 3.0, "still")
    logged = B.sim_env(params, 3.0, "logged", np.array([0.0, np.pi]))
    o_still, _ = still.reset(seed=40)
    o_logged, _ = logged.reset(seed=40)
    np.testing.assert_array_equal(o_logged, o_still)
    for _ in range(20):
        a = np.array([0.5], np.float32)
        np.testing.assert_array_equal(logged.step(a)[0], still.step(a)[0])
    placed = B.sim_env(params, 3.0, "logged", np.array([0.06, np.pi - 0.003])).unwrapped
    placed.reset(seed=40)
    np.testing.assert_array_equal(placed.true_state(), [0.06, 0.0, np.pi - 0.003, 0.0])
    with pytest.raises(ValueError, match="qpos"):
        B.sim_env(params, 3.0, "logged")
    with pytest.raises(ValueError, match="qpos"):
        B.sim_env(params, 3.0, "still", np.array([0.0, np.pi]))
    with pytest.raises(ValueError, match="qpos"):
        B.sim_env(params, 3.0, "logged", np.array([0.0, np.nan]))
