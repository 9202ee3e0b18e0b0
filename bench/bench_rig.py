"""The host loop on the virtual rig over a pty: pacing, round trip, and a soak with corrupted frames.

    PYTHONPATH=. python bench/bench_rig.py [--seconds 60] [--soak-seconds 600] [--corrupt 0.01] [--nice -10]

1. Baseline, same run: the pacing alone (`pacing.sleep_until` at 100 Hz, no I/O): what this machine's
   scheduler allows.
2. Host loop: `FurutaReal-v0` running the shipped policy for `--seconds` at 100 Hz on a virtual rig over a
   pty: deadline error (sample time minus its deadline) p50/p99/max, sample period p50/p99, missed
   deadlines (a sample > 1 ms late).
3. Round trip: `Rig.command` at 100 Hz for 2000 samples: COMMAND sent -> its STATE received, p50/p99.
4. Soak (`--soak-seconds`, 0 to skip): the same deployment with `--corrupt` of the host's frames (one bit
   flipped, `CorruptingTransport`) and of the rig's replies (`--corrupt-tx`). Every STATE the host gets is
   checked: its echo_seq must be a COMMAND that went out intact and, while enabled, its applied command
   that COMMAND's value; a corrupted frame acted on would break one of them. Faults other than those
   injected (none are) are counted.
`--nice N` runs the rig and this process at that niceness (negative needs root); the figures say which.
`--soak-watchdog-ms` sets the soak's watchdog (default 50).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from furuta_gym.envs.furuta_real_v0 import FurutaRealEnv
from furuta_gym.policies import load_policy
from furuta_gym.rig import protocol as P
from furuta_gym.rig.client import Rig, fault_names
from furuta_gym.rig.pacing import sleep_until
from furuta_gym.rig.transport import CorruptingTransport, Transport, open_transport
from furuta_gym.rig.virtual import VirtualRig

PERIOD = 0.01


def pct(x, q):
    return float(np.percentile(np.asarray(x, dtype=float), q)) * 1e3


def baseline(seconds: float) -> dict:
    deadline, errors = time.perf_counter(), []
    for _ in range(int(seconds / PERIOD)):
        deadline += PERIOD
        errors.append(sleep_until(deadline))
    return {"error_p50_ms": pct(errors, 50), "error_p99_ms": pct(errors, 99), "error_max_ms": max(errors) * 1e3,
            "late_gt_1ms": int(np.sum(np.array(errors) > 1e-3))}


class Recorder(Transport):
    """Between the client and the link: records every host frame as intended (seq -> type, fields)."""

    def __init__(self, inner: Transport) -> None:
        self.inner, self.spec = inner, inner.spec
        self.sent: dict[int, tuple[int, dict]] = {}

    def write(self, data: bytes) -> None:
        f = P.decode(data)
        self.sent[f.seq] = (int(f.type), dict(f.fields))
        self.inner.write(data)

    def read(self, timeout: float) -> bytes:
        return self.inner.read(timeout)

    def close(self) -> None:
        self.inner.close()


def run_policy(spec: str, seconds: float, corrupt: float = 0.0, seed: int = 0, watchdog_ms: int = 50) -> dict:
    link: Transport = open_transport(spec)
    corrupted: set[int] = set()
    if corrupt:
        link = CorruptingTransport(link, corrupt, seed, on_corrupt=lambda d: corrupted.add(P.decode(d).seq))
    rec = Recorder(link)
    rig = Rig(rec, reply_timeout=0.005)
    states: list[tuple[int, int, int]] = []
    note = rig._note

    def keep(frame):  # every reply the host takes
        if frame.type == P.FrameType.STATE:
            states.append((frame["echo_seq"], frame["applied_mV"], frame["mode"]))
        note(frame)

    rig._note = keep
    env = FurutaRealEnv(rig, episode_seconds=min(seconds, 60.0), watchdog_ms=watchdog_ms)
    policy, _ = load_policy("shipped", env)
    import torch

    torch.set_num_threads(1)
    for _ in range(20):
        policy(np.zeros(6, np.float32))
    errors, t_samples, alpha, stops = [], [], [], []
    info: dict = {}
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:  # episodes until the time is up (a fault ends one; reset clears it)
        obs, _ = env.reset()
        policy.reset()
        while True:
            obs, _, term, trunc, info = env.step(policy(obs))
            errors.append(info["period_error"])
            t_samples.append(time.perf_counter())
            alpha.append(info["alpha"])
            if term or trunc or time.perf_counter() > end:
                break
        stops.append(info.get("stop_reason") or ("end" if trunc else "running" if not term else "terminated"))
        t_samples.append(np.nan)  # no period across a reset
    faults = sorted({name for f, _ in rig.faults_seen for name in fault_names(f)})
    env.close()
    periods = np.diff(np.array(t_samples))
    periods = periods[np.isfinite(periods)]
    out = {"steps": len(errors), "episodes": len(stops), "stops": stops,
           "error_p50_ms": pct(errors, 50), "error_p99_ms": pct(errors, 99), "error_max_ms": max(errors) * 1e3,
           "period_p50_ms": pct(periods, 50), "period_p99_ms": pct(periods, 99),
           "missed_deadlines": info["missed_deadlines"], "late_gt_1ms": int(np.sum(np.array(errors) > 1e-3)), "faults": faults, "counters": info["counters"],
           "upright_last_2s": bool(np.all(np.abs((np.array(alpha[-200:]) + np.pi) % (2 * np.pi) - np.pi) < 0.1))}
    if corrupt:
        commands = {s: f["command_mV"] for s, (t, f) in rec.sent.items() if t == P.FrameType.COMMAND}
        acted_on_corrupted = sum(1 for echo, _, _ in states if echo in corrupted)
        wrong_applied = sum(1 for echo, mV, mode in states if mode == P.Mode.ENABLED and echo in commands
                            and mV != max(-10000, min(10000, commands[echo])))
        out.update(corrupted_frames=len(corrupted), corrupted_commands=len(corrupted & set(commands)),
                   states_checked=len(states), acted_on_corrupted=acted_on_corrupted, wrong_applied=wrong_applied)
    return out


def round_trip(spec: str, n: int = 2000) -> dict:
    rig = Rig(spec, reply_timeout=0.05)
    rig.enable()
    rtt, deadline = [], time.perf_counter()
    for _ in range(n):
        deadline += PERIOD
        sleep_until(deadline, wait=rig.absorb)
        t = time.perf_counter()
        state = rig.command(0)
        if state is not None:
            rtt.append(state.host_time - t)
    rig.close()
    return {"n": len(rtt), "p50_ms": pct(rtt, 50), "p99_ms": pct(rtt, 99), "max_ms": max(rtt) * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--soak-seconds", type=float, default=600.0)
    ap.add_argument("--corrupt", type=float, default=0.01)
    ap.add_argument("--nice", type=int, default=0)
    ap.add_argument("--soak-watchdog-ms", type=int, default=50)
    args = ap.parse_args()
    if args.nice:
        os.nice(args.nice)
    load = os.getloadavg()
    print(f"# bench_rig: {os.cpu_count()} CPUs, load {load[0]:.1f} at start, nice {args.nice}")
    print("baseline (pacing only, 10 s):", baseline(10.0))
    with VirtualRig(nice=0) as vr:  # inherits this process's niceness
        print(f"host loop ({args.seconds:g} s, shipped policy, pty):", run_policy(vr.spec, args.seconds))
    with VirtualRig() as vr:
        print("round trip COMMAND -> STATE (pty):", round_trip(vr.spec))
    if args.soak_seconds > 0:
        with VirtualRig(corrupt_tx=args.corrupt, seed=1) as vr:
            print(f"soak ({args.soak_seconds:g} s, {args.corrupt:.0%} of frames corrupted both ways, watchdog "
                  f"{args.soak_watchdog_ms} ms):",
                  run_policy(vr.spec, args.soak_seconds, args.corrupt, seed=2, watchdog_ms=args.soak_watchdog_ms))
    print(f"load {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
