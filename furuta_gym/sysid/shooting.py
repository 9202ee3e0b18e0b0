"""Batched short-horizon simulation of the seed's equations of motion (compiled, for shooting fits).

`simulate_batch` integrates many windows at once by classical RK4, each with its own lumped
constants, initial state and per-sample input. The model is the regressor's (see `fit`):

    M = [[C1 + b s^2, C2 c], [C2 c, C3]],  s, c = sin, cos alpha,  b = beta C3
    M qdd = [T - B_theta thd - Tf_theta sg(thd) - K_theta theta + T_cable - 2 b s c ad thd + C2 s ad^2,
             -B_alpha ad - Tf_alpha sg(ad) + b s c thd^2 + C4 s]

with sg(v) = tanh(v / SIGN_EPS), a smooth Coulomb term, and the arm spring K_theta (theta - theta_rest)
written as K_theta theta - T_cable, T_cable = K_theta theta_rest (linear in both) (the MuJoCo model's friction constraint
sticks; below SIGN_EPS the two differ). The motor torque is T = clip(g u - d theta_dot, +-T_max):
current drive u is the torque itself (g = 1, d = 0), voltage drive u = clip(K_A V, +-V_supply) with
g = K_T/R and back-EMF d = K_T^2/R evaluated inside the step. With the arm held, theta_dot = 0. An input
delayed by a fraction of a sample switches from the previous sample's input to this one's inside the
sample (two integrated parts, smooth in the fraction).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from furuta_gym.sim.params import FurutaParams

#: Velocity scale of the smooth sign in the Coulomb terms [rad/s].
SIGN_EPS = 0.01
#: Largest integration substep [s].
MAX_SUBSTEP = 1e-3


def motor_model(base: FurutaParams) -> np.ndarray:
    """(g, d, T_max) of `simulate_batch` for the base rig's drive (see module docstring)."""
    if base.drive == "voltage":
        return np.array([base.K_T / base.R, base.K_T**2 / base.R, base.K_T * base.i_max])
    return np.array([1.0, 0.0, np.inf])


@njit(cache=True)
def _accel(P, x0, x1, x2, x3, T, held, eps):
    C1, C2, C3, C4, b, Bth, Tfth, Bal, Tfal = P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8]
    s, c = np.sin(x2), np.cos(x2)
    if held:
        return 0.0, (C4 * s - Bal * x3 - Tfal * np.tanh(x3 / eps)) / C3
    r1 = T - Bth * x1 - Tfth * np.tanh(x1 / eps) - 2.0 * b * s * c * x3 * x1 + C2 * s * x3 * x3 - P[9] * x0 + P[10]
    r2 = -Bal * x3 - Tfal * np.tanh(x3 / eps) + b * s * c * x1 * x1 + C4 * s
    m11, m12, m22 = C1 + b * s * s, C2 * c, C3
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@njit(cache=True)
def _torque(u, thd, g, d, tmax):
    return min(max(g * u - d * thd, -tmax), tmax)


@njit(cache=True)
def _rk4(p, a, b_, c_, e, u, h, n, hl, g, d, tmax, eps):
    """n RK4 steps of h [s] under the held input u; returns the state (theta, thd, alpha, ad)."""
    for _ in range(n):
        k1a, k1c = _accel(p, a, b_, c_, e, _torque(u, b_, g, d, tmax), hl, eps)
        b2, e2 = b_ + 0.5 * h * k1a, e + 0.5 * h * k1c
        k2a, k2c = _accel(p, a + 0.5 * h * b_, b2, c_ + 0.5 * h * e, e2, _torque(u, b2, g, d, tmax), hl, eps)
        b3, e3 = b_ + 0.5 * h * k2a, e + 0.5 * h * k2c
        k3a, k3c = _accel(p, a + 0.5 * h * b2, b3, c_ + 0.5 * h * e2, e3, _torque(u, b3, g, d, tmax), hl, eps)
        b4, e4 = b_ + h * k3a, e + h * k3c
        k4a, k4c = _accel(p, a + h * b3, b4, c_ + h * e3, e4, _torque(u, b4, g, d, tmax), hl, eps)
        a += h / 6.0 * (b_ + 2.0 * b2 + 2.0 * b3 + b4)
        c_ += h / 6.0 * (e + 2.0 * e2 + 2.0 * e3 + e4)
        b_ += h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        e += h / 6.0 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
    return a, b_, c_, e


@njit(cache=True)
def simulate_batch(P, pidx, X0, U, widx, held, motor, dt, nsub, eps, out, U_old, F):
    """Angles of each rollout r at samples 0..L into out[r] (L+1, 2): theta, alpha (true frame).

    P (np, columns.N_PARAMS) parameter rows (`columns.PARAM_COLUMNS`), pidx (nr,) row of each rollout; X0 (nr, 4) initial states; U (nw, L)
    inputs and held (nw,) arm-held flags per window, widx (nr,) window of each rollout; motor (3,)
    g, d, T_max; dt sample period [s], nsub substeps per sample, eps sign scale [rad/s]. A delayed
    input (a staircase delayed by a fraction F[w] of a sample more than U's whole samples): over the
    first F[w] dt of sample k the input is U_old[w, k] (the sample before's), then U[w, k], each part
    integrated in nsub substeps; F[w] = 0: U alone, nsub substeps of dt / nsub.
    """
    h = dt / nsub
    g, d, tmax = motor[0], motor[1], motor[2]
    L = U.shape[1]
    for r in range(X0.shape[0]):
        p = P[pidx[r]]
        w = widx[r]
        hl = held[w]
        f = F[w]
        a, b_, c_, e = X0[r, 0], X0[r, 1], X0[r, 2], X0[r, 3]
        if hl:
            b_ = 0.0
        out[r, 0, 0], out[r, 0, 1] = a, c_
        for k in range(L):
            if f > 0.0:
                a, b_, c_, e = _rk4(p, a, b_, c_, e, U_old[w, k], f * dt / nsub, nsub, hl, g, d, tmax, eps)
                a, b_, c_, e = _rk4(p, a, b_, c_, e, U[w, k], (1.0 - f) * dt / nsub, nsub, hl, g, d, tmax, eps)
            else:
                a, b_, c_, e = _rk4(p, a, b_, c_, e, U[w, k], h, nsub, hl, g, d, tmax, eps)
            out[r, k + 1, 0], out[r, k + 1, 1] = a, c_
    return out
