"""One plant step: the MuJoCo physics of a control (or sample) period, written once for every simulator.

`Plant` (one MjModel and MjData: the single env, the virtual rig, sysid's simulators) and `BatchPlant`
(n rigs in one `mujoco.batch.Batch`: the batched env) step a period the same way (`PeriodStep.period`):
the torque (n,) [N m] held over the physics steps, split where the rig's delay ends inside the period
(`Actuation.pieces`), then the divergence check (MuJoCo resets a diverged state; a plant raises
instead). Before it, `perturb` applies the per-step randomization as both draw it (`perturbation`:
control-period jitter, a push on the pendulum, the process noise's arm torque in qfrc_applied).

`Actuation` is the actuator state of n rigs that `actuator.drive` runs on: the motor constants, the
deadband, the PWM levels, the command delay line (whole periods) and the rest of the rig's delay
(`FurutaParams.delay`) as a fraction of the period. `FurutaTask` and the virtual rig own one each, so
the rig's deadband and delay act the same in every plant.
"""

from __future__ import annotations

import copy
from typing import Any, Sequence

import mujoco
import mujoco.batch
import numpy as np
from numpy.typing import ArrayLike

from .actuator import TORQUE, AmplifierConfig, CommandDelay, MotorConstants, drive, pwm_levels, split_delay
from .model import BADQACC, DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP, apply_params, build_model
from .params import FurutaParams
from .randomization import DomainRandomization, ProcessNoise


class Actuation:
    """The actuator state of n rigs at one control period [s] (`actuator.drive`'s arguments, `args`).

    `amplifier` sets the PWM levels and every rig's deadband [V] until `reset`; the delay line holds up to
    `max_latency` whole periods."""

    def __init__(self, n: int, period: float, amplifier: AmplifierConfig, max_latency: int) -> None:
        self.n, self.period = n, period
        self.delay = CommandDelay(n, max_latency)
        self.motor = MotorConstants.from_params([FurutaParams()] * n)
        self.deadband = np.full(n, amplifier.deadband)
        #: the rig's delay beyond whole periods, as a fraction of the period (`pieces`)
        self.delay_fraction = np.zeros(n)
        self.held_torque = np.zeros(n)  # the previous period's torque [N m]
        self.fractional = False  # whether any rig has a fractional delay
        self.levels = pwm_levels(amplifier.pwm_bits)
        #: `drive`'s state arguments (arrays only ever updated in place)
        self.args = (
            self.motor.table,
            self.deadband,
            self.levels,
            self.delay.queue,
            self.delay.head,
            self.delay.latency,
        )

    def reset(self, index: int, params: FurutaParams, latency: int, deadband: float) -> None:
        """Rig `index` on `params`: the amplifier's `latency` [periods] and `deadband` [V] in series with the
        rig's own deadband and delay (whole periods through the delay line, the rest as a fraction)."""
        self.motor.table[index] = MotorConstants.from_params(params).table[0]
        self.deadband[index] = deadband + params.deadband if params.deadband else deadband
        whole, fraction = split_delay(params.delay, self.period) if params.delay else (0, 0.0)
        self.delay.reset(index, latency + whole)
        self.delay_fraction[index] = fraction
        self.held_torque[index] = 0.0
        self.fractional = bool(self.delay_fraction.any())

    def drive(self, action: np.ndarray, theta_dot: np.ndarray, out: np.ndarray) -> bool:
        """`actuator.drive` of actions (n,) at arm speeds theta_dot (n,) [rad/s] into out (n, 4)."""
        return drive(action, theta_dot, *self.args, out)

    def pieces(self, torque: np.ndarray, frame_skip: int) -> list[tuple[int, np.ndarray]]:
        """(physics steps, torque (n,) [N m]) pieces of this period for rigs with a fractional delay f: the
        previous period's torque acts for the first round(f frame_skip) steps, this period's after; without
        one, [(frame_skip, torque)]."""
        prev = self.held_torque.copy()
        self.held_torque[:] = torque
        if not self.fractional:
            return [(frame_skip, torque)]
        j = np.rint(self.delay_fraction * frame_skip).astype(np.int64)
        edges = sorted({0, frame_skip, *j.tolist()})
        return [(b - a, np.where(j > a, prev, torque)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def perturbation(
    randomization: DomainRandomization, rng: np.random.Generator, arm_torque: float | None, period: float
) -> tuple[float, float, float | None]:
    """One rig's per-step randomization, drawn from `rng` in the fixed order every plant uses: (period
    factor, push on alpha_dot [rad/s], the process noise's arm torque [N m] (`arm_torque` unchanged
    without process noise; None after a reset))."""
    factor, push = randomization.perturbation(rng, period)
    if randomization.process_noise.rms:
        arm_torque = randomization.arm_torque(arm_torque, rng, period * factor)
    return factor, push, arm_torque


class PeriodStep:
    """What `Plant` and `BatchPlant` share: the physics of one period (`period`) over their `_set_torque`,
    `_advance` and `_check`."""

    frame_skip: int

    def period(self, act: np.ndarray, actuation: Actuation | None = None) -> None:
        """The physics of one period under this period's actuator output act (n, 4) (`actuator.drive`'s,
        ACTUATOR_COLUMNS: its torque [N m]), split by `actuation`'s fractional delay (`Actuation.pieces`;
        None: none); RuntimeError if it diverged."""
        if actuation is not None and actuation.fractional:
            for steps, piece in actuation.pieces(act[:, TORQUE], self.frame_skip):
                self._set_torque(piece)
                self._advance(steps)
        else:
            self._set_torque(act[:, TORQUE])
            self._advance(self.frame_skip)
        self._check()

    def _set_torque(self, torque: np.ndarray) -> None:
        raise NotImplementedError

    def _advance(self, steps: int) -> None:
        raise NotImplementedError

    def _check(self) -> None:
        raise NotImplementedError


class Plant(PeriodStep):
    """One rig: `model` and `data` stepped `frame_skip` physics steps of `timestep` [s] a period.

    randomization: what `perturb` draws (default: none); period: the control period [s] it draws for
    (default timestep * frame_skip). `qpos`, `qvel` (1, 2) and `theta_dot` (1,) are live views.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData | None = None,
        frame_skip: int = 1,
        timestep: float | None = None,
        randomization: DomainRandomization | None = None,
        period: float | None = None,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model) if data is None else data
        self.frame_skip = int(frame_skip)
        self.timestep = float(model.opt.timestep) if timestep is None else timestep
        self.period_s = self.timestep * self.frame_skip if period is None else period
        self.randomization = DomainRandomization() if randomization is None else randomization
        self.params: FurutaParams | None = None
        self.arm_torque: float | None = None  # the process noise's, None until the first period
        # live views of the MjData arrays every period reads (made once: each attribute access builds one)
        d = self.data
        self._bad_qacc = d.warning[BADQACC]
        self._ctrl, self._qfrc, self._velocity = d.ctrl, d.qfrc_applied, d.qvel
        self.qpos, self.qvel, self.theta_dot = d.qpos[None], d.qvel[None], d.qvel[:1]
        self._noise = bool(self.randomization.process_noise.rms)
        self._step = mujoco.mj_step

    @classmethod
    def build(
        cls,
        params: FurutaParams,
        timestep: float = DEFAULT_TIMESTEP,
        frame_skip: int = 1,
        integrator: str = DEFAULT_INTEGRATOR,
        **kwargs: Any,
    ) -> "Plant":
        """A plant on a fresh `build_model(params, timestep, integrator)` (kwargs: `Plant`'s)."""
        plant = cls(build_model(params, timestep, integrator), None, frame_skip, timestep, **kwargs)
        plant.params = params
        return plant

    def start(self, qpos: ArrayLike, qvel: ArrayLike, params: FurutaParams | None = None, forward: bool = True) -> None:
        """Start an episode at (qpos, qvel) (`place`), on `params` when given (`apply_params` edits the model
        in place); the process noise restarts stationary."""
        if params is not None:
            apply_params(self.model, params, self.data)
            self.params = params
        self.arm_torque = None
        self.place(qpos, qvel, forward)

    def place(self, qpos: ArrayLike, qvel: ArrayLike, forward: bool = True) -> None:
        """Put the rig at (qpos, qvel) [rad, rad/s] (then `mj_forward`, unless not `forward`): a start, a hand."""
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        if forward:
            mujoco.mj_forward(self.model, self.data)

    def perturb(self, rng: np.random.Generator) -> None:
        """This period's randomization (`perturbation`): the timestep, a push, the arm torque."""
        factor, push, self.arm_torque = perturbation(self.randomization, rng, self.arm_torque, self.period_s)
        self.model.opt.timestep = self.timestep * factor
        self._velocity[1] += push
        if self._noise:
            self._qfrc[0] = self.arm_torque

    def noise_torque(self, noise: ProcessNoise, rng: np.random.Generator, period: float) -> None:
        """Apply the next arm torque of `noise` [N m] `period` s on (its first: a stationary draw)."""
        self.arm_torque = noise.start(rng) if self.arm_torque is None else noise.step(self.arm_torque, rng, period)
        self._qfrc[0] = self.arm_torque

    def steps(self, pieces: Sequence[tuple[int, float]]) -> None:
        """(physics steps, torque [N m]) pieces of one period in turn; RuntimeError if it diverged."""
        for steps, torque in pieces:
            self._ctrl[0] = torque
            self._step(self.model, self.data, steps)
        self._check()

    def period(self, act: np.ndarray, actuation: Actuation | None = None) -> None:
        if actuation is not None and actuation.fractional:
            return super().period(act, actuation)
        self._ctrl[0] = act[0, TORQUE]  # the env's hot path: one rig, the torque held over the period
        self._step(self.model, self.data, self.frame_skip)
        self._check()

    def _set_torque(self, torque: np.ndarray) -> None:
        self._ctrl[0] = torque[0]

    def _advance(self, steps: int) -> None:
        self._step(self.model, self.data, steps)

    def _check(self) -> None:
        if self._bad_qacc.number:
            raise RuntimeError(
                f"the physics diverged at t = {self.data.time:.3f} s (MuJoCo reset the state); "
                f"check the rig parameters {self.params}"
            )


class BatchPlant(PeriodStep):
    """n rigs of `model` in one `mujoco.batch.Batch` (`threads` threads; results do not depend on it),
    stepped `frame_skip` physics steps of `timestep` [s] a period, `perturb`ed as `Plant` is.

    With `randomization.params` every sim runs on its own MjModel copy (`Batch.set_models`), edited in
    place by `apply_params` at its `start`; otherwise all share one, and the jitter uses a per-sim
    `opt.timestep`. `qpos`, `qvel`, `ctrl`, `time` are live (n, ...) views.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        n: int,
        threads: int,
        frame_skip: int,
        timestep: float,
        randomization: DomainRandomization,
        period: float,
    ) -> None:
        self.model, self.n, self.frame_skip, self.timestep, self.period_s = model, n, frame_skip, timestep, period
        self.randomization = randomization
        self.batch = mujoco.batch.Batch(model, n, nthread=threads)
        self.models: list[mujoco.MjModel] | None = None
        self._timesteps: np.ndarray | None = None
        if randomization.params:  # one model per sim, edited in place at its start
            self.models = [copy.copy(model) for _ in range(n)]
            self._opts = [m.opt for m in self.models]
            self._scratch = mujoco.MjData(model)
            self.batch.set_models(self.models)
        elif randomization.control_jitter > 0:
            self._timesteps = self.batch.expand("opt.timestep")
        self.qpos, self.qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self.ctrl, self.time = self.batch.bind("ctrl"), self.batch.bind("time")
        self.qfrc_applied = self.batch.bind("qfrc_applied") if randomization.process_noise.rms > 0 else None
        self.arm_torques: list[float | None] = [None] * n
        self._bad_before = np.zeros(n, np.int64)

    def reset(self, ids: np.ndarray) -> None:
        """Reset sims `ids` to MuJoCo's defaults (before their `start`)."""
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)

    def start(self, i: int, params: FurutaParams, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put sim i at (qpos, qvel), on `params` where randomized (call `started` after a round of starts)."""
        self.qpos[i], self.qvel[i] = qpos, qvel
        self.arm_torques[i] = None
        if self.models is not None:
            apply_params(self.models[i], params, self._scratch)

    def started(self) -> None:
        """After `start`s: hand the edited models to the batch, as `mujoco.batch` asks."""
        if self.models is not None:
            self.batch.set_models(self.models)

    def perturb(self, rngs: Sequence[np.random.Generator]) -> None:
        """Every sim's randomization of this period (`perturbation`), sim i's from rngs[i]."""
        draws = [perturbation(self.randomization, rng, a, self.period_s) for rng, a in zip(rngs, self.arm_torques)]
        factors, pushes, torques = zip(*draws)
        if self.qfrc_applied is not None:
            self.arm_torques = list(torques)
            self.qfrc_applied[:, 0] = self.arm_torques
        timesteps = self.timestep * np.array(factors)
        if self.models is not None:
            for opt, dt in zip(self._opts, timesteps.tolist()):
                opt.timestep = dt
        elif self._timesteps is not None:
            self._timesteps[:] = timesteps
        self.qvel[:, 1] += np.array(pushes)

    def period(self, act: np.ndarray, actuation: Actuation | None = None) -> None:
        self._bad_before = self.batch.warning[:, BADQACC, 1].copy()
        super().period(act, actuation)

    def _set_torque(self, torque: np.ndarray) -> None:
        self.ctrl[:, 0] = torque

    def _advance(self, steps: int) -> None:
        self.batch.step(nstep=steps)

    def _check(self) -> None:
        diverged = np.flatnonzero(self.batch.warning[:, BADQACC, 1] > self._bad_before)  # MuJoCo reset them
        if len(diverged):
            raise RuntimeError(f"the physics of env(s) {diverged.tolist()} diverged (MuJoCo reset their state)")
