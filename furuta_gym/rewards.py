"""Reward shaping shared by every environment, over arrays with a leading batch dimension.

`tolerance` follows dm_control's `rewards.tolerance` semantics: 1 inside `bounds`, falling smoothly
outside them to `value_at_margin` at a distance `margin`. The task reward is dm_control's
cartpole-style product, so it lies in [0, 1] every step. The upright term is linear in |alpha| (not
dm_control's (1 + cos alpha) / 2, which is flat at the bottom and gives a swing-up learner no signal
for its first small swings); alpha is wrapped to [-pi, pi):

    r = upright * centered * small_control * small_velocity
    upright        = tolerance(alpha, margin=pi, linear) = 1 - |alpha| / pi   1 upright, 0 hanging
    centered       = (1 + tolerance(theta, margin=theta_margin)) / 2
    small_control  = (4 + tolerance(a, margin=1, value_at_margin=0, quadratic)) / 5
    small_velocity = (1 + tolerance(alpha_dot, margin=velocity_margin)) / 2

Leaving the arm's `theta_limit` ends the episode with reward -limit_penalty on that step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


def tolerance(x: Any, bounds: tuple[float, float] = (0.0, 0.0), margin: float = 0.0,
              sigmoid: str = "gaussian", value_at_margin: float = 0.1) -> np.ndarray:
    """1 where bounds[0] <= x <= bounds[1], else a sigmoid of the distance in units of `margin`.

    sigmoid: "gaussian" (exp(-d^2 k)), "quadratic" (1 - d^2 k, clipped at 0), "linear".
    The scale k is chosen so the value at distance `margin` is `value_at_margin`.
    """
    lower, upper = bounds
    if lower > upper:
        raise ValueError(f"tolerance bounds must be ordered, got {bounds}")
    if margin < 0:
        raise ValueError(f"tolerance margin must be >= 0, got {margin}")
    x = np.asarray(x, dtype=float)
    if margin == 0:
        return ((lower <= x) & (x <= upper)).astype(float)
    if lower == upper == 0.0:  # the common case, in two operations
        d = np.abs(x) * (1.0 / margin)
    else:  # 0 inside the bounds, where every sigmoid gives 1
        d = np.maximum(np.maximum(lower - x, x - upper), 0.0) * (1.0 / margin)
    if sigmoid == "gaussian":
        return np.exp(np.log(value_at_margin) * (d * d))
    if sigmoid == "quadratic":
        return np.maximum(1.0 - (1.0 - value_at_margin) * (d * d), 0.0)
    if sigmoid == "linear":
        return np.maximum(1.0 - (1.0 - value_at_margin) * d, 0.0)
    raise ValueError(f"unknown sigmoid {sigmoid!r}; use gaussian, quadratic or linear")


@dataclass(frozen=True)
class RewardConfig:
    """Reward shaping constants. theta_margin [rad], velocity_margin [rad/s], limit_penalty."""

    theta_margin: float = np.pi / 2
    velocity_margin: float = 5.0
    limit_penalty: float = 10.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"reward {name} must be >= 0, got {value!r}")


def wrap_angle(x: Any) -> np.ndarray:
    """Angle wrapped to [-pi, pi) [rad]."""
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def reward_terms(theta: np.ndarray, alpha: np.ndarray, alpha_dot: np.ndarray, action: np.ndarray,
                 config: RewardConfig) -> dict[str, np.ndarray]:
    """The four shaped terms and their product `reward`, each in [0, 1], shape (n,)."""
    terms = {
        "upright": tolerance(alpha, margin=np.pi, sigmoid="linear", value_at_margin=0.0),
        "centered": (1 + tolerance(theta, margin=config.theta_margin)) / 2,
        "small_control": (4 + tolerance(action, margin=1.0, value_at_margin=0.0, sigmoid="quadratic")) / 5,
        "small_velocity": (1 + tolerance(alpha_dot, margin=config.velocity_margin)) / 2,
    }
    terms["reward"] = terms["upright"] * terms["centered"] * terms["small_control"] * terms["small_velocity"]
    return terms
