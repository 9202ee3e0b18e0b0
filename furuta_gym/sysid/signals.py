"""Zero-phase filtering and derivatives of sampled encoder angles."""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, sosfiltfilt

#: Default low-pass corner for angles before differentiation [Hz].
DEFAULT_CUTOFF = 8.0


def lowpass(x: np.ndarray, dt: float, cutoff: float = DEFAULT_CUTOFF, order: int = 4, axis: int = 0) -> np.ndarray:
    """Zero-phase Butterworth low-pass (forward-backward, so 2*order poles, no lag) [Hz]."""
    nyq = 0.5 / dt
    if not 0 < cutoff < nyq:
        raise ValueError(f"cutoff must be in (0, {nyq:g}) Hz for dt = {dt:g} s, got {cutoff!r}")
    sos = butter(order, cutoff / nyq, output="sos")
    return sosfiltfilt(sos, x, axis=axis, padtype="odd", padlen=min(x.shape[axis] - 1, int(3 / (cutoff * dt))))


def derivatives(x: np.ndarray, dt: float, cutoff: float = DEFAULT_CUTOFF) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(filtered x, dx/dt, d2x/dt2) by zero-phase low-pass then central differences."""
    xf = lowpass(np.asarray(x, dtype=float), dt, cutoff)
    xd = np.gradient(xf, dt)
    xdd = np.gradient(xd, dt)
    return xf, xd, xdd


def noise_std(x: np.ndarray, dt: float, cutoff: float | None = None) -> float:
    """Measurement-noise std of a sampled angle [rad]: the RMS of what a zero-phase low-pass at
    `cutoff` [Hz] (default min(50, 0.2 / dt)) removes, divided by sqrt(1 - 2 cutoff dt), the share of
    white noise above the cutoff. Motion faster than the cutoff counts as noise (an overestimate)."""
    fc = min(50.0, 0.2 / dt) if cutoff is None else cutoff
    x = np.asarray(x, dtype=float)
    return float(np.std(x - lowpass(x, dt, fc)) / np.sqrt(1.0 - 2.0 * fc * dt))


def wrap_hanging(alpha: np.ndarray) -> np.ndarray:
    """Pendulum angle from hanging, alpha - pi wrapped to [-pi, pi) [rad]."""
    return np.mod(np.asarray(alpha, dtype=float), 2 * np.pi) - np.pi


def nrmse_fit(measured: np.ndarray, simulated: np.ndarray) -> float:
    """NRMSE fit [%]: 100 (1 - ||y - y_sim|| / ||y - mean(y)||); 100 is perfect, can go negative."""
    y = np.asarray(measured, dtype=float)
    den = np.linalg.norm(y - y.mean())
    if den == 0:
        raise ValueError("NRMSE fit is undefined for a constant measured signal")
    return float(100.0 * (1.0 - np.linalg.norm(y - np.asarray(simulated)) / den))
