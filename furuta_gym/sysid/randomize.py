"""A domain randomization centred on an identified rig: its intervals as factors, its process noise.

`rig_randomization(result)` turns an `Identification` into a `DomainRandomization` whose draws are
factors of the calibrated rig (the env's `params`, the YAML `sysid --out` writes), each uniform over
the estimate's 95 % interval relative to its value, drawn independently (the fit's correlations are
not kept):

- the friction terms B_theta, Tf_theta, B_alpha, Tf_alpha and the arm spring K_theta: their own
  intervals (the low end at MIN_FACTOR where the interval reaches 0 or past it);
- the spring's rest angle theta_rest: its interval as absolute angles [rad] (it may hold 0);
- the amplifier deadband [V] and input delay [s], where fitted (`--deadband --delay`): their
  intervals as factors, like the friction terms;
- the lumped constants through the parts that carry them: C1 through I1zz (a factor that moves C1 by
  its interval), C3 through the pendulum's `inertia` (the same for C3), C4 through m2 (which moves
  C2 and C3 too);
- the torque scale through K_T, where it was identified (`--known`);
- `process_noise`: the arm torque the fit leaves unexplained (`noise.estimate`), RMS and tau.

A term on its bound (an interval of width 0, or a bound the fit reports active) or with a zero value
is left out. The env's own latency, deadband options and sensor noise are left to its configuration.
"""

from __future__ import annotations

import numpy as np

from furuta_gym.sim.randomization import Dist, DomainRandomization, ProcessNoise, uniform

from .fit import NAMES, Identification, theta_rest_interval

#: Smallest factor drawn [-] (a relative factor must stay > 0).
MIN_FACTOR = 0.05
#: Largest relative half-width of a part that carries a lumped constant [-].
MAX_PART_HALF = 0.9


def _factor(half: float) -> Dist | None:
    """Uniform factor 1 +- half (low end at least MIN_FACTOR); None for no spread."""
    if not (np.isfinite(half) and half > 0):
        return None
    return uniform(float(max(1.0 - half, MIN_FACTOR)), float(1.0 + half))


def rig_randomization(result: Identification, name: str = "sysid") -> DomainRandomization:
    """The randomization of the module docstring for `result`'s rig (`result.params`)."""
    est, p = result.estimate, result.params
    v = dict(zip(NAMES, est.values))
    sd = dict(zip(NAMES, est.std))
    half = {k: 1.96 * sd[k] / abs(v[k]) if v[k] != 0 else 0.0 for k in NAMES}
    params: dict[str, Dist] = {}
    on_bound = {label.split()[0] for label in est.info.get("active_bounds", [])}
    for k in ("B_theta", "Tf_theta", "B_alpha", "Tf_alpha", "K_theta"):
        if getattr(p, k) == 0 or abs(getattr(p, k) - v[k]) > 1e-9 * max(abs(v[k]), 1e-30) or k in on_bound:
            continue  # zero, on a bound of the fit, or written at a physical bound other than the estimate
        d = _factor(half[k])
        if d is not None:
            params[k] = d
    parts = (("C1", "I1zz", p.C1 / p.I1zz), ("C3", "inertia", p.C3 / p.I2xx), ("C4", "m2", 1.0))
    for const, part, lever in parts:
        d = _factor(min(half[const] * lever, MAX_PART_HALF))
        if d is not None:
            params[part] = d
    if result.torque_scale_source == "fitted" and result.torque_scale_std:
        d = _factor(1.96 * result.torque_scale_std / result.torque_scale)
        if d is not None:
            params["K_T"] = d
    rest = theta_rest_interval(est) if "K_theta" in params else None
    if rest is not None and np.isfinite(rest[1]) and rest[1] > 0:
        params["theta_rest"] = uniform(rest[0] - 1.96 * rest[1], rest[0] + 1.96 * rest[1], relative=False)
    amp = est.info.get("amplifier") or {}
    for k in ("deadband", "delay"):
        if amp.get(f"{k}_fitted") and getattr(p, k) > 0 and k not in on_bound:
            d = _factor(1.96 * float(amp[f"{k}_std"]) / getattr(p, k))
            if d is not None:
                params[k] = d
    pn = result.process_noise
    noise = ProcessNoise(pn.rms, pn.tau) if pn is not None and np.isfinite(pn.tau) and pn.rms > 0 else ProcessNoise()
    return DomainRandomization(name=name, params=params, process_noise=noise)
