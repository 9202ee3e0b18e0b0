"""On-board control: the board runs an exported controller from its own tick (firmware/PROTOCOL.md,
"On-board control"), loaded over the wire (CTRL_LOAD_*, "Loading a controller") or linked. The firmware core
in process (CTRL_CHECK's and the load's verdicts, the loaded controller against the linked module on the same
counts), and the virtual rig over a pty in real time (the shipped policy loaded and run on board, host
silence, refused controllers).
"""

import csv
import subprocess
import sys

import numpy as np
import pytest
from rig_helpers import RT

from furuta_gym.rig import protocol as P
from furuta_gym.rig.client import ControllerRefused, Rig, RigError
from furuta_gym.rig.firmware import FirmwareConfig, FirmwareCore, controller_blob, controller_id
from furuta_gym.rig.transport import Transport
from furuta_gym.rig.virtual import VirtualRig


@pytest.fixture(scope="module")
def modules(tmp_path_factory):
    """The shipped policy exported to C, at the seed rig's 4096 counts/rev and at 2048, and the LQR."""
    from furuta_gym.rl.export_c import export_c

    root = tmp_path_factory.mktemp("onboard")
    export_c("shipped", root / "shipped")
    export_c("shipped", root / "shipped_2048", cpr=(2048, 2048))
    export_c("lqr", root / "lqr", env_id="Furuta-v0")
    return {name: str(root / name) for name in ("shipped", "shipped_2048", "lqr")}


def _verdict(core, ctrl_id):
    """CTRL_CHECK after a HELLO, one tick later: the CTRL_INFO's fields."""
    core.tick(0, 0, 0)
    core.receive(P.encode(P.FrameType.HELLO, 1, protocol_version=P.PROTOCOL_VERSION), 10)
    core.receive(P.encode(P.FrameType.CTRL_CHECK, 2, **ctrl_id), 20)
    core.tick(0, 0, core.config.tick_us)
    frames = P.Decoder(accept=P.RIG_TYPES).feed(core.transmit())
    assert [f.type for f in frames] == [P.FrameType.HELLO_REPLY, P.FrameType.CTRL_INFO]
    return frames[1].fields


@pytest.mark.slow
def test_ctrl_check_passes_the_linked_module_and_refuses_each_mismatch_by_name(modules):
    """(Slow: it exports the shipped policy twice and builds four firmware libraries.)"""
    want = controller_id(modules["shipped"])
    ok = _verdict(FirmwareCore(controller=modules["shipped"]), want)
    assert ok["verdict"] == 0 and ok["selftest_error"] <= 1e-5
    assert {k: ok[k] for k in want} == want
    cases = [
        (FirmwareCore(), want, "NO_CONTROLLER"),
        (FirmwareCore(controller=modules["shipped"], capacity_bytes=want["weights_bytes"] - 1), want, "CTRL_TOO_BIG"),
        (FirmwareCore(controller=modules["shipped"]), {**want, "weights_bytes": 10**6}, "CTRL_TOO_BIG"),
        (FirmwareCore(FirmwareConfig(tick_us=3000), controller=modules["shipped"]), want, "CTRL_PERIOD"),
        (FirmwareCore(controller=modules["shipped"]), {**want, "period_us": 20000}, "CTRL_PERIOD"),
        (FirmwareCore(controller=modules["shipped_2048"]), controller_id(modules["shipped_2048"]), "CTRL_RESOLUTION"),
        (FirmwareCore(controller=modules["shipped"]), {**want, "theta_cpr": 2048}, "CTRL_RESOLUTION"),
        (FirmwareCore(controller=modules["lqr"]), want, "CTRL_WEIGHTS"),
        (
            FirmwareCore(controller=modules["shipped"]),
            {**want, "weights_crc32": want["weights_crc32"] ^ 1},
            "CTRL_WEIGHTS",
        ),
    ]
    for core, ctrl_id, reason in cases:
        got = _verdict(core, ctrl_id)
        assert P.NackReason(got["verdict"]).name == reason, (ctrl_id, got)
    # RUN_CONTROLLER without a passing check is refused
    core = cases[-1][0]
    core.receive(P.encode(P.FrameType.RUN_CONTROLLER, 3, supervision_ms=200), 1100)
    core.tick(0, 0, 2000)
    (nack,) = P.Decoder(accept=P.RIG_TYPES).feed(core.transmit())
    assert nack.type == P.FrameType.NACK and nack["reason"] in (P.NackReason.CTRL_NOT_CHECKED, P.NackReason.NOT_ENABLED)
    assert core.source == 0


def _read_csv(path):
    with open(path) as fh:
        rows = [line for line in fh if not line.startswith("#")]
    reader = csv.DictReader(rows)
    data = list(reader)
    return reader.fieldnames, {k: np.array([float(r[k]) if r[k] else np.nan for r in data]) for k in reader.fieldnames}


@pytest.mark.slow
def test_shipped_policy_on_board_ends_upright_and_logs_the_boards_ticks(modules, tmp_path):
    """10 s in real time on a virtual rig with no controller linked: deploy loads the shipped policy's blob
    over the wire (CTRL_LOAD_*), and it holds the pendulum upright over the last 2 s,
    no fault, no missed deadline and no lost TELEMETRY in rig time; the log has the host loop's columns,
    one row per control tick on the board's 10 ms grid, its angles the firmware's counts of the plant's
    true angles at those ticks and its voltage what the output stage drove from that tick on."""
    from furuta_gym.deploy.deploy import EXTRA, deploy

    log, tr_path = tmp_path / "run.csv", tmp_path / "truth.csv"
    with VirtualRig(truth=str(tr_path), prefix=RT) as vr:
        s = deploy("shipped", vr.spec, 10.0, log, home=True, on_board=modules["shipped"])
        state = vr.state()
    assert s["stop_reason"] == "end of episode" and s["faults"] == [] and s["loop"] == "on board", s
    assert s["controller"] == "loaded", s
    assert s["final_upright_s"] >= 2.0 and s["missed_deadlines"] == 0 and s["lost_telemetry"] == 0, s
    assert state["mode"] == P.Mode.DISABLED and state["applied_mV"] == 0
    assert state["counters"]["ctrl_ticks"] == s["steps"] + 1 and state["counters"]["commands"] == 0
    columns, run = _read_csv(log)
    assert columns == ["t", "voltage", "theta", "alpha", *EXTRA]
    assert np.all(np.diff(run["t_rig_us"]) == 10_000) and len(run["t"]) == s["steps"] + 1
    _, tr = _read_csv(tr_path)
    idx = np.searchsorted(tr["t_us"], run["t_rig_us"])
    assert np.all(tr["t_us"][idx] == run["t_rig_us"])
    q = 2 * np.pi / 4096
    np.testing.assert_allclose(run["theta"], tr["theta_count"][idx] * q, atol=1e-12)
    np.testing.assert_allclose(run["alpha"], np.pi + tr["alpha_count"][idx] * q, atol=1e-12)
    np.testing.assert_allclose(run["voltage"] * 1000, tr["applied_mV"][idx], atol=1e-9)
    wrapped = (run["alpha"][run["t"] > run["t"][-1] - 2.0] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(wrapped)) < 0.1


@pytest.mark.slow
def test_host_silence_on_board_is_a_supervision_fault_and_the_observations_agree(modules):
    """The host pipeline's observation equals the board's at every tick; a host that stops for 3 x the
    100 ms supervision timeout leaves a rig faulted (supervision), output 0, the controller stopped."""
    from furuta_gym.envs.furuta_real_v0 import FurutaRealEnv

    with VirtualRig(controller=modules["shipped"], prefix=RT) as vr:
        env = FurutaRealEnv(vr.spec, "Furuta-v0", {"episode_seconds": 30.0}, home=True)
        try:
            env.check_controller(controller_id(modules["shipped"]))
            env.reset()
            ticks = env.run_on_board(supervision_ms=100)
            worst, n = 0.0, 0
            for obs, _, terminated, truncated, info in ticks:
                worst = max(worst, float(np.max(np.abs(obs - info["obs_board"]))))
                n += 1
                assert not (terminated or truncated), info
                if n == 150:  # 1.5 s in: the host goes silent (the generator sends nothing while suspended)
                    break
            assert worst <= 1e-6
            import time

            time.sleep(0.3)
            state = env.rig.poll(0.1)
            assert state is not None
            assert state.faults == P.Fault.SUPERVISION and state.applied_mV == 0, state
            assert state.mode in (P.Mode.FAULT, P.Mode.STOPPING) and not state.flags & P.Flag.ON_BOARD
            ticks.close()
        finally:
            env.close()
        assert vr.state()["faults"] == P.Fault.SUPERVISION


@pytest.mark.slow
def test_a_board_holding_another_controller_refuses_it_by_name(modules, tmp_path):
    """A controller that cannot be loaded (the LQR: linked only) against a board linking another one."""
    from furuta_gym.deploy.deploy import deploy

    with VirtualRig(controller=modules["shipped"], prefix=RT) as vr:
        with pytest.raises(ControllerRefused, match="CTRL_WEIGHTS") as err:
            deploy("lqr", vr.spec, 1.0, tmp_path / "run.csv", home=True, on_board=modules["lqr"])
        assert err.value.reason == "CTRL_WEIGHTS"
        # the command line: it exports the policy itself, and the refusal is one line naming it (exit 3)
        cmd = [sys.executable, "-m", "furuta_gym.cli", "deploy", "lqr", "--rig", vr.spec, "--seconds", "1"]
        done = subprocess.run(
            [*cmd, "--home", "--on-board", "--c-dir", str(tmp_path / "c")], capture_output=True, text=True, timeout=300
        )
        assert done.returncode == 3, done.stderr[-3000:]
        assert "CTRL_WEIGHTS" in done.stderr and "Traceback" not in done.stderr, done.stderr[-3000:]
        assert controller_id(tmp_path / "c") == controller_id(modules["lqr"])  # the export is deterministic
        with Rig(vr.spec) as rig:  # nothing moved
            assert rig.poll(0.1).mode == P.Mode.DISABLED
    # a board whose controller buffer is smaller than the weights: refused by name, with both sizes
    want = controller_id(modules["shipped"])
    cap = want["weights_bytes"] // 2
    with VirtualRig(controller=modules["shipped"], ctrl_capacity_bytes=cap, prefix=RT) as vr, Rig(vr.spec) as rig:
        with pytest.raises(ControllerRefused, match=f"exceed the board's controller buffer of {cap} bytes") as err:
            rig.check_controller(**want)
        assert err.value.reason == "CTRL_TOO_BIG"
        with pytest.raises(RigError, match=r"refused RUN_CONTROLLER \(NOT_ENABLED"):
            rig.run_controller(200)


def test_deploy_cli_checks_the_on_board_options():
    import argparse

    from furuta_gym.cli.deploy import add_parser, check

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    for argv, message in (
        (["deploy", "lqr", "--rig", "udp:127.0.0.1:1", "--host-loop", "--c-dir", "x"], "--c-dir is for on-board"),
        (["deploy", "lqr", "--rig", "udp:127.0.0.1:1", "--on-board", "--supervision-ms", "5"], "--supervision-ms"),
    ):
        with pytest.raises(ValueError, match=message):
            check(parser.parse_args(argv))
    with pytest.raises(SystemExit):  # one loop or the other
        parser.parse_args(["deploy", "lqr", "--rig", "udp:127.0.0.1:1", "--on-board", "--host-loop"])


def test_on_board_is_the_default_only_for_an_sb3_actor():
    from furuta_gym.cli.deploy import on_board_default

    assert on_board_default("shipped") is None
    assert "built-in controller" in on_board_default("lqr")
    assert "not an SB3 zip" in on_board_default("policy.onnx")


# ------------------------------------------------------------------------------------------- loading
class CoreLink(Transport):
    """An in-process rig: a FirmwareCore that runs one tick per read (lockstep), counts from `counts(k)`.
    tamper: a CTRL_LOAD_CHUNK offset whose first data byte is changed and the frame re-sealed (a corruption
    the frame check missed)."""

    def __init__(self, core, counts=lambda k: (0, 0), tamper=None):
        self.core, self.counts, self.tamper, self.k, self.t = core, counts, tamper, 0, 0
        self.dec = P.Decoder(accept=P.HOST_TYPES)

    def write(self, data):
        if self.tamper is not None:
            out = b""
            for f in self.dec.feed(data):
                if f.type == P.FrameType.CTRL_LOAD_CHUNK and f["offset"] == self.tamper:
                    d = bytearray(f["data"])
                    d[0] ^= 0x01
                    out += P.encode(f.type, f.seq, offset=f["offset"], data=bytes(d))
                else:
                    out += f.encode()
            data = out
        self.core.receive(data, self.t + 10)

    def read(self, timeout):
        self.k += 1
        self.t += self.core.config.tick_us
        self.core.tick(*self.counts(self.k), self.t)
        return self.core.transmit()

    def close(self):
        pass


@pytest.mark.slow
def test_a_blob_loads_over_the_wire_and_each_refusal_is_named(modules):
    """The shipped policy's blob loads (its CTRL_INFO names it, the board's self-test passes, CTRL_CHECK then
    passes); each refusal names its reason: too big for the buffer, another period, another resolution, a
    CRC mismatch, a failed self-test, a blob it cannot evaluate; a failed load leaves no controller."""
    blob, want = controller_blob(modules["shipped"])
    core = FirmwareCore()
    with Rig(CoreLink(core), reply_timeout=0.05) as rig:
        info = rig.load_controller(blob)
        assert info["verdict"] == 0 and info["selftest_error"] <= 1e-5, info
        assert {k: info[k] for k in want} == want and want["weights_bytes"] == len(blob)
        assert rig.check_controller(**want)["verdict"] == 0
        n_layers, normalize, n_self, dim = blob[60], blob[61], blob[62], blob[59]
        at = 248 + 8 * n_layers + 16 * dim * normalize + 4 * n_self * dim  # the first expected action
        bad_selftest = bytearray(blob)
        bad_selftest[at : at + 4] = (np.frombuffer(blob[at : at + 4], "<f4") + np.float32(1e-3)).tobytes()
        bad_format = b"XRC1" + blob[4:]
        for bad, reason in ((bytes(bad_selftest), "CTRL_SELFTEST"), (bad_format, "CTRL_FORMAT")):
            with pytest.raises(ControllerRefused) as err:
                rig.load_controller(bad)
            assert err.value.reason == reason, err.value
            with pytest.raises(ControllerRefused) as err:  # and the board holds no controller now
                rig.check_controller(**want)
            assert err.value.reason == "NO_CONTROLLER"
        assert rig.load_controller(blob)["verdict"] == 0  # loads again
    blob_2048, _ = controller_blob(modules["shipped_2048"])
    for core, data, tamper, reason, words in (
        (FirmwareCore(capacity_bytes=len(blob) - 1), blob, None, "CTRL_TOO_BIG", f"{len(blob)} bytes exceeds"),
        (FirmwareCore(ctrl_period_us=20_000), blob, None, "CTRL_PERIOD", "the board's 20000 us"),
        (FirmwareCore(), blob_2048, None, "CTRL_RESOLUTION", "the board's 4096/4096"),
        (FirmwareCore(), blob, 4000, "CTRL_CRC", "corrupted in transit"),
    ):
        with Rig(CoreLink(core, tamper=tamper), reply_timeout=0.05) as rig:
            with pytest.raises(ControllerRefused, match=words) as err:
                rig.load_controller(data)
            assert err.value.reason == reason


@pytest.mark.slow
def test_loads_are_refused_while_enabled_and_while_the_controller_runs(modules):
    blob, want = controller_blob(modules["shipped"])
    with VirtualRig(prefix=RT) as vr, Rig(vr.spec) as rig:
        rig.home()
        rig.check_polarity()
        assert rig.load_controller(blob)["verdict"] == 0
        rig.check_controller(**want)
        rig.enable()
        with pytest.raises(ControllerRefused, match="NOT_WHILE_ENABLED") as err:
            rig.load_controller(blob)
        assert err.value.reason == "NOT_WHILE_ENABLED"
        rig.run_controller(500)
        with pytest.raises(ControllerRefused) as err:
            rig.load_controller(blob)
        assert err.value.reason == "CTRL_RUNNING"
        assert rig.poll(0.1).flags & P.Flag.ON_BOARD  # still running, untouched
        assert rig.disable()


def _run_on_board(core, k_ticks, counts, blob=None, ctrl_id=None):
    """In lockstep: HELLO, ZERO, (load blob), CTRL_CHECK, ENABLE through the polarity check (the arm moves
    forwards 2 counts a tick while probed), RUN_CONTROLLER, then k_ticks ticks at counts(k) with a POLL
    every 20 ticks; the TELEMETRY frames."""
    link = CoreLink(core)
    rig = Rig(link, reply_timeout=0.05)
    rig.home()
    if blob is not None:
        assert rig.load_controller(blob)["verdict"] == 0
    assert rig.check_controller(**ctrl_id)["verdict"] == 0
    theta = [0]

    def probing(k):
        theta[0] += 2 if core.flags & P.Flag.PROBING else 0
        return theta[0], 0

    link.counts = probing
    rig.enable()
    while core.flags & P.Flag.PROBING:
        link.read(0)
    base, k0 = theta[0], link.k
    link.counts = lambda k: (base + counts(k - k0)[0], counts(k - k0)[1])
    rig.run_controller(200)
    rig.take_telemetry()
    out = []
    for k in range(k_ticks):
        if k % 20 == 0:
            rig.heartbeat()
        rig.absorb(0)
        out += [f for f, _ in rig.take_telemetry()]
    return out


@pytest.mark.slow
def test_the_loaded_controller_runs_as_the_linked_module_on_the_same_counts(modules):
    """Two firmware cores, one with the shipped module linked, one with its blob loaded over the wire, fed the
    same counts (a swinging pendulum, a swinging arm) for 3 s: every control tick's command and
    observation are equal, bit for bit."""
    blob, loaded_id = controller_blob(modules["shipped"])

    def counts(k):
        t = k * 1e-3
        return int(round(300 * np.sin(2 * np.pi * 1.0 * t))), int(round(1400 * np.sin(2 * np.pi * 0.9 * t)))

    linked = _run_on_board(
        FirmwareCore(controller=modules["shipped"]), 3000, counts, None, controller_id(modules["shipped"])
    )
    loaded = _run_on_board(FirmwareCore(), 3000, counts, blob, loaded_id)
    assert len(linked) == len(loaded) >= 290
    keys = ["theta_count", "alpha_count", "applied_mV", "mode", "faults", "ctrl_tick"] + [f"obs{i}" for i in range(6)]
    for a, b in zip(linked, loaded):
        assert {k: a[k] for k in keys} == {k: b[k] for k in keys}
        assert a["t_us"] - linked[0]["t_us"] == b["t_us"] - loaded[0]["t_us"]  # the load took longer: its own start
    assert len({f["applied_mV"] for f in loaded}) > 50  # the controller did drive (not a constant command)


class OldFirmwareLink(CoreLink):
    """An in-process core in real time (a tick per millisecond) that says it is firmware 1.0 in its HELLO_REPLY
    (no on-board control), with an arm that turns with the output (so its polarity check passes)."""

    def __init__(self, core):
        super().__init__(core)
        self.theta = 0.0
        self.counts = lambda k: (int(self.theta), 0)
        self.out_dec = P.Decoder(accept=P.RIG_TYPES)

    def read(self, timeout):
        import time

        time.sleep(min(timeout, 0.001))  # in real time: a tick per millisecond since the last read
        now = time.perf_counter()
        last = getattr(self, "last", now - 0.001)
        data = b""
        for _ in range(max(1, min(200, int((now - last) * 1000)))):
            data += super().read(0)
            self.theta += self.core.applied_mV / 2500
        self.last = now
        out = b""
        for f in self.out_dec.feed(data):
            fields = {**f.fields, "firmware_version": 0x0100} if f.type == P.FrameType.HELLO_REPLY else f.fields
            out += P.encode(f.type, f.seq, **fields)
        return out


@pytest.mark.slow
def test_firmware_without_on_board_control_falls_back_to_the_host_loop_with_a_note(modules, capsys):
    from furuta_gym.deploy.deploy import deploy

    link = OldFirmwareLink(FirmwareCore())
    s = deploy("shipped", link, 0.2, None, home=True, on_board=modules["shipped"], on_board_fallback=True)
    err = capsys.readouterr().err
    assert "note: firmware 1.0 has no on-board control (needs 2.0): running the host loop" in err, err
    assert s["loop"] == "host" and s["steps"] >= 5, s
    assert link.core.counters["commands"] >= 5 and link.core.counters["ctrl_ticks"] == 0


@pytest.mark.slow
def test_deploy_runs_an_sb3_policy_on_board_by_default_and_on_the_host_when_told(tmp_path):
    """The command line with no loop flag loads the shipped policy into the board and runs it there;
    --host-loop runs it on the host (COMMANDs, no control ticks)."""
    cmd = [sys.executable, "-m", "furuta_gym.cli", "deploy", "shipped", "--seconds", "1", "--home"]
    with VirtualRig(prefix=RT) as vr:
        done = subprocess.run([*cmd, "--rig", vr.spec], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-3000:]
        assert "on board (controller loaded)" in done.stdout and done.stderr == "", (done.stdout, done.stderr)
        ticks = vr.state()["counters"]["ctrl_ticks"]
        assert ticks >= 100 and vr.state()["counters"]["commands"] == 0
        done = subprocess.run([*cmd, "--rig", vr.spec, "--host-loop"], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-3000:]
        assert "on board" not in done.stdout
        assert vr.state()["counters"]["ctrl_ticks"] == ticks and vr.state()["counters"]["commands"] >= 50
