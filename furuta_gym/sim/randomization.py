"""Domain randomization for sim-to-real: a pure function of (nominal rig, rng).

A `DomainRandomization` names, for each randomized quantity, a `Dist`. Physical parameters are drawn
as factors of the nominal value (`relative=True`) or as absolute values; the rest (latency, deadband,
encoder index offset, sensor noise) as absolute values. `sample(nominal, rng)` returns a validated
`FurutaParams` and a `RigVariation`; environments call it at every reset with their own `np_random`,
so `reset(seed=s)` reproduces the rig.

Derived quantities stay consistent with the geometry: the pendulum's inertia about its CG scales as
m2 l2^2 (transverse, product entry as m2 l2) and as m2 (axial), the arm's I1zz as m1 l1^2, and the
`inertia` factor scales the whole pendulum tensor at once, so it stays positive definite and obeys the
triangle inequality. l21 is kept <= l2.

The rig's own arm spring and amplifier input (FurutaParams' K_theta, theta_rest, deadband [V], delay
[s], what `furuta-gym sysid --spring --deadband --delay` identifies) are params like the others, drawn
only where a randomization names them (the `default` and `wide` presets do not: they draw exactly
what they drew before these terms existed); `variation`'s `deadband` and `latency` are the env's
amplifier options, in series with the rig's. Preset `qube-real`: `default` plus a cable spring, a
fractional input delay and the process noise, absolute ranges around what the DECAR QUBE-Servo 2
logs gave (reports/2026-12-22-sysid-real-logs.md; QUBE-sized torques).

Per-step randomness (options of the same object): `control_jitter` (relative std of the control
period; the physics runs a period of T (1 + e) while the estimator still divides by T) and pushes
(`push_rate_hz` Poisson-rate impulses on the pendulum, each a jump of alpha_dot with std
`push_std` [rad/s]) and `process_noise` (a random torque on the arm joint, an Ornstein-Uhlenbeck
process of RMS `rms` [N m] and correlation time `tau` [s], `ProcessNoise`: what a rig's
identification leaves unexplained, `furuta_gym.sysid.noise`; applied as MuJoCo's qfrc_applied on the
arm joint and held over each control period; none by default).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .params import FurutaParams
from .sensors import count_resolution
from .yamlio import dump_yaml, load_yaml

_DIST_KINDS = ("uniform", "normal", "loguniform", "choice")


@dataclass
class RigVariation:
    """What a domain-randomized reset draws besides the physical params (per rig)."""

    latency: int = 0  # control periods
    deadband: float = 0.0  # [V]
    encoder_offset: tuple[float, float] = (0.0, 0.0)  # [rad]
    angle_noise_std: float = 0.0  # [rad]
    velocity_noise_std: float = 0.0  # [rad/s]


@dataclass(frozen=True)
class ProcessNoise:
    """A random torque on the arm joint [N m]: an Ornstein-Uhlenbeck process, stationary RMS `rms`
    [N m], autocorrelation exp(-|lag| / tau), `tau` [s]; rms = 0 is none. Sampled exactly at any
    period (`step`) and held between samples."""

    rms: float = 0.0
    tau: float = 0.1

    def __post_init__(self) -> None:
        if not (np.isfinite(self.rms) and self.rms >= 0):
            raise ValueError(f"process_noise rms must be a torque >= 0 [N m], got {self.rms!r}")
        if not (np.isfinite(self.tau) and self.tau > 0):
            raise ValueError(f"process_noise tau must be a correlation time > 0 [s], got {self.tau!r}")

    def start(self, rng: np.random.Generator) -> float:
        """A draw from the stationary distribution N(0, rms^2) [N m]."""
        return float(self.rms * rng.standard_normal())

    def step(self, torque: float, rng: np.random.Generator, period: float) -> float:
        """The torque `period` s after `torque` [N m] (one normal draw)."""
        a = math.exp(-period / self.tau)  # math's exp: CPU-independent (see Dist.draw)
        return float(a * torque + self.rms * math.sqrt(1.0 - a * a) * rng.standard_normal())

    @classmethod
    def from_spec(cls, spec: Any) -> "ProcessNoise":
        """From a ProcessNoise or a mapping {rms: N m, tau: s}."""
        if isinstance(spec, ProcessNoise):
            return spec
        if not isinstance(spec, Mapping) or set(spec) - {"rms", "tau"}:
            raise ValueError(f"process_noise must be a mapping {{rms: N m, tau: s}}, got {spec!r}")
        return cls(**{k: float(v) for k, v in spec.items()})


@dataclass(frozen=True)
class Dist:
    """One distribution. uniform/loguniform: [low, high]; normal: mean, std, clipped to [low, high];
    choice: one of `values`. With relative=True the draw multiplies the nominal value."""

    dist: str = "uniform"
    low: float = 1.0
    high: float = 1.0
    mean: float = 1.0
    std: float = 0.0
    values: tuple[float, ...] = ()
    relative: bool = True

    def __post_init__(self) -> None:
        if self.dist not in _DIST_KINDS:
            raise ValueError(f"unknown distribution {self.dist!r}; use one of {_DIST_KINDS}")
        object.__setattr__(self, "values", tuple(self.values))
        if self.dist == "choice":
            if not self.values:
                raise ValueError("a 'choice' distribution needs a non-empty 'values' list")
        elif not self.low <= self.high:
            raise ValueError(f"distribution bounds must satisfy low <= high, got [{self.low}, {self.high}]")
        if self.dist == "loguniform" and not self.low > 0:
            raise ValueError(f"a loguniform distribution needs low > 0, got {self.low}")
        if self.dist == "normal" and not self.std >= 0:
            raise ValueError(f"a normal distribution needs std >= 0, got {self.std}")

    def draw(self, rng: np.random.Generator, nominal: float = 1.0) -> float:
        if self.dist == "uniform":
            x = rng.uniform(self.low, self.high)
        elif self.dist == "loguniform":
            # math's exp and log (the C library's), not NumPy's: NumPy picks its float64 exp/log by the CPU's
            # SIMD extensions (AVX-512 or not), which differ in the last bit, and a draw must not depend on the CPU
            x = math.exp(rng.uniform(math.log(self.low), math.log(self.high)))
        elif self.dist == "normal":
            x = np.clip(rng.normal(self.mean, self.std), self.low, self.high)
        else:
            x = self.values[rng.integers(len(self.values))]
        return float(x * nominal if self.relative else x)

    @property
    def bounds(self) -> tuple[float, float]:
        if self.dist == "choice":
            return float(min(self.values)), float(max(self.values))
        return self.low, self.high


def uniform(low: float, high: float, relative: bool = True) -> Dist:
    return Dist("uniform", low, high, relative=relative)


def loguniform(low: float, high: float) -> Dist:
    return Dist("loguniform", low, high)


def pm(fraction: float) -> Dist:
    """Relative uniform +-fraction around nominal."""
    return uniform(1 - fraction, 1 + fraction)


# Parameters drawn directly as factors (or values); "inertia" and "I1zz" are handled with the geometry.
_DIRECT = (
    "m1",
    "l1",
    "m2",
    "l2",
    "l21",
    "J",
    "B_theta",
    "Tf_theta",
    "B_alpha",
    "Tf_alpha",
    "K_theta",
    "K_T",
    "K_A",
    "R",
    "g",
    "theta_rest",
    "deadband",
    "delay",
)
#: FurutaParams fields that must stay >= 0 (an absolute draw of one must not go below 0).
_NON_NEGATIVE_PARAMS = ("K_theta", "deadband", "delay")
_PARAM_KEYS = _DIRECT + ("inertia", "I1zz")
_VARIATION_KEYS = ("latency", "deadband", "encoder_offset", "angle_noise_std", "velocity_noise_std")


@dataclass(frozen=True)
class DomainRandomization:
    """What to randomize at each reset, and per-step timing jitter and pushes."""

    name: str = "custom"
    params: Mapping[str, Dist] = field(default_factory=dict)
    variation: Mapping[str, Dist] = field(default_factory=dict)
    control_jitter: float = 0.0
    push_rate_hz: float = 0.0
    push_std: float = 0.0
    process_noise: ProcessNoise = ProcessNoise()

    def __post_init__(self) -> None:
        object.__setattr__(self, "process_noise", ProcessNoise.from_spec(self.process_noise))
        unknown = sorted(set(self.params) - set(_PARAM_KEYS))
        if unknown:
            raise ValueError(f"cannot randomize {unknown}; randomizable params: {list(_PARAM_KEYS)}")
        unknown = sorted(set(self.variation) - set(_VARIATION_KEYS))
        if unknown:
            raise ValueError(f"unknown variation(s) {unknown}; known: {list(_VARIATION_KEYS)}")
        for key, d in self.variation.items():
            if d.relative:
                raise ValueError(f"variation {key!r} must be an absolute distribution (relative: false)")
            if key != "encoder_offset" and d.bounds[0] < 0:
                raise ValueError(f"variation {key!r} must not go below 0, got bounds {d.bounds}")
        if "latency" in self.variation and any(int(v) != v for v in _support(self.variation["latency"])):
            raise ValueError("latency must be drawn from whole numbers of control periods (use dist: choice)")
        for key, d in self.params.items():
            if d.bounds[0] <= 0 and d.relative:
                raise ValueError(f"relative factor for {key!r} must stay > 0, got bounds {d.bounds}")
            if key in _NON_NEGATIVE_PARAMS and not d.relative and d.bounds[0] < 0:
                raise ValueError(f"params {key!r} must not go below 0, got absolute bounds {d.bounds}")
        for name in ("control_jitter", "push_rate_hz", "push_std"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.control_jitter >= 0.3:
            raise ValueError(f"control_jitter is a relative std and must be < 0.3, got {self.control_jitter}")

    @property
    def per_step(self) -> bool:
        """Whether `perturbation` or `arm_torque` draws anything (timing jitter, pushes, process noise)."""
        return bool(self.control_jitter or self.push_rate_hz or self.process_noise.rms)

    def arm_torque(self, torque: float | None, rng: np.random.Generator, period: float) -> float:
        """The process noise's arm torque [N m] for the next control period: a stationary draw where
        `torque` is None (the first period after a reset), else `ProcessNoise.step` from it; 0 and no
        draw without process noise. Drawn after `perturbation`'s draws."""
        pn = self.process_noise
        if not pn.rms:
            return 0.0
        return pn.start(rng) if torque is None else pn.step(torque, rng, period)

    def perturbation(self, rng: np.random.Generator, period: float) -> tuple[float, float]:
        """One control period's (period factor 1 + e, push as a jump of alpha_dot [rad/s]).

        Draws, in this order and only when enabled: the jitter e ~ N(0, control_jitter) clipped to
        +-3 sigma; whether a push happens (rate push_rate_hz); its size N(0, push_std).
        """
        factor, push = 1.0, 0.0
        if self.control_jitter > 0:
            j = self.control_jitter
            factor += float(np.clip(rng.normal(0.0, j), -3 * j, 3 * j))
        if self.push_rate_hz > 0 and rng.random() < -math.expm1(-self.push_rate_hz * period):
            push = float(rng.normal(0.0, self.push_std))
        return factor, push

    def max_latency(self, base: int = 0) -> int:
        d = self.variation.get("latency")
        return int(max(base, d.bounds[1])) if d is not None else base

    def max_delay(self, nominal: FurutaParams) -> float:
        """The longest rig input delay [s] (FurutaParams.delay) a draw gives on `nominal`."""
        d = self.params.get("delay")
        if d is None:
            return nominal.delay
        return max(nominal.delay, d.bounds[1] * nominal.delay if d.relative else d.bounds[1])

    # ------------------------------------------------------------------ sampling
    def sample(
        self, nominal: FurutaParams, rng: np.random.Generator, base: RigVariation | None = None
    ) -> tuple[FurutaParams, RigVariation | None]:
        """(rig, variation) for one reset. With nothing to randomize, (nominal, base) and no draws."""
        if not (self.params or self.variation):
            return nominal, base
        return self.sample_params(nominal, rng), self.sample_variation(rng, base)

    def sample_params(self, nominal: FurutaParams, rng: np.random.Generator, tries: int = 100) -> FurutaParams:
        if not self.params:
            return nominal
        for _ in range(tries):
            try:
                return nominal.replace(**self._draw_params(nominal, rng))
            except ValueError:  # e.g. a wide draw that breaks the triangle inequality: draw again
                continue
        raise ValueError(f"randomization {self.name!r} drew no valid rig in {tries} tries; narrow its bounds")

    def _draw_params(self, p: FurutaParams, rng: np.random.Generator) -> dict[str, float]:
        v = {k: self.params[k].draw(rng, getattr(p, k)) for k in _DIRECT if k in self.params}
        m1, l1 = v.get("m1", p.m1), v.get("l1", p.l1)
        m2, l2 = v.get("m2", p.m2), v.get("l2", p.l2)
        v["l21"] = min(v.get("l21", p.l21 * l2 / p.l2), l2)
        f_I = self.params["inertia"].draw(rng) if "inertia" in self.params else 1.0
        s_m, s_l = m2 / p.m2, l2 / p.l2
        v.update(
            I2xx=p.I2xx * s_m * s_l**2 * f_I,
            I2zz=p.I2zz * s_m * s_l**2 * f_I,
            I2yy=p.I2yy * s_m * f_I,
            I2xy=p.I2xy * s_m * s_l * f_I,
        )
        f_I1 = self.params["I1zz"].draw(rng) if "I1zz" in self.params else 1.0
        v["I1zz"] = p.I1zz * (m1 / p.m1) * (l1 / p.l1) ** 2 * f_I1
        return v

    def sample_variation(self, rng: np.random.Generator, base: RigVariation | None = None) -> RigVariation:
        b = base or RigVariation()
        d = self.variation
        draw = lambda key, default: d[key].draw(rng) if key in d else default
        offset = (draw("encoder_offset", b.encoder_offset[0]), draw("encoder_offset", b.encoder_offset[1]))
        return RigVariation(
            latency=int(draw("latency", b.latency)),
            deadband=draw("deadband", b.deadband),
            encoder_offset=offset,
            angle_noise_std=draw("angle_noise_std", b.angle_noise_std),
            velocity_noise_std=draw("velocity_noise_std", b.velocity_noise_std),
        )

    # ------------------------------------------------------------------ YAML
    def to_dict(self) -> dict[str, Any]:
        dist = lambda d: {k: (list(val) if isinstance(val, tuple) else val) for k, val in asdict(d).items()}
        return {
            "name": self.name,
            "params": {k: dist(d) for k, d in self.params.items()},
            "variation": {k: dist(d) for k, d in self.variation.items()},
            "control_jitter": self.control_jitter,
            "push_rate_hz": self.push_rate_hz,
            "push_std": self.push_std,
            **({"process_noise": asdict(self.process_noise)} if self.process_noise.rms else {}),
        }

    def to_yaml(self, path: str | Path | None = None) -> str:
        return dump_yaml(self.to_dict(), path)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "DomainRandomization":
        if not isinstance(data, Mapping):
            raise ValueError(f"randomization must be a mapping, got {type(data).__name__}")
        allowed = {"name", "params", "variation", "control_jitter", "push_rate_hz", "push_std", "process_noise"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"unknown randomization key(s) {unknown}; allowed: {sorted(allowed)}")
        dists = lambda section: {k: _dist(k, spec) for k, spec in (data.get(section) or {}).items()}
        return cls(
            name=str(data.get("name", "custom")),
            params=dists("params"),
            variation=dists("variation"),
            control_jitter=float(data.get("control_jitter", 0.0)),
            push_rate_hz=float(data.get("push_rate_hz", 0.0)),
            push_std=float(data.get("push_std", 0.0)),
            process_noise=ProcessNoise.from_spec(data.get("process_noise") or {}),
        )

    @classmethod
    def from_yaml(cls, source: str | Path) -> "DomainRandomization":
        return cls.from_dict(load_yaml(source, "randomization") or {})


def _dist(key: str, spec: Any) -> Dist:
    if isinstance(spec, Dist):
        return spec
    if not isinstance(spec, Mapping):
        raise ValueError(f"randomization entry {key!r} must be a mapping like {{dist: uniform, low: 0.9, high: 1.1}}")
    try:
        return Dist(**spec)
    except TypeError as exc:
        raise ValueError(f"randomization entry {key!r}: {exc}") from None


def _support(d: Dist) -> tuple[float, ...]:
    return d.values if d.dist == "choice" else d.bounds


_COUNT = count_resolution(FurutaParams.encoder_cpr)  # one count of the seed rig's encoders [rad]
PRESETS: dict[str, DomainRandomization] = {
    "none": DomainRandomization(name="none"),
    "default": DomainRandomization(
        name="default",
        params={
            "m1": pm(0.10),
            "l1": pm(0.10),
            "m2": pm(0.10),
            "l2": pm(0.10),
            "l21": pm(0.10),
            "inertia": pm(0.20),
            "I1zz": pm(0.20),
            "J": pm(0.20),
            "K_T": pm(0.12),
            "K_A": pm(0.10),
            "B_theta": loguniform(0.5, 1.5),
            "Tf_theta": loguniform(0.5, 1.5),
            "B_alpha": loguniform(0.5, 1.5),
            "Tf_alpha": loguniform(0.5, 1.5),
            "g": pm(0.01),
        },
        variation={
            "latency": Dist("choice", values=(0, 1), relative=False),
            "deadband": uniform(0.0, 0.2, relative=False),
            "encoder_offset": uniform(-3 * _COUNT, 3 * _COUNT, relative=False),
            "angle_noise_std": uniform(0.0, 0.5 * _COUNT, relative=False),
            "velocity_noise_std": uniform(0.0, 0.05, relative=False),
        },
    ),
    "wide": DomainRandomization(
        name="wide",
        params={
            "m1": pm(0.20),
            "l1": pm(0.20),
            "m2": pm(0.20),
            "l2": pm(0.20),
            "l21": pm(0.20),
            "inertia": pm(0.30),
            "I1zz": pm(0.30),
            "J": pm(0.30),
            "K_T": pm(0.20),
            "K_A": pm(0.20),
            "R": pm(0.20),
            "B_theta": loguniform(0.2, 5.0),
            "Tf_theta": loguniform(0.2, 3.0),
            "B_alpha": loguniform(0.2, 5.0),
            "Tf_alpha": loguniform(0.2, 5.0),
            "g": pm(0.02),
        },
        variation={
            "latency": Dist("choice", values=(0, 1, 2), relative=False),
            "deadband": uniform(0.0, 0.5, relative=False),
            "encoder_offset": uniform(-8 * _COUNT, 8 * _COUNT, relative=False),
            "angle_noise_std": uniform(0.0, 1.0 * _COUNT, relative=False),
            "velocity_noise_std": uniform(0.0, 0.1, relative=False),
        },
        control_jitter=0.05,
        push_rate_hz=0.2,
        push_std=0.5,
    ),
}
#: `default` plus the terms the real QUBE-Servo 2 logs showed (reports/2026-12-22-sysid-real-logs.md):
#: a cable spring (identified 1e-4 to 6e-4 N m/rad, rest angles within 0.3 rad of 0), an input delay
#: (0.9 to 1.1 ms; the env's `latency` adds whole periods) and an arm torque (1.5e-4 to 3e-4 N m RMS,
#: 0.024 to 0.05 s); the identified amplifier deadband (0.06 to 0.08 V) lies inside default's 0 to 0.2 V.
PRESETS["qube-real"] = DomainRandomization(
    name="qube-real",
    params={
        **PRESETS["default"].params,
        "K_theta": uniform(0.0, 1e-3, relative=False),
        "theta_rest": uniform(-0.3, 0.3, relative=False),
        "delay": uniform(0.0, 2e-3, relative=False),
    },
    variation=PRESETS["default"].variation,
    process_noise=ProcessNoise(2.5e-4, 0.035),
)


def as_randomization(spec: "DomainRandomization | str | Path | Mapping[str, Any] | None") -> DomainRandomization:
    """Accept an object, a preset name ("none", "default", "wide", "qube-real"), a YAML path or a mapping."""
    if spec is None:
        return PRESETS["none"]
    if isinstance(spec, DomainRandomization):
        return spec
    if isinstance(spec, Mapping):
        return DomainRandomization.from_dict(spec)
    if isinstance(spec, (str, Path)):
        if str(spec) in PRESETS:
            return PRESETS[str(spec)]
        if Path(spec).is_file():
            return DomainRandomization.from_yaml(spec)
        raise ValueError(f"randomization {str(spec)!r} is neither a preset ({sorted(PRESETS)}) nor a YAML file")
    raise ValueError(
        f"randomization must be a DomainRandomization, preset name or YAML path, got {type(spec).__name__}"
    )
