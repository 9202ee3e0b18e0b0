"""Closed-loop replica of a log: the identified rig, its process noise, under the log's own controller.

An unstable plant under feedback is judged fairly against a replica of the experiment: the calibrated
rig (its MuJoCo model) run from the log's first state under the controller the log names, with the
log's references and feed-forward, its process noise (`randomization.ProcessNoise`, the arm torque
`noise.estimate` found), the encoders' quantization and the log's sample period. The replica's own
k-step fit (`pem.kstep_fit` of the same model on the replica log) is what the model would score on
the log if the rig were the model plus that noise; `validate` prints it beside the log's.

The controller comes from the log's ``# controller:`` line. Known: ``pd kp_theta=.. kd_theta=..
kp_alpha=.. kd_alpha=.. tau=.. v_limit=..`` (the DECAR QUBE-Servo 2 loop, tests/data/real/README.md):

    V = clip(-kp_theta e_theta - kd_theta D[e_theta] - kp_alpha e_alpha - kd_alpha D[e_alpha] + ff, +-v_limit)

with e = reference - measured angle, D the derivative through tau / (s + tau) by backward Euler
[rad/s], references from the columns ``target_theta``, ``target_alpha`` [rad] and ``feedforward``
[V] (0 where absent). The motor's torque is the fit's (`shooting.motor_model`: the command through
clip(K_A V, +-V_supply), the current limit, the back-EMF at the sample's speed), after the rig's
deadband and delay (`closedloop.AmplifiedCommand`)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from furuta_gym.sim.actuator import motor_torque
from furuta_gym.sim.params import FurutaParams, as_params
from furuta_gym.sim.plant import Plant
from furuta_gym.sim.randomization import ProcessNoise
from furuta_gym.sim.sensors import quantize

from .closedloop import AmplifiedCommand
from .logs import Log
from .pem import _local_state
from .shooting import motor_model
from .synth import rig_model

#: The replica stops where the log's controller stops the run [rad] (|alpha| > pi/4).
ALPHA_STOP = np.pi / 4


@dataclass(frozen=True)
class PDController:
    """The ``pd`` controller of the module docstring: gains [V/rad, V s/rad], tau [rad/s], v_limit [V]."""

    kp_theta: float
    kd_theta: float
    kp_alpha: float
    kd_alpha: float
    tau: float
    v_limit: float

    @classmethod
    def parse(cls, text: str) -> "PDController":
        """From a ``# controller:`` line ("pd kp_theta=6.0 ..."); ValueError naming what is wrong."""
        words = text.split()
        if not words or words[0] != "pd":
            raise ValueError(f"controller {text!r}: only 'pd kp_theta=.. kd_theta=.. ...' is known")
        kv = dict(w.split("=", 1) for w in words[1:] if "=" in w)
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in kv]
        if missing:
            raise ValueError(f"controller {text!r} lacks {missing}")
        try:
            values = {n: float(kv[n]) for n in names}
        except ValueError:
            raise ValueError(f"controller {text!r}: a value is not a number") from None
        if not (values["tau"] > 0 and values["v_limit"] > 0):
            raise ValueError(f"controller {text!r}: tau and v_limit must be > 0")
        return cls(**values)

    def start(self) -> list[float]:
        """Filter state: [previous e_theta, previous e_alpha, D[e_theta], D[e_alpha]] (the errors set at
        the first sample, so the loop starts without a derivative kick)."""
        return [np.nan, np.nan, 0.0, 0.0]

    def voltage(
        self, state: list[float], theta: float, alpha: float, refs: tuple[float, float, float], dt: float
    ) -> float:
        """Command [V] at one sample from the measured angles [rad]; updates `state` in place."""
        e_th, e_al = refs[0] - theta, refs[1] - alpha
        if np.isnan(state[0]):
            state[0], state[1] = e_th, e_al
        state[2] = (state[2] + self.tau * (e_th - state[0])) / (1.0 + self.tau * dt)
        state[3] = (state[3] + self.tau * (e_al - state[1])) / (1.0 + self.tau * dt)
        state[0], state[1] = e_th, e_al
        v = -self.kp_theta * e_th - self.kd_theta * state[2] - self.kp_alpha * e_al - self.kd_alpha * state[3] + refs[2]
        return float(min(max(v, -self.v_limit), self.v_limit))


def controller_of(log: Log) -> PDController | None:
    """The log's controller (its ``# controller:`` line), None if it names none."""
    text = log.meta.get("controller")
    return None if text is None else PDController.parse(text)


def references(log: Log) -> np.ndarray:
    """(n, 3) theta reference [rad], alpha reference [rad], feed-forward [V] of each sample (0 where absent)."""
    cols = ("target_theta", "target_alpha", "feedforward")
    return np.column_stack([log.extra.get(c, np.zeros(len(log))) for c in cols])


def controller_voltage(log: Log, controller: PDController) -> np.ndarray:
    """The command [V] the controller computes from the log's own angles (to check it against the log's)."""
    refs = references(log)
    state = controller.start()
    return np.array(
        [controller.voltage(state, th, al, tuple(r), log.dt) for th, al, r in zip(log.theta, log.alpha, refs)]
    )


def _torque(p: FurutaParams, v_in: float, speed: float, g: float, back_emf: float, tmax: float) -> float:
    """The motor torque [N m] of amplifier input v_in [V] at arm speed [rad/s]: the fit's motor model
    (`shooting.motor_model`: g, back_emf, tmax) in voltage drive, `actuator.motor_torque` in current drive."""
    if p.drive != "voltage":
        return float(motor_torque(v_in, speed, p)[1])
    u = min(max(p.K_A * v_in, -p.V_supply), p.V_supply)
    return min(max(g * u - back_emf * speed, -tmax), tmax)


def replica_log(
    params: FurutaParams | str,
    log: Log,
    controller: PDController,
    process_noise: ProcessNoise | None = None,
    alpha_offset: float = 0.0,
    cpr: int | None = None,
    seed: int = 0,
) -> Log:
    """The replica of `log` (module docstring): same times, references and controller; angles as its
    encoders would read them (`cpr` counts/rev, default the rig's), alpha in the log's frame (true
    minus alpha_offset). Raises ValueError if the replica's pendulum passes |alpha| > ALPHA_STOP."""
    p = as_params(params)
    cpr = p.encoder_cpr if cpr is None else int(cpr)
    dt = log.dt
    m = rig_model(p, False)
    nsub = int(round(dt / m.opt.timestep))
    if nsub < 1 or abs(nsub * m.opt.timestep - dt) > 1e-6 * dt:
        raise ValueError(
            f"{log.name}: sample period {dt:g} s is not a multiple of the physics step {m.opt.timestep:g} s"
        )
    plant = Plant(m, None, nsub)
    plant.params = p
    al = np.unwrap(log.alpha)
    x0 = _local_state(log.theta, al, 0, dt, False, 0.0, 0.0)
    plant.start((x0[0], x0[2] + alpha_offset), (x0[1], x0[3]))
    d = plant.data
    g, back_emf, tmax = motor_model(p)
    rng = np.random.default_rng([seed, 2])
    pn = process_noise if process_noise is not None and process_noise.rms > 0 else None
    refs = references(log)
    state = controller.start()
    amp = AmplifiedCommand(p, dt, nsub)
    n = len(log)
    theta, alpha, volt = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        meas = quantize(np.array([d.qpos[0], d.qpos[1] - alpha_offset]), cpr)
        v = controller.voltage(state, float(meas[0]), float(meas[1]), tuple(refs[k]), dt)
        theta[k], alpha[k], volt[k] = meas[0], meas[1], v
        if abs(d.qpos[1]) > ALPHA_STOP:
            raise ValueError(f"{log.name}: the replica's pendulum fell at t = {k * dt:.3f} s (|alpha| > pi/4)")
        if pn:
            plant.noise_torque(pn, rng, dt)
        speed = d.qvel[0]
        pieces = [(nsub, v)] if amp.ideal else amp.pieces(v)  # the rig's deadband and delay
        plant.steps([(steps, _torque(p, v_in, speed, g, back_emf, tmax)) for steps, v_in in pieces])
    return replace(log, voltage=volt, theta=theta, alpha=alpha, name=f"{log.name} replica {seed}")
