"""A cable (or arm encoder zero) that lies differently in each session: `per_log_bias` in the fit and
the k-step observer's bias on synthetic closed-loop logs where each log's offset is known."""

from functools import lru_cache

import numpy as np
import pytest

from furuta_gym.sysid import closedloop, fit, pem
from furuta_gym.sysid.validate import rig_values

QUBE = closedloop.study_rigs()["qube"][0]
CABLE = QUBE.replace(K_theta=6e-4, theta_rest=-0.15)
#: Each session's rest angle [rad]: the same cable with the arm encoder zeroed 0.2 rad apart.
RESTS = (-0.15, 0.05)
FIT = dict(quality=False, spring=True, max_windows=160, pem_nfev=15)


def session_log(rest: float, seed: int, duration: float = 8.0):
    return closedloop.balance_log(
        CABLE.replace(theta_rest=rest),
        duration,
        seed=seed,
        design=QUBE,
        ref_amplitude=closedloop.STUDY_AMPLITUDE["qube"],
        name=f"rest{rest:+.2f}",
    )


@lru_cache(maxsize=None)
def session_fits() -> tuple[fit.Identification, fit.Identification]:
    logs = [session_log(r, i + 1) for i, r in enumerate(RESTS)]
    return (
        fit.identify(logs, "qube-servo-2", per_log_bias=True, **FIT),
        fit.identify(logs, "qube-servo-2", **FIT),
    )


def test_per_log_bias_recovers_each_sessions_cable_torque_and_one_bias_cannot():
    """Two 8 s logs of one cable (6e-4 N m/rad), its rest at -0.15 and +0.05 rad: with per_log_bias each
    log's T_cable = K_theta theta_rest (-9e-5, +3e-5 N m) lies inside its 95 % interval (seen -9.17e-5
    +- 6.3e-6, 2.68e-5 +- 5.4e-6) and K_theta inside its own; one T_cable for both lies outside both."""
    plb, one = session_fits()
    truth = [CABLE.K_theta * r for r in RESTS]
    got = plb.estimate.info["per_log_bias"]
    assert len(got) == len(RESTS)
    for (v, sd), t in zip(got, truth):
        assert abs(v - t) < 1.96 * sd, (v, sd, t)
        assert 1.96 * sd < 0.25 * abs(truth[1] - truth[0]), sd  # resolved: the sessions are told apart
    lo, hi = plb.estimate.ci95()["K_theta"]
    assert lo < CABLE.K_theta < hi, (lo, hi)
    assert plb.estimate.as_dict()["T_cable"] == pytest.approx(np.mean([v for v, _ in got]))
    assert "per_log_bias" not in one.estimate.info
    lo, hi = one.estimate.ci95()["T_cable"]
    assert all(not lo < t < hi for t in truth), (lo, hi, truth)
    from furuta_gym.sysid.report import table

    assert "arm bias torque (T_cable) of rest-0.15" in table(plb)


def test_the_k_step_observer_sees_a_held_out_sessions_bias_from_its_past_samples_only():
    """The true rig of the -0.15 rad session on a held-out log whose rest is +0.05 rad: the observer's
    bias (fitted per start on the 0.1 s before it) differs between the two logs by the 1.2e-4 N m the
    rest angles differ by (seen 1.187e-4), median over the starts; each start's own is noisy."""
    v = rig_values(CABLE, 0.0)
    med = [
        float(np.median(pem.observer_bias(v, "qube-servo-2", session_log(r, 5, 6.0), max_starts=None))) for r in RESTS
    ]
    truth = CABLE.K_theta * (RESTS[1] - RESTS[0])
    assert abs((med[1] - med[0]) - truth) < 0.1 * truth, (med, truth)
    log = session_log(RESTS[1], 5, 6.0)
    plain = pem.kstep_fit(v, "qube-servo-2", log, max_starts=None)[0.1]
    with_bias = pem.kstep_fit(v, "qube-servo-2", log, max_starts=None, bias=True)[0.1]
    assert with_bias["theta"] > plain["theta"], (plain, with_bias)


def test_per_log_bias_needs_prediction_error():
    from furuta_gym.sysid import synth

    with pytest.raises(ValueError, match="per_log_bias=True is fitted by prediction error only"):
        fit.identify(synth.protocol_logs(QUBE, seed=1, scale=0.3), "qube-servo-2", method="ls-oe", per_log_bias=True)
