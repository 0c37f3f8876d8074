"""``gcs ops`` against three real PX4 SIH instances, each result checked on PX4's own GCS link.

The instances boot fresh (empty dataman: no fence on board), so the fence read back by the observer is the one
``gcs ops fence`` uploaded. The flight sequence is takeoff, status, rtl, hold, land: hold is asked while PX4 is
returning, so its AUTO.LOITER is the service's doing and not PX4's own state after a takeoff.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from conftest import Px4Sitl, fleet_file, fresh_px4, gcs
from px4_observer import Observer

from gcs.geo import distance_m

pytestmark = pytest.mark.px4

IDS = [1, 2, 3]
ALT_M = 15.0


@pytest.fixture(scope="module")
def fleet(px4_build: Path, observer: Observer, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    tmp = tmp_path_factory.mktemp("px4-ops")
    sitl: Px4Sitl = fresh_px4(px4_build, tmp / "run", 3, observer)
    try:
        yield fleet_file(tmp, "px4-sitl-3.yaml", altitude_m=ALT_M)
    finally:
        sitl.stop()


def ops(op: str, fleet: Path, *extra: str) -> dict:
    out = gcs("ops", op, "--fleet", str(fleet), "--json", *extra)
    return json.loads(out.stdout)


def test_fence_upload_is_on_board(fleet: Path, observer: Observer) -> None:
    ring = yaml.safe_load(fleet.read_text())["geofence"]["inclusion"][:-1]  # PX4 stores the ring open
    assert all(observer.fence(s) == [] for s in IDS)  # fresh instances: nothing on board yet
    res = ops("fence", fleet, "--yes")
    assert res["ok"] and [v["result"] for v in res["vehicles"]] == ["SUCCESS"] * 3
    for s in IDS:
        got = observer.fence(s)
        assert len(got) == len(ring)
        assert all(abs(a - c) < 1e-7 and abs(b - d) < 1e-7 for (a, b), (c, d) in zip(got, ring))


def test_preflight_passes_on_px4(fleet: Path, observer: Observer) -> None:
    res = ops("preflight", fleet)
    assert res["ok"], res
    for v, s in zip(res["vehicles"], IDS):
        checks = {c["name"]: c for c in v["checks"]}
        assert checks["autopilot"]["detail"].startswith("px4")
        assert observer.get(s).gps_fix >= 3 and not observer.get(s).armed


def test_takeoff_status_rtl_hold_land(fleet: Path, observer: Observer) -> None:
    res = ops("takeoff", fleet, "--yes")
    assert res["ok"] and all(v["result"] == "ACCEPTED" for v in res["vehicles"]), res
    assert observer.wait(
        lambda: all(observer.get(s).armed and observer.get(s).rel_alt_m > 0.9 * ALT_M for s in IDS), 45
    )

    status = ops("status", fleet)
    for v, s in zip(status["vehicles"], IDS):
        seen = observer.get(s)
        assert v["armed"] is True and v["in_air"] is True and v["link_ok"] is True
        assert distance_m(v["lat"], v["lon"], seen.lat, seen.lon) < 3.0  # the same place PX4 says it is
        assert abs(v["rel_alt_m"] - seen.rel_alt_m) < 2.0

    for op, mode in (("rtl", "AUTO.RTL"), ("hold", "AUTO.LOITER")):
        res = ops(op, fleet, "--yes")
        assert res["ok"] and all(v["result"] == "ACCEPTED" for v in res["vehicles"]), res
        assert observer.wait(lambda m=mode: all(observer.get(s).mode == m for s in IDS), 10), [
            observer.get(s).modes[-4:] for s in IDS
        ]

    res = ops("land", fleet, "--yes")
    assert res["ok"], res
    assert observer.wait(lambda: all(observer.get(s).mode == "AUTO.LAND" for s in IDS), 10)
    assert observer.wait(lambda: not any(observer.get(s).armed for s in IDS), 60)  # landed and disarmed
    for s in IDS:
        assert observer.get(s).rel_alt_m < 1.0
