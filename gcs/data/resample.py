"""Segmentation at gaps and resampling to a fixed step (the paper uses 3 s) by linear interpolation.

GeoLife logs every 1-5 s with gaps; the ESN needs a uniform clock. Each UE's
fixes are cut where the clock jumps by more than ``max_gap_s`` or where the
implied speed is impossible (a GPS jump), and each piece is interpolated onto
``t0 + k * step_s``. Linear interpolation of latitude/longitude over a few
seconds differs from the geodesic by far less than a millimetre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.data.trajectory import Trajectories
from gcs.geo import distance_m


@dataclass(frozen=True)
class Track:
    """One UE's uniformly sampled segment: fix ``k`` is at time ``t0_s + k * step_s``."""

    ue_id: str
    t0_s: float
    step_s: float
    lat_deg: NDArray[np.float64]
    lon_deg: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.lat_deg.size)

    @property
    def t_s(self) -> NDArray[np.float64]:
        return self.t0_s + self.step_s * np.arange(len(self), dtype=np.float64)


def split_points(
    t_s: NDArray[np.float64],
    lat_deg: NDArray[np.float64],
    lon_deg: NDArray[np.float64],
    max_gap_s: float,
    max_speed_mps: float,
) -> NDArray[np.int64]:
    """Indices ``i`` where a new segment starts at fix ``i`` (a gap or an impossible jump before it)."""
    if t_s.size < 2:
        return np.zeros(0, dtype=np.int64)
    dt = np.diff(t_s)
    dist = distance_m(lat_deg[:-1], lon_deg[:-1], lat_deg[1:], lon_deg[1:])
    cut = (dt > max_gap_s) | (dist > max_speed_mps * np.maximum(dt, 1e-9))
    return np.flatnonzero(cut) + 1


def resample(
    traj: Trajectories, step_s: float = 3.0, max_gap_s: float = 60.0, max_speed_mps: float = 70.0, min_steps: int = 2
) -> list[Track]:
    """Uniform :class:`Track` segments of every UE (segments shorter than ``min_steps`` are dropped)."""
    if step_s <= 0:
        raise ValueError(f"step_s must be > 0, got {step_s}")
    tracks: list[Track] = []
    for ue, sl in traj.groups():
        t, lat, lon = traj.t_s[sl], traj.lat_deg[sl], traj.lon_deg[sl]
        bounds = np.r_[0, split_points(t, lat, lon, max_gap_s, max_speed_mps), t.size]
        for a, b in zip(bounds[:-1], bounds[1:]):
            if b - a < 2:
                continue
            ts = t[a:b]
            n = int(np.floor((ts[-1] - ts[0]) / step_s + 1e-9)) + 1
            if n < min_steps:
                continue
            grid = ts[0] + step_s * np.arange(n)
            tracks.append(
                Track(ue, float(ts[0]), float(step_s), np.interp(grid, ts, lat[a:b]), np.interp(grid, ts, lon[a:b]))
            )
    return tracks
