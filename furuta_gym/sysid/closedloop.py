"""Closed-loop synthetic logs, recorded as a lab records a balance run.

`balance_log` runs a state-feedback balance controller on the MuJoCo model of a rig with the
pendulum upright and logs ``t,voltage,theta,alpha`` the way a lab's real-time loop does at each
sample k: read both encoders (noise, then floor to whole counts), estimate the speeds by backward
difference through a first-order low-pass, compute the command

    V[k] = clip(-K_V [theta - theta_ref, theta_dot, alpha, alpha_dot], +-v_limit)    [V]

and apply V[k] from sample k to k + 1 through the rig's amplifier (`actuator.motor_torque`). The
reference theta_ref is a pseudo-random step sequence (new level uniform in +-ref_amplitude rad after
a hold drawn uniformly in ref_hold s). K_V [V/rad, V s/rad] is a PD gain on both joints: given, or
by default the discrete LQR gain (`controllers.lqr_gain`) of the design rig, turned from torque into
volts at rest by the design rig's amplifier gain. The log's commands are thus a function of the
measured state: feedback correlates them with the sensor noise, which is what biases least squares
on filtered derivatives (see `pem`). `process_noise` adds a random arm torque (an Ornstein-Uhlenbeck
`randomization.ProcessNoise`, updated every sample, from its own generator seeded by `seed`): what
a real rig's identification leaves unexplained (`noise`). The rig's amplifier `deadband` and input
`delay` act on the command (`AmplifiedCommand`: the delay a true staircase, resolved to the physics
step), and `hold` s of a hand holding the rig at x0 while the controller already runs make a
start-up transient (`--skip` it).
"""

from __future__ import annotations

from collections import deque
from typing import Sequence

import numpy as np

from furuta_gym.sim.actuator import deadband_voltage, motor_torque, split_delay
from furuta_gym.sim.controllers import lqr_gain
from furuta_gym.sim.model import DEFAULT_TIMESTEP, substeps
from furuta_gym.sim.params import FurutaParams, as_params
from furuta_gym.sim.plant import Plant
from furuta_gym.sim.randomization import ProcessNoise
from furuta_gym.sim.sensors import count_resolution, quantize

from .known import torque_per_volt
from .logs import Log
from .synth import rig_model

#: LQR weights of the default balance gain: [theta, theta_dot, alpha, alpha_dot] and torque.
LQR_Q = (4.0, 0.05, 40.0, 0.2)
LQR_R = 1.0e3


class AmplifiedCommand:
    """The command the amplifier applies within each sample: the controller's commands V [V] through
    the rig's deadband (`actuator.deadband_voltage`) and delayed by its `delay` [s] as a staircase,
    resolved to the physics step (nsub steps a sample of dt s)."""

    def __init__(self, p: FurutaParams, dt: float, nsub: int) -> None:
        n, f = split_delay(p.delay, dt)
        j = int(round(f * nsub))
        if j == nsub:
            n, j = n + 1, 0
        self.n, self.j, self.nsub, self.deadband = n, j, nsub, p.deadband
        self.history: deque[float] = deque([0.0] * (n + 2), maxlen=n + 2)

    @property
    def ideal(self) -> bool:
        """No deadband and no delay: the command itself, held over the whole sample."""
        return self.deadband == 0.0 and self.n == 0 and self.j == 0

    def pieces(self, v: float) -> list[tuple[int, float]]:
        """Push the command v [V] of this sample; (physics steps, applied V_in [V]) over the sample."""
        self.history.append(float(deadband_voltage(v, self.deadband)))
        new, old = self.history[-1 - self.n], self.history[-2 - self.n]
        return [(c, x) for c, x in ((self.j, old), (self.nsub - self.j, new)) if c > 0]


def balance_gain(design: FurutaParams, dt: float, Q: Sequence[float] = LQR_Q, R: float = LQR_R) -> np.ndarray:
    """Default PD gain K_V (4,) in volts for `balance_log`: discrete LQR on `design`, torque weight
    R scaled by the arm inertia (C1 / 2.3e-4 kg m^2, a QUBE's), so rigs of any size get similar poles.

    Rounded to 6 significant digits, as a lab types gains in: the Riccati solution's last digits
    depend on the CPU's BLAS kernels (~1e-10 relative), and through the encoders' floor one such
    digit changes a whole closed-loop log after a few seconds; rounded, every machine logs the same.
    """
    k_torque = lqr_gain(design, dt, Q, R * design.C1 / 2.3e-4).reshape(-1)
    return np.array([float(f"{k:.6g}") for k in k_torque / torque_per_volt(design)])


def reference_steps(
    n: int, dt: float, amplitude: float, hold: tuple[float, float], rng: np.random.Generator, start_hold: float = 0.5
) -> np.ndarray:
    """Pseudo-random steps: 0 for start_hold s, then levels U(-amplitude, amplitude) held U(*hold) s [rad]."""
    ref = np.zeros(n)
    k = int(round(start_hold / dt))
    while k < n:
        span = int(round(rng.uniform(*hold) / dt))
        ref[k : k + span] = rng.uniform(-amplitude, amplitude)
        k += span
    return ref


def balance_log(
    params: FurutaParams | str,
    duration: float = 10.0,
    dt: float = 2e-3,
    cpr: int = 2048,
    noise_counts: float = 0.3,
    v_limit: float = 10.0,
    gains: Sequence[float] | None = None,
    design: FurutaParams | str | None = None,
    ref_amplitude: float = 1.0,
    ref_hold: tuple[float, float] = (0.15, 0.4),
    velocity_cutoff: float = 50.0,
    x0: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    seed: int = 0,
    name: str = "balance",
    timestep: float = DEFAULT_TIMESTEP,
    process_noise: ProcessNoise | None = None,
    hold: float = 0.0,
) -> Log:
    """A closed-loop balance log of `duration` s on the rig `params`, sampled every dt [s].

    cpr: encoder counts/rev; noise_counts: Gaussian angle noise before quantization [counts];
    v_limit: the lab controller's command saturation [V] (a lab's choice, not the env's V_cmd_max: the real
    QUBE-Servo 2 logs in tests/data/real/ clip at +-10 V while the `qube-servo-2` preset's full scale is 5 V); gains: K_V (4,) [V/rad, V s/rad] (None: `balance_gain(design)`,
    design defaults to the rig itself); velocity_cutoff: the lab's speed low-pass [Hz]; seed: noise
    and reference; process_noise: a random arm torque (None: none), drawn from a generator of its
    own, so the noise and reference of a seed stay what they are without it; hold: the first `hold` s
    both joints are held at x0 (a hand) while the controller runs and is logged. The rig's deadband and
    delay act on the command (`AmplifiedCommand`). Raises ValueError if the pendulum falls (|alpha| > 0.8 rad).
    """
    p = as_params(params)
    des = p if design is None else as_params(design)
    K = np.asarray(balance_gain(des, dt) if gains is None else gains, dtype=float).reshape(4)
    nsub = substeps(dt, timestep)
    n = int(round(duration / dt))
    rng = np.random.default_rng(seed)
    ref = reference_steps(n, dt, ref_amplitude, ref_hold, rng)
    plant = Plant(rig_model(p, False, timestep), None, nsub)
    plant.params = p
    plant.start((x0[0], x0[2]), (x0[1], x0[3]))
    d = plant.data
    q = count_resolution(cpr)
    a_lp = np.exp(-2 * np.pi * velocity_cutoff * dt)
    theta, alpha, volt = np.empty(n), np.empty(n), np.empty(n)
    prev = None
    vel = np.zeros(2)
    pn = process_noise if process_noise is not None and process_noise.rms > 0 else None
    rng_pn = np.random.default_rng([seed, 1])
    amp = AmplifiedCommand(p, dt, nsub)
    n_hold = int(round(hold / dt))
    for k in range(n):
        meas = quantize(np.array([d.qpos[0], d.qpos[1]]) + noise_counts * q * rng.standard_normal(2), cpr)
        if prev is not None:
            vel = a_lp * vel + (1 - a_lp) * (meas - prev) / dt
        prev = meas
        # a plain sum, not K @ x: BLAS's dot sums in a CPU-dependent order (see balance_gain)
        u = K[0] * (meas[0] - ref[k]) + K[1] * vel[0] + K[2] * meas[1] + K[3] * vel[1]
        v = float(min(max(-u, -v_limit), v_limit))
        theta[k], alpha[k], volt[k] = meas[0], meas[1], v
        if abs(d.qpos[1]) > 0.8:
            raise ValueError(
                f"{name}: the pendulum fell at t = {k * dt:.3f} s (|alpha| > 0.8 rad); "
                "use a gentler reference (ref_amplitude) or other gains"
            )
        if pn:
            plant.noise_torque(pn, rng_pn, dt)
        speed = d.qvel[0]  # the back-EMF from the speed at the sample's start
        pieces = [(nsub, v)] if amp.ideal else amp.pieces(v)
        plant.steps([(steps, float(motor_torque(v_in, speed, p)[1])) for steps, v_in in pieces])
        if k < n_hold:
            plant.place((x0[0], x0[2]), (0.0, 0.0))
    meta = {"source": "furuta_gym.sysid.closedloop", "cpr": str(cpr), "experiment": "closed_loop_balance"}
    return Log(np.arange(n) * dt, volt, theta, alpha, name=name, meta=meta)


#: Reference-step amplitude [rad] of the closed-loop study's logs per rig: on a heavy arm the pendulum's
#: reaction is a few % of the arm's torque, and +-1 rad steps see its scale (C2..C4) only to +-10-30 %;
#: +-2.5 rad steps (the arm reaches ~1.9 rad, inside the env's +-pi) narrow that to +-2-9 % (2 x 20 s;
#: bench/bench_sysid.py). The QUBE's light arm needs no more than 1 rad (at 2.5 rad its pendulum falls).
STUDY_AMPLITUDE: dict[str, float] = {"qube": 1.0, "seed": 2.5, "heavy": 2.5}


def study_rigs() -> dict[str, tuple[FurutaParams, str]]:
    """The closed-loop study's rigs (tests, bench/bench_sysid.py): name -> (true rig, base preset).

    qube: a QUBE-Servo 2 (voltage drive) with other friction; seed: the seed rig; heavy: a heavier,
    longer pendulum on a shorter arm, other friction, identified from the seed rig as base.
    """
    from furuta_gym.sim.params import _rod

    seed = FurutaParams()
    heavy = seed.replace(
        m2=0.095,
        l2=0.40,
        l21=0.20,
        **_rod(0.095, 0.40, 0.0095),
        I2xy=-5e-6,
        l1=0.17,
        I1zz=3.0e-3,
        B_theta=4e-4,
        Tf_theta=5e-3,
        B_alpha=1.2e-4,
        Tf_alpha=4e-4,
    )
    qube = FurutaParams.preset("qube-servo-2").replace(Tf_theta=2e-3, Tf_alpha=5e-5, B_theta=1.0e-3, B_alpha=3e-4)
    return {"qube": (qube, "qube-servo-2"), "seed": (seed, "seed-rig"), "heavy": (heavy, "seed-rig")}
