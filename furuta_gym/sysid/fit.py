"""Full-system identification: least squares on the seed's equations of motion, then output error.

Unknowns (torque units, given the base rig's amplifier, see below):
    C1, C2, C3, C4 [kg m^2, kg m^2, kg m^2, N m/rad], B_theta, B_alpha [N m s/rad],
    Tf_theta, Tf_alpha [N m], and alpha_offset [rad] (true alpha minus the logged alpha; an
    encoder zeroed a few counts off, or the half-count bias of a floor-quantizing counter); the
    prediction-error fit (`pem`, `spring=True`) also fits the arm spring K_theta [N m/rad] and its
    torque at theta = 0, T_cable = K_theta theta_rest [N m] (least squares and output error leave
    them at 0).

Regressor. With M11 = C1 + b sin^2(alpha), b = m2 l21^2 + I2zz - I2yy, the seed's [1A], [2A] read
    theta: C1 thdd + b (s^2 thdd + 2 s c ad thd) + C2 (c add - s ad^2) + B_theta thd + Tf_theta sgn(thd) = T
    alpha: C3 add + C2 c thdd - b s c thd^2 - C4 s + B_alpha ad + Tf_alpha sgn(ad) = 0
(s, c = sin, cos alpha). b is tied to C3 as b = beta C3 with beta = b/C3 of the base rig (for a rod
beta = 1 - I2yy/C3, ~0.9996): b is only excited at large arm speeds and the split in `split.py`
keeps that ratio, so the fitted model and the written MJCF agree exactly. Both equations are linear
in theta = (C1, C2, C3, C4, B_theta, Tf_theta, B_alpha, Tf_alpha, C4 alpha_offset).

Input. The torque is `actuator.motor_torque(V, theta_dot, base)`: in current drive K_T clip(K_A V),
so only the product K_T K_A scales it and every identified constant is relative to the base rig's
K_T K_A (a 5 % error in K_T K_A scales C1..C4 and the friction terms by 5 %; the motion is the same).

Derivatives: angles are zero-phase low-passed (`signals.lowpass`), differentiated by central
differences, the regressor is built, and its columns and the torque are low-passed again with the
same filter, so discontinuous terms (sgn, command steps) stay consistent. Rows where a joint is slow
(possible stiction, where sgn is wrong) are left out, and the start and end of each log.

Output error: the MuJoCo model built from the constants (`split.params_from_constants`) is rolled
out over segments of each log from the measured state, the torque from the logged command, and the
angle errors are minimized with scipy's least_squares.

Closed-loop logs (a controller running, or a pendulum balanced upright; `diagnose.is_closed_loop`)
bias the least squares above through feedback and the filter's lag; `identify` then uses the
short-horizon prediction-error fit of `pem` instead (`method="auto"`), checks the logs against the
base rig (`diagnose.log_warnings`), takes known parts (`known`) and refits at other derivative
cutoffs on request (`sensitivity`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import mujoco
import numpy as np
from mujoco import rollout
from scipy.ndimage import binary_dilation
from scipy.optimize import least_squares

from furuta_gym.sim.actuator import motor_torque
from furuta_gym.sim.model import DEFAULT_TIMESTEP, substeps
from furuta_gym.sim.params import FurutaParams, as_params, b_theta_min
from furuta_gym.sim.sensors import count_resolution

from . import noise, pem, transient
from .columns import ALPHA_OFFSET, B_THETA, FRICTION, K_THETA, N_CONSTANTS, N_LUMPED, N_RIGID, NAMES, T_CABLE
from .diagnose import encoder_cpr, is_closed_loop, log_warnings, nonpositive_causes
from .known import Known
from .known import resolve as resolve_known
from .logs import MIN_DURATION, MIN_MOTION_COUNTS, Log, check_log
from .noise import ProcessNoiseEstimate
from .pem import bootstrap, robust_std
from .signals import DEFAULT_CUTOFF, derivatives, lowpass, nrmse_fit, wrap_hanging
from .split import beta, params_from_constants
from .synth import rig_model, simulate

#: Entries in torque units (scaled by the torque scale k): all but alpha_offset.
TORQUE_UNITS = [j for j, n in enumerate(NAMES) if n != "alpha_offset"]
UNITS = {
    "C1": "kg m^2",
    "C2": "kg m^2",
    "C3": "kg m^2",
    "C4": "N m/rad",
    "B_theta": "N m s/rad",
    "Tf_theta": "N m",
    "B_alpha": "N m s/rad",
    "Tf_alpha": "N m",
    "alpha_offset": "rad",
    "K_theta": "N m/rad",
    "T_cable": "N m",
}


def _pad(v: np.ndarray) -> np.ndarray:
    """NAMES-length values from the first N_RIGID (the arm spring 0)."""
    return np.concatenate([np.asarray(v, dtype=float)[:N_RIGID], np.zeros(len(NAMES) - N_RIGID)])


#: Joint speeds below this are treated as possibly stuck and left out of the regression [rad/s].
MIN_SPEED = 0.15
#: Seconds dropped at each end of a log (filter edge effects).
EDGE = 0.25


def is_arm_held(log: Log, cpr: int | None = None) -> bool:
    """Whether `log` is an arm-held free decay: tagged so, or zero command and an arm that never moves
    (by fewer than MIN_MOTION_COUNTS of `cpr` counts/rev, default `FurutaParams().encoder_cpr`)."""
    if log.experiment is not None:
        return log.experiment == "free_decay"
    cpr = FurutaParams().encoder_cpr if cpr is None else cpr
    return bool(np.all(log.voltage == 0) and np.ptp(log.theta) < MIN_MOTION_COUNTS * count_resolution(cpr))


@dataclass
class Prepared:
    """Filtered signals of one log: q = [theta, alpha] and derivatives, torque [N m], flags."""

    log: Log
    arm_held: bool
    th: np.ndarray
    thd: np.ndarray
    thdd: np.ndarray
    al: np.ndarray
    ad: np.ndarray
    add: np.ndarray
    torque: np.ndarray


def prepare(log: Log, base: FurutaParams, cutoff: float = DEFAULT_CUTOFF) -> Prepared:
    """Filter and differentiate a log; torque from the logged command through the base amplifier."""
    held = is_arm_held(log, base.encoder_cpr)
    if not held and np.all(log.voltage == 0):
        raise ValueError(
            f"{log.name}: the arm moves but the command is 0 V throughout: an outside torque moved it; "
            "hold the arm for a free decay (tag '# experiment: free_decay') or excite it with the motor"
        )
    th, thd, thdd = derivatives(log.theta, log.dt, cutoff)
    al, ad, add = derivatives(np.unwrap(log.alpha), log.dt, cutoff)
    torque = np.zeros_like(thd) if held else motor_torque(log.voltage, thd, base)[1]
    return Prepared(log, held, th, thd, thdd, al, ad, add, np.asarray(torque, dtype=float))


def regressor(pr: Prepared, b_ratio: float, cutoff: float = DEFAULT_CUTOFF) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """[(equation, Y, y)] blocks with Y @ theta ~= y, one per equation the log informs."""
    dt = pr.log.dt
    s, c = np.sin(pr.al), np.cos(pr.al)
    n = len(s)
    z = np.zeros(n)
    edge = np.zeros(n, bool)
    ne = int(EDGE / dt)
    edge[:ne] = edge[n - ne :] = True
    grow = np.ones(2 * int(0.5 / (cutoff * dt)) + 1, bool)
    blocks = []
    f = lambda a: lowpass(a, dt, cutoff)
    if not pr.arm_held:
        Y = np.column_stack(
            [
                pr.thdd,
                c * pr.add - s * pr.ad**2,
                b_ratio * (s**2 * pr.thdd + 2 * s * c * pr.ad * pr.thd),
                z,
                pr.thd,
                np.sign(pr.thd),
                z,
                z,
                z,
            ]
        )
        bad = binary_dilation(np.abs(pr.thd) < MIN_SPEED, grow) | edge
        blocks.append(("theta", f(Y)[~bad], f(pr.torque)[~bad]))
    Y = np.column_stack([z, c * pr.thdd, pr.add - b_ratio * s * c * pr.thd**2, -s, z, z, pr.ad, np.sign(pr.ad), -c])
    bad = binary_dilation(np.abs(pr.ad) < MIN_SPEED, grow) | edge
    blocks.append(("alpha", f(Y)[~bad], np.zeros(int((~bad).sum()))))
    return blocks


@dataclass
class Estimate:
    """Identified constants (NAMES order), their standard deviations, and the method."""

    values: np.ndarray
    std: np.ndarray
    method: str
    info: dict = field(default_factory=dict)

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in zip(NAMES, self.values)}

    def ci95(self) -> dict[str, tuple[float, float]]:
        return {k: (float(v - 1.96 * s), float(v + 1.96 * s)) for k, v, s in zip(NAMES, self.values, self.std)}


def _wls(blocks: list[tuple[np.ndarray, np.ndarray]], n_eff_per_row: float) -> tuple[np.ndarray, np.ndarray]:
    """Weighted linear least squares over blocks (weights: 1/residual RMS of each block, iterated).

    Returns (x, std); residuals are taken as correlated, `n_eff_per_row` independent samples per row.
    """
    A0 = np.vstack([X for X, _ in blocks])
    col = np.linalg.norm(A0, axis=0)
    col[col == 0] = 1.0
    w = [1.0] * len(blocks)
    for _ in range(3):
        A = np.vstack([wi * X for wi, (X, _) in zip(w, blocks)]) / col
        rhs = np.concatenate([wi * y for wi, (_, y) in zip(w, blocks)])
        x = np.linalg.lstsq(A, rhs, rcond=None)[0] / col
        w = [1.0 / max(np.sqrt(np.mean((X @ x - y) ** 2)), 1e-15) for X, y in blocks]
    A = np.vstack([wi * X for wi, (X, _) in zip(w, blocks)])
    r = A @ x - np.concatenate([wi * y for wi, (_, y) in zip(w, blocks)])
    n = len(r)
    n_eff = max(n * n_eff_per_row, len(x) + 1)
    s2 = float(r @ r) / n * n_eff / (n_eff - len(x))
    Ac = A / col
    cov = s2 * np.linalg.pinv(Ac.T @ Ac) / np.outer(col, col) * (n / n_eff)
    return x, np.sqrt(np.clip(np.diag(cov), 0, None))


def least_squares_fit(logs: Sequence[Log], base: FurutaParams | str, cutoff: float = DEFAULT_CUTOFF) -> Estimate:
    """Two-stage weighted least squares of the EOM over all logs.

    Stage 1, the pendulum equation divided by C3 (it has no input, so fitted as it stands it would be
    homogeneous and its noise would shrink every coefficient toward 0): regress
    -(add - beta s c thd^2) on [c thdd, -s, ad, sgn(ad), -c] -> C2/C3, C4/C3, B_alpha/C3, Tf_alpha/C3,
    C4 alpha_offset/C3. Stage 2, the arm equation with C2 = (C2/C3) C3: regress T on
    [thdd, beta(s^2 thdd + 2 s c ad thd) + (C2/C3)(c add - s ad^2), thd, sgn(thd)] -> C1, C3, B_theta,
    Tf_theta. Standard deviations treat residuals as correlated over the filter's support (one
    independent sample per 1/(2 cutoff) s) and combine the two stages to first order.
    """
    base = as_params(base)
    br = beta(base)
    theta_blocks: list[tuple[str, np.ndarray, np.ndarray]] = []
    alpha_blocks: list[tuple[str, np.ndarray, np.ndarray]] = []
    for log in logs:
        for eq, Y, y in regressor(prepare(log, base, cutoff), br, cutoff):
            (theta_blocks if eq == "theta" else alpha_blocks).append((log.name, Y, y))
    if not any(len(y) for _, _, y in theta_blocks):
        raise ValueError(
            "no log moves the arm under motor command: the torque scale (C1..C4 in N m) is "
            "unidentifiable from free decays alone; add a chirp or multisine log"
        )
    if not any(len(y) for _, _, y in alpha_blocks):
        raise ValueError(
            f"the pendulum never swings faster than {MIN_SPEED} rad/s in these logs: least squares cannot "
            "see C2..C4; add a free decay or chirp, or for balance (closed-loop) logs use --method pem"
        )
    dt = logs[0].dt
    per_row = min(1.0, 2 * cutoff * dt)
    a_cols = [1, 3, 6, 7, 8]
    r, r_std = _wls([(Y[:, a_cols], -Y[:, 2]) for _, Y, y in alpha_blocks if len(y)], per_row)
    r2 = r[0]
    t_blocks = [
        (np.column_stack([Y[:, 0], Y[:, 2] + r2 * Y[:, 1], Y[:, 4], Y[:, 5]]), y) for _, Y, y in theta_blocks if len(y)
    ]
    t, t_std = _wls(t_blocks, per_row)
    C1, C3, B_th, Tf_th = t
    vals = np.array([C1, r2 * C3, C3, r[1] * C3, B_th, Tf_th, r[2] * C3, r[3] * C3, r[4] / r[1]])
    rel3 = t_std[1] / abs(C3)
    std = np.array(
        [
            t_std[0],
            abs(vals[1]) * np.hypot(rel3, r_std[0] / abs(r2)),
            t_std[1],
            abs(vals[3]) * np.hypot(rel3, r_std[1] / abs(r[1])),
            t_std[2],
            t_std[3],
            abs(vals[6]) * np.hypot(rel3, r_std[2] / max(abs(r[2]), 1e-30)),
            abs(vals[7]) * np.hypot(rel3, r_std[3] / max(abs(r[3]), 1e-30)),
            r_std[4] / abs(r[1]),
        ]
    )
    return Estimate(
        _pad(vals),
        _pad(std),
        "least squares",
        {
            "rows": sum(len(y) for _, _, y in theta_blocks + alpha_blocks),
            "blocks": [(n, "theta", len(y)) for n, _, y in theta_blocks]
            + [(n, "alpha", len(y)) for n, _, y in alpha_blocks],
        },
    )


# ------------------------------------------------------------------------------------- output error
@dataclass
class _Segment:
    log_index: int
    start: int
    x0: np.ndarray  # [theta, theta_dot, alpha, alpha_dot]
    torque: np.ndarray  # per sample [N m]
    theta: np.ndarray
    alpha: np.ndarray
    held: bool


def _segments(prepared: Sequence[Prepared], seconds: float, max_segments: int | None) -> list[_Segment]:
    segs = []
    for i, pr in enumerate(prepared):
        dt = pr.log.dt
        L = int(round(seconds / dt))
        n = len(pr.log)
        starts = list(range(int(EDGE / dt), n - L, L))
        for s in starts:
            e = s + L
            segs.append(
                _Segment(
                    i,
                    s,
                    np.array([pr.th[s], 0.0 if pr.arm_held else pr.thd[s], pr.al[s], pr.ad[s]]),
                    pr.torque[s:e],
                    pr.log.theta[s:e],
                    np.unwrap(pr.log.alpha)[s:e],
                    pr.arm_held,
                )
            )
    if max_segments is not None and len(segs) > max_segments:
        # spread the budget: round-robin over logs, evenly in time within each log
        by_log: dict[int, list[_Segment]] = {}
        for sg in segs:
            by_log.setdefault(sg.log_index, []).append(sg)
        quota = {k: 0 for k in by_log}
        left = max_segments
        while left:
            for k in by_log:
                if left and quota[k] < len(by_log[k]):
                    quota[k] += 1
                    left -= 1
        segs = []
        for k, lst in by_log.items():
            idx = np.unique(np.linspace(0, len(lst) - 1, quota[k]).round().astype(int))
            segs += [lst[j] for j in idx]
    return segs


def _rollout_angles(
    params: FurutaParams,
    segs: Sequence[_Segment],
    dt: float,
    alpha_offset: float = 0.0,
    timestep: float = DEFAULT_TIMESTEP,
) -> list[np.ndarray]:
    """Simulated [theta, alpha] of each segment (length L each), alpha in the log's frame.

    The true pendulum angle is the logged one plus `alpha_offset` [rad]."""
    nsub = substeps(dt, timestep)
    out: dict[int, np.ndarray] = {}  # segment index -> its angles; every segment is held or not
    for held in (False, True):
        idx = [i for i, sg in enumerate(segs) if sg.held == held]
        if not idx:
            continue
        m = rig_model(params, held, timestep)
        d = mujoco.MjData(m)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        size = mujoco.mj_stateSize(m, spec)
        L = len(segs[idx[0]].torque)
        init = np.empty((len(idx), size))
        ctrl = np.empty((len(idx), L * nsub, 1))
        for j, i in enumerate(idx):
            sg = segs[i]
            mujoco.mj_resetData(m, d)
            d.qpos[:] = sg.x0[0], sg.x0[2] + alpha_offset
            d.qvel[:] = sg.x0[[1, 3]]
            mujoco.mj_getState(m, d, init[j], spec)
            ctrl[j, :, 0] = np.repeat(sg.torque, nsub)
        state, _ = rollout.rollout(m, d, init, ctrl)
        for j, i in enumerate(idx):
            q = state[j, nsub - 1 :: nsub, 1:3][: L - 1] - [0.0, alpha_offset]
            out[i] = np.vstack([segs[i].x0[[0, 2]], q])
    return [out[i] for i in range(len(segs))]


def output_error_fit(
    logs: Sequence[Log],
    base: FurutaParams | str,
    initial: Estimate,
    segment: float = 2.0,
    max_segments: int | None = 16,
    max_nfev: int = 12,
    cutoff: float = DEFAULT_CUTOFF,
) -> Estimate:
    """Refine `initial` by minimizing simulated-minus-measured angles over log segments.

    Each segment of `segment` s starts from the measured (filtered) state; residuals are scaled per
    log and angle by that angle's standard deviation in the log, so arm and pendulum count alike.
    """
    base = as_params(base)
    prepared = [prepare(log, base, cutoff) for log in logs]
    dt = logs[0].dt
    if any(abs(log.dt - dt) > 1e-6 * dt for log in logs):
        raise ValueError(f"all logs must share one sample period; got {[log.dt for log in logs]}")
    segs = _segments(prepared, segment, max_segments)
    if not segs:
        raise ValueError(f"logs are shorter than one output-error segment ({segment} s + edges)")
    scale_th = {i: max(np.std(pr.log.theta), 1e-3) for i, pr in enumerate(prepared)}
    scale_al = {i: max(np.std(np.unwrap(pr.log.alpha)), 1e-3) for i, pr in enumerate(prepared)}
    x0 = np.asarray(initial.values, dtype=float)[:N_RIGID].copy()
    ref = np.array([base.C1, base.C2, base.C3, base.C4, base.B_theta, base.Tf_theta, base.B_alpha, base.Tf_alpha, 0.0])
    for k in range(4):
        if not x0[k] > 0:
            x0[k] = ref[k]
    for k in range(4, 8):
        x0[k] = max(x0[k], 0.0)
    scale = np.maximum(np.abs(x0), 0.05 * np.abs(ref))
    scale[ALPHA_OFFSET] = count_resolution(base.encoder_cpr)
    lo = np.array([0.2] * 4 + [0.0] * 4 + [-np.inf])
    hi = np.array([5.0] * 4 + [np.inf] * 4 + [np.inf])
    z0 = np.clip(x0 / scale, lo, hi)
    z0[FRICTION] = np.maximum(z0[FRICTION], 1e-3)  # start friction off the bound

    def unpack(z):
        x = z * scale
        return params_from_constants(base, *x[:N_CONSTANTS]), x[ALPHA_OFFSET]

    def residuals(z):
        p, off = unpack(z)
        sims = _rollout_angles(p, segs, dt, off)
        res = []
        for sg, sim in zip(segs, sims):
            if not sg.held:
                res.append((sim[:, 0] - sg.theta) / scale_th[sg.log_index])
            res.append((sim[:, 1] - sg.alpha) / scale_al[sg.log_index])
        return np.concatenate(res)

    sol = least_squares(residuals, z0, bounds=(lo, hi), x_scale=1.0, diff_step=1e-3, max_nfev=max_nfev, method="trf")
    x = sol.x * scale
    J = sol.jac
    dof = max(len(sol.fun) - len(x), 1)
    s2 = float(sol.fun @ sol.fun) / dof
    # samples within a segment are correlated by the motion; a conservative count: 50 per second
    n_eff = max(len(segs) * segment * 50.0, len(x) + 1)
    cov = s2 * np.linalg.pinv(J.T @ J) * (len(sol.fun) / n_eff)
    std = np.sqrt(np.clip(np.diag(cov), 0, None)) * scale
    # intervals that cover segment-to-segment differences too: bootstrap over logs and segments
    groups = np.concatenate([np.full(len(sg.torque) * (1 if sg.held else 2), i) for i, sg in enumerate(segs)])
    zb = np.clip(bootstrap(sol.x, J, sol.fun, groups, np.array([sg.log_index for sg in segs])), lo, hi)
    std = np.maximum(std, robust_std(zb) * scale)
    labels = (
        [f"{n} >= 0.2 x start" for n in NAMES[:N_LUMPED]] + [f"{n} >= 0" for n in NAMES[FRICTION]] + ["alpha_offset"]
    )
    active = [labels[j] for j in np.flatnonzero(sol.active_mask)]
    return Estimate(
        _pad(x),
        _pad(std),
        "output error",
        {
            "nfev": sol.nfev,
            "cost": float(sol.cost),
            "segments": len(segs),
            "status": sol.message,
            "active_bounds": active,
        },
    )


# ------------------------------------------------------------------------------------- validation
def initial_state(log: Log, cutoff: float = DEFAULT_CUTOFF) -> np.ndarray:
    """[theta, theta_dot, alpha, alpha_dot] at the first sample, from filtered derivatives."""
    th, thd, _ = derivatives(log.theta, log.dt, cutoff)
    al, ad, _ = derivatives(np.unwrap(log.alpha), log.dt, cutoff)
    return np.array([log.theta[0], thd[0], np.unwrap(log.alpha)[0], ad[0]])


def simulate_log(params: FurutaParams | str, log: Log, alpha_offset: float = 0.0, cpr: int | None = None) -> np.ndarray:
    """Open-loop simulation of a whole log from its first state: [theta, alpha] (n, 2), in the log's frame."""
    p = as_params(params)
    x0 = initial_state(log)
    x0[2] += alpha_offset
    x = simulate(p, log.voltage, log.dt, x0, arm_held=is_arm_held(log, cpr or p.encoder_cpr))
    return np.column_stack([x[:, 0], x[:, 2] - alpha_offset])


def fit_quality(params: FurutaParams | str, log: Log, alpha_offset: float = 0.0) -> dict[str, float]:
    """NRMSE fit [%] of simulated theta and alpha over a whole log (open loop from its first state)."""
    sim = simulate_log(params, log, alpha_offset)
    out = {"alpha": nrmse_fit(wrap_hanging(log.alpha), wrap_hanging(sim[:, 1]))}
    if not is_arm_held(log, as_params(params).encoder_cpr):
        out["theta"] = nrmse_fit(log.theta, sim[:, 0])
    return out


@dataclass
class Identification:
    """Result of `identify`: the rig, the estimates of each stage, fit quality per log.

    estimate: in N m units of the torque scale found (`torque_scale` times the base's, 1 when it is
    not identified: then every constant is relative to the base's K_T K_A). quality: open-loop
    simulation NRMSE fit [%] of each whole log, meaningful only where `open_loop_valid`; kstep:
    k-step-ahead prediction fit [%] per log, horizon [s] and angle, and kstep_ceiling what a perfect
    prediction would score there against the log's noisy readings; warnings: one line per problem;
    sensitivity: the estimate at each derivative-filter cutoff tried [Hz]; skip: seconds left out at
    the start of every log (fit and scores), or "auto" (each log's detected start-up transient;
    skips: the seconds left out of each log); process_noise: the arm torque the fitted model leaves
    unexplained (`noise.estimate`: RMS [N m], correlation time [s]), None where no log has the arm free.
    """

    params: FurutaParams
    estimate: Estimate
    least_squares: Estimate | None
    quality: dict[str, dict[str, float]]
    logs: list[Log]
    method: str = "ls-oe"
    closed_loop: dict[str, bool] = field(default_factory=dict)
    open_loop_valid: dict[str, bool] = field(default_factory=dict)
    kstep: dict[str, dict[float, dict[str, float]]] = field(default_factory=dict)
    kstep_ceiling: dict[str, dict[float, dict[str, float]]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    torque_scale: float = 1.0
    torque_scale_std: float | None = None
    torque_scale_source: str = "base"  # "base" (assumed), "known" (given), "fitted" (from known parts)
    known: Known = field(default_factory=Known)
    sensitivity: dict[float, np.ndarray] = field(default_factory=dict)
    base: FurutaParams | None = None
    skip: float | str = 0.0
    process_noise: ProcessNoiseEstimate | None = None
    skips: dict[str, float] = field(default_factory=dict)

    @property
    def alpha_offset(self) -> float:
        return float(self.estimate.values[ALPHA_OFFSET])


METHODS = ("auto", "ls-oe", "pem")


def _estimate(
    logs: Sequence[Log],
    base: FurutaParams,
    method: str,
    cutoff: float,
    refine: bool,
    segment: float,
    max_segments: int | None,
    max_nfev: int,
    horizon: float,
    known: Known,
    held: list[bool],
    max_windows: int | None,
    pem_nfev: int,
    spring: bool = False,
    deadband: bool = False,
    delay: bool = False,
    per_log_bias: bool = False,
) -> tuple[Estimate | None, Estimate, float, float | None, str]:
    """(least squares, final estimate in the base's torque units, k, std of k, source of k) at one cutoff."""
    try:
        ls = least_squares_fit(logs, base, cutoff)
    except ValueError:
        if method != "pem":
            raise
        ls = None
    if method == "pem":
        est = pem.prediction_error_fit(
            logs,
            base,
            None if ls is None else ls.values,
            horizon,
            cutoff,
            held,
            known.constants,
            1.0 if known.scale is not None else None,
            max_windows,
            pem_nfev,
            spring=spring,
            deadband=deadband,
            delay=delay,
            per_log_bias=per_log_bias,
        )
        k, k_std = est.info["torque_scale"], est.info["torque_scale_std"]
        source = "known" if known.scale is not None else ("fitted" if est.info["torque_scale_fitted"] else "base")
        return ls, est, k, (k_std if source == "fitted" else None), source
    if ls is None:  # cannot happen: outside pem a failed least squares fit re-raised above
        raise RuntimeError("least squares fit missing outside --method pem")
    est = output_error_fit(logs, base, ls, segment, max_segments, max_nfev, cutoff) if refine else ls
    if known.scale is not None:
        return ls, est, 1.0, None, "known"
    ratios = [
        (known.constants[c] / est.values[j], est.std[j] / abs(est.values[j]))
        for j, c in enumerate(NAMES[:N_LUMPED])
        if c in known.constants and est.values[j] > 0
    ]
    if not ratios:
        return ls, est, 1.0, None, "base"
    k, rel = min(ratios, key=lambda kr: kr[1])  # the best-determined known constant sets k
    return ls, est, k, k * rel, "fitted"


def _to_absolute(est: Estimate, k: float, k_std: float | None, known: Known) -> Estimate:
    """The estimate in N m units of torque scale k; known constants take their known values."""
    v, sd = est.values.copy(), est.std.copy()
    rel_k = 0.0 if not k_std else k_std / k
    extra = {}
    if "boot" in est.info and "boot_k" in est.info:
        sd = _boot_std(est.info["boot"], est.info["boot_k"])
        if "boot_unclipped" in est.info:
            extra["std_unclipped"] = _boot_std(est.info["boot_unclipped"], est.info["boot_k_unclipped"])
    else:
        sd[TORQUE_UNITS] = k * np.hypot(sd[TORQUE_UNITS], np.abs(v[TORQUE_UNITS]) * rel_k)
    v[TORQUE_UNITS] *= k
    for j, c in enumerate(NAMES[:N_LUMPED]):
        if c in known.constants:
            v[j], sd[j] = known.constants[c], 0.0
    return Estimate(v, sd, est.method, dict(est.info, relative_values=est.values, relative_std=est.std, **extra))


def _boot_std(boot: np.ndarray, boot_k: np.ndarray) -> np.ndarray:
    """Robust std (NAMES order) of bootstrap replicates in N m units (constants times each one's k)."""
    b = boot * boot_k[:, None]
    b[:, ALPHA_OFFSET] = boot[:, ALPHA_OFFSET]
    return robust_std(b)


def scale_torque(params: FurutaParams, k: float) -> FurutaParams:
    """`params` with k times the drive's torque at every command and speed (K_T; voltage drive: R, i_max)."""
    if k == 1.0:
        return params
    if params.drive == "voltage":
        return params.replace(R=params.R / k, i_max=params.i_max * k)
    return params.replace(K_T=params.K_T * k)


def start_skips(logs: Sequence[Log], skip: float | str) -> list[float]:
    """Seconds to leave out at the start of each log: `skip` for every one, or with skip = "auto" each
    closed-loop log's detected start-up transient (`transient.start_transient`; 0 for open-loop logs)."""
    if isinstance(skip, str):
        if skip != transient.AUTO:
            raise ValueError(f"skip must be a number of seconds >= 0 or 'auto', got {skip!r}")
        return [transient.start_transient(log) if is_closed_loop(log) else 0.0 for log in logs]
    if not (np.isfinite(skip) and skip >= 0):
        raise ValueError(f"skip must be a number of seconds >= 0 or 'auto', got {skip!r}")
    return [float(skip)] * len(logs)


def skip_start(logs: Sequence[Log], skip: float | str) -> list[Log]:
    """`logs` without their first `skip` s (names kept; "auto": each its detected start-up transient,
    `start_skips`); a log with 0 to skip is returned as it is."""
    out = []
    for log, s in zip(logs, start_skips(logs, skip)):
        if s == 0:
            out.append(log)
            continue
        if s >= log.duration - MIN_DURATION:
            raise ValueError(
                f"{log.name}: skip {s:g} s leaves less than {MIN_DURATION:g} s of its {log.duration:.3g} s"
            )
        out.append(check_log(log.slice(s, np.inf, name=log.name)))
    return out


def rig_params(base: FurutaParams, values: np.ndarray, k: float) -> FurutaParams:
    """The calibrated rig from NAMES-ordered values in N m units of torque scale k (values beyond the
    physical bounds at their bound; the spring as K_theta, theta_rest = T_cable / K_theta)."""
    p = scale_torque(params_from_constants(base, *np.maximum(values[:N_CONSTANTS], 0.0)), k)
    changes = {}
    if values[B_THETA] < 0:
        changes["B_theta"] = max(float(values[B_THETA]), b_theta_min(p))
    if values[K_THETA] > 0:
        changes.update(K_theta=float(values[K_THETA]), theta_rest=float(values[T_CABLE] / values[K_THETA]))
    return p.replace(**changes) if changes else p


def theta_rest_interval(est: Estimate) -> tuple[float, float] | None:
    """(theta_rest [rad], its robust std) = T_cable / K_theta from the estimate and its bootstrap
    replicates; None without a spring."""
    K, Tc = est.values[K_THETA], est.values[T_CABLE]
    if not K > 0:
        return None
    boot = est.info.get("boot")
    if boot is None or boot.shape[1] < len(NAMES):
        return float(Tc / K), float("nan")
    ok = boot[:, K_THETA] > 0
    return float(Tc / K), float(robust_std((boot[ok, T_CABLE] / boot[ok, K_THETA])[:, None])[0])


def identify(
    logs: Sequence[Log],
    base: FurutaParams | str = "seed-rig",
    refine: bool = True,
    segment: float = 2.0,
    max_segments: int | None = 16,
    max_nfev: int = 12,
    cutoff: float = DEFAULT_CUTOFF,
    quality: bool = True,
    method: str = "auto",
    known: Sequence[str] | dict[str, float] | None = None,
    horizon: float = pem.DEFAULT_HORIZON,
    sensitivity: Sequence[float] | None = None,
    max_windows: int | None = 400,
    pem_nfev: int = 30,
    horizons: Sequence[float] = pem.HORIZONS,
    spring: bool = False,
    skip: float | str = 0.0,
    progress: Callable[[str], object] | None = None,
    deadband: bool = False,
    delay: bool = False,
    per_log_bias: bool = False,
) -> Identification:
    """Identify the rig from `logs`; returns the calibrated FurutaParams and the evidence.

    method: "ls-oe" least squares then (if `refine`) output error over `segment` s (open-loop logs),
    "pem" short-horizon prediction error (`pem`, consistent in closed loop), "auto": "pem" when a log
    is closed loop or balanced upright (`diagnose.is_closed_loop`), else "ls-oe". known: measured
    parts (``["m2=0.024", ...]`` or a mapping, see `known`). sensitivity: other derivative-filter
    cutoffs [Hz] to refit at; a constant that moves more than its 95 % interval gets a warning.
    spring: fit the arm spring K_theta and T_cable too (prediction error only). skip: seconds left
    out at the start of every log, in the fit and in its scores (start-up or hand-release transients),
    or "auto": each closed-loop log's detected start-up transient (`transient`).
    progress: called with one line at the start of each phase (the fit, each refit, each log's
    scoring), saying what it does, the time so far and an estimate of what is left.
    deadband, delay: fit the amplifier's deadband [V] and the input delay [s] too (prediction error
    only; written to the rig as its `deadband` and `delay`, and used for its scores and process noise).
    per_log_bias: fit a constant arm torque per log too (`pem.prediction_error_fit`; the rig gets their
    mean as its T_cable, each log's is in the estimate's info["per_log_bias"]).
    """
    start = time.perf_counter()

    def say(what: str, left: float | None = None) -> None:
        if progress is not None:
            t = time.perf_counter() - start
            progress(f"[{t:6.1f} s] {what}" + ("" if left is None else f" (about {left:.0f} s left)"))

    if not logs:
        raise ValueError("identify needs at least one log")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    skips = dict(zip((log.name for log in logs), start_skips(logs, skip)))
    logs = skip_start(logs, skip)
    base0 = as_params(base)
    base, kn = resolve_known(base0, known)
    warnings = log_warnings(logs, base)
    cprs = {c for log in logs for c in (encoder_cpr(log.theta), encoder_cpr(log.alpha)) if c is not None}
    if len(cprs) == 1 and cprs != {base.encoder_cpr}:
        base = base.replace(encoder_cpr=cprs.pop())
    closed = {log.name: is_closed_loop(log) for log in logs}
    held = [is_arm_held(log, base.encoder_cpr) for log in logs]
    if method == "auto":
        method = "pem" if any(closed.values()) else "ls-oe"
    for flag, on in (("spring", spring), ("deadband", deadband), ("delay", delay), ("per_log_bias", per_log_bias)):
        if on and method != "pem":
            raise ValueError(
                f"{flag}=True is fitted by prediction error only, and these logs are open loop "
                "(method 'auto' chose ls-oe): pass method='pem'"
            )
    fit_args = (
        refine,
        segment,
        max_segments,
        max_nfev,
        horizon,
        kn,
        held,
        max_windows,
        pem_nfev,
        spring,
        deadband,
        delay,
        per_log_bias,
    )
    stage = {"pem": "prediction-error fit", "ls-oe": "least squares" + (" + output-error refinement" if refine else "")}
    refits = [float(c) for c in sensitivity or () if float(c) != float(cutoff)]
    say(f"{stage[method]} of {len(logs)} log(s) at the {cutoff:g} Hz derivative cutoff")
    t_fit = time.perf_counter()
    ls, est_rel, k, k_std, source = _estimate(logs, base, method, cutoff, *fit_args)
    t_fit = time.perf_counter() - t_fit
    v = est_rel.values
    bad = [n for n, x in zip(NAMES[:N_LUMPED], v[:N_LUMPED]) if not x > 0]
    if bad:
        raise ValueError(
            nonpositive_causes(bad, any(closed.values()), cutoff, logs[0].dt)
            + f" (values {dict(zip(NAMES, v.round(8)))})"
        )
    for label in est_rel.info.get("active_bounds", []):
        warnings.append(
            f"bound active in the {est_rel.method} fit: {label}: the data push past it, the value "
            "sits on the bound (friction the fit wants negative usually means feedback, a wrong "
            "torque scale or back-EMF, or an unmodelled effect; see the least-squares column)"
        )
    b_min = -pem.motor_model(base)[1]
    neg = [n for n, x, lo in zip(NAMES[FRICTION], v[FRICTION], (b_min, 0.0, 0.0, 0.0)) if x < lo]
    if neg:
        warnings.append(
            f"{est_rel.method} gives negative friction {', '.join(f'{n} = {v[NAMES.index(n)]:.3g}' for n in neg)}"
            "; written to the YAML at its physical bound (non-physical: likely feedback or noise through the "
            "derivative filter; try --method pem)"
        )
    est = _to_absolute(est_rel, k, k_std, kn)
    sens: dict[float, np.ndarray] = {float(cutoff): est.values}
    for i, c in enumerate(refits):
        say(f"sensitivity refit {i + 1}/{len(refits)} at {c:g} Hz", (len(refits) - i) * t_fit)
        try:
            _, e_c, k_c, _, _ = _estimate(logs, base, method, float(c), *fit_args)
            sens[float(c)] = _to_absolute(e_c, k_c, None, kn).values
        except ValueError as exc:
            warnings.append(f"derivative-filter sensitivity: the fit at {c:g} Hz failed: {exc}")
    if len(sens) > 1:
        allv = np.array(list(sens.values()))
        # the data's resolution: a constant on its bound has a +-0 interval (every replicate is clipped
        # there) and moves by where the solver's last interior step left it (1e-10 N m s seen)
        sd = est.info.get("std_unclipped", est.std)
        for j, n in enumerate(NAMES[:N_CONSTANTS]):
            spread = float(np.ptp(allv[:, j]))
            half = 1.96 * max(est.std[j], sd[j])
            if spread > half and spread > 1e-12 * abs(est.values[j]):
                warnings.append(
                    f"derivative-filter sensitivity: {n} moves by {spread:.3g} "
                    f"({100 * spread / max(abs(est.values[j]), 1e-30):.1f} %) across cutoffs "
                    f"{sorted(sens)} Hz, more than its 95 % interval +-{half:.3g}: the estimate "
                    "depends on the filter, so the interval understates its error"
                )
    amp = est_rel.info.get("amplifier", {})
    if deadband or delay:  # the identified amplifier input: the rig's, and what its scores and noise use
        base = base.replace(deadband=amp["deadband"], delay=amp["delay"])
    params = rig_params(base, est.values, k)
    if est.values[K_THETA] <= 0 and est.values[T_CABLE] != 0:
        warnings.append(
            f"a constant arm torque T_cable = {est.values[T_CABLE]:.3g} N m without a spring (K_theta on its bound 0) "
            "cannot be written as K_theta, theta_rest: left out of the YAML"
        )
    process_noise = None
    if not all(held):
        try:
            process_noise = noise.estimate(logs, base, est_rel.values, held, cutoff, k)
        except ValueError as exc:
            warnings.append(f"process noise not estimated: {exc}")
    q, ks, ceil, valid = {}, {}, {}, {}
    if quality:
        t_scores = time.perf_counter()
        for i, (log, hl) in enumerate(zip(logs, held)):
            per = (time.perf_counter() - t_scores) / i if i else None
            left = None if per is None else (len(logs) - i) * per
            say(f"scoring log {i + 1}/{len(logs)} ({log.name}): open-loop simulation, k-step prediction", left)
            valid[log.name] = not closed[log.name]
            q[log.name] = fit_quality(params, log, est.values[ALPHA_OFFSET])
            ks[log.name] = pem.kstep_fit(est_rel.values, base, log, horizons, held=hl, cutoff=cutoff)
            ceil[log.name] = pem.kstep_ceiling(base, log, horizons, held=hl, cutoff=cutoff)
    result = Identification(
        params,
        est,
        ls,
        q,
        list(logs),
        method=method,
        closed_loop=closed,
        open_loop_valid=valid,
        kstep=ks,
        kstep_ceiling=ceil,
        warnings=warnings,
        torque_scale=k,
        torque_scale_std=k_std,
        torque_scale_source=source,
        known=kn,
        sensitivity=sens if len(sens) > 1 else {},
        base=base,
        skip=skip if isinstance(skip, str) else float(skip),
        skips=skips,
        process_noise=process_noise,
    )
    say(f"fit and scores done in {time.perf_counter() - start:.1f} s")
    return result
