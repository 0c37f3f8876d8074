"""Replay of recorded fixes (a ``ue_id,t,lat,lon`` CSV or a GeoLife ``Data/`` directory), optionally time-compressed.

Fixes come out in time order, paced so that ``speedup`` seconds of recorded
time pass per wall second (``speedup=inf``: as fast as the consumer takes
them, which is what a dry-run wants). Rows that cannot be used are skipped and
counted in the feed's :class:`~gcs.feed.base.DropCounter`, exactly like a live
feed; only a file that cannot be opened at all is an :class:`InputError`.

GeoLife users were recorded on different days; with ``align=True`` every UE's
track is shifted to start at the same instant so the crowd moves together,
which is what a replay for the controller needs.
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

    async def __aiter__(self) -> AsyncIterator[Fix]:  # type: ignore[override]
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


def geolife_feed(root: str | Path, speedup: float = 1.0, users: list[str] | None = None) -> ReplayFeed:
    """Replay a GeoLife ``Data/`` directory through :mod:`gcs.data.geolife`, users aligned to start together."""
    from ..data import geolife  # the prediction engineer's reader: one GeoLife parser in the project

    loaded = geolife.load_geolife(root, users=users)
    traj = loaded[0] if isinstance(loaded, tuple) else loaded
    return ReplayFeed.from_trajectories(traj, speedup, align=True, source=str(root))
