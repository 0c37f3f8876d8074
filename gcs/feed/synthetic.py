"""The synthetic UE crowd as a feed: :func:`gcs.data.synthetic.generate` replayed in time order.

The crowd roams a square centred on the fleet's operating area, sized to fit
inside the geofence so the UAV-BSs can follow it; ``duration_s`` bounds the
feed (the controller stops with the exit action when its feed ends).
"""

from __future__ import annotations

import numpy as np

from ..config import Fleet
from ..errors import InputError
from .registry import FeedKind, FeedRequest, register
from .replay import ReplayFeed


def crowd_area(fleet: Fleet) -> tuple[float, float, float]:
    """(centre lat, centre lon, side in metres) of a square well inside the inclusion fence."""
    fence = fleet.geofence.fence()
    ring = np.asarray(fleet.geofence.inclusion, dtype=float)
    xy = fence.local.points_xy(ring[:, 0], ring[:, 1])
    side = 0.6 * float(min(np.ptp(xy[:, 0]), np.ptp(xy[:, 1])))
    homes = np.array([[v.home.lat, v.home.lon] for v in fleet.vehicles])
    return float(homes[:, 0].mean()), float(homes[:, 1].mean()), max(side, 50.0)


class SyntheticFeed(ReplayFeed):
    """``n_ues`` synthetic walkers, cyclists and vehicles around the fleet's homes, one fix per UE every ``step_s``."""

    name = "synthetic"

    def __init__(
        self,
        fleet: Fleet,
        n_ues: int,
        duration_s: float,
        step_s: float,
        speedup: float = 1.0,
        seed: int = 0,
        area_m: float | None = None,
        mix: tuple[tuple[str, float], ...] | None = None,
    ) -> None:
        from ..data.synthetic import DEFAULT_MIX, generate  # one mobility model for the project

        lat, lon, side = crowd_area(fleet)
        traj = generate(
            n_ues,
            duration_s,
            step_s=step_s,
            center_lat=lat,
            center_lon=lon,
            seed=seed,
            area_m=area_m or side,
            mix=mix or DEFAULT_MIX,
        )
        base = ReplayFeed.from_trajectories(traj, speedup, source=f"synthetic n={n_ues} seed={seed}")
        super().__init__(base.fixes, speedup, base.counter, base.source)
        self.n_ues, self.seed, self.step_s = n_ues, seed, step_s


MAX_SYNTHETIC_FIXES = 20_000_000  # ~2 GB of Python fix objects: beyond it, a replay file or a longer lambda


def _open_synthetic(req: FeedRequest) -> SyntheticFeed:
    fleet = req.fleet
    n_fixes = fleet.feed.ues * (req.duration_s / fleet.sample_interval_s + 1)
    if n_fixes > MAX_SYNTHETIC_FIXES:
        raise InputError(
            f"{req.source}: feed.ues: a synthetic crowd of {fleet.feed.ues} UEs for {req.duration_s:g} s every {fleet.sample_interval_s:g} s "
            f"is {n_fixes:.3g} fixes (limit {MAX_SYNTHETIC_FIXES:.0e}); lower feed.ues or --duration/--periods"
        )
    return SyntheticFeed(
        fleet, fleet.feed.ues, req.duration_s, fleet.sample_interval_s, req.speedup, seed=fleet.feed.seed
    )


register(FeedKind("synthetic", "synthetic", "the built-in synthetic crowd around the fleet's homes", _open_synthetic))
