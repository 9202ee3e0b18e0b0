"""The reference firmware: its C unit tests under cc, and the C core driven through ctypes on a simulated clock."""

from __future__ import annotations

import math
import random
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from furuta_gym.rig import firmware as F
from furuta_gym.rig import protocol as P
from furuta_gym.rig.firmware import FirmwareBuildError, FirmwareConfig, FirmwareCore
from furuta_gym.sim.params import FurutaParams

FW = F.FIRMWARE_DIR
STRICT = ["-std=c11", "-Wall", "-Wextra", "-Werror", "-Wpedantic", "-Wconversion"]
TICK = 1000


def _cc(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([F.find_cc(), *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_c_unit_tests_build_warning_free_and_pass(tmp_path):
    assert tuple(STRICT) == F.CFLAGS[:6]
    run = F.run_c_tests(directory=tmp_path)  # FirmwareBuildError on any warning (-Werror)
    assert run.returncode == 0, run.stdout + run.stderr
    assert " 0 failures" in run.stdout and "fuzz: 5000 injections" in run.stdout


def test_c_unit_tests_pass_under_address_and_undefined_behaviour_sanitizers(tmp_path):
    probe = tmp_path / "probe.c"
    probe.write_text("int main(void) { return 0; }\n")
    flags = ("-fsanitize=address,undefined", "-fno-sanitize-recover=undefined", "-fno-omit-frame-pointer")
    if _cc([*flags, str(probe), "-o", str(tmp_path / "probe")], tmp_path).returncode != 0:
        pytest.skip("this cc cannot build with -fsanitize=address,undefined")
    run = F.run_c_tests(directory=tmp_path, extra_flags=flags)
    assert run.returncode == 0 and " 0 failures" in run.stdout, run.stdout + run.stderr


MUTANTS = [  # (what the core says, what a broken core says instead, the C test that must catch it)
    (
        "        } else if (since_cmd > 1000 * (int32_t)c->watchdog_ms) {\n            trip(c, FR_FAULT_WATCHDOG);",
        "        } else if (0) {\n            trip(c, FR_FAULT_WATCHDOG);",
        "check_watchdog",
    ),
    # on-board control
    (
        "            if (since_cmd > 1000 * (int32_t)c->supervision_ms)\n                trip(c, FR_FAULT_SUPERVISION);",
        "            if (0)\n                trip(c, FR_FAULT_SUPERVISION);",
        "test_supervision",
    ),
    ("    c->commanded_mV = clamp_command(c, mV);", "    c->commanded_mV = (int16_t)mV;", "test_run_controller_clamp"),
    ("        c->last_cmd_us = c->now_us; /* on board, any", "        (void)0; /* on board, any", "test_supervision"),
    ("    if (!accept_seq(c, f))\n        return;", "    (void)accept_seq(c, f);", "test_supervision"),
    ("        return FR_NACK_CTRL_TOO_BIG;", "        return 0;", "test_ctrl_check"),
    ("        return FR_NACK_CTRL_PERIOD;", "        return 0;", "test_ctrl_check"),
    ("        return FR_NACK_CTRL_RESOLUTION;", "        return 0;", "test_ctrl_check"),
    ("        return FR_NACK_CTRL_WEIGHTS;", "        return 0;", "test_ctrl_check"),
    ("            verdict = FR_NACK_CTRL_SELFTEST;", "            (void)0;", "test_ctrl_check"),
    ("    if (!c->ctrl_checked) {", "    if (0) {", "test_onboard_safety"),
    (
        "    if (c->mode != FR_MODE_ENABLED || c->probing) {\n        nack(c, FR_RUN_CONTROLLER",
        "    if (0) {\n        nack(c, FR_RUN_CONTROLLER",
        "test_run_controller",
    ),
    (
        "        if (c->source == FR_SOURCE_BOARD) {\n            c->echo_seq = f->seq;",
        "        if (0) {\n            c->echo_seq = f->seq;",
        "test_run_controller",
    ),
    ("    to_host(c);\n    c->faults |= bits;", "    c->faults |= bits;", "test_supervision"),
    (
        "        if (c->source == FR_SOURCE_BOARD) { /* the running controller's check stands */",
        "        if (0) { /* the running controller's check stands */",
        "test_run_controller",
    ),
    (
        "    to_host(c);\n    if (c->mode == FR_MODE_ENABLED) {",
        "    if (c->mode == FR_MODE_ENABLED) {",
        "test_onboard_safety",
    ),
    (
        "if (beyond_arm_limit(c) || stop_would_pass_limit(c))",
        "if (beyond_arm_limit(c) || (stop_would_pass_limit(c) && 0))",
        "test_quick_stop_at_the_limit",
    ),
    ("    if (speed <= c->cfg.stop_cps) {", "    if (speed <= c->cfg.stop_cps || 1) {", "test_quick_stop"),
    (
        "            trip(c, FR_FAULT_ENCODER);\n    }\n    c->have_raw = true;",
        "            (void)0;\n    }\n    c->have_raw = true;",
        "test_encoder_plausibility",
    ),
    (
        "            trip_frozen(c, now_us);\n        return;",
        "            if (0) trip_frozen(c, now_us);\n        return;",
        "test_encoder_plausibility",
    ),
    (
        "        c->frozen_cps = c->mean_cps;\n        trip_frozen(c, now_us);",
        "        c->frozen_cps = c->mean_cps;",
        "test_encoder_plausibility",
    ),
    ("        if (now_us - c->stop_t0_us >= c->open_loop_us) {", "        if (0) {", "test_encoder_plausibility"),
    ("        trip(c, FR_FAULT_POLARITY);", "        (void)0;", "test_polarity_check"),
    ("    if (needs_session(f->type) && !c->session) {", "    if (needs_session(f->type) && 0) {", "test_session"),
    ("        if (f->type == FR_DISABLE)\n            return true;", "", "test_replay"),
    ("    else if (beyond_arm_limit(c))\n        nack(c, FR_ZERO, FR_NACK_ARM_LIMIT);", "", "test_zero_and_homing"),
    ("    if (!c->homed) {", "    if (0) {", "test_zero_and_homing"),
    (
        "        if (c->mode == FR_MODE_ENABLED || c->mode == FR_MODE_STOPPING) {\n            nack(c, FR_SET_WATCHDOG",
        "        if (0) {\n            nack(c, FR_SET_WATCHDOG",
        "test_watchdog",
    ),
    # loading a controller over the wire (CTRL_LOAD_*)
    ("    if (fr_crc32(c->loader->buffer, c->load_total) != crc)", "    if (0)", "test_ctrl_load"),
    ("    if (n > c->loader->capacity) {", "    if (0) {", "test_ctrl_load"),
    ("    if (off <= c->load_received) {", "    if (1) {", "test_ctrl_load"),
    ("    if (!c->loading || c->load_received != c->load_total) {", "    if (!c->loading) {", "test_ctrl_load"),
    ("    else if (k->id.period_us != c->loader->period_us", "    else if (0", "test_ctrl_load"),
    (
        "    else if (k->id.theta_cpr != c->cfg.theta_cpr || k->id.alpha_cpr != c->cfg.alpha_cpr)",
        "    else if (0)",
        "test_ctrl_load",
    ),
    ("        verdict = err <= FR_CTRL_SELFTEST_TOL ?", "        verdict = 1 ?", "test_ctrl_load"),
    ("    c->ctrl = verdict == 0u ? k : NULL;", "    c->ctrl = k;", "test_ctrl_load"),
    (
        "    if (c->source == FR_SOURCE_BOARD) {\n        nack(c, type, FR_NACK_CTRL_RUNNING);",
        "    if (0) {\n        nack(c, type, FR_NACK_CTRL_RUNNING);",
        "test_ctrl_load_run",
    ),
    (
        "    if (c->mode == FR_MODE_ENABLED || c->mode == FR_MODE_STOPPING) {\n        nack(c, type, FR_NACK_NOT_WHILE",
        "    if (0) {\n        nack(c, type, FR_NACK_NOT_WHILE",
        "test_ctrl_load_run",
    ),
]


@pytest.mark.slow  # ~40 mutants, 1.4 s each: the full suite (.ci/run) runs them
@pytest.mark.parametrize("original, broken, caught_by", MUTANTS, ids=[m[2] + str(i) for i, m in enumerate(MUTANTS)])
def test_c_unit_tests_fail_when_the_core_is_broken(tmp_path, monkeypatch, original, broken, caught_by):
    """The C tests can fail: each safety check taken out of the core is caught by the test named."""
    copy = tmp_path / "firmware"
    shutil.copytree(FW, copy)
    src = copy / "core" / "fr_core.c"
    text = src.read_text()
    assert text.count(original) == 1, original
    src.write_text(text.replace(original, broken))
    monkeypatch.setattr(F, "FIRMWARE_DIR", copy)
    run = F.run_c_tests(directory=tmp_path)
    assert run.returncode == 1 and f": {caught_by}" in run.stderr, run.stderr[-2000:]


def test_teensy_sketch_exports_and_passes_a_host_syntax_check(tmp_path):
    """No Teensy toolchain here: the exported sketch is type-checked by c++ against declarations of the
    Teensyduino, QuadEncoder and Watchdog_t4 calls it makes (boards/teensy41/host_check), and its C core
    files are the package's."""
    assert F.sketch_config((F.SKETCH_DIR / "board_config.h").read_text()) == vars(FirmwareConfig())
    cfg = FirmwareConfig.from_params(FurutaParams.preset("qube-servo-2"), arm_limit_rad=2.0, watchdog_ms=20)
    out = F.export_sketch(tmp_path, cfg)
    assert (out / "furuta_rig.ino").exists() and (out / "fr_core.c").read_bytes() == (
        F.CORE_DIR / "fr_core.c"
    ).read_bytes()
    assert F.sketch_config((out / "board_config.h").read_text()) == vars(cfg)
    with pytest.raises(ValueError, match="already exists"):
        F.export_sketch(tmp_path)
    cxx = shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")
    if cxx is None:
        pytest.skip("no C++ compiler for the sketch's syntax check")
    mocks = FW / "boards" / "teensy41" / "host_check"
    for src, extra in (("board_teensy41.cpp", []), ("furuta_rig.ino", ["-include", "Arduino.h", "-x", "c++"])):
        r = subprocess.run(
            [
                cxx,
                "-std=c++17",
                "-fsyntax-only",
                "-Wall",
                "-Wextra",
                "-Werror",
                f"-I{mocks}",
                f"-I{out}",
                *extra,
                str(out / src),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 0 and not r.stderr, (src, r.stderr)
    for src in ("fr_frame.c", "fr_core.c", "fr_app.c"):  # the core also compiles as C++ (Arduino builds mix both)
        r = subprocess.run(
            [cxx, "-std=c++17", "-fsyntax-only", "-Wall", "-Wextra", "-Werror", "-x", "c++", str(out / src)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 0 and not r.stderr, (src, r.stderr)


def test_firmware_cli(tmp_path, capsys):
    from furuta_gym.cli import main

    assert main(["firmware", "build"]) == 0 and Path(capsys.readouterr().out.strip()).exists()
    assert main(["firmware", "sketch", str(tmp_path), "--params", "qube-servo-2", "--watchdog-ms", "30"]) == 0
    cfg = F.sketch_config((tmp_path / "furuta_rig" / "board_config.h").read_text())
    assert cfg == vars(FirmwareConfig.from_params(FurutaParams.preset("qube-servo-2"), watchdog_ms=30))
    assert main(["firmware", "sketch", str(tmp_path)]) == 2 and "already exists" in capsys.readouterr().err
    assert main(["firmware", "sketch", str(tmp_path / "x"), "--watchdog-ms", "2"]) == 2
    assert "watchdog_ms must be in 10..100" in capsys.readouterr().err


def test_core_compiles_under_stricter_warnings(tmp_path):
    extra = ["-Wconversion", "-Wshadow", "-Wcast-qual", "-Wstrict-prototypes", "-Wmissing-prototypes"]
    for src in ("core/fr_frame.c", "core/fr_core.c", "core/fr_app.c"):
        r = _cc([*STRICT, *extra, "-Icore", "-c", src, "-o", str(tmp_path / "x.o")], FW)
        assert r.returncode == 0 and not r.stderr, (src, r.stderr)


def test_vectors_header_is_generated_from_vectors_json():
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("gen_vectors", FW / "tests" / "gen_vectors.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert (FW / "tests" / "vectors.h").read_text() == gen.make_header(
        json.loads((FW / "tests" / "vectors.json").read_text())
    )


def test_build_is_cached_by_source_hash_and_missing_cc_is_a_clear_error(tmp_path, monkeypatch):
    a = F.build_core(directory=tmp_path)
    assert F.build_core(directory=tmp_path) == a and a.stat().st_size > 0
    copy = tmp_path / "core"
    shutil.copytree(F.CORE_DIR, copy)
    (copy / "fr_core.c").write_text((copy / "fr_core.c").read_text() + "\n/* changed */\n")
    monkeypatch.setattr(F, "CORE_DIR", copy)
    b = F.build_core(directory=tmp_path)
    assert b != a and b.exists()
    with pytest.raises(FirmwareBuildError, match="no C compiler 'no-such-cc-xyz'"):
        F.build_core(cc="no-such-cc-xyz", directory=tmp_path)
    (copy / "fr_core.c").write_text("this is not C;\n")
    with pytest.raises(FirmwareBuildError, match="C compiler failed"):
        F.build_core(directory=tmp_path)


def test_config_from_params_and_validation():
    cfg = FirmwareConfig.from_params(FurutaParams().replace(encoder_cpr=2048, V_cmd_max=5.0), arm_limit_rad=math.pi)
    assert (cfg.theta_cpr, cfg.alpha_cpr, cfg.cmd_limit_mV, cfg.arm_limit_counts) == (2048, 2048, 5000, 1024)
    for bad in [
        dict(theta_cpr=0),
        dict(cmd_limit_mV=40000),
        dict(arm_limit_counts=0),
        dict(watchdog_ms=2),
        dict(watchdog_ms=9),
        dict(watchdog_ms=101),
        dict(tick_us=20),
        dict(tick_us=6000, watchdog_ms=10),
        dict(watchdog_ms=50.0),
        dict(brake_mV=20000),
        dict(brake_decel=0),
        dict(stop_cps=0),
        dict(brake_lin_cps=100),
        dict(overspeed_cps=1000),
        dict(enc_check_mV=0),
        dict(probe_counts=0),
        dict(probe_ms=1),
    ]:
        with pytest.raises(ValueError, match="FirmwareConfig"):
            FirmwareConfig(**bad)
    with pytest.raises(ValueError, match="arm_limit_rad"):
        FirmwareConfig.from_params(FurutaParams(), arm_limit_rad=float("nan"))
    with pytest.raises(ValueError, match="overspeed_rad_s"):
        FirmwareConfig.from_params(FurutaParams(), overspeed_rad_s=0.0)
    assert FirmwareConfig.from_params(FurutaParams()) == FirmwareConfig()  # the defaults are the seed rig's
    with pytest.raises(ValueError, match="FirmwareConfig"):
        FirmwareCore().init({"theta_cpr": 1})


class Host:
    """A minimal host: encodes with one SEQ counter, decodes replies."""

    def __init__(self, core: FirmwareCore, seq: int = 0) -> None:
        self.core, self.seq, self.decoder = core, seq, P.Decoder(accept=P.RIG_TYPES, check_seq=True)

    def send(self, type_: P.FrameType, now_us: int, **fields: int) -> None:
        self.core.receive(P.encode(type_, self.seq, **fields), now_us)
        self.seq = (self.seq + 1) & 0xFFFF

    def replies(self) -> list[P.Frame]:
        return self.decoder.feed(self.core.transmit())


def _open(core: FirmwareCore, t: int = 0) -> tuple[Host, int]:
    """A session (HELLO) and homing (ZERO) on a fresh core; returns the host and the time of the last tick."""
    host = Host(core)
    host.send(P.FrameType.HELLO, t, protocol_version=P.PROTOCOL_VERSION)
    host.send(P.FrameType.ZERO, t + 10)
    core.tick(0, 0, t + TICK)
    hello, state = host.replies()
    assert hello.type == P.FrameType.HELLO_REPLY and hello["flags"] & P.Flag.SESSION and hello["next_seq"] == host.seq
    assert state["flags"] == P.Flag.SESSION | P.Flag.HOMED
    return host, t + TICK


def _pass_probe(core: FirmwareCore, host: Host, t: int) -> int:
    """ENABLE and the polarity check: the arm moves forwards 2 counts a tick, back, and stands still."""
    host.send(P.FrameType.ENABLE, t + 10)
    theta = 0
    while not core.flags & P.Flag.POLARITY_OK:
        t += TICK
        assert core.tick(theta, 0, t) == core.config.probe_mV
        theta += 2
        t += TICK
        core.tick(theta, 0, t)
    while theta > 0 or core.theta_cps:
        theta = max(0, theta - 2)
        host.send(P.FrameType.COMMAND, t + 10, command_mV=0)
        t += TICK
        assert core.tick(theta, 0, t) == 0
    host.replies()
    return t


def _enabled(cfg: FirmwareConfig | None = None, mV: int = 2000, watchdog_ms: int | None = None) -> tuple:
    """A core enabled (session, homed, polarity checked) and driving mV: (core, host, time of the last tick)."""
    core = FirmwareCore(cfg)
    host, t = _open(core)
    if watchdog_ms is not None:
        host.send(P.FrameType.SET_WATCHDOG, t + 10, timeout_ms=watchdog_ms)
        t += TICK
        core.tick(0, 0, t)
        (state,) = host.replies()
        assert state.type == P.FrameType.STATE and core.watchdog_ms == watchdog_ms
    t = _pass_probe(core, host, t)
    host.send(P.FrameType.COMMAND, t + 200, command_mV=mV)
    t += TICK
    assert core.tick(0, 0, t) == mV and core.mode == P.Mode.ENABLED and core.output_enabled
    host.replies()
    return core, host, t


@pytest.mark.parametrize("watchdog_ms", [50, 20])
def test_watchdog_zeroes_the_output_within_watchdog_plus_one_tick_and_latches(watchdog_ms):
    core, host, t = _enabled(watchdog_ms=None if watchdog_ms == 50 else watchdog_ms)
    rng = random.Random(3)
    for i in range(40):  # the host commands with jitter, then stops
        t_last = t + rng.randrange(100, 900)
        host.send(P.FrameType.COMMAND, t_last, command_mV=1000 + i)
        t += TICK
        assert core.tick(0, 6, t) == 1000 + i
    host.replies()
    outputs = []
    while t - t_last <= 1000 * watchdog_ms + 3 * TICK:
        t += TICK
        outputs.append((t - t_last, core.tick(0, 6, t)))
    zero_at = min(dt for dt, mV in outputs if mV == 0)
    assert 1000 * watchdog_ms < zero_at <= 1000 * watchdog_ms + TICK
    assert all(mV == 1039 for dt, mV in outputs if dt < zero_at) and all(mV == 0 for dt, mV in outputs if dt >= zero_at)
    assert core.mode == P.Mode.FAULT and core.faults == P.Fault.WATCHDOG and not core.output_enabled
    (fault,) = host.replies()
    assert fault.type == P.FrameType.FAULT and fault["faults"] == P.Fault.WATCHDOG and fault["t_us"] == t_last + zero_at
    host.send(P.FrameType.ENABLE, t + 10)  # refused until cleared
    host.send(P.FrameType.COMMAND, t + 20, command_mV=2000)
    t += TICK
    assert core.tick(0, 6, t) == 0
    nack, state = host.replies()
    assert (nack.type, nack["refused_type"], nack["reason"]) == (
        P.FrameType.NACK,
        P.FrameType.ENABLE,
        P.NackReason.FAULTED,
    )
    assert (state["mode"], state["faults"], state["applied_mV"]) == (P.Mode.FAULT, P.Fault.WATCHDOG, 0)
    host.send(P.FrameType.CLEAR_FAULT, t + 10)
    host.send(P.FrameType.ENABLE, t + 20)
    host.send(P.FrameType.COMMAND, t + 30, command_mV=2000)
    assert core.tick(0, 6, t + TICK) == 2000 and core.faults == 0


def test_arm_running_towards_its_limit_trips_on_the_stopping_distance_and_brakes_to_standstill():
    """The arm runs away at 3 counts a tick (2.8 rad/s): the limit trips at the first tick where the quick
    stop, started then, would end beyond it (not when the arm is already there); the output then brakes
    against the motion within +-brake_mV until standstill, then FAULT with the output off."""
    cfg = FirmwareConfig.from_params(FurutaParams())
    core, host, t = _enabled(cfg, mV=-2000)
    theta = 0
    while True:
        theta += 3
        host.send(P.FrameType.COMMAND, t + 100, command_mV=-2000)
        t += TICK
        out = core.tick(theta, 0, t)
        frames = host.replies()
        if core.mode != P.Mode.ENABLED:
            break
        assert out == -2000 and theta + core.stopping_counts(core.theta_cps) <= cfg.arm_limit_counts
    assert core.mode == P.Mode.STOPPING and core.faults == P.Fault.ARM_LIMIT and core.output_enabled
    assert theta < cfg.arm_limit_counts < theta + core.stopping_counts(core.theta_cps)
    assert frames[-2].type == P.FrameType.FAULT and frames[-2]["faults"] == P.Fault.ARM_LIMIT
    assert frames[-1]["mode"] == P.Mode.STOPPING and frames[-1]["applied_mV"] == out
    assert -cfg.brake_mV <= out < 0  # against the motion, bounded
    step, ticks = 3.0, 0
    pos = float(theta)
    while core.mode == P.Mode.STOPPING:  # the arm slows under the brake
        step = max(0.0, step - 0.02)
        pos += step
        t += TICK
        out = core.tick(int(pos), 0, t)
        ticks += 1
        assert out <= 0 and (core.mode == P.Mode.STOPPING or out == 0)
    assert core.mode == P.Mode.FAULT and core.faults == P.Fault.ARM_LIMIT and not core.output_enabled
    assert pos <= cfg.arm_limit_counts and 100 < ticks < cfg.stop_timeout_ms
    assert core.counters["quick_stops"] == 1


def _flush_like_the_core(d: P.Decoder, idle_us: int) -> None:
    if d.pending and idle_us > 2000:  # FR_RX_IDLE_US
        d.flush()


def test_core_fuzz_counts_drops_and_recovers_and_matches_the_python_decoder():
    """Thousands of seeded injections into an enabled core: random bytes, bogus headers, truncated frames, flipped bits
    (CRC, header or payload) and replayed SEQs carrying commands the host never meant (odd mV). None is
    applied, each is counted, the next good command is applied, and the core's counters equal the Python
    Decoder's on the same bytes."""
    rng = random.Random(1215)
    core, host, t = _enabled(mV=0)
    mirror = P.Decoder(accept=P.HOST_TYPES, check_seq=True)
    mirror.feed(P.encode(P.FrameType.COMMAND, host.seq - 1, command_mV=0))  # same last SEQ as the core
    mirror.counters = P.DecoderCounters()
    last_rx = t
    for i in range(3000):
        kind = i % 4
        bad_mV = 2 * rng.randrange(-2000, 2000) + 1
        if kind == 0:
            junk = rng.randbytes(rng.randrange(1, 120))
            if rng.random() < 0.5:  # a bogus header (LEN 0..63) from line noise
                junk = P.SYNC + bytes([rng.randrange(64)]) + junk
        elif kind == 3:
            junk = P.encode(P.FrameType.COMMAND, (host.seq - 1 - rng.randrange(0, 32768)) & 0xFFFF, command_mV=bad_mV)
        else:
            frame = bytearray(P.encode(P.FrameType.COMMAND, host.seq, command_mV=bad_mV))
            host.seq = (host.seq + 1) & 0xFFFF
            if kind == 1:
                n = rng.randrange(1, len(frame))
                while len(frame) - n <= 2 and P.SYNC.startswith(bytes(frame[n:])):
                    n -= 1  # cut bytes equal to the next SYNC would leave the frame whole
                junk = bytes(frame[:n])
            else:
                frame[rng.randrange(2, len(frame))] ^= 1 << rng.randrange(8)
                junk = bytes(frame)
        before = core.counters
        core.receive(junk, t)
        mirror.feed(junk)
        good_mV = 2 * rng.randrange(-2000, 2000)
        good = P.encode(P.FrameType.COMMAND, host.seq, command_mV=good_mV)
        host.seq = (host.seq + 1) & 0xFFFF
        core.receive(good, t + 100)
        mirror.feed(good)
        last_rx = t + 100
        for _ in range(10):
            t += TICK
            _flush_like_the_core(mirror, t - last_rx)
            out = core.tick(0, 0, t)
            assert out % 2 == 0, (i, kind, junk.hex())
            if out == good_mV:
                break
        assert core.applied_mV == good_mV, (i, kind, junk.hex())
        after = core.counters
        assert after["commands"] == before["commands"] + 1
        if kind == 3:
            assert after["stale_frames"] == before["stale_frames"] + 1
        else:
            assert sum(after[k] - before[k] for k in ("crc_errors", "bad_frames", "garbage_bytes")) > 0
        m = mirror.counters
        assert (after["crc_errors"], after["bad_frames"], after["garbage_bytes"], after["stale_frames"]) == (
            m.crc_errors,
            m.bad_frames,
            m.garbage_bytes,
            m.stale_frames,
        ), i
        host.replies()
    assert core.mode == P.Mode.ENABLED and core.counters["stale_frames"] == 750


def test_replayed_enable_after_disable_is_dropped_and_hello_reports_next_seq():
    core, host, t = _enabled()
    host.send(P.FrameType.DISABLE, t + 10)
    replay = P.encode(P.FrameType.ENABLE, host.seq - 1)  # same SEQ as the DISABLE
    core.receive(replay, t + 20)
    core.receive(P.encode(P.FrameType.ENABLE, 1), t + 30)  # the session's own old ENABLE
    t += TICK
    assert core.tick(0, 0, t) == 0 and core.mode == P.Mode.DISABLED
    assert len(host.replies()) == 1 and core.counters["stale_frames"] == 2
    core.receive(P.encode(P.FrameType.HELLO, 0, protocol_version=P.PROTOCOL_VERSION), t + 10)  # a reconnecting host
    t += TICK
    core.tick(0, 0, t)
    (hello,) = host.decoder.feed(core.transmit())
    assert hello["next_seq"] == host.seq


def test_zero_and_count_conventions_through_ctypes():
    core = FirmwareCore()
    host = Host(core)
    host.send(P.FrameType.HELLO, 0, protocol_version=P.PROTOCOL_VERSION)
    core.tick(100, -4096, TICK)
    host.replies()
    host.send(P.FrameType.ZERO, TICK + 10)
    core.tick(103, -4097, 2 * TICK)
    (state,) = host.replies()
    assert (state["theta_count"], state["alpha_count"]) == (0, 0) and state["flags"] & P.Flag.HOMED
    core.encoder_resync()  # a count far away (the test's hands), not a jump
    core.tick(2**31 + 5, -4097, 3 * TICK)  # the board's int32 counter wraps; so do the differences
    assert core.theta_count == F._wrap_i32(2**31 + 5 - 103) and core.faults == 0
    core.encoder_resync()
    core.receive(b"", 0)  # empty reads are fine
    core.tick(np.int64(0), np.int32(0), np.uint32(2 * TICK + 10))  # numpy integers are fine, floats are not
    for bad in [dict(theta_count=1.5), dict(alpha_count=float("nan")), dict(now_us=3.0)]:
        args = dict(theta_count=0, alpha_count=0, now_us=3 * TICK) | bad
        with pytest.raises(ValueError, match=f"{next(iter(bad))} must be a whole number"):
            core.tick(**args)
    with pytest.raises(ValueError, match="now_us must be a whole number"):
        core.receive(b"\x00", 1.0)
    core.receive(bytearray(P.encode(P.FrameType.POLL, host.seq)), 4 * TICK)
    core.tick(0, 0, 5 * TICK)
    assert len(host.replies()) == 1


def test_safety_invariants_under_random_host_sessions():
    """30000 ticks of a random host (every frame type, random values, gaps, replays, a SEQ falling behind,
    HELLOs of either version) and a random arm: after every tick the output is within the clamp and 0
    unless ENABLED or STOPPING; STOPPING brakes against the motion within +-brake_mV; ENABLED only in a
    session, homed, with the arm inside its limit and short of it by the stopping distance, below the
    overspeed, and (outside the polarity check) the last accepted COMMAND, ENABLE or the check's end at
    most watchdog_ms old; faults latched exactly in FAULT (or while a fault's quick stop runs); the
    enable line high exactly in ENABLED and STOPPING; every good non-stale frame answered."""
    rng = random.Random(99)
    cfg = FirmwareConfig.from_params(FurutaParams(), arm_limit_rad=0.8, watchdog_ms=20)
    core = FirmwareCore(cfg)
    host = Host(core)
    t, theta, speed, fed_at, replies = 0, 0, 0, None, 0
    mode_counts = {m: 0 for m in P.Mode}
    lim = cfg.arm_limit_counts
    for _ in range(30000):
        t += rng.choice([TICK, TICK, TICK, 3 * TICK, 17 * TICK])
        speed = max(-20, min(20, speed + rng.randrange(-3, 4)))  # counts per tick: up to 20 rad/s, sometimes more
        theta = max(-2 * lim, min(2 * lim, theta + speed))
        for _ in range(rng.choice([0, 1, 1, 1, 2, 3])):
            r, t_rx = rng.random(), t - rng.randrange(TICK)
            was, commands = core.mode, core.counters["commands"]
            if r < 0.50:
                host.send(P.FrameType.COMMAND, t_rx, command_mV=rng.randrange(-32768, 32768))
            elif r < 0.62:
                host.send(P.FrameType.ENABLE, t_rx)
            elif r < 0.68:
                host.send(P.FrameType.CLEAR_FAULT, t_rx)
            elif r < 0.71:
                host.send(P.FrameType.DISABLE, t_rx)
            elif r < 0.75:
                host.send(P.FrameType.SET_WATCHDOG, t_rx, timeout_ms=rng.randrange(0, 1200))
            elif r < 0.80:
                host.send(P.FrameType.ZERO, t_rx)
            elif r < 0.84:
                host.send(P.FrameType.POLL, t_rx)
            elif r < 0.88:
                host.send(P.FrameType.HELLO, t_rx, protocol_version=rng.choice([2, 2, 2, 1, 3]))
            elif r < 0.99:  # a replay of an old SEQ
                core.receive(P.encode(P.FrameType.ENABLE, (host.seq - 1 - rng.randrange(100)) & 0xFFFF), t_rx)
            else:  # the host's counter falls behind (stale until it passes the rig's again)
                host.seq = (host.seq - rng.randrange(1, 60)) & 0xFFFF
            if core.mode == P.Mode.ENABLED and (was != P.Mode.ENABLED or core.counters["commands"] > commands):
                fed_at = t_rx  # an ENABLE, or a COMMAND accepted while enabled, feeds the watchdog
        probing = bool(core.flags & P.Flag.PROBING)
        out = core.tick(theta, 0, t)
        if probing and not core.flags & P.Flag.PROBING:
            fed_at = t  # the polarity check ended: the watchdog starts
        got = host.decoder.feed(core.transmit())
        replies += sum(f.type != P.FrameType.FAULT for f in got)
        mode = P.Mode(core.mode)
        mode_counts[mode] += 1
        assert out == core.applied_mV and abs(out) <= cfg.cmd_limit_mV
        assert core.output_enabled == (mode in (P.Mode.ENABLED, P.Mode.STOPPING))
        assert out == 0 or mode in (P.Mode.ENABLED, P.Mode.STOPPING)
        assert (core.faults != 0) == (mode == P.Mode.FAULT) or mode == P.Mode.STOPPING
        if mode == P.Mode.STOPPING:
            assert abs(out) <= cfg.brake_mV and out * core.theta_cps <= 0
        if mode == P.Mode.ENABLED:
            flags = core.flags
            assert flags & P.Flag.SESSION and flags & P.Flag.HOMED
            assert abs(core.theta_count) <= lim and abs(core.theta_cps) <= cfg.overspeed_cps
            if abs(core.theta_cps) > cfg.stop_cps:
                direction = 1 if core.theta_cps > 0 else -1
                assert abs(core.theta_count + direction * core.stopping_counts(core.theta_cps)) <= lim
            if flags & P.Flag.PROBING:
                assert out == cfg.probe_mV
            else:
                assert t - fed_at <= 1000 * core.watchdog_ms
        assert all(f["faults"] and f["faults"] & ~0xFF == 0 for f in got if f.type == P.FrameType.FAULT)
    c = core.counters
    assert replies == c["rx_frames"] - c["stale_frames"] - c["tx_dropped"]
    assert c["stale_frames"] > 1000 and min(mode_counts.values()) > 200, (c, mode_counts)  # all paths visited
    assert c["quick_stops"] > 20 and c["crc_errors"] == c["bad_frames"] == c["garbage_bytes"] == 0


def _fuzz(tmp_path: Path, events: int, mask: str | None = None) -> tuple[int, dict]:
    import json

    exe = tmp_path / f"fuzz{mask or ''}"
    flags = ["-DFR_FUZZ_HOOK"] + ([f"-DFR_CRC_CHECK_MASK={mask}"] if mask else [])
    src = ["core/fr_frame.c", "core/fr_core.c", "tests/fuzz_core.c"]
    r = _cc([*STRICT, "-O2", *flags, "-Icore", "-Itests", *src, "-o", str(exe)], FW)
    assert r.returncode == 0, r.stderr
    done = subprocess.run([str(exe), str(events), "1"], capture_output=True, text=True, timeout=300)
    return done.returncode, json.loads(done.stdout)


def test_fuzz_harness_finds_no_unintended_frame_acted_on_and_has_the_power_to(tmp_path):
    """tests/fuzz_core.c, bounded (300k events: seconds): random and mutated frames (1..8 flipped bits,
    bursts, cuts, insertions, splices, noise); its oracle (the generator's ledger of the frames it meant)
    sees no other frame acted on with the CRC-32C, and the safety invariants hold after every tick. The
    same harness with only 8 of the CRC's bits compared finds unintended frames acted on, ENABLEs among
    them: it can. (The report's long runs: 0 in 50M events at 32 bits, 9 in 20M at 16 bits.)"""
    rc, out = _fuzz(tmp_path, 300_000)
    assert rc == 0 and out["unintended_acted"] == 0 and out["invariant_violations"] == 0, out
    assert out["mutated"] > 140_000 and out["crc_errors"] > 100_000 and out["quick_stops"] > 1000, out
    rc, weak = _fuzz(tmp_path, 300_000, "0xFFu")
    assert rc == 1 and weak["unintended_acted"] > 20 and weak["invariant_violations"] == 0, weak


def _ci(step: str) -> subprocess.CompletedProcess:
    done = subprocess.run(["bash", str(FW / "ci.sh"), step], capture_output=True, text=True, timeout=600)
    if done.returncode == 77:
        pytest.skip(next(line for line in done.stdout.splitlines() if line.startswith("SKIP:")))
    return done


def test_cross_build_for_the_teensy_cortex_m7_is_warning_free_and_small():
    """The core and the portable loop (fr_app.c) with arm-none-eabi-gcc -mcpu=cortex-m7 -mfpu=fpv5-d16
    -mfloat-abi=hard -Werror, and a linked image; arm-none-eabi-size's figures (skips without the
    toolchain: apt-get install gcc-arm-none-eabi)."""
    done = _ci("m7")
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    sizes = {
        line.split()[-1].rsplit("/", 1)[-1]: [int(x) for x in line.split()[:3]]
        for line in done.stdout.splitlines()
        if line.strip() and line.split()[0].isdigit()
    }
    code = sum(sizes[f][0] for f in ("fr_frame.o", "fr_core.o", "fr_app.o"))
    assert 0 < code < 16_384 and all(sizes[f][1] == sizes[f][2] == 0 for f in ("fr_frame.o", "fr_core.o")), sizes
    app = next(line for line in done.stdout.splitlines() if line.endswith(" app"))
    assert int(app.split()[1], 16) < 2048  # the loop's whole state (core, parser, tx buffers) in RAM [bytes]


@pytest.mark.slow
def test_unit_tests_and_fuzz_pass_on_arm_under_qemu():
    """The C unit tests and a fuzz run built with arm-linux-gnueabihf-gcc -static and run under qemu-arm:
    integer and float behaviour checked off x86 (skips without them: apt-get install
    gcc-arm-linux-gnueabihf qemu-user)."""
    done = _ci("qemu")
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert " 0 failures" in done.stdout and '"unintended_acted": 0' in done.stdout


def test_the_hosts_watchdog_bounds_are_the_firmwares():
    import re

    header = (F.CORE_DIR / "fr_core.h").read_text()
    defined = {m[0]: int(m[1]) for m in re.findall(r"#define (FR_WATCHDOG_M(?:IN|AX)_MS) (\d+)u", header)}
    assert defined == {"FR_WATCHDOG_MIN_MS": P.WATCHDOG_MIN_MS, "FR_WATCHDOG_MAX_MS": P.WATCHDOG_MAX_MS}
    assert P.WATCHDOG_MIN_MS <= P.WATCHDOG_MS <= P.WATCHDOG_MAX_MS
    assert FirmwareConfig().watchdog_ms == P.WATCHDOG_MS
