"""Report maths against hand calculations on a hand-written log."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.config import parse_fleet
from gcs.fly.demo import CENTER, demo_fleet_dict
from gcs.fly.log import LogContents
from gcs.fly.report import build_report, coverage_of
from gcs.geo import destination


def _fleet(capacity_one: bool = False):
    d = demo_fleet_dict([14999])
    d["placement"]["coverage_radius_m"] = 100.0
    if capacity_one:
        d["placement"]["min_rate_hz"] = d["placement"]["bandwidth_hz"]
    return d


def _east(m: float) -> list[float]:
    lat, lon = destination(CENTER[0], CENTER[1], 90.0, m)
    return [float(lat), float(lon)]


def test_coverage_by_hand():
    fleet = parse_fleet(_fleet())
    ues = np.array([CENTER, _east(99.0), _east(101.0), _east(250.0)])
    assert coverage_of(ues, np.array([CENTER]), fleet, 100.0) == pytest.approx(2 / 4)
    # a 2nd UAV-BS at 250 m east adds only the UE at 250 m: the one at 101 m is 101 m and 149 m from the two
    assert coverage_of(ues, np.array([CENTER, _east(250.0)]), fleet, 100.0) == pytest.approx(3 / 4)
    assert coverage_of(ues, np.zeros((0, 2)), fleet, 100.0) == 0.0
    capped = parse_fleet(_fleet(capacity_one=True))  # one user per UAV-BS
    assert coverage_of(ues, np.array([CENTER]), capped, 100.0) == pytest.approx(1 / 4)


def test_report_by_hand():
    d = _fleet()
    home = [d["vehicles"][0]["home"]["lat"], d["vehicles"][0]["home"]["lon"]]
    far = _east(400.0)
    recs = [
        {"type": "start", "mode": "dry-run", "fleet": d},
        # UE a stays at the centre; UE b is 50 m east at t=0, then 400 m east
        {
            "type": "ues",
            "period": 0,
            "t_s": [0.0],
            "ue_ids": ["a", "b"],
            "lat": [[CENTER[0]], [_east(50)[0]]],
            "lon": [[CENTER[1]], [_east(50)[1]]],
        },
        {
            "type": "plan",
            "period": 0,
            "feed_t": 0.0,
            "available": ["uav1"],
            "uav_positions": {"uav1": home},
            "targets": [{"lat": CENTER[0], "lon": CENTER[1]}],
            "pairs": [],
            "coverage_ratio": 1.0,
        },
        {
            "type": "command",
            "period": 0,
            "uav": "uav1",
            "cmd": "reposition",
            "ok": True,
            "result": "ASSUMED",
            "lat": CENTER[0],
            "lon": CENTER[1],
            "distance_m": 12.0,
            "energy_j": 34.0,
        },
        {
            "type": "ues",
            "period": 1,
            "t_s": [10.0, 20.0],
            "ue_ids": ["a", "b"],
            "lat": [[CENTER[0]] * 2, [far[0]] * 2],
            "lon": [[CENTER[1]] * 2, [far[1]] * 2],
        },
        {
            "type": "plan",
            "period": 1,
            "feed_t": 10.0,
            "available": ["uav1"],
            "uav_positions": {"uav1": list(CENTER)},
            "targets": [{"lat": far[0], "lon": far[1]}],
            "pairs": [],
            "coverage_ratio": 0.5,
        },
        {
            "type": "command",
            "period": 1,
            "uav": "uav1",
            "cmd": "reposition",
            "ok": False,
            "result": "DENIED",
            "lat": far[0],
            "lon": far[1],
            "distance_m": 400.0,
            "energy_j": 5000.0,
        },
        {"type": "end", "reason": "done"},
    ]
    r = build_report(LogContents(recs))
    # the denied command does not count and the UAV-BS stays at the centre: a covered, b (400 m) not
    assert r.t_s == [0.0, 10.0, 20.0]
    assert r.coverage_planned == pytest.approx([1.0, 0.5, 0.5])
    assert r.commanded_distance_m == 12.0 and r.commanded_energy_j == 34.0
    # reactive: at t=0 one disk covers both (50 m apart); at t=10 a and b are 400 m > 2r apart: one of two
    assert r.coverage_reactive == pytest.approx([1.0, 0.5, 0.5])
    assert r.per_period[0]["coverage_planned"] == pytest.approx(1.0)
    assert r.per_period[1]["coverage_planned"] == pytest.approx(0.5)
    # the initial slot (t=0, planned on current positions in both arms) is reported apart, not averaged in
    d = r.to_dict()
    assert r.complete and d["predictive"]["mean_coverage_planned"] == pytest.approx(0.5)
    assert d["initial_slot"]["samples"] == 1 and d["initial_slot"]["coverage_planned"] == pytest.approx(1.0)
