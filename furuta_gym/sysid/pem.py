"""Prediction-error identification over short horizons: consistent on closed-loop logs.

Least squares on filtered derivatives is biased on feedback data: the filter's phase and gain error
and the sensor noise that the controller feeds back into the command both correlate with the
regressors. Here each log is cut into windows of `horizon` s; in each window the model
(`shooting.simulate_batch`) is run from a free initial state x0 = [theta, theta_dot, alpha,
alpha_dot] with the logged command, and the angle errors (in encoder counts) are minimized over
the lumped constants, the friction terms and alpha_offset (`fit.NAMES`), the initial states being
fitted for each window inside every evaluation (variable projection: the Jacobian of the globals is
projected off each window's initial-state directions). Each window's initial state is seeded by
a quadratic fitted to its first GUESS_SPAN s; the derivative filter enters only through the start
values (least squares, in `fit.identify`) and a current drive's supply-headroom limit, so the result
does not depend on its cutoff. The noise enters as output error and the logged command is the
model's input, so feedback does not bias it.

Bounds (never a silent clamp), each one physics imposes: Coulomb terms and B_alpha >= 0; B_theta >=
-K_T^2/R in voltage drive (the arm's total viscous term with the back-EMF that the model adds is
>= 0; 0 in current drive); a positive-definite mass matrix, C1 - C2^2 / C3 >= 0 (the fit runs on that
reduced arm inertia instead of C1) and C2, C3, C4 > 0; with `spring`, the arm spring K_theta >= 0
(restoring) and its torque at theta = 0, T_cable = K_theta theta_rest, free; with `deadband` and
`delay`, the amplifier deadband >= 0 [V] and the input delay, 0 to MAX_DELAY [s]. Every bound active at
the solution is returned in `info["active_bounds"]`.

Amplifier input: the logged command goes through the deadband (`actuator.deadband_voltage`, the env's)
and is delayed as a held staircase, (n + f) samples: over each sample the command of n + 1 samples
back acts for its first f, the one of n back for the rest (`shooting.simulate_batch` integrates the
two parts, so the fit is smooth in the delay). Each window carries the commands of the MAX_DELAY before it.

Intervals: a bootstrap over logs and, within each resampled log, over its windows, of the
linearized fit (one Gauss-Newton step per replicate from the optimum with the replicate's window
weights), its spread taken as 1.4826 MAD; it covers window-to-window differences (model error,
friction regimes), not only noise, but not a bias common to every window.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.optimize import least_squares

from furuta_gym.sim.actuator import deadband_voltage, motor_torque, split_delay
from furuta_gym.sim.params import FurutaParams, as_params
from furuta_gym.sim.sensors import count_resolution

from .columns import (
    ALPHA_OFFSET,
    FRICTION,
    K_THETA,
    N_RIGID,
    NAMES,
    PARAM_COLUMNS,
    T_CABLE,
    Z_DEADBAND,
    Z_DELAY,
    Z_SPRING,
    Z_TORQUE_SCALE,
)
from .logs import Log
from .shooting import MAX_SUBSTEP, SIGN_EPS, motor_model, simulate_batch
from .signals import DEFAULT_CUTOFF, derivatives, noise_std, nrmse_fit

#: Default window length [s], k-step horizons reported [s], observer span for the k-step fit [s].
DEFAULT_HORIZON = 0.25
HORIZONS = (0.1, 0.25, 0.5)
OBSERVE = 0.1
#: Finite-difference steps of the initial state [rad, rad/s, rad, rad/s].
_X0_STEP = np.array([1e-4, 1e-3, 1e-4, 1e-3])
#: Seconds dropped at the start and end of each log (filter edges).
EDGE = 0.1
#: Span of the local quadratic that seeds each window's initial state [s].
GUESS_SPAN = 0.03
#: Longest input delay the windows carry commands for (`--delay`'s upper bound) [s].
MAX_DELAY = 0.02
#: Finite-difference step of the observer's arm bias torque, a fraction of the base's torque_max.
_BIAS_STEP = 1e-4
_P_T_CABLE = PARAM_COLUMNS.index("T_cable")


def pre_samples(dt: float) -> int:
    """Commands each window keeps before its start (for the input delay): at most EDGE's samples."""
    return max(1, min(int(round(EDGE / dt)), int(np.ceil(MAX_DELAY / dt - 1e-9)) + 1))


@dataclass
class Windows:
    """Windows of all logs: inputs u, u_old (W, L) and F (W,) (`drive_u`), measured angles (W, L+1),
    x0 guesses (W, 4); the logged
    commands V [V] and filtered arm speeds thd [rad/s] (W, pre + L) from `pre` samples before each
    window's start, from which `inputs` recomputes u for another deadband and delay."""

    log_index: np.ndarray
    start: np.ndarray
    u: np.ndarray
    u_old: np.ndarray
    F: np.ndarray
    theta: np.ndarray
    alpha: np.ndarray
    held: np.ndarray
    x0: np.ndarray
    dt: float
    motor: np.ndarray
    V: np.ndarray
    thd: np.ndarray
    pre: int
    base: FurutaParams

    def __len__(self) -> int:
        return len(self.start)

    @property
    def max_delay(self) -> float:
        """The longest delay [s] that `inputs` can apply from the commands the windows carry."""
        return (self.pre - 1) * self.dt

    def inputs(self, deadband: float, delay: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, u_old (W, L), F (W,)) of `shooting.simulate_batch` for an amplifier deadband [V] and an
        input delay [s] (<= max_delay)."""
        if not 0.0 <= delay <= self.max_delay * (1 + 1e-9):
            raise ValueError(f"delay must be in [0, {self.max_delay:g}] s, got {delay!r}")
        u, u_old, f = drive_u(self.V, self.thd, self.base, self.dt, deadband, min(delay, self.max_delay))
        u, u_old = u[:, self.pre :], u_old[:, self.pre :]
        u[self.held] = 0.0
        u_old[self.held] = 0.0
        return np.ascontiguousarray(u), np.ascontiguousarray(u_old), np.full(len(u), f)


def _shift(x: np.ndarray, n: int) -> np.ndarray:
    """x delayed by n samples along the last axis, its first value repeated before it."""
    if n == 0:
        return x
    pad = np.repeat(x[..., :1], n, axis=-1)
    return np.concatenate([pad, x[..., : x.shape[-1] - n]], axis=-1)


def drive_u(
    V: np.ndarray, theta_dot: np.ndarray, base: FurutaParams, dt: float, deadband: float, delay: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Inputs of `shooting.simulate_batch` for commands V [V] held over samples of dt [s] along the last
    axis, through the amplifier's deadband [V] (`actuator.deadband_voltage`, as the env applies it), an
    input delay [s] = (n + f) dt (`actuator.split_delay`) and the base rig's drive: (u, u_old, f), u
    the input n samples back, u_old n + 1 back, f the fraction of each sample that u_old still acts."""
    Vin = deadband_voltage(V, deadband)
    n, f = split_delay(delay, dt)
    out = []
    for m in (n, n + 1):
        Vm = _shift(Vin, m)
        if base.drive == "voltage":
            out.append(np.clip(base.K_A * Vm, -base.V_supply, base.V_supply))
        else:
            out.append(np.asarray(motor_torque(Vm, theta_dot, base)[1], dtype=float))
    return out[0], out[1], f


def drive_input(log: Log, base: FurutaParams, theta_dot: np.ndarray, held: bool) -> np.ndarray:
    """Per-sample input of the base rig's drive, deadband and delay: over each sample, its mean
    ((1 - f) u + f u_old of `drive_u`)."""
    if held:
        return np.zeros(len(log))
    u, u_old, f = drive_u(log.voltage, theta_dot, base, log.dt, base.deadband, base.delay)
    return u if f == 0.0 else (1.0 - f) * u + f * u_old


def make_windows(
    logs: Sequence[Log],
    base: FurutaParams,
    horizon: float,
    cutoff: float,
    held: Sequence[bool],
    stride: float | None = None,
    max_windows: int | None = None,
) -> Windows:
    """Cut each log into windows of `horizon` s every `stride` s (default: back to back)."""
    dt = logs[0].dt
    if any(abs(log.dt - dt) > 1e-6 * dt for log in logs):
        raise ValueError(f"all logs must share one sample period; got {[log.dt for log in logs]}")
    L = int(round(horizon / dt))
    if L < 5:
        raise ValueError(f"horizon {horizon!r} s is under 5 samples of {dt:g} s")
    step = L if stride is None else max(1, int(round(stride / dt)))
    pre = pre_samples(dt)
    if base.delay > (pre - 1) * dt * (1 + 1e-9):
        raise ValueError(f"the rig's delay {base.delay!r} s exceeds the {(pre - 1) * dt:g} s the fit handles")
    keys = ("log_index", "start", "theta", "alpha", "held", "x0", "V", "thd")
    rows: dict[str, list[Any]] = {k: [] for k in keys}
    for i, (log, hl) in enumerate(zip(logs, held)):
        _, thd, _ = derivatives(log.theta, dt, cutoff)
        al_raw = np.unwrap(log.alpha)
        _, ad, _ = derivatives(al_raw, dt, cutoff)
        ne = int(round(EDGE / dt))
        for s in range(ne, len(log) - L - ne, step):
            rows["log_index"].append(i)
            rows["start"].append(s)
            rows["theta"].append(log.theta[s : s + L + 1])
            rows["alpha"].append(al_raw[s : s + L + 1])
            rows["held"].append(hl)
            rows["x0"].append(_local_state(log.theta, al_raw, s, dt, hl, thd[s], ad[s]))
            rows["V"].append(log.voltage[s - pre : s + L])
            rows["thd"].append(thd[s - pre : s + L])
    if not rows["start"]:
        raise ValueError(f"logs are shorter than one window ({horizon:g} s plus {EDGE:g} s edges)")
    idx = np.arange(len(rows["start"]))
    if max_windows is not None and len(idx) > max_windows:
        idx = np.unique(np.linspace(0, len(idx) - 1, max_windows).round().astype(int))
    arr = {k: np.asarray(v)[idx] for k, v in rows.items()}
    W = len(idx)
    win = Windows(
        arr["log_index"],
        arr["start"],
        np.zeros((W, L)),
        np.zeros((W, L)),
        np.zeros(W),
        arr["theta"].astype(float),
        arr["alpha"].astype(float),
        arr["held"].astype(np.bool_),
        arr["x0"].astype(float),
        dt,
        motor_model(base),
        arr["V"].astype(float),
        arr["thd"].astype(float),
        pre,
        base,
    )
    win.u, win.u_old, win.F = win.inputs(base.deadband, base.delay)
    return win


def _local_state(
    theta: np.ndarray, alpha: np.ndarray, s: int, dt: float, held: bool, thd: float, ad: float
) -> list[float]:
    """x0 guess at sample s: angles and speeds of a quadratic fit to the next GUESS_SPAN s.

    With fewer than 6 samples there the filtered speeds thd, ad are used."""
    n = int(round(GUESS_SPAN / dt))
    if n < 6 or s + n > len(theta):
        return [theta[s], 0.0 if held else thd, alpha[s], ad]
    t = np.arange(n) * dt
    A = np.column_stack([np.ones(n), t, t**2])
    c = np.linalg.lstsq(A, np.column_stack([theta[s : s + n], alpha[s : s + n]]), rcond=None)[0]
    return [c[0, 0], 0.0 if held else c[1, 0], c[0, 1], c[1, 1]]


def param_row(values: np.ndarray, b_ratio: float) -> np.ndarray:
    """`shooting` parameter row (PARAM_COLUMNS) from NAMES-ordered values (alpha_offset left out; N_RIGID
    values: no spring), b = b_ratio C3."""
    v = dict(zip(NAMES, values))
    v["b"] = b_ratio * v["C3"]
    spring = len(values) > N_RIGID
    return np.array([v[c] if spring or c not in ("K_theta", "T_cable") else 0.0 for c in PARAM_COLUMNS])


class Shooter:
    """Runs the windows for parameter rows and fits their initial states."""

    def __init__(self, win: Windows, q: float):
        self.w = win
        self.q = q  # residual unit [rad]: one encoder count
        self.nsub = max(1, int(np.ceil(win.dt / MAX_SUBSTEP - 1e-9)))
        # the inputs the rollouts use (`Windows.inputs` of the deadband and delay in force)
        self.u, self.u_old, self.F = win.u, win.u_old, win.F

    def angles(
        self,
        P: np.ndarray,
        pidx: np.ndarray,
        X0: np.ndarray,
        widx: np.ndarray,
        U: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        held: np.ndarray | None = None,
    ) -> np.ndarray:
        """Rollouts' angles (n, L+1, 2); U (u, u_old (m, L), F (m,)) and held (m,): other inputs that
        widx indexes."""
        u, u_old, F = (self.u, self.u_old, self.F) if U is None else U
        out = np.empty((len(X0), self.w.u.shape[1] + 1, 2))
        return simulate_batch(
            np.ascontiguousarray(P),
            pidx.astype(np.int64),
            np.ascontiguousarray(X0),
            np.ascontiguousarray(u),
            widx.astype(np.int64),
            self.w.held if held is None else held,
            self.w.motor,
            self.w.dt,
            self.nsub,
            SIGN_EPS,
            out,
            np.ascontiguousarray(u_old),
            np.ascontiguousarray(F, dtype=float),
        )

    def residual(self, sim: np.ndarray, widx: np.ndarray, offset: float) -> np.ndarray:
        """(n, L+1, 2) errors in counts: simulated minus measured (alpha in the log's frame)."""
        r = np.empty_like(sim)
        r[..., 0] = sim[..., 0] - self.w.theta[widx]
        r[..., 1] = sim[..., 1] - offset - self.w.alpha[widx]
        r[self.w.held[widx], :, 0] = 0.0
        return r / self.q

    def _rows(self, prow: np.ndarray, X: np.ndarray, widx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P, pidx) of the rollouts of windows widx from states X: prow (N_PARAMS,) one row for all,
        (n_logs, N_PARAMS) a row per log (`Windows.log_index`); a fifth state column is an arm bias
        torque [N m] added to that rollout's T_cable."""
        if X.shape[1] == 4:
            if prow.ndim == 1:
                return prow[None, :], np.zeros(len(widx), np.int64)
            return prow, self.w.log_index[widx].astype(np.int64)
        P = np.array(
            np.broadcast_to(prow if prow.ndim == 1 else prow[self.w.log_index[widx]], (len(widx), prow.shape[-1]))
        )
        P[:, _P_T_CABLE] += X[:, 4]
        return P, np.arange(len(widx), dtype=np.int64)

    def fit_x0(
        self, prow: np.ndarray, offset: float, X0: np.ndarray, iters: int = 3, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Levenberg-Marquardt on each window's x0 (true frame), all windows at once.

        prow: one parameter row, or one per log (see `_rows`); X0 (W, 4), or (W, 5) with an arm bias
        torque [N m] per window fitted as a fifth state (the k-step observer's `bias`).
        Returns (x0, residual (W, R), J_x0 (W, R, n_states)) at the last accepted x0; mask (L+1,):
        samples that count (default all)."""
        W = len(self.w)
        widx = np.arange(W)
        ns = X0.shape[1]
        step = _X0_STEP if ns == 4 else np.append(_X0_STEP, _BIAS_STEP * self.w.base.torque_max)
        wts = np.ones(self.w.u.shape[1] + 1) if mask is None else mask.astype(float)
        X = X0.copy()
        X[self.w.held, 1] = 0.0
        lam = np.full(W, 1e-3)
        eye = np.eye(ns)
        for it in range(iters + 1):
            pert = np.concatenate([X] + [X + step[c] * eye[c] for c in range(ns)])
            P, pidx = self._rows(prow, pert, np.tile(widx, ns + 1))
            sim = self.angles(P, pidx, pert, np.tile(widx, ns + 1))
            res = self.residual(sim, np.tile(widx, ns + 1), offset) * wts[None, :, None]
            r0 = res[:W].reshape(W, -1)
            J = np.stack([(res[(c + 1) * W : (c + 2) * W].reshape(W, -1) - r0) / step[c] for c in range(ns)], axis=2)
            if self.w.held.any():
                J[self.w.held, :, 0:2] = 0.0
            if it == iters:
                return X, r0, J
            JtJ = np.einsum("wri,wrj->wij", J, J)
            JtJ[self.w.held, 0, 0] += 1.0
            JtJ[self.w.held, 1, 1] += 1.0
            g = np.einsum("wri,wr->wi", J, r0)
            cost = np.sum(r0**2, axis=1)
            todo = np.ones(W, bool)
            for _ in range(8):  # raise lambda in the windows whose step did not lower the cost
                t = np.flatnonzero(todo)
                D = JtJ[t] + lam[t, None, None] * (np.einsum("wii->wi", JtJ[t])[:, :, None] * eye + 1e-12 * eye)
                Xn = X.copy()
                Xn[t] = X[t] - np.linalg.solve(D, g[t, :, None])[..., 0]
                P, pidx = self._rows(prow, Xn[t], t)
                simn = self.angles(P, pidx, Xn[t], t)
                cn = np.full(W, np.inf)
                cn[t] = np.sum((self.residual(simn, t, offset) * wts[None, :, None]).reshape(len(t), -1) ** 2, axis=1)
                ok = todo & (cn < cost)
                X = np.where(ok[:, None], Xn, X)
                lam = np.where(ok, lam * 0.3, np.where(todo, lam * 10.0, lam))
                todo &= ~ok
                if not todo.any():
                    break
        raise AssertionError("unreachable")


#: What each fitted variable's lower bound means (Z_COLUMNS order; z[0] = C1 - C2^2/C3, the torque scale k).
BOUND_LABELS = (
    "C1 - C2^2/C3 >= 0 (positive-definite inertia)",
    "C2 > 0",
    "C3 > 0",
    "C4 > 0",
    "B_theta >= 0",
    "Tf_theta >= 0",
    "B_alpha >= 0",
    "Tf_alpha >= 0",
    "alpha_offset",
    "torque scale > 0",
    "K_theta >= 0 (a restoring spring)",
    "T_cable",
    "deadband >= 0",
    "delay >= 0",
)


def bound_labels(base: FurutaParams) -> tuple[str, ...]:
    """BOUND_LABELS with B_theta's bound as the base's drive sets it."""
    if base.drive != "voltage":
        return BOUND_LABELS
    labels = list(BOUND_LABELS)
    labels[4] = f"B_theta >= -K_T^2/R = {-(base.K_T**2) / base.R:.4g} (total arm damping with back-EMF >= 0)"
    return tuple(labels)


_CONSTANTS = ("C1", "C2", "C3", "C4")


def from_z(z: np.ndarray, known: dict[str, float] | None = None) -> np.ndarray:
    """NAMES-ordered values in the base's torque units from z (see BOUND_LABELS).

    known: constants in N m units; they enter as known / k, k = z[Z_TORQUE_SCALE]."""
    v = np.concatenate([np.asarray(z[:N_RIGID], dtype=float), np.asarray(z[Z_SPRING : Z_SPRING + 2], dtype=float)])
    for j, name in enumerate(_CONSTANTS):
        if known and name in known:
            v[j] = known[name] / z[Z_TORQUE_SCALE]
    if not (known and "C1" in known):
        v[0] = z[0] + v[1] ** 2 / v[2]
    return v


def to_z(v: np.ndarray, k: float = 1.0) -> np.ndarray:
    spring = np.asarray(v[K_THETA : T_CABLE + 1], dtype=float) if len(v) > N_RIGID else np.zeros(2)
    z = np.concatenate([np.array(v[:N_RIGID], dtype=float), [k], spring])
    z[0] = v[0] - v[1] ** 2 / v[2]
    return z


def _start(initial: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """A start inside the bounds: constants from `initial` where it is physical, else the base's."""
    x = np.array(initial, dtype=float)
    for k in range(4):
        if not (np.isfinite(x[k]) and 0.1 * ref[k] < x[k] < 10 * ref[k]):
            x[k] = ref[k]
    if not x[0] > x[1] ** 2 / x[2]:
        x[:4] = ref[:4]
    x[FRICTION] = np.where(np.isfinite(x[FRICTION]) & (x[FRICTION] > 0), x[FRICTION], 0.0)
    x[ALPHA_OFFSET] = x[ALPHA_OFFSET] if np.isfinite(x[ALPHA_OFFSET]) and abs(x[ALPHA_OFFSET]) < 0.1 else 0.0
    if len(x) < len(NAMES):
        x = np.concatenate([x, ref[len(x) : len(NAMES)]])
    x[K_THETA] = x[K_THETA] if np.isfinite(x[K_THETA]) and x[K_THETA] >= 0 else ref[K_THETA]
    x[T_CABLE] = x[T_CABLE] if np.isfinite(x[T_CABLE]) else ref[T_CABLE]
    return x


def bootstrap(
    values: np.ndarray,
    jac: np.ndarray,
    res: np.ndarray,
    groups: np.ndarray,
    clusters: np.ndarray,
    n: int = 400,
    seed: int = 0,
) -> np.ndarray:
    """Replicates (n, p) of `values` by a two-level bootstrap of a least-squares fit, linearized.

    jac (N, p), res (N,): Jacobian and residuals at the optimum (in the parameters of `values`);
    groups (N,): the window of each residual; clusters: the log of each window (index = window).
    Each replicate draws logs with replacement, then windows within each drawn log, and takes one
    Gauss-Newton step with those counts as weights.
    """
    ng = int(groups.max()) + 1
    p = jac.shape[1]
    H = np.zeros((ng, p, p))
    g = np.zeros((ng, p))
    np.add.at(H, groups, jac[:, :, None] * jac[:, None, :])
    np.add.at(g, groups, jac * res[:, None])
    rng = np.random.default_rng(seed)
    logs = np.unique(clusters)
    members = {c: np.flatnonzero(clusters == c) for c in logs}
    out = np.empty((n, p))
    for b in range(n):
        cnt = np.zeros(ng)
        for c in rng.choice(logs, len(logs)):
            m = members[c]
            np.add.at(cnt, rng.choice(m, len(m)), 1.0)
        Hb = np.tensordot(cnt, H, 1)
        gb = cnt @ g
        out[b] = values - np.linalg.lstsq(Hb, gb, rcond=None)[0]
    return out


def robust_std(samples: np.ndarray) -> np.ndarray:
    """Per-column standard deviation from the median absolute deviation (1.4826 MAD): a replicate
    whose resampled windows cannot see a parameter (a singular step) does not swamp it."""
    med = np.median(samples, axis=0)
    return 1.4826 * np.median(np.abs(samples - med), axis=0)


def prediction_error_fit(
    logs: Sequence[Log],
    base: FurutaParams | str,
    initial: np.ndarray | None = None,
    horizon: float = DEFAULT_HORIZON,
    cutoff: float = DEFAULT_CUTOFF,
    held: Sequence[bool] | None = None,
    known: dict[str, float] | None = None,
    torque_scale: float | None = None,
    max_windows: int | None = 400,
    max_nfev: int = 30,
    n_boot: int = 400,
    seed: int = 0,
    spring: bool = False,
    deadband: bool = False,
    delay: bool = False,
    per_log_bias: bool = False,
):
    """Fit NAMES-ordered constants to `logs` by short-horizon prediction error (module docstring).

    initial: start values (NAMES order; non-physical entries are replaced by the base's); the fit
    starts from whichever of it and the base's values predicts the windows better.
    known: lumped constants known in N m units ({"C3": ..., "C4": ...}); torque_scale: k = G / G_base
    if known (None: fitted when `known` is given, else 1). spring: also fit the arm spring K_theta and
    T_cable (else they stay at the base's K_theta and K_theta theta_rest). deadband, delay: also fit the
    amplifier's deadband [V] and the input delay [s] (<= MAX_DELAY; else the base's). per_log_bias: also fit
    a constant arm torque per log [N m] (a cable or an arm encoder zero that differs per session: with a
    spring K_theta, an offset d of theta's zero is a torque -K_theta d), T_cable of log i = T_cable + d_i;
    the returned T_cable is their mean and info["per_log_bias"] holds each log's (value, std; the std from a
    bootstrap over the windows of all logs together). Returns a `fit.Estimate` in the base's
    torque units whose std is the bootstrap's; info holds torque_scale and its std, active_bounds,
    windows, nfev, cost, `amplifier` (deadband, delay and their stds; `boot_amplifier` the replicates), the replicates (`boot`, `boot_k`: clipped to the bounds; `boot_unclipped`,
    `boot_k_unclipped`: as the Gauss-Newton steps gave them, whose spread is the data's resolution
    even where the value sits on a bound and `boot`'s spread is 0) and the initial states.
    """
    from .fit import Estimate
    from .split import beta

    base = as_params(base)
    known = dict(known or {})
    held = [False] * len(logs) if held is None else list(held)
    win = make_windows(logs, base, horizon, cutoff, held, max_windows=max_windows)
    q = count_resolution(base.encoder_cpr)
    sh = Shooter(win, q)
    br = beta(base)
    ref = np.array(
        [base.C1, base.C2, base.C3, base.C4, base.B_theta, base.Tf_theta, base.B_alpha, base.Tf_alpha, 0.0]
        + [base.K_theta, base.K_theta * base.theta_rest]
    )
    k0 = 1.0 if torque_scale is None else float(torque_scale)
    X_guess = win.x0.copy()
    starts = []
    for cand in [ref] + ([] if initial is None else [initial]):  # the base's values, and `initial`
        x = _start(cand, ref)
        for j, name in enumerate(_CONSTANTS):
            if name in known:
                x[j] = known[name] / k0
        if not x[0] > x[1] ** 2 / x[2]:
            x[0] = 1.05 * x[1] ** 2 / x[2]
        X = X_guess.copy()
        X[:, 2] += x[ALPHA_OFFSET]
        X, r, _ = sh.fit_x0(param_row(x, br), x[ALPHA_OFFSET], X, iters=5)
        starts.append((float(np.sum(r**2)), x, X))
    _, x_start, X_start = min(starts, key=lambda c: c[0])  # the start that predicts better
    nb = len(logs) if per_log_bias else 0  # per-log bias torques: z[14:14 + nb], about T_cable's start
    zs = np.concatenate([to_z(x_start, k0), [base.deadband, min(base.delay, win.max_delay)], np.zeros(nb)])
    zref = np.abs(to_z(ref))
    tau = base.torque_max
    floor = np.concatenate([0.05 * zref[:4], [0.01 * tau, 0.01 * tau, 1e-3 * base.C4, 1e-3 * base.C4]])
    spring_floor = np.maximum(np.abs(zs[10:12]), [0.01 * base.C4, 0.01 * tau])
    amp_floor = np.maximum(np.abs(zs[12:14]), [0.02, 1e-3])  # [V], [s]
    scale = np.concatenate(
        [np.maximum(np.abs(zs[:8]), floor), [q, 1.0], spring_floor, amp_floor, np.full(nb, 0.01 * tau)]
    )
    b_min = -motor_model(base)[1]  # -K_T^2/R in voltage drive: the model's back-EMF; 0 in current drive
    lo_all = (
        np.array(
            [0.0, 1e-6 * zref[1], 1e-6 * zref[2], 1e-6 * zref[3], b_min, 0, 0, 0, -np.inf, 1e-3, 0.0, -np.inf, 0.0, 0.0]
            + [-np.inf] * nb
        )
        / scale
    )
    hi_all = np.full(14 + nb, np.inf)
    hi_all[Z_DELAY] = win.max_delay / scale[Z_DELAY]
    free_j = [
        j
        for j in range(14 + nb)
        if not (
            (j < 4 and _CONSTANTS[j] in known)
            or (j == 9 and (torque_scale is not None or not known))
            or (j == 10 and not spring)
            or (j == 11 and (nb or not spring))
            or (j == 12 and not deadband)
            or (j == 13 and not delay)
        )
    ]
    if "C1" in known and 0 in free_j:
        free_j.remove(0)
    free = np.array(free_j)
    lo, hi = lo_all[free], hi_all[free]
    amp_free = bool(deadband or delay)
    zfull0 = zs / scale

    def full(zf):
        z = zfull0.copy()
        z[free] = zf
        return z * scale

    def values(zf):
        z = full(zf)
        v = from_z(z[:14], known)
        if nb:
            v[T_CABLE] += np.mean(z[14:])
        return v

    def prow_of(v, zf):
        """The parameter row(s) of values v at zf: one, or one per log with its bias."""
        row = param_row(v, br)
        if not nb:
            return row
        d = full(zf)[14:]
        rows = np.tile(row, (nb, 1))
        rows[:, _P_T_CABLE] += d - np.mean(d)
        return rows

    def log_bias(zf) -> np.ndarray:
        """Each log's T_cable [N m, the base's torque units] at zf."""
        return values(zf)[T_CABLE] + full(zf)[14:] - np.mean(full(zf)[14:])

    def amp(zf) -> tuple[float, float]:
        """(deadband [V], delay [s]) at zf."""
        z = full(zf)
        return float(z[Z_DEADBAND]), float(min(max(z[Z_DELAY], 0.0), win.max_delay))

    def replicates(Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Constants (NAMES order) and torque scale k of each bootstrap replicate."""
        return np.array([values(z) for z in Z]), np.array([full(z)[Z_TORQUE_SCALE] for z in Z])

    state = {"x0": X_start}

    def evaluate(zf):
        v = values(zf)
        if amp_free:
            sh.u, sh.u_old, sh.F = win.inputs(*amp(zf))
        X, r, Jx = sh.fit_x0(prow_of(v, zf), v[ALPHA_OFFSET], state["x0"], iters=2)
        state.update(x0=X, z=zf.copy(), r=r, Jx=Jx)
        return v, X, r, Jx

    def fun(zf):
        if "z" in state and np.array_equal(state["z"], zf):
            return state["r"].ravel()
        return evaluate(zf)[2].ravel()

    W = len(win)
    fd = [i for i, j in enumerate(free) if j not in (8, 12, 13)]  # parameter rows by finite differences
    fd_amp = [i for i, j in enumerate(free) if j in (12, 13)]  # input columns by finite differences

    def jac(zf):
        if "z" in state and np.array_equal(state["z"], zf):
            v, X, r, Jx = values(zf), state["x0"], state["r"], state["Jx"]
        else:
            v, X, r, Jx = evaluate(zf)
        rows, steps = [], []
        for i in fd:
            dz = zf.copy()
            steps.append(1e-4 * max(abs(zf[i]), 1.0))
            dz[i] += steps[-1]
            rows.append(np.atleast_2d(prow_of(values(dz), dz)))
        n = len(rows)
        R = rows[0].shape[0]  # rows per evaluation: 1, or one per log
        wrow = win.log_index if nb else np.zeros(W, np.int64)
        pidx = (np.arange(n)[:, None] * R + wrow[None, :]).ravel()
        sims = sh.angles(np.concatenate(rows), pidx, np.tile(X, (n, 1)), np.tile(np.arange(W), n))
        res = sh.residual(sims, np.tile(np.arange(W), n), v[ALPHA_OFFSET]).reshape(n, W, -1)
        Jg = np.zeros((W, r.shape[1], len(free)))
        for c, (i, h) in enumerate(zip(fd, steps)):
            Jg[:, :, i] = (res[c] - r) / h
        if fd_amp:
            Us, hs = [], []
            for i in fd_amp:
                dz = zf.copy()
                hs.append(1e-3 * max(abs(zf[i]), 1.0))
                dz[i] = dz[i] + hs[-1] if dz[i] + hs[-1] <= hi[i] else dz[i] - hs[-1]
                hs[-1] = dz[i] - zf[i]
                Us.append(win.inputs(*amp(dz)))
            na = len(fd_amp)
            sims = sh.angles(
                np.atleast_2d(prow_of(v, zf)),
                np.tile(wrow, na),
                np.tile(X, (na, 1)),
                np.arange(na * W),
                U=tuple(np.concatenate([x[c] for x in Us]) for c in range(3)),
                held=np.tile(win.held, na),
            )
            res = sh.residual(sims, np.tile(np.arange(W), na), v[ALPHA_OFFSET]).reshape(na, W, -1)
            for c, (i, h) in enumerate(zip(fd_amp, hs)):
                Jg[:, :, i] = (res[c] - r) / h
        if 8 in free:
            d_off = np.zeros((W, r.shape[1] // 2, 2))
            d_off[..., 1] = -scale[ALPHA_OFFSET] / q
            Jg[:, :, list(free).index(8)] = d_off.reshape(W, -1)
        Q, _ = np.linalg.qr(Jx)
        Jp = Jg - np.einsum("wri,wij->wrj", Q, np.einsum("wri,wrj->wij", Q, Jg))
        return Jp.reshape(-1, len(free))

    z0 = np.clip(zfull0[free], lo, hi)
    sol = least_squares(
        fun, z0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=max_nfev, ftol=1e-6, xtol=1e-6
    )
    v, X, r, _ = evaluate(sol.x)
    Jp = jac(sol.x)
    groups = np.repeat(np.arange(W), r.shape[1])
    zraw = bootstrap(sol.x, Jp, r.ravel(), groups, win.log_index, n_boot, seed)
    vb, kb = replicates(np.clip(zraw, lo, hi))
    vb_raw, kb_raw = replicates(zraw)
    labels = bound_labels(base)
    active = [
        labels[free[i]] if sol.active_mask[i] < 0 or free[i] != 13 else f"delay <= {win.max_delay:g} s (MAX_DELAY)"
        for i in np.flatnonzero(sol.active_mask)
    ]
    zb = np.clip(zraw, lo, hi)
    boot_amp = np.array([amp(z) for z in zb])
    db_v, dl_v = amp(sol.x)
    amp_std = robust_std(boot_amp)
    info = {
        "torque_scale": float(full(sol.x)[Z_TORQUE_SCALE]),
        "torque_scale_std": float(robust_std(kb[:, None])[0]),
        "torque_scale_fitted": 9 in free,
        "active_bounds": active,
        "windows": W,
        "horizon": horizon,
        "nfev": sol.nfev,
        "cost": float(sol.cost),
        "status": sol.message,
        "boot": vb,
        "boot_k": kb,
        "boot_unclipped": vb_raw,
        "boot_k_unclipped": kb_raw,
        "x0": X,
        "rms_counts": float(np.sqrt(np.mean(r**2))),
        "amplifier": {
            "deadband": db_v,
            "deadband_std": float(amp_std[0]) if deadband else 0.0,
            "deadband_fitted": bool(deadband),
            "delay": dl_v,
            "delay_std": float(amp_std[1]) if delay else 0.0,
            "delay_fitted": bool(delay),
        },
        "boot_amplifier": boot_amp,
    }
    if nb:  # each log's bias from replicates that keep every log (windows drawn across them): a log's own
        # value is not seen in a replicate that leaves the log out, which would shrink its spread
        zw = bootstrap(sol.x, Jp, r.ravel(), groups, np.zeros(W, int), n_boot, seed)
        lb = np.array([log_bias(z) for z in np.clip(zw, lo, hi)])
        info["per_log_bias"] = list(zip(log_bias(sol.x).tolist(), robust_std(lb).tolist()))
        info["boot_per_log_bias"] = lb
    return Estimate(v, robust_std(vb), f"prediction error ({horizon:g} s windows)", info)


# ------------------------------------------------------------------------------------- k-step fit
def _kstep_windows(
    log: Log,
    base: FurutaParams,
    H: float,
    held: bool,
    observe: float,
    stride: float,
    max_starts: int | None,
    cutoff: float,
) -> tuple[Windows, int]:
    """The k-step fit's windows (observe + H s from each start) and the observer's sample count."""
    win = make_windows([log], base, observe + H, cutoff, [held], stride=stride, max_windows=max_starts)
    return win, int(round(observe / win.dt))


def _kstep_sim(
    values: np.ndarray,
    base: FurutaParams,
    log: Log,
    H: float,
    held: bool,
    observe: float,
    stride: float,
    max_starts: int | None,
    cutoff: float,
    bias: bool = False,
) -> tuple[Windows, int, np.ndarray, np.ndarray]:
    """(windows, observer samples, simulated angles (W, L + 1, 2) [rad], observed states (W, 4 or 5)) of
    `kstep_fit`'s predictions; bias: the observer also fits a constant arm torque [N m] (added to
    T_cable) per start, the states' fifth column."""
    from .split import beta

    win, nobs = _kstep_windows(log, base, H, held, observe, stride, max_starts, cutoff)
    sh = Shooter(win, count_resolution(base.encoder_cpr))
    mask = np.zeros(win.u.shape[1] + 1)
    mask[: nobs + 1] = 1.0
    X0 = win.x0.copy()
    X0[:, 2] += values[ALPHA_OFFSET]
    if bias:
        X0 = np.column_stack([X0, np.zeros(len(X0))])
    prow = param_row(np.asarray(values, dtype=float), beta(base))
    X, _, _ = sh.fit_x0(prow, values[ALPHA_OFFSET], X0, iters=3, mask=mask)
    P, pidx = sh._rows(prow, X, np.arange(len(win)))
    sim = sh.angles(P, pidx, X, np.arange(len(win)))
    return win, nobs, sim, X


def kstep_predictions(
    values: np.ndarray,
    base: FurutaParams | str,
    log: Log,
    horizons: Sequence[float] = HORIZONS,
    held: bool = False,
    observe: float = OBSERVE,
    stride: float = 0.02,
    max_starts: int | None = 60,
    cutoff: float = DEFAULT_CUTOFF,
    bias: bool = False,
) -> dict[float, dict[str, np.ndarray]]:
    """`kstep_fit`'s predictions themselves: per horizon [s], the time each prediction is for ("t" [s],
    t0 + horizon on the log's clock) and per angle the logged and the predicted values [rad] there
    (alpha in the log's convention, the model's offset taken off)."""
    win, nobs, sim, _ = _kstep_sim(
        values, as_params(base), log, max(horizons), held, observe, stride, max_starts, cutoff, bias
    )
    out: dict[float, dict[str, np.ndarray]] = {}
    for h in horizons:
        k = nobs + int(round(h / win.dt))
        q = {
            "t": log.t[win.start + k],
            "alpha": win.alpha[:, k],
            "alpha_predicted": sim[:, k, 1] - values[ALPHA_OFFSET],
        }
        if not held:
            q.update(theta=win.theta[:, k], theta_predicted=sim[:, k, 0])
        out[float(h)] = q
    return out


def observer_bias(
    values: np.ndarray,
    base: FurutaParams | str,
    log: Log,
    observe: float = OBSERVE,
    stride: float = 0.02,
    max_starts: int | None = 60,
    cutoff: float = DEFAULT_CUTOFF,
) -> np.ndarray:
    """The arm bias torque [N m, values' torque units] that `kstep_fit(..., bias=True)`'s observer fits at
    each start from its `observe` s before it only, beyond the model's T_cable (W,)."""
    return _kstep_sim(values, as_params(base), log, 0.0, False, observe, stride, max_starts, cutoff, True)[3][:, 4]


def kstep_fit(
    values: np.ndarray,
    base: FurutaParams | str,
    log: Log,
    horizons: Sequence[float] = HORIZONS,
    held: bool = False,
    observe: float = OBSERVE,
    stride: float = 0.02,
    max_starts: int | None = 60,
    cutoff: float = DEFAULT_CUTOFF,
    bias: bool = False,
) -> dict[float, dict[str, float]]:
    """k-step-ahead prediction NRMSE fit [%] per horizon [s] and angle.

    At start times t0 every `stride` s (at most `max_starts`, spread evenly) the model state at t0 - `observe` is fitted to the samples in
    [t0 - observe, t0] only (a least-squares observer, no later data), then the model runs on with
    the logged command; the prediction of each angle `horizon` s after t0 is compared with the log.
    The log's own noise bounds what any model can score: see `kstep_ceiling`. bias: the observer
    also fits a constant arm torque [N m] per start from the same samples (a session's own cable bias or
    arm encoder zero), which the prediction keeps.
    """
    predictions = kstep_predictions(values, base, log, horizons, held, observe, stride, max_starts, cutoff, bias)
    angles = ("alpha",) if held else ("theta", "alpha")
    return {h: {a: nrmse_fit(q[a], q[f"{a}_predicted"]) for a in angles} for h, q in predictions.items()}


def kstep_ceiling(
    base: FurutaParams | str,
    log: Log,
    horizons: Sequence[float] = HORIZONS,
    held: bool = False,
    observe: float = OBSERVE,
    stride: float = 0.02,
    max_starts: int | None = 60,
    cutoff: float = DEFAULT_CUTOFF,
) -> dict[float, dict[str, float]]:
    """The k-step fit [%] that a perfect prediction of the true angles would score on `log`, per
    horizon [s] and angle: 100 (1 - sqrt(N) sigma_n / ||y - mean(y)||) over `kstep_fit`'s N samples y,
    sigma_n the log's measurement noise (`signals.noise_std`: encoder quantization plus sensor
    noise). A balanced pendulum moves a few counts, so its alpha ceiling can sit near 90 %."""
    base = as_params(base)
    win, nobs = _kstep_windows(log, base, max(horizons), held, observe, stride, max_starts, cutoff)
    signals = {"alpha": (np.unwrap(log.alpha), win.alpha)}
    if not held:
        signals = {"theta": (log.theta, win.theta), **signals}
    angles = {name: (noise_std(x, log.dt), at) for name, (x, at) in signals.items()}  # once per log
    out: dict[float, dict[str, float]] = {}
    for h in horizons:
        k = nobs + int(round(h / win.dt))
        out[float(h)] = {}
        for name, (sigma, at) in angles.items():
            y = at[:, k]
            den = np.linalg.norm(y - y.mean())
            out[float(h)][name] = float(100.0 * (1.0 - np.sqrt(len(y)) * sigma / den))
    return out
