"""Pacing on absolute deadlines: sleep most of the way, then spin on time.perf_counter for the rest."""

from __future__ import annotations

import time
from typing import Callable

#: Default busy-wait before a deadline [s]: covers the sleep's wake-up latency on a loaded machine.
SPIN = 0.0005


def sleep_until(deadline: float, spin: float = SPIN, wait: Callable[[float], object] = time.sleep) -> float:
    """Return at `deadline` (a time.perf_counter value) or at once if it has passed; returns the lateness [s].

    Until `spin` before it, `wait(seconds)` is called (time.sleep, or a reader that returns early when
    bytes arrive, such as `Rig.absorb`); then it spins.
    """
    while (left := deadline - time.perf_counter()) > spin:
        wait(left - spin)
    while (now := time.perf_counter()) < deadline:
        pass
    return now - deadline
