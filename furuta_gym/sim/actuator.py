"""The actuator chain: normalized action -> PWM servo-amplifier -> motor current -> torque.

Each formula is written once, as a compiled NumPy ufunc (numba): the single and the batched
environments run them through one per-period kernel (`drive`) that calls them per rig, and the array
functions (`motor_current`, ...) that the controllers' plant models and system identification call
apply the same ufuncs to arrays (any shape, broadcast).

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

from .compiled import kernel, ufunc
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


#: Columns of `drive`'s output (`FurutaTask.actuate`'s result): the clipped action, V_in [V], current [A],
#: torque [N m].
ACTUATOR_COLUMNS = ("action", "voltage", "current", "torque")
TORQUE = ACTUATOR_COLUMNS.index("torque")

_MOTOR_FIELDS = ("K_T", "K_A", "R", "i_max", "V_supply", "V_cmd_max", "voltage_mode")
_K_T, _K_A, _R, _I_MAX, _V_SUPPLY, _V_CMD_MAX, _VOLTAGE_MODE = range(len(_MOTOR_FIELDS))  # their columns


class MotorConstants:
    """Per-rig motor and amplifier constants for batched evaluation.

    `table` (n, 7) holds the columns K_T [N m/A], K_A [A/V], R [ohm], i_max [A], V_supply [V],
    V_cmd_max [V] and voltage_mode (1.0: voltage drive, 0.0: current drive); each is also an attribute
    (a view of its column, shape (n,)).
    """

    K_T: np.ndarray
    K_A: np.ndarray
    R: np.ndarray
    i_max: np.ndarray
    V_supply: np.ndarray
    V_cmd_max: np.ndarray
    voltage_mode: np.ndarray

    def __init__(self, table: np.ndarray) -> None:
        self.table = np.ascontiguousarray(table, dtype=float)
        if self.table.ndim != 2 or self.table.shape[1] != len(_MOTOR_FIELDS):
            raise ValueError(f"motor table must have shape (n, {len(_MOTOR_FIELDS)}), got {self.table.shape}")

    @classmethod
    def from_params(cls, params: FurutaParams | Sequence[FurutaParams]) -> "MotorConstants":
        rigs = [params] if isinstance(params, FurutaParams) else list(params)
        return cls(
            np.array(
                [[*(float(getattr(p, f)) for f in _MOTOR_FIELDS[:-1]), float(p.drive == "voltage")] for p in rigs]
            ).reshape(len(rigs), len(_MOTOR_FIELDS))
        )


def _column(j: int) -> property:
    return property(lambda self: self.table[:, j], doc=f"column {_MOTOR_FIELDS[j]} of the table, (n,)")


for _j, _name in enumerate(_MOTOR_FIELDS):
    setattr(MotorConstants, _name, _column(_j))


def _voltage_mode(p: Any) -> Any:
    return p.drive == "voltage" if isinstance(p, FurutaParams) else p.voltage_mode.astype(bool)


# ---------------------------------------------------------------------------- the formulas
# Each formula is written once, here, as a compiled ufunc: the environments' per-period kernel
# (`drive`, below) calls them on scalars, the array functions further down on arrays.


@ufunc("float64(float64, float64)")
def deadband_ufunc(v: float, deadband: float) -> float:
    """sign(v) max(|v| - deadband, 0) [V], written as v minus its part inside the band."""
    return v - min(max(v, -deadband), deadband)


@ufunc("float64(float64, float64, int64, float64)")
def amplifier_input_ufunc(a: float, V_cmd_max: float, levels: int, deadband: float) -> float:
    """V_in [V] for a clipped action a; `levels` PWM levels per polarity (0: continuous), deadband [V]."""
    if levels > 0:
        a = np.round(a * levels) / levels
    return deadband_ufunc(a * V_cmd_max, deadband)


@ufunc("float64(float64, float64, float64, float64, float64, float64, float64, boolean)")
def motor_current_ufunc(
    V_in: float, theta_dot: float, K_T: float, K_A: float, R: float, i_max: float, V_supply: float, voltage_mode: bool
) -> float:
    """Motor current [A]; see `motor_current`."""
    emf = K_T * theta_dot
    i = (K_A * V_in - emf) / R if voltage_mode else K_A * V_in
    i = min(max(i, (-V_supply - emf) / R), (V_supply - emf) / R)
    return min(max(i, -i_max), i_max)


def pwm_levels(pwm_bits: int | None) -> int:
    """Duty-cycle levels per polarity for a PWM resolution in bits (0 for None: continuous)."""
    return 0 if pwm_bits is None else 2 ** (int(pwm_bits) - 1) - 1


@kernel
def drive(
    action: np.ndarray,
    theta_dot: np.ndarray,
    motor: np.ndarray,
    deadband: np.ndarray,
    levels: int,
    queue: np.ndarray,
    head: np.ndarray,
    latency: np.ndarray,
    out: np.ndarray,
) -> bool:
    """One control period of the actuator chain for n rigs, in place.

    action (n,) raw actions; theta_dot (n,) arm speeds [rad/s]; motor (n, 7) `MotorConstants.table`;
    queue (n, L + 1), head (1,) and latency (n,) the `CommandDelay` state; out (n, 4) receives
    [clipped action, V_in [V] reaching the amplifier, current [A], torque [N m]]. Returns False, with
    nothing changed, when an action is NaN or inf.
    """
    n = action.shape[0]
    for k in range(n):
        if not np.isfinite(action[k]):
            return False
    size = queue.shape[1]
    h = (head[0] + 1) % size
    head[0] = h
    for k in range(n):
        a = min(max(action[k], -1.0), 1.0)
        m = motor[k]
        queue[k, h] = amplifier_input_ufunc(a, m[_V_CMD_MAX], levels, deadband[k])
        V_in = queue[k, (h - latency[k]) % size]
        i = motor_current_ufunc(
            V_in, theta_dot[k], m[_K_T], m[_K_A], m[_R], m[_I_MAX], m[_V_SUPPLY], m[_VOLTAGE_MODE] != 0.0
        )
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = a, V_in, i, m[_K_T] * i
    return True


# ---------------------------------------------------------------------------- array functions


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
    return amplifier_input_ufunc(np.asarray(a, dtype=float), V_cmd_max, pwm_levels(pwm_bits), deadband)


def deadband_voltage(V: Any, deadband: Any) -> np.ndarray:
    """The amplifier's deadband [V] applied to commands V [V] (`deadband_ufunc`, what `drive` applies)."""
    return deadband_ufunc(np.asarray(V, dtype=float), deadband)


def split_delay(delay: float, period: float) -> tuple[int, float]:
    """(whole periods n, fraction f in [0, 1)) of a delay [s] >= 0 at a period [s] (delay = (n + f) period)."""
    if not (np.isfinite(delay) and delay >= 0):
        raise ValueError(f"delay must be >= 0 s, got {delay!r}")
    if not period > 0:
        raise ValueError(f"period must be > 0 s, got {period!r}")
    x = delay / period
    n = int(np.floor(x + 1e-12))
    return n, max(0.0, x - n)


def motor_current(V_in: Any, theta_dot: Any, p: FurutaParams | MotorConstants) -> np.ndarray:
    """Motor current [A] for amplifier input V_in [V] at arm speed theta_dot [rad/s].

    The commanded current (K_A V_in in current mode, (K_A V_in - K_T theta_dot) / R in voltage mode)
    is limited first by what the supply can drive through the winding against the back-EMF,
    |i R + K_T theta_dot| <= V_supply, then by the amplifier's current limit |i| <= i_max.
    """
    return motor_current_ufunc(
        np.asarray(V_in, dtype=float),
        np.asarray(theta_dot, dtype=float),
        p.K_T,
        p.K_A,
        p.R,
        p.i_max,
        p.V_supply,
        _voltage_mode(p),
    )


def motor_torque(V_in: Any, theta_dot: Any, p: FurutaParams | MotorConstants) -> tuple[np.ndarray, np.ndarray]:
    """(current [A], torque [N m]) for amplifier input V_in [V] at arm speed theta_dot [rad/s]."""
    i = motor_current(V_in, theta_dot, p)
    return i, p.K_T * i


class CommandDelay:
    """Per-env FIFO that delays amplifier commands by a whole number of control periods.

    `queue` (n, max_latency + 1) is a ring buffer written at column `head[0]`; `drive` advances it.
    """

    def __init__(self, num_envs: int, max_latency: int) -> None:
        self.queue = np.zeros((num_envs, max_latency + 1))
        self.head = np.zeros(1, dtype=np.int64)
        self.latency = np.zeros(num_envs, dtype=np.int64)

    def reset(self, index: Any, latency: Any) -> None:
        """Clear the queue of envs `index` and set their latencies [periods]."""
        latency = np.asarray(latency, dtype=int)
        if np.any(latency < 0) or np.any(latency >= self.queue.shape[1]):
            raise ValueError(f"latency must be in [0, {self.queue.shape[1] - 1}] control periods, got {latency}")
        self.queue[index] = 0.0
        self.latency[index] = latency
