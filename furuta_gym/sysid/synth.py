"""Synthetic rig logs: run an excitation on the MuJoCo model of a known rig and record it.

Used by the tests (identify a known rig back) and by users who want to dry-run the pipeline before
logging the real rig. The recording mimics the rig: the command V[k] is applied from sample k to
k+1 through the amplifier model (`actuator.motor_torque`, evaluated at the arm speed of sample k),
angles are read at each sample, noise is added, then they are quantized to whole encoder counts
(floor, as a counter does).
"""

from __future__ import annotations

from typing import Sequence

import mujoco
import numpy as np

from furuta_gym.sim.actuator import motor_torque
from furuta_gym.sim.model import DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP, build_model, substeps
from furuta_gym.sim.params import FurutaParams, as_params
from furuta_gym.sim.plant import Plant
from furuta_gym.sim.sensors import count_resolution, quantize

from .logs import Log

#: Rotor armature that stands in for a hand or clamp holding the arm [kg m^2]: the coupling it
#: leaves on the pendulum, C2^2 / ARM_HELD_ARMATURE, is ~1e-9 kg m^2, far below C3.
ARM_HELD_ARMATURE = 1.0e3


def rig_model(
    params: FurutaParams,
    arm_held: bool = False,
    timestep: float = DEFAULT_TIMESTEP,
    integrator: str = DEFAULT_INTEGRATOR,
) -> mujoco.MjModel:
    """`build_model(params)`, with the arm held still when `arm_held`."""
    m = build_model(params, timestep, integrator)
    if arm_held:
        m.dof_armature[0] = ARM_HELD_ARMATURE
    return m


def simulate(
    params: FurutaParams | str,
    voltage: np.ndarray,
    dt: float,
    x0: Sequence[float] | np.ndarray,
    arm_held: bool = False,
    timestep: float = DEFAULT_TIMESTEP,
) -> np.ndarray:
    """True states x = [theta, theta_dot, alpha, alpha_dot] at each sample, shape (n, 4).

    voltage [V] (n,): amplifier command of each sample period dt [s]; x0: state at sample 0.
    dt must be a whole multiple of the physics timestep [s].
    """
    p = as_params(params)
    voltage = np.asarray(voltage, dtype=float)
    nsub = substeps(dt, timestep)
    plant = Plant(rig_model(p, arm_held, timestep), None, nsub)
    plant.params = p
    plant.start([x0[0], x0[2]], [0.0 if arm_held else x0[1], x0[3]])
    d = plant.data
    out = np.empty((len(voltage), 4))
    for k, v in enumerate(voltage):
        out[k] = d.qpos[0], d.qvel[0], d.qpos[1], d.qvel[1]
        plant.steps([(nsub, 0.0 if arm_held else float(motor_torque(v, d.qvel[0], p)[1]))])
    return out


def synth_log(
    params: FurutaParams | str,
    voltage: np.ndarray,
    dt: float = 1e-3,
    x0: Sequence[float] = (0.0, 0.0, np.pi, 0.0),
    arm_held: bool = False,
    cpr: int | None = None,
    noise_counts: float = 0.3,
    seed: int = 0,
    name: str = "synth",
    experiment: str | None = None,
) -> Log:
    """A log of `voltage` [V] run on the rig `params`, sampled every dt [s].

    cpr: encoder counts/rev (default: the rig's encoder_cpr); noise_counts: standard deviation of
    Gaussian angle noise before quantization [counts]; seed: seed of that noise.
    """
    p = as_params(params)
    cpr = p.encoder_cpr if cpr is None else int(cpr)
    x = simulate(p, voltage, dt, x0, arm_held)
    rng = np.random.default_rng(seed)
    q = count_resolution(cpr)
    theta = quantize(x[:, 0] + noise_counts * q * rng.standard_normal(len(x)), cpr)
    alpha = quantize(x[:, 2] + noise_counts * q * rng.standard_normal(len(x)), cpr)
    meta = {"source": "furuta_gym.sysid.synth", "cpr": str(cpr)}
    if experiment:
        meta["experiment"] = experiment
    return Log(
        np.arange(len(voltage)) * dt, np.asarray(voltage, dtype=float).copy(), theta, alpha, name=name, meta=meta
    )


def protocol_logs(
    params: FurutaParams | str, seed: int = 0, scale: float = 1.0, dt: float = 1e-3, noise_counts: float = 0.3
) -> list[Log]:
    """Synthetic logs of the standard calibration protocol (`experiments.protocol`) run on `params`.

    Log i uses noise seed `seed + i`; `scale` scales every duration.
    """
    from .experiments import protocol

    p = as_params(params)
    return [
        synth_log(
            p,
            e.voltage,
            e.dt,
            e.x0,
            e.arm_held,
            noise_counts=noise_counts,
            seed=seed + i,
            name=e.name,
            experiment=e.name,
        )
        for i, e in enumerate(protocol(p, dt, scale))
    ]
