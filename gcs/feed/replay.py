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
import csv
import math
from collections.abc import AsyncIterator, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .base import DropCounter, Fix, FixFeed


class ReplayFeed(FixFeed):
    """Emit already-validated fixes in time order at ``speedup`` x real time."""

    name = "replay"

    def __init__(
        self, fixes: Iterable[Fix], speedup: float = 1.0, counter: DropCounter | None = None, source: str = ""
    ) -> None:
        super().__init__()
        if counter is not None:
            self.counter = counter
        if not speedup > 0:
            raise InputError(f"feed.speedup: must be positive, got {speedup}")
        self.speedup = float(speedup)
        self.fixes = sorted(fixes, key=lambda f: f.t)  # stable: a UE's own order is kept
        self.source = source
        # Bad records were counted as they were loaded; good ones count when they are delivered,
        # so "received"/"accepted" in the flight log mean what reached the controller by then.
        self.counter.received -= self.counter.accepted
        self.counter.accepted = 0

    @classmethod
    def from_records(cls, records: Iterable[Any], speedup: float = 1.0, source: str = "") -> ReplayFeed:
        """Validate raw records (mappings) in their recorded order; bad ones are counted and skipped."""
        counter = DropCounter()
        fixes = [f for f in (counter.admit(r) for r in records) if f is not None]
        return cls(fixes, speedup, counter, source)

    @classmethod
    def from_csv(cls, path: str | Path, speedup: float = 1.0) -> ReplayFeed:
        """A ``ue_id,t,lat,lon`` CSV (the project's interchange format); garbage rows are counted."""
        path = Path(path)
        try:
            fh = path.open(newline="", encoding="utf-8", errors="replace")
        except OSError as err:
            raise InputError(f"{path}: cannot open: {err.strerror or err}") from None
        with fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None:
                raise InputError(f"{path}: empty file, expected a header ue_id,t,lat,lon")
            cols = [h.strip().lower() for h in header]
            missing = [c for c in ("t", "lat", "lon") if c not in cols] + (
                [] if any(c in cols for c in ("ue_id", "id")) else ["ue_id"]
            )
            if missing:
                raise InputError(f"{path}: header: missing column(s) {', '.join(missing)}; expected ue_id,t,lat,lon")
            records = (
                dict(zip(cols, (v.strip() for v in row))) if len(row) == len(cols) else {"_short": True}
                for row in reader
                if row
            )
            return cls.from_records(records, speedup, str(path))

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

    async def __aiter__(self) -> AsyncIterator[Fix]:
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
            self.counter.received += 1
            self.counter.accepted += 1
            yield fix

    @property
    def duration_s(self) -> float:
        return (self.fixes[-1].t - self.fixes[0].t) if self.fixes else 0.0

    def describe(self) -> dict[str, Any]:
        return {"kind": self.name, "source": self.source, "speedup": self.speedup, "fixes": len(self.fixes)}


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
