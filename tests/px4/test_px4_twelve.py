"""Twelve real PX4 SIH instances, the last three on PX4's one shared port (UDP 14549): each gets its own commands.

``fleet_configs/px4-sitl-12.yaml`` as shipped: uav1..uav9 on 14540..14548, uav10..uav12 (system ids 10-12)
sharing 14549. Fence and preflight must pass 12/12; then commands go to chosen vehicles only (``--only``), and
PX4's GCS link shows that exactly those vehicles acted: a command misrouted on the shared port would move
the wrong vehicle or none.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import ROOT, Px4Sitl, fresh_px4, gcs
from px4_observer import Observer

pytestmark = pytest.mark.px4

IDS = list(range(1, 13))
FLEET = ROOT / "fleet_configs" / "px4-sitl-12.yaml"


@pytest.fixture(scope="module")
def twelve(px4_build: Path, observer: Observer, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Px4Sitl]:
    sitl = fresh_px4(px4_build, tmp_path_factory.mktemp("px4-12") / "run", 12, observer, ready_s=120.0)
    try:
        yield sitl
    finally:
        sitl.stop()


def ops(op: str, *extra: str) -> dict:
    return json.loads(gcs("ops", op, "--fleet", str(FLEET), "--json", *extra, timeout_s=180).stdout)


def test_fence_and_preflight_pass_on_all_twelve(twelve: Px4Sitl, observer: Observer) -> None:
    res = ops("fence", "--yes")
    assert res["ok"] and len(res["vehicles"]) == 12, [(v["id"], v["result"], v["detail"]) for v in res["vehicles"]]
    for s in (1, 10, 11, 12):  # one on its own port and the three on the shared one, read back on PX4's side
        assert len(observer.fence(s)) == 4
    res = ops("preflight")
    assert res["ok"], [(v["id"], [c for c in v["checks"] if not c["ok"]]) for v in res["vehicles"] if not v["ok"]]


def test_commands_on_the_shared_port_reach_only_their_vehicle(twelve: Px4Sitl, observer: Observer) -> None:
    chosen = {1, 10, 12}  # 10 and 12 share 14549 with 11, which must stay on the ground
    res = ops("takeoff", "--yes", "--only", ",".join(f"uav{s}" for s in sorted(chosen)))
    assert res["ok"], res
    assert observer.wait(lambda: all(observer.get(s).armed and observer.get(s).rel_alt_m > 10 for s in chosen), 60)
    assert not any(observer.get(s).armed for s in set(IDS) - chosen)  # 11 among them

    res = ops("land", "--yes", "--only", "uav12")
    assert res["ok"], res
    assert observer.wait(lambda: observer.get(12).mode == "AUTO.LAND", 10)
    assert observer.get(10).mode != "AUTO.LAND" and observer.get(1).mode != "AUTO.LAND"
    assert not observer.get(11).armed  # still on the ground; the instances are stopped by the fixture
