"""Start-up transients of a log: the seconds to leave out before the run is the rig's own dynamics.

A lab's balance run starts with a hand holding the pendulum up and letting go while the controller
already runs: the command kicks to the rail and then pushes against a held (or sticking) arm that
barely moves, and the loop takes a few tenths of a second to settle once released. Neither part is
free dynamics. `start_transient(log)` finds its end from the log alone:

1. r(t), the RMS of the command over a centred `window` (0.1 s) [V], and the log's quiet level
   r_q, its 10th percentile (the settled loop's command; 0 for a log without command);
2. the held phase: the initial run of samples where the command is at the rail (|V| >= 0.99 max |V|)
   or above its quiet level (r > r_q) while neither joint moves (each angle's range over the window
   at most HELD_COUNTS encoder counts, the reading's noise: a hand holds the rig), if it lasts at
   least a window (a shorter one is a moment of stiction or a kick, which the settling covers);
3. the settling: from the held phase's end, the first time from which r stays <= factor r_q for
   `settle` (0.2 s) [s].

The transient ends there (0 for a log that starts settled: an open-loop chirp or multisine whose
level does not change, a free decay). A log with no such settled stretch in its first
MAX_FRACTION raises ValueError (give the seconds instead).
"""

from __future__ import annotations

import numpy as np

from furuta_gym.sim.sensors import count_resolution

from .logs import Log

#: Window of the command's RMS and of the arm's range [s].
WINDOW = 0.1
#: How long the command must stay settled [s].
SETTLE = 0.2
#: Settled: the command's RMS at most FACTOR x the log's quiet level [-].
FACTOR = 2.0
#: The arm "barely moves": its angle's range over the window under this many counts.
HELD_COUNTS = 2
#: The transient must end within this fraction of the log [-].
MAX_FRACTION = 0.5
#: What `skip` is for the detected transient.
AUTO = "auto"


def _centred(x: np.ndarray, n: int, how: str) -> np.ndarray:
    """Centred running RMS ("rms") or range ("ptp") of x over n samples (shorter at the edges)."""
    h = n // 2
    i = np.arange(len(x))
    lo, hi = np.clip(i - h, 0, len(x)), np.clip(i + h + 1, 0, len(x))
    if how == "rms":
        c = np.concatenate([[0.0], np.cumsum(x * x)])
        return np.sqrt(np.maximum(c[hi] - c[lo], 0.0) / (hi - lo))
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    return maximum_filter1d(x, n, mode="nearest") - minimum_filter1d(x, n, mode="nearest")


def start_transient(
    log: Log, cpr: int | None = None, window: float = WINDOW, settle: float = SETTLE, factor: float = FACTOR
) -> float:
    """Seconds from the log's start to the end of its start-up transient (module docstring); `cpr`
    the arm encoder's counts/rev (default: the log's grid, else 4096)."""
    from .diagnose import encoder_cpr

    for name, x in (("window", window), ("settle", settle), ("factor", factor)):
        if not (np.isfinite(x) and x > 0):
            raise ValueError(f"start_transient: {name} must be > 0, got {x!r}")
    n = max(1, int(round(window / log.dt)))
    m = max(1, int(round(settle / log.dt)))
    v = np.asarray(log.voltage, dtype=float)
    r = _centred(v, n, "rms")
    quiet = float(np.percentile(r, 10))
    calm = r <= factor * quiet
    cpr = cpr or encoder_cpr(log.theta) or 4096
    tol = (HELD_COUNTS + 0.5) * count_resolution(cpr)
    still = (_centred(np.asarray(log.theta, dtype=float), n, "ptp") <= tol) & (
        _centred(np.unwrap(np.asarray(log.alpha, dtype=float)), n, "ptp") <= tol
    )
    vmax = float(np.max(np.abs(v)))
    held = (vmax > 0) & (np.abs(v) >= 0.99 * vmax) | (still & (r > quiet))
    start = int(np.argmin(held)) if not held.all() else len(v)
    if start < n:  # shorter than the window: a moment of stiction, or a kick the settling covers
        start = 0
    else:  # the centred window sees the release half a window early
        start = min(start + n // 2, len(v))
    bad = np.concatenate([[0], np.cumsum(~calm[start:])])
    ok = np.flatnonzero(bad[m:] - bad[:-m] == 0) if len(bad) > m else np.array([], int)
    end = start + int(ok[0]) if len(ok) else len(v)
    t = float(log.t[min(end, len(v) - 1)] - log.t[0])
    if end >= len(v) or t > MAX_FRACTION * log.duration:
        raise ValueError(
            f"{log.name}: no start-up transient end found in its first {MAX_FRACTION * log.duration:.3g} s (the "
            f"command's {window:g} s RMS never stays within {factor:g} x its quiet level for {settle:g} s): "
            "give --skip SECONDS"
        )
    return t
