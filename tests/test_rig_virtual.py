"""The host code against the virtual rig (firmware core + MuJoCo plant) over a pty, in real time (seconds).

Where this user may (root), the real-time processes run under SCHED_FIFO (`rig_helpers.RT`): on a
loaded 2-core box an ordinary process at times waits tens of ms for a core. Timing figures are the
benchmark's (bench/bench_rig.py), not asserted here.
"""

import csv
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rig_helpers import RT, realtime

from furuta_gym.rig import protocol as P
from furuta_gym.rig.client import Rig, RigError, fault_names
from furuta_gym.rig.virtual import VirtualRig

PERIOD_US = 10_000  # the host's 100 Hz


def read_csv(path):
    with open(path) as fh:
        rows = [line for line in fh if not line.startswith("#")]
    return {
        k: np.array([float(r[k]) if r[k] not in ("",) else np.nan for r in csv.DictReader(rows)])
        for k in csv.DictReader(rows[:1]).fieldnames
    }


def truth(path):
    return read_csv(path)


@pytest.mark.slow
def test_watchdog_end_to_end(tmp_path):
    """Host stops sending -> output 0 within watchdog + one period (rig clock), fault reported, enable refused
    until the fault is cleared."""
    with VirtualRig(truth=str(tmp_path / "truth.csv"), watchdog_ms=50, prefix=RT) as vr, realtime():
        rig = Rig(vr.spec, reply_timeout=0.05)
        rig.home()
        rig.check_polarity()
        rig.enable()
        last = None
        for _ in range(30):
            last = rig.command(1500) or last
            time.sleep(0.01)
        assert last is not None and last.applied_mV == 1500
        t_last = last.t_us  # the tick that accepted the last command
        deadline = time.perf_counter() + 1.0
        while not rig.faults_seen and time.perf_counter() < deadline:
            rig.poll(0.05)
        state = rig.poll(0.05)
        while state.stopping and time.perf_counter() < deadline + 2.0:  # a moving arm is braked first
            state = rig.poll(0.05) or state
        assert state.faulted and state.faults == P.Fault.WATCHDOG and state.applied_mV == 0
        fault_mask, fault_t = rig.faults_seen[0]
        assert fault_mask & 0x01 and t_last < fault_t <= t_last + 50_000 + PERIOD_US
        print(f"\n| watchdog 50 ms | WATCHDOG {(fault_t - t_last) / 1000:.0f} ms after the last command's tick |")
        with pytest.raises(RigError, match="FAULTED.*watchdog"):
            rig.enable()
        rig.clear_fault()
        assert rig.enable().enabled
        rig.close()
    tr = truth(tmp_path / "truth.csv")
    after = tr["t_us"] > t_last
    first_off = tr["t_us"][after & (tr["mode"] != 1)][0]  # FAULT, or the quick stop if the arm still moved
    assert first_off <= t_last + 50_000 + PERIOD_US
    assert np.all(tr["applied_mV"][after & (tr["t_us"] < first_off)] == 1500)
    braking = (tr["t_us"] >= first_off) & (np.abs(tr["theta_dot"]) > 0.5)  # against the motion (above standstill)
    assert np.all(tr["applied_mV"][braking] * tr["theta_dot"][braking] <= 1e-9)


@pytest.mark.slow
def test_arm_driven_at_its_limit_trips_on_the_stopping_distance_and_stops_inside_it(tmp_path):
    """3 V held towards a 0.5 rad limit: the firmware trips ARM_LIMIT before the arm gets there (its
    stopping distance at the present speed would reach it), brakes it against the motion and ends in
    FAULT at standstill with the output off; the arm never passes the limit."""
    limit = 0.5  # rad
    with (
        VirtualRig(truth=str(tmp_path / "truth.csv"), arm_limit_rad=limit, watchdog_ms=100, prefix=RT) as vr,
        realtime(),
    ):
        rig = Rig(vr.spec, reply_timeout=0.05)
        rig.home()
        rig.check_polarity()
        rig.enable()
        deadline = time.perf_counter() + 5.0
        state = None
        while time.perf_counter() < deadline:
            state = rig.command(3000) or state
            if state is not None and state.faulted:
                break
            time.sleep(0.01)
        assert state is not None and state.faulted and state.faults == P.Fault.ARM_LIMIT and state.applied_mV == 0
        assert any(f & 0x02 for f, _ in rig.faults_seen)
        time.sleep(0.3)
        end = vr.state()
        rig.close()
    assert abs(end["theta_dot"]) < 0.5
    tr = truth(tmp_path / "truth.csv")
    assert np.max(np.abs(tr["theta"])) < limit
    stopping = tr["mode"] == 3
    assert stopping.sum() > 20  # braked over more than 20 ms
    fast = stopping & (np.abs(tr["theta_dot"]) > 0.5)  # against the motion, above the standstill speed
    assert np.all(tr["applied_mV"][fast] * tr["theta_dot"][fast] <= 1e-9)
    first = np.flatnonzero(stopping)[0]
    assert tr["faults"][first] == P.Fault.ARM_LIMIT and np.abs(tr["theta"][first]) < limit


def _deploy_cmd(spec, log, seconds):
    return [
        *RT,
        sys.executable,
        "-m",
        "furuta_gym.cli",
        "deploy",
        "shipped",
        "--rig",
        spec,
        "--seconds",
        str(seconds),
        "--log",
        str(log),
        "--watchdog-ms",
        "100",
        "--home",
        "--host-loop",
    ]


@pytest.mark.slow
def test_shipped_policy_deployed_over_a_pty_is_upright_and_its_log_agrees_with_the_truth(tmp_path):
    """10 s in real time: upright (|alpha| < 0.1) over the last 2 s; the log's angles are the firmware's counts
    of the plant's true angles (joined on the rig clock). The watchdog is 100 ms here, the firmware's most
    (the watchdog test checks 50 ms): this VM, loaded, stalls even a SCHED_FIFO process for tens of ms at
    times, which would (rightly) fault at 50 ms."""
    log, tr_path = tmp_path / "run.csv", tmp_path / "truth.csv"
    with VirtualRig(truth=str(tr_path), prefix=RT) as vr:
        done = subprocess.run(_deploy_cmd(vr.spec, log, 10), capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr[-3000:]
        state = vr.state()
    assert "stopped: end of episode" in done.stdout, done.stdout
    assert state["mode"] == 0 and state["applied_mV"] == 0, done.stdout  # disabled at the end
    run = read_csv(log)
    assert run["t"][-1] == pytest.approx(10.0)
    last2 = run["t"] > run["t"][-1] - 2.0
    wrapped = (run["alpha"][last2] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(wrapped)) < 0.1, done.stdout
    tr = truth(tr_path)
    idx = np.searchsorted(tr["t_us"], run["t_rig_us"])
    assert np.all(tr["t_us"][idx] == run["t_rig_us"])
    q = 2 * np.pi / 4096
    np.testing.assert_allclose(run["theta"], tr["theta_count"][idx] * q, atol=1e-12)
    np.testing.assert_allclose(run["alpha"], np.pi + tr["alpha_count"][idx] * q, atol=1e-12)
    # and the counts are the true angles floored to whole counts
    assert np.all((tr["theta"][idx] - run["theta"] >= -1e-9) & (tr["theta"][idx] - run["theta"] < q + 1e-9))
    assert np.all((tr["alpha"][idx] - run["alpha"] >= -1e-9) & (tr["alpha"][idx] - run["alpha"] < q + 1e-9))


@pytest.mark.slow
def test_sigint_during_deploy_disables_the_rig_and_flushes_the_log(tmp_path):
    log = tmp_path / "run.csv"
    with VirtualRig(prefix=RT) as vr:
        proc = subprocess.Popen(
            _deploy_cmd(vr.spec, log, 30), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        deadline = time.perf_counter() + 60
        while (s := vr.state())["mode"] != 1 or s["flags"] & P.Flag.PROBING:  # until the policy drives the motor
            assert proc.poll() is None and time.perf_counter() < deadline, proc.stderr.read() if proc.poll() else ""
            time.sleep(0.05)
        time.sleep(1.0)
        assert vr.state()["applied_mV"] != 0
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        state = vr.state()
    assert proc.returncode == 130, err[-3000:]
    assert state["mode"] == 0 and state["applied_mV"] == 0
    assert "stopped: interrupted" in out
    run = read_csv(log)
    assert len(run["t"]) > 50 and np.all(np.isfinite(run["theta"]))


@pytest.mark.slow
@pytest.mark.parametrize("catch_up", ["pause", "replay"])
def test_a_stall_of_the_rig_process_pauses_its_clock_or_is_replayed(catch_up):
    """The machine stops the virtual rig's process for 0.2 s (SIGSTOP) while the host commands it at 100 Hz.
    Default: the rig clock (plant and firmware) stands still through the stall, which is listed, and the
    firmware sees no gap in the commands. With max_catch_up_us=None the stall is replayed as ticks without
    bytes, and the watchdog trips: what a board would do if the host, not the rig, had stalled."""
    kwargs = {} if catch_up == "pause" else {"max_catch_up_us": None}
    with VirtualRig(watchdog_ms=50, prefix=RT, **kwargs) as vr, realtime():
        rig = Rig(vr.spec, reply_timeout=0.05)
        rig.home()
        rig.check_polarity()
        rig.enable()
        pid = vr._proc.pid
        t_end = time.perf_counter() + 0.6
        stopped = resumed = False
        while time.perf_counter() < t_end:
            left = t_end - time.perf_counter()
            if not stopped and left < 0.45:
                os.kill(pid, signal.SIGSTOP)
                stopped, t_stop = True, time.perf_counter()
            if stopped and not resumed and time.perf_counter() - t_stop > 0.2:
                os.kill(pid, signal.SIGCONT)
                resumed = True
            rig.send(P.FrameType.COMMAND, command_mV=500)
            time.sleep(0.01)
        state = rig.poll(0.2)
        loop = vr.state()
        rig.close()
    assert state is not None
    if catch_up == "pause":
        assert not state.faulted and state.enabled, fault_names(state.faults)
        assert loop["paused_us"] >= 150_000 and max(late for _, late in loop["stalls"]) >= 150_000, loop
    else:
        assert state.faulted and state.faults & P.Fault.WATCHDOG
        assert loop["paused_us"] == 0


@pytest.mark.slow
def test_deploy_shorter_than_the_success_window(tmp_path):
    """A run shorter than the task's success_seconds (2 s) is judged over the whole run, not refused."""
    from furuta_gym.deploy.deploy import deploy

    with VirtualRig(prefix=RT) as vr, realtime():
        summary = deploy("energy", vr.spec, 0.5, tmp_path / "run.csv", home=True)
    assert summary["stop_reason"] == "end of episode" and summary["faults"] == [], summary
    # 50 periods: the log holds the start and the state after each step
    assert summary["steps"] == 50 and len(read_csv(tmp_path / "run.csv")["t"]) == summary["steps"] + 1
