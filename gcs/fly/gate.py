"""The feed gate: where the feed pump may run ahead of the controller's decisions, and where it must wait.

A dry run replays a file as fast as it is consumed, so without a gate a fix from
after the next decision time would reach the collector before the controller
took that period's window: the future would leak into the past. The pump offers
every fix to the gate; a fix past the *hold time* waits until the controller
has taken its window and moves the hold on (:meth:`FeedGate.open_period`).

The gate also remembers when (wall clock) the fix that completed a period
arrived, which is where the controller's tick latency starts, and the feed time
of the first fix, on which decision times are anchored (a live run starts
planning only once airborne; anchoring on the feed makes it decide on the same
windows as a dry run).

For a live feed, whose time *is* the wall clock (``wall_skew_s`` set), the gate
also bounds the feed clock by the wall clock: it never reads more than
``wall_skew_s`` ahead of it, whatever a fix says, and it moves on with the wall
clock (``grace_s`` behind it) when the feed is silent, so decision times come on
the wall clock's periods whether or not fixes arrive.

Plain state and one :class:`asyncio.Event`; no I/O, no clock of its own (the
caller passes wall times), so it is unit-tested on plain numbers.
"""

from __future__ import annotations

import asyncio
import math


class FeedGate:
    """Hold fixes past the next decision time until the controller has taken its window.

    ``hold_first``: hold everything after the first fix's time until the initial
    placement has been planned (a dry run plans period 0 on the very first
    fixes); otherwise (live) fixes flow freely until the first period opens.
    """

    def __init__(
        self, hold_first: bool, warmup_s: float = 0.0, wall_skew_s: float | None = None, grace_s: float = 0.0
    ) -> None:
        self.wall_skew_s = wall_skew_s  # None: the feed keeps its own time (a replay); no wall-clock bound
        self.grace_s = grace_s  # a silent live feed: the clock trails the wall clock by this much
        self.hold_t: float | None = None if hold_first else math.inf  # fixes after this wait (None: first fix's t)
        self.warmup_s = warmup_s  # with hold_first: let this much feed time through before the initial slot
        self.held_t = -math.inf  # feed time of the fix waiting at the gate (-inf: none)
        self.boundary_t = math.inf  # the decision time the controller waits for
        self.boundary_wall: float | None = None  # wall time the fix completing that period arrived
        self.t_first: float | None = None  # feed time of the first fix: decision times are anchored on it
        self._resume = asyncio.Event()

    def offer(self, t: float, wall: float) -> bool:
        """A fix stamped ``t`` arrived at wall time ``wall``: True if it may go into the collector now.

        False means hold it: the caller awaits :meth:`wait_release` and then calls :meth:`passed`.
        """
        if self.hold_t is None:
            self.hold_t = t + self.warmup_s
        if self.t_first is None:
            self.t_first = t
        if t <= self.hold_t:
            return True
        if self.boundary_wall is None and t >= self.boundary_t:
            self.boundary_wall = wall  # the fix that completes the period arrived now
        self.held_t = t
        return False

    async def wait_release(self, t: float) -> None:
        """Wait until a fix stamped ``t`` may pass (the controller moved the hold past it)."""
        while self.hold_t is not None and t > self.hold_t:
            self._resume.clear()
            await self._resume.wait()

    def passed(self) -> None:
        """The held fix went into the collector."""
        self.held_t = -math.inf

    def release_until(self, t: float) -> None:
        """Let every fix up to feed time ``t`` through."""
        self.hold_t = t
        self._resume.set()

    def open_period(self, boundary_t: float) -> None:
        """The controller now waits for decision time ``boundary_t``: fixes up to it pass, later ones are held."""
        self.boundary_t, self.boundary_wall = boundary_t, None
        self.release_until(boundary_t)

    def move_boundary(self, boundary_t: float) -> None:
        """Skip ahead to decision time ``boundary_t`` within the same wait (the period's timing is kept)."""
        self.boundary_t = boundary_t
        self.release_until(boundary_t)

    def mark_boundary(self, wall: float) -> None:
        """The period's boundary was passed at ``wall`` (if no held fix already said when)."""
        if self.boundary_wall is None:
            self.boundary_wall = wall

    @property
    def holding(self) -> bool:
        return self.held_t > -math.inf

    def clock(self, collector_clock: float, wall_t: float | None = None) -> float:
        """Latest feed time seen, including a fix held back at a period boundary.

        With a wall-clock bound and ``wall_t`` (Unix seconds): never ahead of
        ``wall_t + wall_skew_s``, never behind ``wall_t - grace_s``.
        """
        seen = max(collector_clock, self.held_t)
        if self.wall_skew_s is None or wall_t is None:
            return seen
        return min(max(seen, wall_t - self.grace_s), wall_t + self.wall_skew_s)

    def wall_wait_s(self, feed_t: float, wall_t: float) -> float | None:
        """Wall seconds until the wall clock alone takes the feed clock past ``feed_t`` (None: no wall bound)."""
        if self.wall_skew_s is None:
            return None
        return max(0.0, feed_t + self.grace_s - wall_t)
