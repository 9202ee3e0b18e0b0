"""Process noise: the arm torque a fitted model leaves unexplained, its RMS [N m] and correlation time [s].

For each log (arm not held) the arm equation of the fitted model (`shooting`'s; the theta row of
`fit.regressor`) is evaluated on the angles, low-passed and differentiated as the fit does
(`signals.derivatives` at its cutoff), and on the logged command through the base amplifier:

    w = (C1 + b s^2) thdd + C2 (c add - s ad^2) + 2 b s c ad thd + B_theta thd + Tf_theta sgn(thd)
        + K_theta theta - T_cable - T(V, thd)

(s, c of the true alpha = logged + alpha_offset; sgn the shooting model's smooth sign; T the motor's
torque, its limit applied at each sample, its command part low-passed by the angles' filter and
taken half a sample late, as a command held over the sample acts on average). w [N m] is the torque on the
arm joint that the model misses: the residual of the model's theta_ddot times the arm's inertia,
what a torque in MuJoCo's qfrc_applied on the arm would have to supply (`randomization.ProcessNoise`).
Only samples where the arm moves count (|theta_dot| >= fit.MIN_SPEED, widened by the filter's
span, as the least-squares fit keeps them): where it stops, stiction supplies any torque up to
Tf_theta and the smooth sign cannot say which. Its mean over those samples (a constant torque the fit
did not take, such as a cable's) is reported apart as `bias`. The encoder noise, twice
differentiated through the filter, adds a short-correlated part whose autocovariance is known from
the log's noise level (`signals.noise_std`) and the filter (`floor`); it is subtracted. `rms` is
the square root of what remains at lag 0, `tau` the first lag at which it falls to 1/e of that
(interpolated linearly): the correlation time of an Ornstein-Uhlenbeck torque.

What it cannot see: the filter removes w above the cutoff (an Ornstein-Uhlenbeck torque of tau =
0.1 s keeps (2/pi) atan(2 pi 8 Hz 0.1 s) = 87 % of its variance below 8 Hz: rms reads ~6 % low).
Model error counts as unexplained torque, as it should: it is what a simulator of the rig misses.
From one 20 s log whose arm moves in ~40 % of the samples, tau scatters by tens of % (0.09 to 0.21 s
for a 0.1 s torque over four seeds of a synthetic PD balance log); pooling logs narrows it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.ndimage import binary_dilation

from furuta_gym.sim.params import FurutaParams, as_params

from .columns import ALPHA_OFFSET, K_THETA, N_RIGID, T_CABLE
from .logs import Log
from .pem import drive_input
from .shooting import SIGN_EPS, motor_model
from .signals import DEFAULT_CUTOFF, derivatives, lowpass, noise_std

#: Seconds dropped at each end of a log (filter edges), as the least-squares fit drops them.
EDGE = 0.25
#: Longest autocorrelation lag searched for the 1/e time [s].
MAX_LAG = 2.0


@dataclass
class ProcessNoiseEstimate:
    """Unexplained arm torque: rms [N m], tau [s] over all logs (pooled autocovariance), and per log
    {"rms", "tau", "bias", "floor" [N m] (the encoder noise's part, subtracted), "samples" (used)}."""

    rms: float
    tau: float
    logs: dict[str, dict[str, float]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {"rms": self.rms, "tau": self.tau, "logs": {k: dict(v) for k, v in self.logs.items()}}


def arm_torque_residual(
    log: Log,
    base: FurutaParams | str,
    values: np.ndarray,
    cutoff: float = DEFAULT_CUTOFF,
    edge: float = EDGE,
    min_speed: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(w [N m, the base's torque units], moving (bool)) at each sample of `log` but the first and last
    `edge` s (module docstring); values: NAMES-ordered constants (`fit.NAMES`) in the base's torque
    units; moving: where |theta_dot| >= min_speed [rad/s] (default `fit.MIN_SPEED`), widened by the
    filter's span (the samples that count)."""
    from .fit import MIN_SPEED
    from .split import beta

    base = as_params(base)
    v = np.asarray(values, dtype=float)
    if len(v) < N_RIGID:
        raise ValueError(f"values must hold at least the {N_RIGID} constants of NAMES[:{N_RIGID}], got {len(v)}")
    C1, C2, C3, _, Bt, Tft = v[:6]
    K, Tc = (v[K_THETA], v[T_CABLE]) if len(v) > T_CABLE else (0.0, 0.0)
    dt = log.dt
    th, thd, thdd = derivatives(log.theta, dt, cutoff)
    al, ad, add = derivatives(np.unwrap(log.alpha) + v[ALPHA_OFFSET], dt, cutoff)
    s, c = np.sin(al), np.cos(al)
    b = beta(base) * C3
    g, d, tmax = motor_model(base)
    # the motor's torque at each sample (its limit applied there, the back-EMF from the filtered speed),
    # its command part low-passed as the angles are, and at sample k the mean of the commands over
    # [k-1, k] and [k, k+1] (each is held for the sample after it: half a sample later on average)
    emf = d * thd
    drive = lowpass(np.clip(g * drive_input(log, base, thd, False) - emf, -tmax, tmax) + emf, dt, cutoff)
    torque = 0.5 * (drive + np.concatenate([drive[:1], drive[:-1]])) - emf
    w = (
        C1 * thdd
        + b * (s**2 * thdd + 2 * s * c * ad * thd)
        + C2 * (c * add - s * ad**2)
        + Bt * thd
        + Tft * np.tanh(thd / SIGN_EPS)
        + K * th
        - Tc
        - torque
    )
    ne = int(round(edge / dt))
    if len(w) <= 2 * ne + 10:
        raise ValueError(f"{log.name}: {log.duration:.3g} s is too short for the {edge:g} s edges")
    grow = np.ones(2 * int(0.5 / (cutoff * dt)) + 1, bool)
    moving = ~binary_dilation(np.abs(thd) < (MIN_SPEED if min_speed is None else min_speed), grow)
    return w[ne : len(w) - ne], moving[ne : len(w) - ne]


def floor(
    log: Log, base: FurutaParams | str, values: np.ndarray, nlag: int, cutoff: float = DEFAULT_CUTOFF
) -> np.ndarray:
    """Autocovariance [N m^2] at lags 0..nlag-1 of the encoder noise's part of w: white angle noise of
    the log's levels (`signals.noise_std`) through the filter's second derivative, times C1 (theta:
    the arm's inertia upright, where b sin^2 alpha vanishes) and C2 (alpha); values as in `arm_torque_residual`."""
    v = np.asarray(values, dtype=float)
    m = max(4 * nlag, int(8 / (cutoff * log.dt)))
    e = np.zeros(2 * m + 1)
    e[m] = 1.0
    h = derivatives(e, log.dt, cutoff)[2]
    hh = np.array([h[: len(h) - k] @ h[k:] for k in range(nlag)])
    var = (v[0] * noise_std(log.theta, log.dt)) ** 2 + (v[1] * noise_std(np.unwrap(log.alpha), log.dt)) ** 2
    return var * hh


def _acf(x: np.ndarray, nlag: int) -> np.ndarray:
    """Sums of x_i x_(i+k) at lags k = 0..nlag-1 (FFT)."""
    f = np.fft.rfft(x, 2 * len(x))
    return np.fft.irfft(f * np.conj(f))[:nlag]


def correlation_time(acov: np.ndarray, dt: float) -> float:
    """First lag [s] where the autocovariance `acov` (lag 0 first) falls to acov[0] / e, linearly
    interpolated; nan if it never does within its lags or acov[0] <= 0."""
    if not acov[0] > 0:
        return float("nan")
    r = acov / acov[0]
    e = np.exp(-1.0)
    below = np.flatnonzero(r < e)
    if not len(below):
        return float("nan")
    k = int(below[0])
    return float(dt * (k - 1 + (r[k - 1] - e) / (r[k - 1] - r[k])))


def estimate(
    logs: Sequence[Log],
    base: FurutaParams | str,
    values: np.ndarray,
    held: Sequence[bool] | None = None,
    cutoff: float = DEFAULT_CUTOFF,
    torque_scale: float = 1.0,
    min_speed: float | None = None,
) -> ProcessNoiseEstimate:
    """Process noise of the fitted model `values` (NAMES order, the base's torque units) on the logs
    with the arm free; figures in N m of the torque scale found (`torque_scale` times the base's);
    min_speed: see `arm_torque_residual` (0: every sample counts)."""
    held = [False] * len(logs) if held is None else list(held)
    used = [log for log, h in zip(logs, held) if not h]
    if not used:
        raise ValueError("the process noise needs a log with the arm free (every log is arm-held)")
    res = [arm_torque_residual(log, base, values, cutoff, min_speed=min_speed) for log in used]
    nlag = min(min(len(w) for w, _ in res), int(round(MAX_LAG / used[0].dt)) + 1)
    per: dict[str, dict[str, float]] = {}
    sums, pairs, floors = np.zeros(nlag), np.zeros(nlag), np.zeros(nlag)
    for log, (w, moving) in zip(used, res):
        if moving.sum() < nlag:
            raise ValueError(f"{log.name}: the arm moves in {int(moving.sum())} samples, too few for the process noise")
        w = torque_scale * w
        bias = float(np.mean(w[moving]))
        x = np.where(moving, w - bias, 0.0)
        sx, sp = _acf(x, nlag), np.maximum(_acf(moving.astype(float), nlag), 1.0)
        fl = torque_scale**2 * floor(log, base, values, nlag, cutoff)
        acov = sx / sp - fl
        per[log.name] = {
            "rms": float(np.sqrt(max(acov[0], 0.0))),
            "tau": correlation_time(acov, log.dt),
            "bias": bias,
            "floor": float(np.sqrt(fl[0])),
            "samples": float(moving.sum()),
        }
        sums += sx
        pairs += sp
        floors += fl * sp
    pooled = (sums - floors) / pairs
    return ProcessNoiseEstimate(float(np.sqrt(max(pooled[0], 0.0))), correlation_time(pooled, used[0].dt), per)
