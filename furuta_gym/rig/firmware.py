"""The reference firmware's portable C core, built with the host C compiler and driven through ctypes.

`build_core()` compiles firmware/core/*.c (shipped inside the package) into a shared library cached
under a directory keyed by a hash of the sources, the compiler and the flags, so it is built once per
change. `FirmwareCore` wraps one `fr_core` instance: the same code the board runs, with the board's
microsecond clock replaced by the `now_us` arguments, which makes it testable on a simulated clock and
usable as the brain of a virtual rig.

    core = FirmwareCore(FirmwareConfig.from_params(FurutaParams()))
    core.receive(protocol.encode(FrameType.HELLO, 0, protocol_version=1), now_us=0)
    applied_mV = core.tick(theta_count, alpha_count, now_us=1000)
    replies = core.transmit()
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import math
import operator
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from furuta_gym.sim.params import FurutaParams

from . import protocol as P

FIRMWARE_DIR = Path(__file__).resolve().parent.parent / "firmware"
CORE_DIR = FIRMWARE_DIR / "core"
CORE_SOURCES = ("fr_frame.c", "fr_core.c")
CORE_HEADERS = ("fr_frame.h", "fr_core.h")
CFLAGS = ("-std=c11", "-Wall", "-Wextra", "-Werror", "-Wpedantic", "-Wconversion", "-O2", "-fPIC")
C_TEST_SOURCES = (
    "core/fr_frame.c",
    "core/fr_core.c",
    "core/fr_app.c",
    "controller/fr_mlp.c",
    "controller/fr_ctrl.c",
    "boards/host_stub/board_stub.c",
    "tests/test_core.c",
)
SKETCH_DIR = FIRMWARE_DIR / "boards" / "teensy41" / "furuta_rig"
SKETCH_CORE = ("fr_frame.h", "fr_frame.c", "fr_core.h", "fr_core.c", "fr_board.h", "fr_app.h", "fr_app.c")
#: The controller loader and its runtime, copied into the sketch beside the core (firmware/controller/).
SKETCH_CONTROLLER = ("fr_mlp.h", "fr_mlp.c", "fr_ctrl.h", "fr_ctrl.c")
ARM_LIMIT_RAD = 1.25 * math.pi  # default soft limit: beyond the tasks' theta_limit (pi), inside a cable's reach
OVERSPEED_RAD_S = 20.0  # default arm overspeed limit [rad/s]
STOP_RAD_S = 0.5  # the quick stop's standstill [rad/s]
BRAKE_LIN_RAD_S = 2.0  # below this the quick stop brakes in proportion to the speed [rad/s]
BRAKE_SAFETY = 0.7  # the deceleration the firmware counts on, as a fraction of the model's worst case
ALPHA_MAX_RAD_S = 100.0  # a pendulum count step beyond this speed is implausible [rad/s]
ENC_CHECK_FRACTION = 0.3  # |output| >= this x the clamp, theta still for enc_frozen_ms: ENCODER fault
PROBE_FRACTION = 0.25  # the polarity check's command, x the clamp
PROBE_RAD = 0.026  # the polarity check's travel [rad] (1.5 deg)


class FirmwareBuildError(RuntimeError):
    """The C core could not be compiled (no compiler, or the compiler failed)."""


def find_cc(cc: str | None = None) -> str:
    """The C compiler: `cc`, else $CC, else `cc` on PATH; FirmwareBuildError if there is none."""
    name = cc or os.environ.get("CC") or "cc"
    path = shutil.which(name)
    if path is None:
        raise FirmwareBuildError(
            f"no C compiler {name!r} found on PATH: the rig's firmware core is C and is compiled at run time; "
            "install one (e.g. `apt install gcc`, Xcode command line tools) or set CC"
        )
    return path


def cache_dir() -> Path:
    """Where built libraries go: $FURUTA_GYM_CACHE, else $XDG_CACHE_HOME/furuta-gym, else ~/.cache/furuta-gym."""
    if os.environ.get("FURUTA_GYM_CACHE"):
        return Path(os.environ["FURUTA_GYM_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "furuta-gym"


@functools.lru_cache(maxsize=None)
def _compiler_id(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


def _run_cc(cmd: list[str], cwd: Path | None = None) -> None:
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=cwd)
    except (OSError, subprocess.SubprocessError) as exc:
        raise FirmwareBuildError(f"could not run the C compiler ({' '.join(cmd)}): {exc}") from exc
    if done.returncode != 0:
        raise FirmwareBuildError(f"C compiler failed ({' '.join(cmd)}):\n{done.stdout}{done.stderr}")


CONTROLLER_DIR = FIRMWARE_DIR / "controller"
ONBOARD_SOURCES = ("fr_onboard.c", "fr_onboard.h")
#: The loader of controllers sent over the wire (CTRL_LOAD_*) and the runtime it evaluates them with.
LOADER_SOURCES = ("fr_mlp.c", "fr_mlp.h", "fr_ctrl.c", "fr_ctrl.h")
#: The control period a board runs a loaded controller at unless told [us] (the envs' 100 Hz).
ONBOARD_PERIOD_US = 10_000
#: The board's controller buffer [bytes] unless told: a Teensy 4.1 keeps a linked module's weights in its
#: 8 MB flash; 512 kB is the budget the firmware grants one linked controller (the shipped actor takes ~70 kB).
#: A loaded controller's buffer is RAM: at most fr_mlp.c's FR_MLP_BUFFER_BYTES (128 kB).
ONBOARD_CAPACITY_BYTES = 512 * 1024


def module_prefix(module_dir: str | Path) -> str:
    """The C prefix of an exported controller module (its manifest.json); ValueError if it is not one."""
    import json

    manifest = Path(module_dir) / "manifest.json"
    if not manifest.is_file():
        raise ValueError(f"{module_dir} is not an exported controller module (no manifest.json): run export --c")
    prefix = json.loads(manifest.read_text()).get("prefix")
    if not isinstance(prefix, str) or not re.fullmatch(r"[a-z_][a-z0-9_]{0,30}", prefix):
        raise ValueError(f"{manifest} names no valid C prefix: {prefix!r}")
    return prefix


def controller_id(module_dir: str | Path) -> dict[str, int]:
    """The CTRL_CHECK identity of an exported module (its manifest.json): period_us, theta_cpr, alpha_cpr,
    weights_bytes, weights_crc32."""
    import json

    module_prefix(module_dir)
    m = json.loads((Path(module_dir) / "manifest.json").read_text())
    return {
        "period_us": int(round(float(m["period_s"]) * 1e6)),
        "theta_cpr": int(m["cpr"][0]),
        "alpha_cpr": int(m["cpr"][1]),
        "weights_bytes": int(m["weights_bytes"]),
        "weights_crc32": int(m["weights_crc32"], 16),
    }


def controller_blob(module_dir: str | Path) -> tuple[bytes, dict[str, int]] | None:
    """The controller blob an exported module's directory holds for loading over the wire (CTRL_LOAD_*) and its
    CTRL_CHECK identity (as `controller_id`, with the blob's size and CRC-32), or None (a built-in controller:
    only linked). ValueError if the blob on disk is not the one its manifest names."""
    import json
    import zlib

    ctrl = controller_id(module_dir)
    info = json.loads((Path(module_dir) / "manifest.json").read_text()).get("blob")
    if info is None:
        return None
    blob = (Path(module_dir) / info["file"]).read_bytes()
    crc = zlib.crc32(blob) & 0xFFFFFFFF
    if len(blob) != int(info["bytes"]) or crc != int(info["crc32"], 16):
        raise ValueError(f"{module_dir}/{info['file']}: {len(blob)} bytes CRC-32 {crc:#010x}, the manifest says {info}")
    return blob, {**ctrl, "weights_bytes": len(blob), "weights_crc32": crc}


def onboard_defines(prefix: str) -> list[str]:
    """The -D flags that make controller/fr_onboard.c link the exported module `prefix`."""
    P_ = prefix.upper()
    keys = (
        "PERIOD_US",
        "THETA_CPR",
        "ALPHA_CPR",
        "WEIGHTS_BYTES",
        "WEIGHTS_CRC32",
        "THETA_ZERO",
        "ALPHA_ZERO",
        "OBS_DIM",
    )
    return [f'-DFR_ONBOARD_HEADER="{prefix}.h"', f"-DFR_ONBOARD_PREFIX_CONTROLLER={prefix}_controller"] + [
        f"-DFR_ONBOARD_{k}={P_}_{k}" for k in keys
    ]


def build_core(
    cc: str | None = None, directory: str | Path | None = None, controller: str | Path | None = None
) -> Path:
    """Compile the core into a shared library (cached by content hash); returns its path. controller: an
    exported module's directory (`export --c`) to link as the on-board controller (controller/fr_onboard.c)."""
    cc_path = find_cc(cc)
    digest = hashlib.sha256()
    for name in CORE_HEADERS + CORE_SOURCES:
        digest.update(name.encode() + b"\0" + (CORE_DIR / name).read_bytes() + b"\0")
    # the loader of controllers sent over the wire and its runtime, always (firmware/controller/fr_mlp.c)
    for name in LOADER_SOURCES:
        digest.update(name.encode() + b"\0" + (CONTROLLER_DIR / name).read_bytes() + b"\0")
    extra: list[str] = [
        "-ffp-contract=off",
        "-DFR_MLP_POSIX_CLOCK",
        f"-I{CONTROLLER_DIR}",
        f"-I{CORE_DIR}",
        str(CONTROLLER_DIR / "fr_mlp.c"),
    ]
    if controller is not None:
        mdir = Path(controller).resolve()
        prefix = module_prefix(mdir)
        for f in sorted(mdir.glob("*.[ch]")):
            digest.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
        for name in ONBOARD_SOURCES:
            digest.update(name.encode() + b"\0" + (CONTROLLER_DIR / name).read_bytes() + b"\0")
        extra += [
            "-DFR_ONBOARD_POSIX_CLOCK",
            *onboard_defines(prefix),
            f"-I{mdir}",
            str(mdir / f"{prefix}.c"),
            str(mdir / "fr_ctrl.c"),
            str(CONTROLLER_DIR / "fr_onboard.c"),
        ]
    else:
        extra.append(str(CONTROLLER_DIR / "fr_ctrl.c"))
    digest.update(" ".join(extra).encode())
    digest.update(" ".join(CFLAGS).encode() + cc_path.encode() + _compiler_id(cc_path).encode() + sys.platform.encode())
    suffix = ".dll" if sys.platform == "win32" else ".dylib" if sys.platform == "darwin" else ".so"
    out_dir = Path(directory) if directory is not None else cache_dir()
    target = out_dir / f"fr_core-{digest.hexdigest()[:16]}{suffix}"
    if target.exists():
        return target
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=suffix, dir=out_dir)  # build aside, then rename: safe against races
    os.close(fd)
    try:
        cmd = [cc_path, *CFLAGS, "-shared", "-o", tmp, *(str(CORE_DIR / s) for s in CORE_SOURCES), *extra]
        _run_cc(cmd + ["-lm"])
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def run_c_tests(
    cc: str | None = None, directory: str | Path | None = None, extra_flags: tuple[str, ...] = ()
) -> subprocess.CompletedProcess:
    """Compile the core's C unit tests (core + host stub board, -std=c11 -Wall -Wextra -Werror -Wpedantic
    -Wconversion, plus `extra_flags`) and run them; returns the finished test process (returncode 0: all passed).
    FirmwareBuildError if they do not compile."""
    cc_path = find_cc(cc)
    with tempfile.TemporaryDirectory(dir=directory) as tmp:
        exe = str(Path(tmp) / "test_core")
        _run_cc(
            [
                cc_path,
                *CFLAGS[:6],
                *extra_flags,
                "-O1",
                "-Icore",
                "-Iboards/host_stub",
                "-Itests",
                "-Icontroller",
                "-ffp-contract=off",
                *(str(FIRMWARE_DIR / s) for s in C_TEST_SOURCES),
                "-lm",
                "-o",
                exe,
            ],
            cwd=FIRMWARE_DIR,
        )
        return subprocess.run([exe], capture_output=True, text=True, timeout=120)


def sketch_config(text: str) -> dict[str, int]:
    """The FirmwareConfig fields a board_config.h sets with its `#define CFG_<FIELD> <value>` lines."""
    found = {m.group(1).lower(): int(m.group(2)) for m in re.finditer(r"^#define CFG_(\w+) (-?\d+)u?\b", text, re.M)}
    return {f.name: found[f.name.lower()] for f in fields(FirmwareConfig) if f.name.lower() in found}


def export_sketch(dest: str | Path, config: "FirmwareConfig | None" = None) -> Path:
    """Write a ready-to-build Arduino/Teensyduino sketch folder `dest/furuta_rig` (the Teensy 4.1 sketch,
    its board layer and the portable core side by side), with board_config.h's CFG_* constants set from
    `config` (default: `FirmwareConfig.from_params(FurutaParams())`); returns it. ValueError if it exists."""
    config = config if config is not None else FirmwareConfig.from_params(FurutaParams())
    if not isinstance(config, FirmwareConfig):
        raise ValueError(f"config must be a FirmwareConfig, got {type(config).__name__}")
    out = Path(dest) / SKETCH_DIR.name
    if out.exists():
        raise ValueError(f"{out} already exists; remove it or pick another destination")
    out.mkdir(parents=True)
    for f in sorted(SKETCH_DIR.iterdir()):
        shutil.copy2(f, out / f.name)
    for name in SKETCH_CORE:
        shutil.copy2(CORE_DIR / name, out / name)
    for name in SKETCH_CONTROLLER:
        shutil.copy2(FIRMWARE_DIR / "controller" / name, out / name)
    header = out / "board_config.h"
    text = header.read_text()
    for fld in fields(config):
        text, n = re.subn(
            rf"^(#define CFG_{fld.name.upper()} )-?\d+(u?)\b",
            rf"\g<1>{getattr(config, fld.name)}\g<2>",
            text,
            flags=re.M,
        )
        if n != 1:
            raise FirmwareBuildError(f"board_config.h has no single CFG_{fld.name.upper()} line")
    header.write_text(text)
    return out


_CONFIG_TYPES = (
    ("theta_cpr", ctypes.c_uint32),
    ("alpha_cpr", ctypes.c_uint32),
    ("cmd_limit_mV", ctypes.c_int16),
    ("arm_limit_counts", ctypes.c_int32),
    ("watchdog_ms", ctypes.c_uint16),
    ("tick_us", ctypes.c_uint16),
    ("brake_mV", ctypes.c_int16),
    ("brake_decel", ctypes.c_int32),
    ("brake_lin_cps", ctypes.c_int32),
    ("stop_cps", ctypes.c_int32),
    ("stop_timeout_ms", ctypes.c_uint16),
    ("overspeed_cps", ctypes.c_int32),
    ("alpha_max_cps", ctypes.c_int32),
    ("enc_check_mV", ctypes.c_int16),
    ("enc_frozen_ms", ctypes.c_uint16),
    ("probe_mV", ctypes.c_int16),
    ("probe_counts", ctypes.c_uint16),
    ("probe_ms", ctypes.c_uint16),
)


class _Config(ctypes.Structure):
    _fields_ = list(_CONFIG_TYPES)


COUNTER_NAMES = (
    "rx_frames",
    "crc_errors",
    "bad_frames",
    "stale_frames",
    "garbage_bytes",
    "commands",
    "clamped",
    "nacks",
    "tx_dropped",
    "ticks",
    "v1_hellos",
    "quick_stops",
    "ctrl_ticks",
    "ctrl_overruns",
)


class _Counters(ctypes.Structure):
    _fields_ = [(name, ctypes.c_uint32) for name in COUNTER_NAMES]


class _Loader(ctypes.Structure):  # fr_core.h fr_loader
    _fields_ = [
        ("buffer", ctypes.c_void_p),
        ("capacity", ctypes.c_uint32),
        ("period_us", ctypes.c_uint32),
        ("install", ctypes.c_void_p),
    ]


_LIBS: dict[Path, ctypes.CDLL] = {}


def load_core(cc: str | None = None, controller: str | Path | None = None) -> ctypes.CDLL:
    """The built core library (with `controller` linked, if given) with its function signatures declared
    (loaded once per process)."""
    path = build_core(cc, controller=controller)
    if path in _LIBS:
        return _LIBS[path]
    lib = ctypes.CDLL(str(path))
    p, u8p, sz = ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint8), ctypes.c_size_t
    signatures = {
        "fr_core_size": ([], sz),
        "fr_config_size": ([], sz),
        "fr_counters_size": ([], sz),
        "fr_init": ([p, ctypes.POINTER(_Config)], ctypes.c_int),
        "fr_receive": ([p, u8p, sz, ctypes.c_uint32], None),
        "fr_tick": ([p, ctypes.c_int32, ctypes.c_int32, ctypes.c_uint32], ctypes.c_int16),
        "fr_transmit": ([p, u8p, sz], sz),
        "fr_mode": ([p], ctypes.c_uint8),
        "fr_faults": ([p], ctypes.c_uint8),
        "fr_flags": ([p], ctypes.c_uint8),
        "fr_theta_cps": ([p], ctypes.c_int32),
        "fr_stopping_counts": ([p, ctypes.c_int32], ctypes.c_int64),
        "fr_encoder_resync": ([p], None),
        "fr_applied_mV": ([p], ctypes.c_int16),
        "fr_commanded_mV": ([p], ctypes.c_int16),
        "fr_watchdog_ms": ([p], ctypes.c_uint16),
        "fr_output_enabled": ([p], ctypes.c_bool),
        "fr_theta_count": ([p], ctypes.c_int32),
        "fr_alpha_count": ([p], ctypes.c_int32),
        "fr_get_counters": ([p, ctypes.POINTER(_Counters)], None),
        "fr_source": ([p], ctypes.c_uint8),
        "fr_mlp_posix_loader": ([ctypes.c_uint32, ctypes.c_uint32], p),
        "fr_set_loader": ([p, p], None),
        "fr_mlp_parse": ([u8p, ctypes.c_uint32], ctypes.c_int),
        "fr_mlp_action": ([ctypes.POINTER(ctypes.c_float)], ctypes.c_float),
    }
    if controller is not None:
        signatures["fr_onboard_link"] = ([p, ctypes.c_uint32], None)
    for name, (args, res) in signatures.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    if lib.fr_config_size() != ctypes.sizeof(_Config) or lib.fr_counters_size() != ctypes.sizeof(_Counters):
        raise FirmwareBuildError("fr_config/fr_counters layout differs between the C core and the ctypes wrapper")
    _LIBS[path] = lib
    return lib


_INIT_ERRORS = {
    1: "theta_cpr and alpha_cpr must be > 0",
    2: "cmd_limit_mV must be in 1..32767",
    3: "arm_limit_counts must be > 0",
    4: "watchdog_ms must be in 10..100 and at least two ticks",
    5: "tick_us must be in 50..10000",
    6: "brake_mV must be in 1..cmd_limit_mV, brake_decel > 0 and stop_timeout_ms at least two ticks",
    7: "speeds must be 0 < stop_cps < brake_lin_cps < overspeed_cps and alpha_max_cps > 0",
    8: "enc_check_mV must be in 1..cmd_limit_mV and enc_frozen_ms at least two ticks",
    9: "probe_mV must be in 1..cmd_limit_mV, probe_counts >= 1 and probe_ms at least two ticks",
}


def _brake_decel_rad_s2(params: FurutaParams, brake_V: float, overspeed: float) -> float:
    """The least deceleration [rad/s^2] a brake command of brake_V [V] against the motion gives the arm
    at any speed up to `overspeed` [rad/s] (the amplifier model's torque, supply and current limits),
    with the pendulum placed for the largest arm inertia (C1 + C3) and friction left out."""
    from furuta_gym.sim.actuator import motor_torque

    speeds = [overspeed * k / 64 for k in range(65)]
    torque = min(abs(float(motor_torque(-brake_V, w, params)[1])) for w in speeds)
    return torque / (params.C1 + params.C3)


@dataclass(frozen=True)
class FirmwareConfig:
    """The firmware's fixed configuration (fr_config). Counts are quadrature counts per revolution.

    theta_cpr, alpha_cpr [counts/rev]; cmd_limit_mV [mV] command clamp; arm_limit_counts [counts] limit
    on |theta count|; watchdog_ms [ms] default command timeout (SET_WATCHDOG changes it while disabled,
    10..100); tick_us [us]. The quick stop: brake_mV [mV] its output bound, brake_decel [counts/s^2] the
    deceleration it guarantees, brake_lin_cps [counts/s] the speed below which it brakes in proportion,
    stop_cps [counts/s] standstill, stop_timeout_ms [ms] its longest run. overspeed_cps [counts/s] the
    arm's speed limit; alpha_max_cps [counts/s] the pendulum's plausible speed; enc_check_mV [mV] and
    enc_frozen_ms [ms] the frozen-encoder check; probe_mV [mV], probe_counts, probe_ms [ms] the
    polarity check. The defaults are the seed rig's (`from_params(FurutaParams())`).
    """

    theta_cpr: int = FurutaParams.encoder_cpr
    alpha_cpr: int = FurutaParams.encoder_cpr
    cmd_limit_mV: int = round(1000 * FurutaParams.V_cmd_max)
    arm_limit_counts: int = round(ARM_LIMIT_RAD * FurutaParams.encoder_cpr / (2 * math.pi))
    watchdog_ms: int = P.WATCHDOG_MS
    tick_us: int = 1000
    brake_mV: int = round(1000 * FurutaParams.V_cmd_max)
    brake_decel: int = 5585
    brake_lin_cps: int = 1304
    stop_cps: int = 326
    stop_timeout_ms: int = 3802
    overspeed_cps: int = 13038
    alpha_max_cps: int = 65190
    enc_check_mV: int = 3000
    enc_frozen_ms: int = 100
    probe_mV: int = 2500
    probe_counts: int = 17
    probe_ms: int = 300

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, int) or isinstance(v, bool):
                raise ValueError(f"FirmwareConfig.{f.name} must be an int, got {v!r}")
        two_ticks = 2 * self.tick_us
        checks = [
            (0 < self.theta_cpr < 2**32 and 0 < self.alpha_cpr < 2**32, 1),
            (0 < self.cmd_limit_mV <= 32767, 2),
            (0 < self.arm_limit_counts < 2**31, 3),
            (50 <= self.tick_us <= 10000, 5),
            (10 <= self.watchdog_ms <= 100 and 1000 * self.watchdog_ms >= two_ticks, 4),
            (
                0 < self.brake_mV <= self.cmd_limit_mV
                and 0 < self.brake_decel < 2**31
                and two_ticks <= 1000 * self.stop_timeout_ms
                and self.stop_timeout_ms < 2**16,
                6,
            ),
            (
                0 < self.stop_cps < self.brake_lin_cps < self.overspeed_cps < 2**31 and 0 < self.alpha_max_cps < 2**31,
                7,
            ),
            (
                0 < self.enc_check_mV <= self.cmd_limit_mV
                and two_ticks <= 1000 * self.enc_frozen_ms
                and self.enc_frozen_ms < 2**16,
                8,
            ),
            (
                0 < self.probe_mV <= self.cmd_limit_mV
                and 0 < self.probe_counts < 2**16
                and two_ticks <= 1000 * self.probe_ms
                and self.probe_ms < 2**16,
                9,
            ),
        ]
        for ok, code in checks:
            if not ok:
                raise ValueError(f"bad FirmwareConfig ({self}): {_INIT_ERRORS[code]}")

    @classmethod
    def from_params(
        cls,
        params: FurutaParams,
        arm_limit_rad: float = ARM_LIMIT_RAD,
        overspeed_rad_s: float = OVERSPEED_RAD_S,
        **overrides: Any,
    ) -> "FirmwareConfig":
        """The rig's firmware settings from its params: counts per revolution from `encoder_cpr`, the clamp
        and the brake's bound from `V_cmd_max`, the limit from radians, the brake's guaranteed deceleration
        from the amplifier and motor model (`BRAKE_SAFETY` x its worst case over 0..overspeed), the speeds
        from rad/s; `overrides` set fields directly."""
        for name, v in (("arm_limit_rad", arm_limit_rad), ("overspeed_rad_s", overspeed_rad_s)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        cpr = int(params.encoder_cpr)
        q = cpr / (2 * math.pi)  # counts per rad
        cmd = min(32767, round(1000 * params.V_cmd_max))
        decel = BRAKE_SAFETY * _brake_decel_rad_s2(params, cmd / 1000, overspeed_rad_s)
        kw: dict[str, Any] = dict(
            theta_cpr=cpr,
            alpha_cpr=cpr,
            cmd_limit_mV=cmd,
            arm_limit_counts=round(arm_limit_rad * q),
            brake_mV=cmd,
            brake_decel=max(1, round(decel * q)),
            brake_lin_cps=round(BRAKE_LIN_RAD_S * q),
            stop_cps=max(1, round(STOP_RAD_S * q)),
            stop_timeout_ms=min(65535, math.ceil(1000 * (1.5 * overspeed_rad_s / decel + 0.3))),
            overspeed_cps=round(overspeed_rad_s * q),
            alpha_max_cps=round(ALPHA_MAX_RAD_S * q),
            enc_check_mV=max(1, round(ENC_CHECK_FRACTION * cmd)),
            probe_mV=max(1, round(PROBE_FRACTION * cmd)),
            probe_counts=max(4, round(PROBE_RAD * q)),
        )
        kw.update(overrides)
        return cls(**kw)


class FirmwareCore:
    """One instance of the C firmware core (fr_core) on a caller-driven microsecond clock."""

    def __init__(
        self,
        config: FirmwareConfig | None = None,
        cc: str | None = None,
        controller: str | Path | None = None,
        capacity_bytes: int = ONBOARD_CAPACITY_BYTES,
        ctrl_period_us: int = ONBOARD_PERIOD_US,
    ) -> None:
        """controller: an exported module's directory linked as the on-board controller, in a buffer of
        capacity_bytes [bytes] (None: none linked; CTRL_CHECK then answers NO_CONTROLLER until one is loaded).
        The host may load a controller blob (CTRL_LOAD_*) into a buffer of capacity_bytes (at most the C
        build's FR_MLP_BUFFER_BYTES) whose period must be ctrl_period_us [us]."""
        if not (isinstance(capacity_bytes, int) and 0 <= capacity_bytes < 2**32):
            raise ValueError(f"capacity_bytes must be an int in 0..2^32-1, got {capacity_bytes!r}")
        if not (isinstance(ctrl_period_us, int) and 0 < ctrl_period_us < 2**32):
            raise ValueError(f"ctrl_period_us must be an int in 1..2^32-1 [us], got {ctrl_period_us!r}")
        self.ctrl_period_us = ctrl_period_us
        self.controller = None if controller is None else str(controller)
        self.capacity_bytes = capacity_bytes
        self._lib = load_core(cc, controller)
        self._mem = ctypes.create_string_buffer(self._lib.fr_core_size())
        self._ptr = ctypes.cast(self._mem, ctypes.c_void_p)
        self._rx = (ctypes.c_uint8 * 4096)()
        self.init(config if config is not None else FirmwareConfig())

    def init(self, config: FirmwareConfig) -> None:
        """(Re)start the core, as at power-up: disabled, output 0, counters and encoder offsets cleared."""
        if not isinstance(config, FirmwareConfig):
            raise ValueError(f"config must be a FirmwareConfig, got {type(config).__name__}")
        self.config = config
        c = _Config(**{f.name: getattr(config, f.name) for f in fields(config)})
        err = self._lib.fr_init(self._ptr, ctypes.byref(c))
        if err:
            raise ValueError(f"fr_init refused {config}: {_INIT_ERRORS.get(err, err)}")
        if self.controller is not None:
            self._lib.fr_onboard_link(self._ptr, self.capacity_bytes)
        # this core's loader: its own capacity and period, over the library's one static buffer (as on a board;
        # so a process holds one loaded controller at a time, whichever core loaded it last)
        static = _Loader.from_address(self._lib.fr_mlp_posix_loader(self.capacity_bytes, self.ctrl_period_us))
        self._loader = _Loader(static.buffer, static.capacity, static.period_us, static.install)
        self._lib.fr_set_loader(self._ptr, ctypes.byref(self._loader))

    def receive(self, data: bytes, now_us: int) -> None:
        """Bytes from the host, arriving at rig time now_us (uint32, wraps)."""
        data = bytes(data)
        buf = (ctypes.c_uint8 * max(1, len(data))).from_buffer_copy(data or b"\0")
        self._lib.fr_receive(self._ptr, buf, len(data), _whole(now_us, "now_us") & 0xFFFFFFFF)

    def tick(self, theta_count: int, alpha_count: int, now_us: int) -> int:
        """One control tick with the raw encoder counts; returns the applied output [mV]."""
        return self._lib.fr_tick(
            self._ptr,
            _wrap_i32(_whole(theta_count, "theta_count")),
            _wrap_i32(_whole(alpha_count, "alpha_count")),
            _whole(now_us, "now_us") & 0xFFFFFFFF,
        )

    def transmit(self) -> bytes:
        """All queued reply bytes (drained)."""
        out = bytearray()
        while True:
            n = self._lib.fr_transmit(self._ptr, self._rx, len(self._rx))
            out += bytes(self._rx[:n])
            if n < len(self._rx):
                return bytes(out)

    @property
    def source(self) -> int:
        """Who writes the command in ENABLED: 0 the host, 1 the board's controller."""
        return self._lib.fr_source(self._ptr)

    @property
    def mode(self) -> int:
        return self._lib.fr_mode(self._ptr)

    @property
    def faults(self) -> int:
        return self._lib.fr_faults(self._ptr)

    @property
    def flags(self) -> int:
        """Session, homed, polarity-checked and probing bits (`protocol.Flag`)."""
        return self._lib.fr_flags(self._ptr)

    @property
    def theta_cps(self) -> int:
        """The arm speed the core estimates [counts/s]."""
        return self._lib.fr_theta_cps(self._ptr)

    def stopping_counts(self, cps: int) -> int:
        """The quick stop's predicted travel [counts] from arm speed `cps` [counts/s]."""
        return self._lib.fr_stopping_counts(self._ptr, _whole(cps, "cps"))

    def encoder_resync(self) -> None:
        """Forget the last raw counts (a simulated plant moved at once by an operator request)."""
        self._lib.fr_encoder_resync(self._ptr)

    @property
    def applied_mV(self) -> int:
        return self._lib.fr_applied_mV(self._ptr)

    @property
    def commanded_mV(self) -> int:
        return self._lib.fr_commanded_mV(self._ptr)

    @property
    def watchdog_ms(self) -> int:
        return self._lib.fr_watchdog_ms(self._ptr)

    @property
    def output_enabled(self) -> bool:
        """Whether the amplifier enable line would be high."""
        return bool(self._lib.fr_output_enabled(self._ptr))

    @property
    def theta_count(self) -> int:
        return self._lib.fr_theta_count(self._ptr)

    @property
    def alpha_count(self) -> int:
        return self._lib.fr_alpha_count(self._ptr)

    @property
    def counters(self) -> dict[str, int]:
        """The core's 32-bit counters by name (`COUNTER_NAMES`)."""
        c = _Counters()
        self._lib.fr_get_counters(self._ptr, ctypes.byref(c))
        return {name: getattr(c, name) for name in COUNTER_NAMES}


def _whole(v: Any, name: str) -> int:
    """An integer argument (Python or numpy int); ValueError naming it otherwise."""
    try:
        return operator.index(v)
    except TypeError:
        raise ValueError(f"{name} must be a whole number (int), got {v!r}") from None


def _wrap_i32(v: int) -> int:
    """A count as the board's int32 counter holds it (two's-complement wrap)."""
    v = v & 0xFFFFFFFF
    return v - (1 << 32) if v >= 1 << 31 else v
