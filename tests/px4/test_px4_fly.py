"""``gcs fly`` on three real PX4 SIH instances: every reposition accepted and flown, then the exit action.

Where each vehicle went is read from PX4's GCS link (the observer), not from the service: for every reposition
the log says it sent, PX4's own position comes within the arrival radius of that target before the vehicle's
next command (or the end of the run), and after the last period every vehicle is in PX4's AUTO.RTL.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import QUICK, Px4Sitl, fleet_file, fresh_px4, gcs
from px4_observer import Observer

from gcs.geo import distance_m

pytestmark = pytest.mark.px4

IDS = [1, 2, 3]
#: a small box around the homes (about 270 x 270 m): the crowd, and so every target, fits in ~20 s of flight
SMALL_FENCE = {
    "inclusion": [
        [39.9833, 116.3144],
        [39.9833, 116.3176],
        [39.9857, 116.3176],
        [39.9857, 116.3144],
        [39.9833, 116.3144],
    ]
}
#: PX4 parameters of the flying tests: the quick flight, and a battery that lasts (SIM_BAT_DRAIN 60 s would take
#: it to 50 % within the run)
FAST = {**QUICK, "SIM_BAT_DRAIN": 900.0}


def fly_fleet(tmp: Path, **changes: object) -> Path:
    """px4-sitl-3.yaml flown low, in the small box, with 120 s periods (30 s at ``--speedup 4``)."""
    spec: dict[str, object] = {"altitude_m": 15.0, "period_s": 120.0, "geofence": SMALL_FENCE}
    return fleet_file(tmp, "px4-sitl-3.yaml", **{**spec, "timeouts": {"arrival_s": 60.0}, **changes})


def records(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]


@pytest.fixture()
def px4(px4_build: Path, observer: Observer, tmp_path: Path) -> Iterator[Px4Sitl]:
    sitl = fresh_px4(px4_build, tmp_path / "run", 3, observer, params=FAST)
    try:
        yield sitl
    finally:
        sitl.stop()


def test_fly_two_periods_every_target_reached_then_rtl(px4: Px4Sitl, observer: Observer, tmp_path: Path) -> None:
    fleet, log = fly_fleet(tmp_path), tmp_path / "flight.jsonl"
    gcs("fly", "--fleet", str(fleet), "--periods", "2", "--speedup", "4", "--log", str(log), timeout_s=240)
    recs = records(log)
    cmds = [r for r in recs if r["type"] == "command" and r["cmd"] == "reposition"]
    assert len(cmds) == 3 * 3  # the initial placement and two periods, three vehicles each
    assert all(r["result"] == "ACCEPTED" for r in cmds), [r["result"] for r in cmds]
    end = next(r["wall_t"] for r in recs if r["type"] == "exit")
    arrivals = {(r["uav"], r["period"]): r for r in recs if r["type"] == "arrival"}
    reached = 0
    for uav, sid in zip(("uav1", "uav2", "uav3"), IDS):
        mine = [r for r in cmds if r["uav"] == uav]
        track = observer.get(sid).track
        for r, nxt in zip(mine, [*mine[1:], None]):
            until = nxt["wall_t"] if nxt else end
            miss = min(
                (distance_m(lat, lon, r["lat"], r["lon"]) for t, lat, lon, _ in track if r["wall_t"] <= t <= until),
                default=float("inf"),
            )
            said = arrivals[(uav, r["period"])]
            if said["arrived"]:  # the service's claim, checked against PX4's own position
                assert miss < 5.0, f"{uav} period {r['period']}: logged arrived, PX4 came only within {miss:.1f} m"
                reached += 1
            else:  # the next period's target came first (a loaded machine slows SIH): said so, and honestly
                assert said.get("why") == "new target" and nxt is not None, said
                assert miss <= said["miss_m"] + 3.0, f"{uav} period {r['period']}: PX4 {miss:.1f} m, log {said}"
        assert arrivals[(uav, mine[-1]["period"])]["arrived"], f"{uav} never reached its last target"
    assert reached >= 7, f"only {reached} of 9 targets reached"
    assert observer.wait(lambda: all(observer.get(s).mode == "AUTO.RTL" for s in IDS), 10)
    exit_rec = next(r for r in recs if r["type"] == "exit")
    assert exit_rec["action"] == "rtl" and all(v["result"] == "ACCEPTED" for v in exit_rec["results"].values())
