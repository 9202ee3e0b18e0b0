"""A rig that stops where it must: arm travel past the firmware's limit on the virtual rig, in real time.

For the seed rig and the QUBE preset: full command from rest, a host killed (SIGKILL) during the
energy swing-up, and a policy that saturates (1e30). Each run's truth file (the plant's true angle every
firmware tick) gives the largest |theta| until the arm has stopped; its excess over the firmware's limit
(`arm_limit_counts`, 1.25 pi) must be <= 30 deg (the firmware v1 let the first case coast 2317 deg
past it). Also: a frozen arm encoder during a deploy latches ENCODER and cuts the output, and a motor
wired the wrong way round fails the polarity check before anything else drives it.

    PYTHONPATH=. python -m pytest -s -q tests/test_rig_safety.py    # prints one row per case
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rig_helpers import RT, realtime
from test_rig_virtual import truth

from furuta_gym.cli import EXIT_DEVICE
from furuta_gym.rig import protocol as P
from furuta_gym.rig.client import Rig, fault_names
from furuta_gym.rig.virtual import VirtualRig

#: Every test here runs a virtual rig in real time for seconds: the slow lane.
pytestmark = pytest.mark.slow

#: The bound on the arm's travel past the firmware's limit [deg].
MAX_PAST_LIMIT_DEG = 30.0
PRESETS = ("seed-rig", "qube-servo-2")


def _limit_rad(vr: VirtualRig) -> float:
    with Rig(vr.spec) as rig:
        assert rig.info is not None
        return rig.info.arm_limit_counts * 2 * math.pi / rig.info.theta_cpr


def _wait_still(vr: VirtualRig, timeout: float = 8.0) -> dict:
    """Wait until the firmware is FAULT or DISABLED and the arm has stopped; returns the rig's state."""
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        s = vr.state()
        if s["mode"] in (P.Mode.FAULT, P.Mode.DISABLED) and abs(s["theta_dot"]) < 0.05:
            return s
        time.sleep(0.05)
    return vr.state()


def _report(case: str, preset: str, limit: float, tr: dict, final: dict) -> float:
    past = max(0.0, float(np.max(np.abs(tr["theta"]))) - limit)
    stopping = tr["mode"] == P.Mode.STOPPING
    print(
        f"\n| {case} | {preset} | {math.degrees(limit):.0f} | {math.degrees(np.max(np.abs(tr['theta']))):.1f} "
        f"| {math.degrees(past):.1f} | {stopping.sum()} | {', '.join(fault_names(final['faults'])) or 'none'} |"
    )
    return math.degrees(past)


def _check_stop(tr: dict, final: dict) -> None:
    """The quick stop braked against the motion while the arm moved faster than the standstill speed
    (STOP_RAD_S; below it the count-based speed lags the true one by a few ticks), never turned it round
    faster than that, and the rig ended off, at standstill."""
    from furuta_gym.rig.firmware import STOP_RAD_S

    stopping = np.flatnonzero(tr["mode"] == P.Mode.STOPPING)
    for stop in np.split(stopping, np.flatnonzero(np.diff(stopping) > 1) + 1) if stopping.size else []:
        w, v = tr["theta_dot"][stop], tr["applied_mV"][stop]
        fast = np.abs(w) > STOP_RAD_S
        assert np.all(v[fast] * w[fast] <= 1e-9)
        assert np.all(w * np.sign(w[0]) > -STOP_RAD_S), np.min(w * np.sign(w[0]))
    assert final["mode"] in (P.Mode.FAULT, P.Mode.DISABLED) and final["applied_mV"] == 0
    assert abs(final["theta_dot"]) < 0.05


@pytest.mark.parametrize("preset", PRESETS)
def test_full_command_from_rest_stops_within_30_deg_of_the_limit(tmp_path, preset):
    tr_path = tmp_path / "truth.csv"
    with VirtualRig(params=preset, truth=str(tr_path), prefix=RT) as vr, realtime():
        limit = _limit_rad(vr)
        rig = Rig(vr.spec, reply_timeout=0.05)
        rig.home()
        rig.check_polarity()
        rig.enable()
        assert rig.info is not None
        full, state, end = rig.info.cmd_limit_mV, None, time.perf_counter() + 10.0
        while time.perf_counter() < end and (state is None or state.enabled):
            state = rig.command(full) or state
            time.sleep(0.01)
        final = _wait_still(vr)
        rig.link.close()
    tr = truth(tr_path)
    assert final["faults"] & P.Fault.ARM_LIMIT, fault_names(final["faults"])
    _check_stop(tr, final)
    assert _report("+full command from rest", preset, limit, tr, final) <= MAX_PAST_LIMIT_DEG


def _deploy_argv(spec: str, preset: str, policy: str, seconds: float, log: str) -> list[str]:
    return [
        *RT,
        sys.executable,
        "-m",
        "furuta_gym.cli",
        "deploy",
        policy,
        "--rig",
        spec,
        "--seconds",
        str(seconds),
        "--home",
        "--host-loop",
        "--log",
        log,
        "--env-kwargs",
        json.dumps({"params": preset}),
    ]


def _wait_driving(vr: VirtualRig, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until the deploy's policy drives the rig (ENABLED after the polarity check, 20 COMMANDs taken)."""
    end = time.perf_counter() + timeout
    while (s := vr.state())["mode"] != P.Mode.ENABLED or s["flags"] & P.Flag.PROBING or s["counters"]["commands"] < 20:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.perf_counter() < end
        time.sleep(0.02)


@pytest.mark.parametrize("preset", PRESETS)
def test_host_killed_during_swing_up_stops_within_30_deg_of_the_limit(tmp_path, preset):
    """The deploy is SIGKILLed 1.5 s into the energy swing-up; the watchdog trips and the quick stop brakes
    the arm. On this loaded VM the host loop itself stalls past the 50 ms watchdog at times (the watchdog
    rightly trips before the kill), or the episode ends first: such a run is checked the same way and the
    kill tried again, up to three runs."""
    for attempt in range(3):
        tr_path = tmp_path / f"truth{attempt}.csv"
        with VirtualRig(params=preset, truth=str(tr_path), prefix=RT) as vr:
            limit = _limit_rad(vr)
            proc = subprocess.Popen(
                _deploy_argv(vr.spec, preset, "energy", 30, str(tmp_path / f"run{attempt}.csv")),
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            _wait_driving(vr, proc)
            time.sleep(1.5)  # swinging up
            moving = vr.state()
            os.kill(proc.pid, signal.SIGKILL)
            proc.communicate(timeout=30)
            final = _wait_still(vr)
        tr = truth(tr_path)
        _check_stop(tr, final)
        killed = moving["mode"] == P.Mode.ENABLED
        case = "host killed (SIGKILL) in swing-up" if killed else "(run over before the kill)"
        assert _report(case, preset, limit, tr, final) <= MAX_PAST_LIMIT_DEG
        if killed:
            assert final["faults"] == P.Fault.WATCHDOG, fault_names(final["faults"])
            assert abs(moving["theta_dot"]) > 0.1  # killed while the arm moved
            return
    pytest.fail("the run was over (a host stall past the watchdog, or the episode's end) before the kill, 3 times")


@pytest.mark.parametrize("preset", PRESETS)
def test_saturating_policy_stops_within_30_deg_of_the_limit(tmp_path, preset):
    from furuta_gym.deploy.deploy import deploy

    tr_path = tmp_path / "truth.csv"
    with VirtualRig(params=preset, truth=str(tr_path), prefix=RT) as vr, realtime():
        limit = _limit_rad(vr)
        summary = deploy(
            "rig_policies:saturating", vr.spec, 10.0, tmp_path / "run.csv", "Furuta-v0", {"params": preset}, home=True
        )
        final = _wait_still(vr)
    tr = truth(tr_path)
    assert "arm_limit" in summary["faults"] or "host arm limit" in str(summary["stop_reason"]), summary
    _check_stop(tr, final)
    assert _report("policy returning 1e30", preset, limit, tr, final) <= MAX_PAST_LIMIT_DEG


#: The bound on the time from a signal to the deploy until the rig is not ENABLED, in rig ticks [ms].
SIGNAL_STOP_MS = 5.0
#: The true arm speed at which the saturating policy's run freezes the arm encoder [rad/s] (4.5 rad/s
#: when ENCODER trips 100 ms later; a wall-clock wait gave 6.4 rad/s on a loaded host).
FREEZE_RAD_S = 3.5
#: The bound on the arm's travel after a frozen arm encoder [deg].
FROZEN_TRAVEL_DEG = 90.0


def test_frozen_arm_encoder_during_a_deploy_latches_encoder_and_cuts_the_output(tmp_path):
    """The audit: counts frozen 3 s into a deploy went unnoticed while the arm spun to 104 rad. Now the
    frozen-encoder check (|output| >= 30 % of the clamp for 100 ms with theta still) latches ENCODER, a
    timed open-loop brake (no encoder to brake on) takes off part of the speed the arm had when its
    counts stopped, the output is then cut, and the deploy exits 3 naming the fault."""
    tr_path = tmp_path / "truth.csv"
    with VirtualRig(truth=str(tr_path), prefix=RT) as vr:
        proc = subprocess.Popen(
            _deploy_argv(vr.spec, "seed-rig", "rig_policies:saturating", 10, str(tmp_path / "run.csv")),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), os.path.dirname(__file__)])},
        )
        _wait_driving(vr, proc)
        while abs((s := vr.state())["theta_dot"]) < FREEZE_RAD_S:  # rig time, not the loaded host's
            assert s["mode"] == P.Mode.ENABLED, s
            time.sleep(0.002)
        vr.freeze_theta(True)
        t_freeze = s["t_us"]
        out, err = proc.communicate(timeout=60)
        final = _wait_still(vr)
    tr = truth(tr_path)
    assert proc.returncode == EXIT_DEVICE and "encoder" in out + err, (out, err)
    assert final["faults"] == P.Fault.ENCODER and final["applied_mV"] == 0
    trip = int(np.flatnonzero(tr["faults"].astype(int) & P.Fault.ENCODER)[0])
    cut = trip + int(np.flatnonzero(tr["mode"][trip:] == P.Mode.FAULT)[0])
    assert np.all(tr["applied_mV"][cut:] == 0)
    w = tr["theta_dot"][trip:]
    turned = float(np.max(-w * np.sign(w[0])))  # the timed brake may turn the arm round, slowly
    travel = float(np.max(np.abs(tr["theta"][trip:] - tr["theta"][trip])))
    # measured 65 deg from 4.5 rad/s (cut without the brake: 450 deg); an open-loop brake is timed on the
    # guaranteed deceleration, so it removes much but not all of the speed
    assert turned < 0.25 * abs(w[0]) and math.degrees(travel) <= FROZEN_TRAVEL_DEG, (turned, w[0], travel)
    t_detect = tr["t_us"][trip] - t_freeze
    assert 100_000 < t_detect <= 120_000  # enc_frozen_ms (100), a tick, and the operator request's latency
    print(
        f"\n| frozen arm encoder | seed-rig | ENCODER {t_detect / 1000:.0f} ms after the freeze, braked "
        f"{(tr['t_us'][cut] - tr['t_us'][trip]) / 1000:.0f} ms from {abs(w[0]):.2f} rad/s; travel after "
        f"the fault {math.degrees(travel):.1f} deg, turned round at {turned:.2f} rad/s |"
    )


def test_frozen_arm_encoder_under_the_shipped_policy_latches_encoder_and_stops_the_arm(tmp_path):
    """The audit's case: the arm encoder's counts frozen 3 s into a deploy of the shipped policy went
    unnoticed ('faults: none', success) while the arm spun to 104 rad. A balancing policy's output
    oscillates, so the fast check (|output| >= 30 % of the clamp for 100 ms) never sees one sign long
    enough; the slow one (theta still for 4 x 100 ms while the output's low-passed mean, 200 ms, is >= 10 %
    of the clamp, one sign) latches ENCODER, the output is cut, and the deploy exits 3 naming the fault (firmware without
    the slow check: exit 0, 'upright 7.5 s')."""
    tr_path = tmp_path / "truth.csv"
    with VirtualRig(truth=str(tr_path), prefix=RT) as vr:
        proc = subprocess.Popen(
            _deploy_argv(vr.spec, "seed-rig", "shipped", 10, str(tmp_path / "run.csv")),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        _wait_driving(vr, proc)
        time.sleep(3.0)  # the policy swings up and balances
        t_freeze = vr.state()["t_us"]
        vr.freeze_theta(True)
        out, err = proc.communicate(timeout=60)
        final = _wait_still(vr)
    tr = truth(tr_path)
    assert proc.returncode == EXIT_DEVICE and "encoder" in out + err, (out, err)
    assert final["faults"] == P.Fault.ENCODER and final["applied_mV"] == 0
    trip = int(np.flatnonzero(tr["faults"].astype(int) & P.Fault.ENCODER)[0])
    cut = trip + int(np.flatnonzero(tr["mode"][trip:] == P.Mode.FAULT)[0])
    assert np.all(tr["applied_mV"][cut:] == 0)
    after = tr["t_us"] >= t_freeze
    travel = float(np.max(np.abs(tr["theta"][after] - tr["theta"][after][0])))
    t_detect = tr["t_us"][trip] - t_freeze
    # the slow check's still time (400 ms) counts from the counts' last step, up to a few ms before the
    # freeze at the arm's 0.6 rad/s; measured 398-400 ms and 15-46 deg: the arm drifted at 0.6-0.9 rad/s
    # under the balancing policy before and after the freeze
    assert 380_000 < t_detect < 600_000 and math.degrees(travel) <= FROZEN_TRAVEL_DEG, (t_detect, travel)
    print(
        f"\n| frozen arm encoder, shipped policy | seed-rig | ENCODER {t_detect / 1000:.0f} ms after the "
        f"freeze; arm travel from the freeze to standstill {math.degrees(travel):.1f} deg |"
    )


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_to_the_deploy_takes_the_rig_out_of_enabled_within_a_few_ticks(tmp_path, sig):
    """What held in the audit and must keep holding: SIGINT and SIGTERM stop the drive at once (the audit:
    under 1 ms). In rig time (1 ms ticks): the first tick that is not ENABLED comes at most SIGNAL_STOP_MS
    after the rig time read just before the signal: that read and the host's DISABLE each fall inside a
    tick, and Python runs the handler between bytecodes, after the policy call or the step in progress
    (measured 1-4 ms on the loaded 2-core VM, 1 ms in 8 of 12). The rig ends DISABLED with the output
    0, with no fault, and the deploy exits non-zero."""
    tr_path = tmp_path / "truth.csv"
    with VirtualRig(truth=str(tr_path), prefix=RT) as vr:
        proc = subprocess.Popen(
            _deploy_argv(vr.spec, "seed-rig", "shipped", 30, str(tmp_path / "run.csv")),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        _wait_driving(vr, proc)
        time.sleep(1.0)
        before = vr.state()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
        final = _wait_still(vr)
    tr = truth(tr_path)
    assert before["mode"] == P.Mode.ENABLED and proc.returncode != 0, (out, err)
    assert final["mode"] == P.Mode.DISABLED and final["applied_mV"] == 0 and final["faults"] == 0, final
    after = tr["t_us"] > before["t_us"]
    t_off = tr["t_us"][after & (tr["mode"] != P.Mode.ENABLED)][0]
    latency_ms = (t_off - before["t_us"]) / 1000
    print(
        f"\n| {signal.Signals(sig).name} to the deploy | seed-rig | not ENABLED {latency_ms:.0f} ms (rig ticks) later |"
    )
    assert latency_ms <= SIGNAL_STOP_MS, latency_ms


def test_reversed_motor_fails_the_polarity_check_before_anything_drives_it(tmp_path):
    """The audit: reversed motor leads drove the recentring the wrong way into the limit and on to 637 deg.
    Now the first ENABLE's polarity check sees the arm go backwards, latches POLARITY and cuts the output;
    the deploy exits 1 with one line naming the check, the arm moved by about the check's 1.5 deg."""
    tr_path = tmp_path / "truth.csv"
    with VirtualRig(truth=str(tr_path), motor_sign=-1, prefix=RT) as vr:
        vr.place(1.0, math.pi)  # off centre: a deploy would recentre it first
        done = subprocess.run(
            _deploy_argv(vr.spec, "seed-rig", "energy", 5, str(tmp_path / "run.csv")),
            capture_output=True,
            text=True,
            timeout=120,
        )
        final = _wait_still(vr)
    tr = truth(tr_path)
    assert done.returncode == EXIT_DEVICE, done.stderr[-3000:]
    lines = [line for line in done.stderr.splitlines() if line.strip() and "WARN" not in line]
    assert len(lines) == 1 and "polarity check failed" in lines[0] and vr.spec in lines[0], done.stderr
    assert final["faults"] == P.Fault.POLARITY and final["applied_mV"] == 0
    moved = float(np.max(np.abs(tr["theta"] - tr["theta"][0])))
    assert moved < math.radians(5.0), math.degrees(moved)
    print(f"\n| reversed motor | seed-rig | arm moved {math.degrees(moved):.2f} deg, then POLARITY |")
