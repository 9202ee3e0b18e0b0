"""rig.settle's loop against a stub rig: the stall limit, a fault, the upright wait (FurutaReal-v0's balance reset)."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import pytest

from furuta_gym.rig.client import RigError
from furuta_gym.rig.settle import home, wait_still


class StubRig:
    """Answers POLL with `states` in turn (None: no reply), the last one again once they run out."""

    spec = "stub:rig"
    reply_timeout = 0.005
    info = SimpleNamespace(theta_cpr=4096, alpha_cpr=4096)

    def __init__(self, states: list) -> None:
        self.states, self.disabled, self.polled = list(states), 0, []

    def poll(self, timeout: float) -> object:
        s = self.states.pop(0) if len(self.states) > 1 else self.states[0]
        self.polled.append(s)
        if s is None:  # a reply that does not come: the link waits for it
            time.sleep(timeout)
        return s

    def absorb(self, timeout: float) -> None:
        pass

    def disable(self) -> bool:
        self.disabled += 1
        return True

    def home(self) -> None:
        self.homed_after = list(self.polled)


def state(alpha_count: int = 0, faults: int = 0) -> SimpleNamespace:
    return SimpleNamespace(theta_count=0, alpha_count=alpha_count, faulted=False, faults=faults)


def test_a_stalled_link_is_an_error_naming_the_rig_with_it_disabled():
    rig = StubRig([state(), None])
    with pytest.raises(RigError, match=r"stub:rig: no STATE within 50 ms .*while waiting for .*; rig disabled"):
        wait_still(rig, seconds=1.0, stall_timeout=0.05)  # real time: 10 ms a sample
    assert rig.disabled == 1
    rig = StubRig([state(), None])  # without a stall limit: the settle timeout
    with pytest.raises(RigError, match=r"timed out after 0.2 s waiting for the pendulum to hang still"):
        wait_still(rig, timeout=0.2)
    with pytest.raises(ValueError, match="stall_timeout"):
        wait_still(StubRig([state()]), stall_timeout=0.0)


def test_fault_bits_stop_the_wait_with_the_rig_disabled():
    rig = StubRig([state(), state(faults=1)])
    with pytest.raises(
        RigError, match=r"stub:rig: fault .* while waiting for the pendulum to hang still; rig disabled"
    ):
        wait_still(rig, time_scale=math.inf)
    assert rig.disabled == 1


def test_the_upright_wait_takes_a_pendulum_held_still_near_upright_only():
    upright = 2048  # alpha = pi + pi: upright
    held = wait_still(StubRig([state(upright)]), time_scale=math.inf, upright_within=0.2)
    assert held.alpha_count == upright
    assert wait_still(StubRig([state(0)]), time_scale=math.inf).alpha_count == 0  # hanging
    with pytest.raises(
        RigError, match=r"timed out after 0.3 s waiting for the pendulum to be held within 0.2 rad of upright"
    ):
        wait_still(StubRig([state(0)]), time_scale=math.inf, timeout=0.3, upright_within=0.2)
    with pytest.raises(RigError, match="hang still"):  # held upright is not hanging
        wait_still(StubRig([state(upright)]), time_scale=math.inf, timeout=0.3)


def test_home_waits_for_a_swinging_pendulum_to_rest_then_zeroes_where_it_hangs():
    """A swing that decays to rest at an arbitrary count (not homed: no angle check); HOME only then."""
    swing = [state(int(300 * math.cos(k / 5) * 0.9**k) + 777) for k in range(80)]
    rig = StubRig(swing + [state(777)])
    rest = home(rig, time_scale=math.inf)
    last = [s.alpha_count for s in rig.homed_after[-50:]]  # 0.5 s at 10 ms
    assert rest.alpha_count == last[-1] and max(last) - min(last) <= 2
    first = [s.alpha_count for s in rig.homed_after[:50]]
    assert max(first) - min(first) > 100  # it did swing: HOME waited through it
    rig = StubRig([state(700 + 100 * (k % 2)) for k in range(200)])  # swinging on: refused, nothing zeroed
    with pytest.raises(RigError, match=r"stub:rig: timed out after 0.3 s waiting for the pendulum to hang still"):
        home(rig, time_scale=math.inf, timeout=0.3)
    assert not hasattr(rig, "homed_after") and rig.disabled == 1
