"""Replay of recorded fixes (a ``ue_id,t,lat,lon`` CSV or a GeoLife ``Data/`` directory), optionally time-compressed.

Fixes come out in time order, paced so that ``speedup`` seconds of recorded
time pass per wall second (``speedup=inf``: as fast as the consumer takes
them, which is what a dry-run wants). Rows that cannot be used are skipped and
counted in the feed's :class:`~gcs.feed.base.DropCounter`, exactly like a live
feed; only a file that cannot be opened at all is an :class:`InputError`.

GeoLife users were recorded on different days; :func:`geolife_feed` cuts them
into trips and starts every trip at the same instant so the crowd moves
together (and, by default, moves each trip into the fleet's area), which is
what a replay for the controller needs.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .base import BadFix, DropCounter, Fix, FixFeed, parse_fix
from .registry import FeedKind, FeedRequest, register


class ReplayFeed(FixFeed):
    """Emit recorded fixes in time order at ``speedup`` x real time.

    Records are checked for shape when loaded (a bad one is counted as dropped
    then) and sorted by time; the base class counts each fix as it is delivered,
    so "received"/"accepted" in the flight log mean what reached the controller
    by then. ``reordered`` is how many records came out of time order in the
    source and were sorted rather than dropped.
    """

    name = "replay"

    def __init__(
        self,
        fixes: Iterable[Fix],
        speedup: float = 1.0,
        counter: DropCounter | None = None,
        source: str = "",
        reordered: int = 0,
    ) -> None:
        super().__init__()
        if counter is not None:
            self.counter = counter
        if not speedup > 0:
            raise InputError(f"feed.speedup: must be positive, got {speedup}")
        self.speedup = float(speedup)
        self.fixes = sorted(fixes, key=lambda f: f.t)  # stable: a UE's own order is kept
        self.source = source
        self.reordered = reordered

    @classmethod
    def from_records(cls, records: Iterable[Any], speedup: float = 1.0, source: str = "") -> ReplayFeed:
        """Check raw records (mappings) for shape; bad ones are counted as dropped and skipped."""
        counter = DropCounter()
        fixes: list[Fix] = []
        for r in records:
            try:
                fixes.append(r if isinstance(r, Fix) else parse_fix(r))
            except BadFix as err:
                counter.drop(err.reason)
        return cls(fixes, speedup, counter, source)

    @classmethod
    def from_csv(cls, path: str | Path, speedup: float = 1.0) -> ReplayFeed:
        """A ``ue_id,t,lat,lon`` CSV through the project's one reader (:func:`gcs.data.trajcsv.read_fixes`)."""
        from ..data.trajcsv import read_fixes

        got = read_fixes(path)
        tr = got.traj
        fixes = [
            Fix(str(u), float(t), float(la), float(lo))
            for u, t, la, lo in zip(tr.ue_id, tr.t_s, tr.lat_deg, tr.lon_deg)
        ]
        counter = DropCounter()
        for reason, n in got.skipped.items():
            counter.drop(reason, n)
        return cls(fixes, speedup, counter, str(path), got.reordered)

    @classmethod
    def from_trajectories(cls, traj: Any, speedup: float = 1.0, align: bool = False, source: str = "") -> ReplayFeed:
        """From a :class:`gcs.data.trajectory.Trajectories`; ``align`` shifts each UE to start at the earliest start."""
        ue = np.asarray(traj.ue_id).astype(str)
        t = np.asarray(traj.t_s, dtype=float).copy()
        if align and t.size:
            t0 = float(np.min(t))
            for _, sl in traj.groups():
                t[sl] += t0 - t[sl].min()
        records = (
            {"ue_id": u, "t": tt, "lat": la, "lon": lo} for u, tt, la, lo in zip(ue, t, traj.lat_deg, traj.lon_deg)
        )
        return cls.from_records(records, speedup, source)

    async def _raw(self) -> AsyncIterator[Fix]:
        if not self.fixes:
            return
        loop = asyncio.get_running_loop()
        wall0 = loop.time()
        t0 = self.fixes[0].t
        paced = math.isfinite(self.speedup)
        for i, fix in enumerate(self.fixes):
            if paced:
                delay = wall0 + (fix.t - t0) / self.speedup - loop.time()
                if delay > 0:
                    await asyncio.sleep(delay)
            elif i % 256 == 0:
                await asyncio.sleep(0)  # let the controller run between bursts
            yield fix

    @property
    def duration_s(self) -> float:
        return (self.fixes[-1].t - self.fixes[0].t) if self.fixes else 0.0

    def describe(self) -> dict[str, Any]:
        return {
            "kind": self.name,
            "source": self.source,
            "speedup": self.speedup,
            "fixes": len(self.fixes),
            "reordered": self.reordered,
        }


def split_trips(traj: Any, gap_s: float = 1200.0) -> Any:
    """Every trip as its own UE ``<user>-<k>``: a user's fixes cut wherever they pause more than ``gap_s``.

    A GeoLife user is a poor unit for a crowd (one person, one trip at a time, over months); a trip is
    what a UE of a crowd does. The sample's 8 users make 209 trips (median 27 min).
    """
    from ..data.trajectory import Trajectories

    ue = np.asarray(traj.ue_id).astype(str)
    t = np.asarray(traj.t_s, dtype=float)
    new_user = np.r_[True, ue[1:] != ue[:-1]]  # rows are sorted by (ue, t)
    cut = new_user | np.r_[True, np.diff(t) > gap_s]
    trip = np.cumsum(cut) - 1
    first_of_user = np.maximum.accumulate(np.where(new_user, trip, 0))
    ids = np.char.add(np.char.add(ue, "-"), (trip - first_of_user).astype(str))
    return Trajectories.from_arrays(ids, t, traj.lat_deg, traj.lon_deg)


def geolife_trips(root: str | Path, users: list[str] | None = None, gap_s: float = 1200.0) -> Any:
    """The trips (:func:`split_trips`) of a GeoLife ``Data/`` directory."""
    from ..data import geolife  # the prediction engineer's reader: one GeoLife parser in the project

    traj, _ = geolife.load_geolife(root, users=users)
    return split_trips(traj, gap_s)


def trips_together(
    trips: Any,
    centre: tuple[float, float] | None = None,
    area_m: float = 1000.0,
    seed: int = 0,
    n: int | None = None,
    t0_s: float = 1_700_000_000.0,
) -> Any:
    """Start every trip at the same instant ``t0_s``, so the crowd is every trip at once, not whoever was out
    that day (aligning *users* left on average 4 of 8 present and fewer than 1 inside the sim-3 fence).

    ``centre`` given: each trip is moved, rigidly in local metres, so that its first fix lies at a seeded
    uniform point of the ``area_m`` square around ``centre``: every UE starts in the fleet's area and keeps
    its own recorded motion (speed, turns, pauses). ``centre=None`` keeps the recorded places (Beijing,
    spread over tens of km, so most UEs are outside a 2 km fence). ``n`` draws that many trips (seeded;
    without repeats while there are enough).
    """
    from ..data.trajectory import Trajectories
    from ..geo import LocalFrame

    rng = np.random.default_rng(seed)
    groups = list(trips.groups())
    if n is not None:
        pick = rng.choice(len(groups), size=n, replace=n > len(groups))
        groups = [groups[i] for i in pick]
    ids, t, lat, lon = [], [], [], []
    for j, (uid, sl) in enumerate(groups):
        ids.append(np.full(sl.stop - sl.start, f"{uid}#{j}" if n is not None else uid))
        tt = trips.t_s[sl]
        t.append(tt - tt[0] + t0_s)
        lat.append(trips.lat_deg[sl])
        lon.append(trips.lon_deg[sl])
    la, lo = np.concatenate(lat), np.concatenate(lon)
    if centre is not None:
        src = LocalFrame(float(np.median(la)), float(np.median(lo)))  # one frame for all: two pyproj builds
        x, y = src.to_xy(la, lo)
        start = np.cumsum([0] + [len(a) for a in lat[:-1]])
        size = np.array([len(a) for a in lat])
        dest = rng.uniform(-area_m / 2, area_m / 2, (len(groups), 2))
        x = x - np.repeat(x[start] - dest[:, 0], size)
        y = y - np.repeat(y[start] - dest[:, 1], size)
        la, lo = LocalFrame(*centre).to_latlon(x, y)
    return Trajectories.from_arrays(np.concatenate(ids), np.concatenate(t), la, lo)


def geolife_feed(
    root: str | Path,
    speedup: float = 1.0,
    users: list[str] | None = None,
    centre: tuple[float, float] | None = None,
    area_m: float = 1000.0,
    seed: int = 0,
) -> ReplayFeed:
    """Replay a GeoLife ``Data/`` directory: every trip started together (:func:`trips_together`), re-centred
    on ``centre`` (the fleet's area) unless it is None."""
    traj = trips_together(geolife_trips(root, users), centre, area_m, seed)
    where = "re-centred" if centre is not None else "recorded places"
    return ReplayFeed.from_trajectories(traj, speedup, source=f"{root} (trips together, {where})")


def _open_csv(req: FeedRequest) -> ReplayFeed:
    return ReplayFeed.from_csv(req.require_arg("PATH"), req.speedup)  # no usable row: an InputError


def _open_geolife(req: FeedRequest) -> ReplayFeed:
    from .synthetic import crowd_area

    cfg = req.fleet.feed
    lat, lon, side = crowd_area(req.fleet)
    centre = (lat, lon) if cfg.recentre else None
    return geolife_feed(req.require_arg("DIR"), req.speedup, centre=centre, area_m=side, seed=cfg.seed)


register(FeedKind("csv", "csv:PATH", "replay a ue_id,t,lat,lon CSV", _open_csv, needs_arg=True))
register(FeedKind("geolife", "geolife:DIR", "replay GeoLife trips, started together", _open_geolife, True))
