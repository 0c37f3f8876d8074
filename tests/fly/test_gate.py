"""The feed gate on plain numbers: which fixes pass, which wait at a period boundary, and when a period completed."""

from __future__ import annotations

import asyncio
import math

from gcs.fly.gate import FeedGate


def test_dry_run_holds_everything_after_the_first_fix_until_period_0_is_planned():
    g = FeedGate(hold_first=True)
    assert g.offer(100.0, wall=1.0)  # the first fix sets the hold and the anchor
    assert g.t_first == 100.0 and g.hold_t == 100.0
    assert g.offer(100.0, wall=1.0)  # the same feed time is still "the first fixes"
    assert not g.offer(101.0, wall=1.1)  # the future waits
    assert g.holding and g.clock(100.0) == 101.0  # the feed clock counts the held fix
    assert g.boundary_wall is None  # no period open yet: nothing to time


def test_live_lets_fixes_flow_until_the_first_period_opens():
    g = FeedGate(hold_first=False)
    for t in (5.0, 6.0, 1e6):
        assert g.offer(t, wall=0.0)
    assert g.t_first == 5.0 and not g.holding


def test_boundary_fix_is_held_and_timed_then_released():
    g = FeedGate(hold_first=False)
    g.offer(0.0, wall=0.0)
    g.open_period(30.0)
    assert g.offer(30.0, wall=10.0)  # a fix stamped exactly at the boundary belongs to the period
    assert g.boundary_wall is None
    assert not g.offer(30.5, wall=10.2)  # the first fix past it completes the period, and is held
    assert g.boundary_wall == 10.2 and g.held_t == 30.5
    g.mark_boundary(99.0)  # the controller's own mark does not move the time the fix arrived
    assert g.boundary_wall == 10.2
    g.passed()
    assert not g.holding and g.clock(30.0) == 30.0
    g.open_period(60.0)  # the next period: timing starts over
    assert g.boundary_wall is None
    g.mark_boundary(42.0)  # passed without a held fix (e.g. the feed ended): the controller's time
    assert g.boundary_wall == 42.0


def test_a_fix_between_hold_and_boundary_is_held_but_does_not_time_the_period():
    g = FeedGate(hold_first=True)
    g.offer(0.0, wall=0.0)
    g.boundary_t = 60.0  # waiting for decision time 60 while the hold is still at 0
    assert not g.offer(10.0, wall=1.0)
    assert g.boundary_wall is None


def test_wait_release_returns_once_the_hold_moves_past_the_fix():
    async def run() -> list[str]:
        g = FeedGate(hold_first=True)
        g.offer(0.0, wall=0.0)
        assert not g.offer(31.0, wall=0.0)
        events: list[str] = []

        async def pump() -> None:
            await g.wait_release(31.0)
            g.passed()
            events.append("passed")

        task = asyncio.create_task(pump())
        await asyncio.sleep(0.01)
        g.open_period(30.0)  # not far enough: still held
        await asyncio.sleep(0.01)
        events.append("after 30")
        g.open_period(60.0)
        await asyncio.wait_for(task, 1.0)
        return events

    assert asyncio.run(run()) == ["after 30", "passed"]


def test_clock_is_the_later_of_collector_and_held_fix():
    g = FeedGate(hold_first=False)
    assert g.clock(-math.inf) == -math.inf
    g.offer(1.0, wall=0.0)
    g.open_period(2.0)
    g.offer(5.0, wall=0.0)
    assert g.clock(1.0) == 5.0 and g.clock(7.0) == 7.0
