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

    def __init__(self, hold_first: bool, warmup_s: float = 0.0) -> None:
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

    def mark_boundary(self, wall: float) -> None:
        """The period's boundary was passed at ``wall`` (if no held fix already said when)."""
        if self.boundary_wall is None:
            self.boundary_wall = wall

    @property
    def holding(self) -> bool:
        return self.held_t > -math.inf

    def clock(self, collector_clock: float) -> float:
        """Latest feed time seen, including a fix held back at a period boundary."""
        return max(collector_clock, self.held_t)
