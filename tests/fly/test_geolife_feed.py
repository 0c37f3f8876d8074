"""GeoLife replay for the controller: every trip starts together, re-centred on the fleet or not (issue 12, bug 5)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from gcs.data.trajectory import Trajectories
from gcs.feed.replay import geolife_feed, trips_together
from gcs.geo import LocalFrame, distance_m

DAY = 86_400.0


def _two_users() -> Trajectories:
    """User a: one trip on day 0 walking east; user b: two trips (day 3 and day 9) walking north."""
    f = LocalFrame(39.99, 116.32)
    ue, t, x, y = [], [], [], []
    for k in range(50):  # a: 1.5 m/s east
        ue.append("a"), t.append(100.0 + 5 * k), x.append(7.5 * k), y.append(0.0)
    for day in (3, 9):  # b: 1 m/s north, 40 fixes per trip, a day and more between them
        for k in range(40):
            ue.append("b"), t.append(day * DAY + 5 * k), x.append(300.0), y.append(5.0 * k)
    lat, lon = f.to_latlon(np.array(x), np.array(y))
    return Trajectories.from_arrays(ue, t, lat, lon)


def test_trips_start_together_and_keep_their_motion():
    from gcs.feed.replay import split_trips

    trips = split_trips(_two_users(), gap_s=1200.0)
    assert trips.ue_ids == ["a-0", "b-0", "b-1"]  # b's two days are two trips
    centre = (40.0, 116.4)
    out = trips_together(trips, centre, area_m=1000.0, seed=3)
    for uid, sl in out.groups():
        assert out.t_s[sl][0] == out.t_s[0]  # every trip starts at the same instant
        src = trips.select([uid])
        # rigid move: the same step lengths (and durations) as recorded, to a millimetre
        d_src = distance_m(src.lat_deg[:-1], src.lon_deg[:-1], src.lat_deg[1:], src.lon_deg[1:])
        d_out = distance_m(out.lat_deg[sl][:-1], out.lon_deg[sl][:-1], out.lat_deg[sl][1:], out.lon_deg[sl][1:])
        assert np.allclose(d_out, d_src, atol=1e-3)
        assert np.allclose(np.diff(out.t_s[sl]), np.diff(src.t_s))
        # starts inside the 1000 m square around the centre (half-diagonal 707 m)
        assert distance_m(centre[0], centre[1], out.lat_deg[sl][0], out.lon_deg[sl][0]) < 708.0
    kept = trips_together(trips, None)  # not re-centred: the recorded places, shifted in time only
    assert np.array_equal(np.sort(kept.lat_deg), np.sort(trips.lat_deg))


def _sample_dir() -> Path | None:
    base = Path(os.environ.get("GCS_SHARED_DIR", Path(__file__).resolve().parents[2].parent / "shared"))
    d = base / "data" / "geolife"
    return d if (d / "Data").is_dir() else None


@pytest.mark.geolife
def test_geolife_feed_puts_the_crowd_in_the_sim3_fence():
    """Aligning *users* left on average 4 of 8 present and fewer than 1 inside the sim-3 fence. Trips started
    together and re-centred: at the start every trip is present and inside the fence."""
    d = _sample_dir()
    if d is None:
        pytest.skip("GeoLife sample not found (set GCS_SHARED_DIR)")
    from gcs.config import load_fleet
    from gcs.feed import open_feed

    fleet = load_fleet(Path(__file__).resolve().parents[2] / "fleet_configs" / "sim-3.yaml")
    feed = open_feed(fleet, 600.0, kind="geolife", arg=str(d), speedup=float("inf"))
    t0 = feed.fixes[0].t
    first = {}
    for f in feed.fixes:
        if f.ue_id not in first:
            first[f.ue_id] = f
    # the sample's 8 users cut at pauses > 20 min: 209 trips (counted by hand from the PLT times)
    assert len(first) == 209
    assert all(f.t == t0 for f in first.values())
    fence = fleet.geofence.fence()
    starts = np.array([[f.lat, f.lon] for f in first.values()])
    assert np.all(fence.contains(starts[:, 0], starts[:, 1]))
    raw = geolife_feed(d, float("inf"), centre=None)  # recorded places: mostly outside a 2 km fence
    rs = {}
    for f in raw.fixes:
        rs.setdefault(f.ue_id, (f.lat, f.lon))
    inside = np.asarray(fence.contains(*np.array(list(rs.values())).T))
    assert inside.mean() < 0.5
