"""The actuator chain: normalized action -> PWM servo-amplifier -> motor current -> torque.

Written once over arrays with a leading batch dimension (a scalar works too); the single and the
batched environments, the controllers' plant models and system identification all call it.

    a in [-1, 1]  --clip, PWM duty quantization-->  V_in = a V_cmd_max          [V]
    V_in          --deadband-->                     sign(V_in) max(|V_in| - V_db, 0)
    current mode (seed): i = K_A V_in, limited to +-i_max and by the supply headroom
                         |i R + K_T theta_dot| <= V_supply
    voltage mode (QUBE): i = (K_A V_in - K_T theta_dot) / R, limited by the same headroom and +-i_max
    T = K_T i                                                                     [N m]

The amplifier's current loop is taken as instantaneous (the seed's assumption; AMC-class drives have
~2.5 kHz bandwidth), so the torque is evaluated once per control period from the arm speed at its
start and held over the physics substeps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .params import FurutaParams


@dataclass(frozen=True)
class AmplifierConfig:
    """Non-ideal amplifier options.

    pwm_bits: duty-cycle resolution in bits (None: continuous); the command is rounded to
        2**(pwm_bits - 1) - 1 levels per polarity.
    deadband: input deadband [V]; commands inside it give no current, outside it are shifted.
    latency: command latency in whole control periods (0: applied in the period it is sent).
    """

    pwm_bits: int | None = None
    deadband: float = 0.0
    latency: int = 0

    def __post_init__(self) -> None:
        if self.pwm_bits is not None and (int(self.pwm_bits) != self.pwm_bits or not 2 <= self.pwm_bits <= 32):
            raise ValueError(f"pwm_bits must be a whole number in [2, 32] or None, got {self.pwm_bits!r}")
        if not (np.isfinite(self.deadband) and self.deadband >= 0):
            raise ValueError(f"deadband must be >= 0 V, got {self.deadband!r}")
        if int(self.latency) != self.latency or self.latency < 0:
            raise ValueError(f"latency must be a whole number of control periods >= 0, got {self.latency!r}")


@dataclass(frozen=True)
class MotorConstants:
    """Per-rig motor and amplifier constants as arrays of shape (n,), for batched evaluation."""

    K_T: np.ndarray
    K_A: np.ndarray
    R: np.ndarray
    i_max: np.ndarray
    V_supply: np.ndarray
    V_cmd_max: np.ndarray
    voltage_mode: np.ndarray  # bool

    @classmethod
    def from_params(cls, params: FurutaParams | Sequence[FurutaParams]) -> "MotorConstants":
        rigs = [params] if isinstance(params, FurutaParams) else list(params)
        col = lambda name: np.array([getattr(p, name) for p in rigs], dtype=float)
        return cls(col("K_T"), col("K_A"), col("R"), col("i_max"), col("V_supply"), col("V_cmd_max"),
                   np.array([p.drive == "voltage" for p in rigs]))


def _voltage_mode(p: Any) -> Any:
    return p.drive == "voltage" if isinstance(p, FurutaParams) else p.voltage_mode


def check_action(action: Any) -> np.ndarray:
    """The action as a float array; NaN or inf raises ValueError (nothing is clipped yet)."""
    a = np.asarray(action, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {np.asarray(action).tolist()}")
    return a


def clip_action(action: Any) -> np.ndarray:
    """The checked action (`check_action`) clipped to [-1, 1]."""
    return np.minimum(np.maximum(check_action(action), -1.0), 1.0)


def command_voltage(action: Any, V_cmd_max: Any, pwm_bits: int | None = None, deadband: Any = 0.0) -> np.ndarray:
    """Amplifier input V_in [V] for normalized actions (checked and clipped to [-1, 1])."""
    return amplifier_input(clip_action(action), V_cmd_max, pwm_bits, deadband)


def amplifier_input(a: np.ndarray, V_cmd_max: Any, pwm_bits: int | None = None, deadband: Any = 0.0) -> np.ndarray:
    """Amplifier input V_in [V] for an already checked and clipped action `a` (see `clip_action`)."""
    if pwm_bits is not None:
        levels = 2 ** (int(pwm_bits) - 1) - 1
        a = np.round(a * levels) / levels
    v = a * V_cmd_max
    # deadband: sign(v) max(|v| - V_db, 0), written as v minus its part inside the band
    return v - np.minimum(np.maximum(v, -deadband), deadband)


def motor_current(V_in: Any, theta_dot: Any, p: FurutaParams | MotorConstants) -> np.ndarray:
    """Motor current [A] for amplifier input V_in [V] at arm speed theta_dot [rad/s].

    The commanded current (K_A V_in in current mode, (K_A V_in - K_T theta_dot) / R in voltage mode)
    is limited first by what the supply can drive through the winding against the back-EMF,
    |i R + K_T theta_dot| <= V_supply, then by the amplifier's current limit |i| <= i_max.
    """
    emf = p.K_T * theta_dot
    i = np.where(_voltage_mode(p), (p.K_A * V_in - emf) / p.R, p.K_A * V_in)
    i = np.minimum(np.maximum(i, (-p.V_supply - emf) / p.R), (p.V_supply - emf) / p.R)
    return np.minimum(np.maximum(i, -p.i_max), p.i_max)


def motor_torque(V_in: Any, theta_dot: Any, p: FurutaParams | MotorConstants) -> tuple[np.ndarray, np.ndarray]:
    """(current [A], torque [N m]) for amplifier input V_in [V] at arm speed theta_dot [rad/s]."""
    i = motor_current(V_in, theta_dot, p)
    return i, p.K_T * i


class CommandDelay:
    """Per-env FIFO that delays amplifier commands by a whole number of control periods."""

    def __init__(self, num_envs: int, max_latency: int) -> None:
        self._buf = np.zeros((num_envs, max_latency + 1))
        self._rows = np.arange(num_envs)
        self._head = 0
        self.latency = np.zeros(num_envs, dtype=int)

    def reset(self, index: Any, latency: Any) -> None:
        """Clear the queue of envs `index` and set their latencies [periods]."""
        latency = np.asarray(latency, dtype=int)
        if np.any(latency < 0) or np.any(latency >= self._buf.shape[1]):
            raise ValueError(f"latency must be in [0, {self._buf.shape[1] - 1}] control periods, got {latency}")
        self._buf[index] = 0.0
        self.latency[index] = latency

    def push(self, command: np.ndarray) -> np.ndarray:
        """Queue this period's command; return the one that reaches the amplifier now."""
        size = self._buf.shape[1]
        if size == 1:
            return np.asarray(command, dtype=float)
        self._head = (self._head + 1) % size
        self._buf[:, self._head] = command
        return self._buf[self._rows, (self._head - self.latency) % size]
