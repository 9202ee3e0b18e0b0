"""Shared helpers for the physics tests: random rigs and MuJoCo state access."""

import mujoco
import numpy as np

from furuta_gym import FurutaParams


def perturbed_rig(rng: np.random.Generator) -> FurutaParams:
    """A randomly perturbed seed rig with the arm CG off-axis and a larger product of inertia."""
    p = FurutaParams()
    s = lambda: rng.uniform(0.7, 1.3)
    I2xx = p.I2xx * s()
    I2yy = p.I2yy * s() * 20
    return p.replace(
        m1=p.m1 * s(),
        l1=p.l1 * s(),
        l11=rng.uniform(0.01, 0.05),
        I1zz=p.I1zz * s(),
        J=p.J * s(),
        m2=p.m2 * s(),
        l21=p.l21 * s(),
        I2xx=I2xx,
        I2zz=I2xx * rng.uniform(0.98, 1.0),
        I2yy=I2yy,
        I2xy=rng.uniform(-0.5, 0.5) * np.sqrt(I2xx * I2yy),
        B_theta=p.B_theta * s(),
        B_alpha=p.B_alpha * s(),
    )


def state(d: mujoco.MjData) -> np.ndarray:
    """[theta, theta_dot, alpha, alpha_dot] of an MjData."""
    return np.array([d.qpos[0], d.qvel[0], d.qpos[1], d.qvel[1]])


def set_state(d: mujoco.MjData, x) -> None:
    d.qpos[:] = [x[0], x[2]]
    d.qvel[:] = [x[1], x[3]]
