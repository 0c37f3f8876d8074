"""Fixes, their validation, and the sampler that turns a stream of fixes into per-UE histories.

A feed is an async iterator of :class:`Fix`. Whatever the source (a replayed
file, the synthetic crowd, a live UDP socket), a bad fix is never fatal: it is
skipped and counted under a reason in :class:`DropCounter`, and the counts go
into the flight log so an operator can see that a phone sent garbage rather
than guess why a UE vanished.

:class:`Collector` is the paper's "collect the positions of all UEs every
lambda seconds for tau seconds": it samples every UE's latest fix on a fixed
grid of feed time (not wall time, so a time-compressed replay and a dry-run
give the same histories as the live run) and keeps the last ``window_s``.
"""

from __future__ import annotations

import math
from collections import Counter, OrderedDict, deque
from collections.abc import AsyncIterator, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..data.fixes import BadFix, Fix, parse_fix

__all__ = ["BadFix", "Collector", "DropCounter", "Fix", "FixFeed", "Window", "collect", "parse_fix"]


@dataclass
class DropCounter:
    """Fixes seen and dropped by reason; also rejects a UE's fix that goes back in time.

    ``forget_s``: a UE not heard of for this long (in feed time, behind the newest
    fix) is forgotten, so a stream of ever-new ids cannot grow the memory of
    last times without bound. A live feed sets it (its fixes are bounded against
    the wall clock, so a forgotten UE's old fix cannot come back); a replay of a
    file keeps every id (the file bounds them).
    """

    received: int = 0
    accepted: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    forget_s: float = math.inf
    #: The plausibility gate (a live feed sets it): a UE's fix is ``implausible`` when it lies further from
    #: the UE's previous fix than this speed allows over their time difference (plus ``slack_m`` of GPS error),
    #: or when its stamp runs more than ``max_ahead_s`` further ahead of the receive clock than the previous
    #: one did (a fix stamped in the future would drop the UE's next true fixes as ``time_backwards``).
    max_speed_m_s: float = math.inf
    max_ahead_s: float = math.inf
    slack_m: float = 50.0
    _last_t: OrderedDict[str, float] = field(default_factory=OrderedDict, repr=False)  # least recently heard first
    _newest_t: float = field(default=-math.inf, repr=False)
    #: this many implausible fixes in a row that agree with each other re-anchor the UE's track there (a UE
    #: whose first fix was the spoofed one is not held by it for ever; one spoofed fix never moves a UE)
    reanchor_after: int = 3
    _track: dict[str, tuple[float, float, float, float]] = field(default_factory=dict, repr=False)
    _cand: dict[str, tuple[tuple[float, float, float, float], int]] = field(default_factory=dict, repr=False)

    def drop(self, reason: str, n: int = 1) -> None:
        """Count ``n`` records that never became a fix."""
        self.received += n
        self.dropped[reason] += n

    def refuse(self, reason: str) -> None:
        """A fix this counter accepted was turned away later (e.g. ``too_many_ues`` by the collector)."""
        self.accepted -= 1
        self.dropped[reason] += 1

    def _remember(self, ue_id: str, t: float) -> None:
        self._last_t[ue_id] = t
        self._last_t.move_to_end(ue_id)
        self._newest_t = max(self._newest_t, t)
        horizon = self._newest_t - self.forget_s
        while self._last_t:
            oldest = next(iter(self._last_t))
            if self._last_t[oldest] >= horizon:
                break
            del self._last_t[oldest]
            self._track.pop(oldest, None)
            self._cand.pop(oldest, None)

    @property
    def tracked(self) -> int:
        """UE ids whose last time is remembered."""
        return len(self._last_t)

    @property
    def gated(self) -> bool:
        return self.max_speed_m_s < math.inf or self.max_ahead_s < math.inf

    def _plausible(self, prev: tuple[float, float, float, float], fix: Fix, received_at: float) -> bool:
        """Is ``fix`` a possible next fix after ``prev`` (lat, lon, t, received)?"""
        lat, lon, t, prev_received = prev
        dt = fix.t - t
        if dt <= 0 or dt - (received_at - prev_received) > self.max_ahead_s:
            return False
        return approx_distance_m(lat, lon, fix.lat, fix.lon) <= self.max_speed_m_s * dt + self.slack_m

    def _gate(self, fix: Fix, received_at: float) -> bool:
        """The plausibility gate: True to accept ``fix`` (and make it the UE's track)."""
        here = (fix.lat, fix.lon, fix.t, received_at)
        prev = self._track.get(fix.ue_id)
        if prev is None or self._plausible(prev, fix, received_at):
            self._track[fix.ue_id] = here
            self._cand.pop(fix.ue_id, None)
            return True
        cand = self._cand.get(fix.ue_id)
        n = cand[1] + 1 if cand is not None and self._plausible(cand[0], fix, received_at) else 1
        if n >= self.reanchor_after:  # a consistent track of its own: the old one was the wrong one
            self._track[fix.ue_id] = here
            self._cand.pop(fix.ue_id, None)
            return True
        self._cand[fix.ue_id] = (here, n)
        return False

    def admit(self, obj: Any, received_at: float | None = None) -> Fix | None:
        """Validate one raw record; the :class:`Fix`, or ``None`` after counting why not.

        ``received_at``: when a live feed received it (its clock); with the plausibility gate set, the fix
        is also checked against the UE's previous one.
        """
        try:
            fix = obj if isinstance(obj, Fix) else parse_fix(obj)
        except BadFix as err:
            self.drop(err.reason)
            return None
        last = self._last_t.get(fix.ue_id)
        if last is not None and fix.t <= last:
            self.drop("time_backwards" if fix.t < last else "duplicate_time")
            return None
        if self.gated and not self._gate(fix, fix.t if received_at is None else received_at):
            self.drop("implausible")
            return None
        self._remember(fix.ue_id, fix.t)
        self.received += 1
        self.accepted += 1
        return fix

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "accepted": self.accepted, "dropped": dict(sorted(self.dropped.items()))}


def approx_distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Equirectangular distance: within 0.5 % of the geodesic over tens of km, and cheap enough per fix."""
    k = math.cos(math.radians(0.5 * (lat1 + lat2)))
    dlon = (lon2 - lon1 + 180.0) % 360.0 - 180.0
    return 6_371_008.8 * math.radians(math.hypot(lat2 - lat1, k * dlon))


class FixFeed:
    """Base of every feed: an async iterator of valid fixes with a :class:`DropCounter`.

    The contract of a feed kind is one hook, :meth:`_raw`: an async iterator of
    raw records (mappings like ``{"ue_id", "t", "lat", "lon"}``, or :class:`Fix`).
    Iterating the feed validates and counts every record ``_raw`` yields, here,
    once for all feeds (``received``, ``accepted`` and drops by reason, in
    delivery order). The only counting a feed does itself is of input that
    never becomes a record (``self.counter.drop(reason)``: a file row that is
    not a fix, an undecodable datagram).

    A push feed (UDP) that must count a datagram when it arrives, even while
    nobody iterates, validates in its receive callback with
    ``self.counter.admit`` and sets :attr:`admits_on_arrival`: its ``_raw``
    then yields only fixes already counted, and they are not counted again.

    A new kind is one module in :mod:`gcs.feed` that subclasses this and
    registers a :class:`gcs.feed.registry.FeedKind` (see that module).
    """

    name = "feed"
    #: None: the feed's time is its own (a replay's recorded times). A number: feed time is Unix wall time,
    #: and no fix further than this many seconds from the wall clock is ever delivered (a live source).
    max_clock_skew_s: float | None = None
    admits_on_arrival = False

    def __init__(self) -> None:
        self.counter = DropCounter()

    def _raw(self) -> AsyncIterator[Any]:  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__} must implement _raw()")

    async def __aiter__(self) -> AsyncIterator[Fix]:
        async for raw in self._raw():
            fix = raw if self.admits_on_arrival else self.counter.admit(raw)
            if fix is not None:
                yield fix

    def stop_reading(self) -> None:
        """Take no more input (a stop was asked); what is already queued is still delivered. Default: nothing."""

    async def aclose(self) -> None:
        """Release sockets or files; the default has none."""

    def describe(self) -> dict[str, Any]:
        return {"kind": self.name}


@dataclass(frozen=True)
class Window:
    """Per-UE histories on a regular grid: UE ``ue_ids[i]`` was at ``(lat[i, k], lon[i, k])`` at ``t_s[k]``.

    NaN where a UE had not reported yet (or had gone stale) at that sample.
    """

    ue_ids: tuple[str, ...]
    t_s: NDArray[np.float64]
    lat: NDArray[np.float64]
    lon: NDArray[np.float64]

    @property
    def n_ues(self) -> int:
        return len(self.ue_ids)

    @property
    def n_steps(self) -> int:
        return int(self.t_s.size)

    def present(self) -> NDArray[np.bool_]:
        """UEs with a valid position at the last sample (the ones the plan must serve)."""
        if self.n_steps == 0:
            return np.zeros(self.n_ues, dtype=bool)
        return np.isfinite(self.lat[:, -1])

    def filled(self) -> Window:
        """Only the present UEs, with gaps filled by the nearest earlier (or, at the start, later) sample.

        A UE that joined mid-window is taken as standing still before its first
        fix: the predictors need a full history and this is the least-surprise guess.
        """
        keep = self.present()
        lat = self.lat[keep].copy()
        lon = self.lon[keep].copy()
        for arr in (lat, lon):
            if arr.size == 0:
                continue
            ok = np.isfinite(arr)
            idx = np.where(ok, np.arange(arr.shape[1])[None, :], 0)
            np.maximum.accumulate(idx, axis=1, out=idx)
            ffill = np.take_along_axis(arr, idx, axis=1)
            first = np.argmax(np.isfinite(ffill), axis=1)
            first_val = ffill[np.arange(arr.shape[0]), first]
            arr[:] = np.where(np.isfinite(ffill), ffill, first_val[:, None])
        ids = tuple(u for u, k in zip(self.ue_ids, keep) if k)
        return Window(ids, self.t_s.copy(), lat, lon)

    def last_latlon(self) -> NDArray[np.float64]:
        """(N, 2) positions of the present UEs at the last sample."""
        keep = self.present()
        return np.column_stack([self.lat[keep, -1], self.lon[keep, -1]])

    def since(self, t_s: float) -> Window:
        """The samples strictly after feed time ``t_s`` (what the log keeps per period)."""
        sel = self.t_s > t_s
        return Window(self.ue_ids, self.t_s[sel], self.lat[:, sel], self.lon[:, sel])

    def observed(self) -> Window:
        """Only the UEs with a position in at least one sample (a UE silent all along has nothing to log)."""
        keep: NDArray[np.bool_] = np.asarray(np.isfinite(self.lat).any(axis=1), dtype=bool)
        if keep.all():
            return self
        ids = tuple(u for u, k in zip(self.ue_ids, keep.tolist()) if k)
        return Window(ids, self.t_s, self.lat[keep], self.lon[keep])


class Collector:
    """Samples every UE's latest fix every ``interval_s`` of feed time, keeping the last ``window_s``.

    ``add`` is O(1) per fix; a sample copies two float arrays of length N
    (vectorised, no per-UE loop). A UE whose last fix is older than ``stale_s``
    (default: one window) reads as NaN, so a UE that left the area stops
    pulling a UAV-BS after it; once none of the kept samples holds a position
    of it, its row is freed (UE ids are forgotten, so a stream of new ids
    cannot grow memory for ever).

    ``max_ues`` caps the *live* UEs (a fix within ``stale_s``): a new id beyond it
    is refused (:meth:`add` returns False, ``refused`` counts it). A jump of the
    feed clock costs at most one window of samples, whatever its size.
    """

    def __init__(
        self,
        interval_s: float,
        window_s: float,
        stale_s: float | None = None,
        t0: float | None = None,
        max_ues: int | None = None,
    ) -> None:
        if interval_s <= 0 or window_s <= 0:
            raise ValueError(f"interval_s and window_s must be positive, got {interval_s}, {window_s}")
        self.interval_s = float(interval_s)
        self.window_s = float(window_s)
        self.stale_s = float(window_s if stale_s is None else stale_s)
        self.n_keep = int(math.floor(window_s / interval_s + 1e-9)) + 1
        self.max_ues = max_ues
        self.refused = 0  # new ids turned away by max_ues
        self._index: dict[str, int] = {}
        self._ids: list[str] = []
        cap = 64
        self._lat = np.full(cap, np.nan)
        self._lon = np.full(cap, np.nan)
        self._t = np.full(cap, -np.inf)
        self._samples: deque[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = deque(maxlen=self.n_keep)
        # Every sample since the last drain(), however long ago: the flight log must get all of them, not only
        # the last window_s (a period longer than the window would otherwise lose its early samples).
        self._undrained: list[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = []
        self._next: float | None = None if t0 is None else float(t0)
        self.t0: float | None = self._next
        self.clock: float = -math.inf  # latest feed time seen
        self._live = 0  # UEs fresh at the last sample, plus the ids new (or back) since

    def _grow(self, n: int) -> None:
        cap = self._lat.size
        if n <= cap:
            return
        new = max(n, 2 * cap)
        for name, fill in (("_lat", np.nan), ("_lon", np.nan), ("_t", -np.inf)):
            old = getattr(self, name)
            arr = np.full(new, fill)
            arr[:cap] = old
            setattr(self, name, arr)

    def _sample(self, t: float) -> None:
        n = len(self._ids)
        fresh = (t - self._t[:n]) <= self.stale_s
        lat = np.where(fresh, self._lat[:n], np.nan)
        lon = np.where(fresh, self._lon[:n], np.nan)
        self._samples.append((t, lat, lon))
        self._undrained.append((t, lat, lon))
        self._live = int(np.count_nonzero(fresh))

    def _sample_until(self, t: float, inclusive: bool) -> None:
        """Take every grid sample before ``t`` (or at it, ``inclusive``), at most about two windows of them.

        After a jump of the feed clock, every sample later than the latest fix plus ``stale_s`` is
        all-NaN: of those, only the ones still in the window at ``t`` are taken.
        """
        assert self._next is not None
        all_stale_after = self.clock + self.stale_s
        taken = 0

        def due() -> bool:
            assert self._next is not None
            return t > self._next or (inclusive and t >= self._next)

        while due() and self._next <= all_stale_after:
            self._sample(self._next)
            self._next += self.interval_s
            taken += 1
        span = (t - self._next) / self.interval_s
        left = math.floor(span + 1e-9) + 1 if inclusive else math.ceil(span - 1e-9)
        if left > self.n_keep:  # all-NaN samples that would fall out of the window at once: not taken
            self._next += (left - self.n_keep) * self.interval_s
        while due():
            self._sample(self._next)
            self._next += self.interval_s
            taken += 1
        if taken:
            self._forget()

    def _forget(self) -> None:
        """Free the rows of UEs with no position in any kept sample (window or not yet drained)."""
        n = len(self._ids)
        if n == 0 or not self._samples:
            return
        oldest = min(self._samples[0][0], self._undrained[0][0]) if self._undrained else self._samples[0][0]
        dead = (oldest - self._t[:n]) > self.stale_s  # NaN in every kept sample
        if not dead.any():
            return
        keep = np.flatnonzero(~dead)
        self._ids = [self._ids[i] for i in keep]
        self._index = {u: j for j, u in enumerate(self._ids)}
        for name, fill in (("_lat", np.nan), ("_lon", np.nan), ("_t", -np.inf)):
            old = getattr(self, name)
            arr = np.full(old.size, fill)
            arr[: keep.size] = old[keep]
            setattr(self, name, arr)
        for samples in (self._samples, self._undrained):
            for k, (ts, la, lo) in enumerate(samples):
                rows = keep[keep < la.size]
                samples[k] = (ts, la[rows], lo[rows])

    def add(self, fix: Fix) -> bool:
        """Take one valid fix (feeds deliver them in roughly increasing time); False if ``max_ues`` refused it.

        The sample at grid time ``g`` is taken when the first fix *after* ``g``
        arrives (or on :meth:`advance`), so every UE's fix stamped exactly ``g``
        is in it.
        """
        if self._next is None:
            self._next = fix.t
            self.t0 = fix.t
        self._sample_until(fix.t, inclusive=False)
        i = self._index.get(fix.ue_id)
        if i is None:
            if self.max_ues is not None and self._live >= self.max_ues:
                self.refused += 1
                return False
            i = len(self._ids)
            self._index[fix.ue_id] = i
            self._ids.append(fix.ue_id)
            self._grow(i + 1)
            self._live += 1
        elif self.clock - self._t[i] > self.stale_s:
            self._live += 1  # back after going stale: live again (an id already known is never refused)
        if fix.t >= self._t[i]:
            self._lat[i], self._lon[i], self._t[i] = fix.lat, fix.lon, fix.t
        self.clock = max(self.clock, fix.t)
        return True

    def advance(self, t: float) -> None:
        """Sample up to feed time ``t`` without a fix (a stalled feed still moves the grid)."""
        if self._next is None:
            return
        self._sample_until(t, inclusive=True)
        self.clock = max(self.clock, t)

    @property
    def samples_taken(self) -> int:
        return len(self._samples)

    @property
    def n_ues(self) -> int:
        """UE rows held (live ones, and silent ones still present in a kept sample)."""
        return len(self._ids)

    def window(self) -> Window:
        """The last ``window_s`` of samples as a :class:`Window` (UEs in first-seen order)."""
        return self._as_window(self._samples)

    def drain(self) -> Window:
        """Every sample taken since the previous ``drain`` (all of them, not only the last ``window_s``)."""
        w = self._as_window(self._undrained)
        self._undrained = []
        return w

    def _as_window(self, samples: Iterable[tuple[float, NDArray[np.float64], NDArray[np.float64]]]) -> Window:
        samples = list(samples)
        n = len(self._ids)
        if not samples:
            return Window(tuple(self._ids), np.zeros(0), np.zeros((n, 0)), np.zeros((n, 0)))
        t = np.array([s[0] for s in samples])
        lat = np.full((n, len(samples)), np.nan)
        lon = np.full((n, len(samples)), np.nan)
        for k, (_, la, lo) in enumerate(samples):
            lat[: la.size, k] = la
            lon[: lo.size, k] = lo
        return Window(tuple(self._ids), t, lat, lon)


async def collect(feed: FixFeed, interval_s: float, window_s: float, collector: Collector | None = None) -> Window:
    """Read ``feed`` until ``window_s`` seconds of feed time have been sampled every ``interval_s``.

    Returns the per-UE histories. Ends early (with what it has) when the feed ends.
    """
    col = collector or Collector(interval_s, window_s)
    start: float | None = None
    async for fix in feed:
        if start is None:
            start = fix.t
        if fix.t > start + window_s:
            break
        col.add(fix)
    if start is not None:
        col.advance(min(col.clock, start + window_s) if col.clock < start + window_s else start + window_s)
    return col.window()
