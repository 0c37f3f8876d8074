"""End to end: the controller flies the built-in SITL through real MAVSDK over loopback UDP (no mocks).

One live multi-period flight (vehicles reach their targets), then the dry-run on
the very same feed must produce the same predictions and targets.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from gcs.fly.controller import Controller, DryFleet, RunOptions
from gcs.fly.demo import demo_feed, demo_fleet, fly_against_sitl, free_udp_ports
from gcs.fly.log import FlightLog, read_log
from gcs.geo import distance_m

pytestmark = pytest.mark.sitl
SCALE = 5.0


@pytest.fixture(scope="module")
def live_flight(tmp_path_factory):
    fleet = demo_fleet(free_udp_ports(3))
    path = tmp_path_factory.mktemp("flight") / "live.jsonl"
    res = asyncio.run(fly_against_sitl(fleet, demo_feed(fleet, 2, SCALE), FlightLog(path), periods=2, time_scale=SCALE))
    return fleet, path, res


def test_multi_period_flight_reaches_targets(live_flight):
    fleet, path, res = live_flight
    log = read_log(path)
    assert log.complete and log.bad_lines == 0
    assert res.summary.reason == "2 period(s) done"
    pre = log.first("preflight")["vehicles"]
    assert all(v["ok"] for v in pre.values()), pre
    assert all(v["fence"]["ok"] for v in pre.values())  # uploaded and read back equal
    plans = log.of("plan")
    assert len(plans) == 3 and plans[0]["period"] == 0
    cmds = [c for c in log.of("command") if c["cmd"] == "reposition"]
    assert len(cmds) == 9 and all(c["result"] == "ACCEPTED" and c["mav_result"] == 0 for c in cmds)
    # what the simulator received: COMMAND_INT 192 in frame 5 with our lat/lon*1e7 and AMSL = home + altitude
    for c in cmds:
        assert c["alt_amsl_m"] == pytest.approx(50.0 + fleet.altitude_m, abs=0.5)
    # every vehicle reached every target it was sent to in the periods that ran their full length
    full = {p["period"] for p in plans[:-1]}
    arrivals = [a for a in log.of("arrival") if a["period"] in full]
    assert len(arrivals) == 6 and all(a["arrived"] for a in arrivals), arrivals
    assert all(a["miss_m"] <= 4.0 for a in arrivals)
    # and what the simulator itself received: one COMMAND_INT DO_REPOSITION per logged command, frame
    # MAV_FRAME_GLOBAL_INT, our lat/lon * 1e7, CHANGE_MODE flag, altitude AMSL
    for v in res.sim.vehicles:
        got = [c for c in v.commands if c.command == 192]
        mine = [c for c in cmds if c["uav"] == f"uav{v.system_id}"]
        assert len(got) == len(mine) == 3
        for rx, c in zip(got, mine):
            assert rx.msg_type == "COMMAND_INT" and rx.frame == 5 and rx.result == 0
            assert rx.params[1] == 1.0  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
            assert rx.params[4] == round(c["lat"] * 1e7) and rx.params[5] == round(c["lon"] * 1e7)
            assert rx.params[6] == pytest.approx(c["alt_amsl_m"], abs=1e-3)
    ex = log.first("exit")
    assert set(ex["results"]) == {"uav1", "uav2", "uav3"} and all(r["ok"] for r in ex["results"].values())
    assert {v.nav.name for v in res.sim.vehicles} == {"RTL"}


def test_dry_run_equals_live_plan(live_flight):
    fleet, path, _ = live_flight
    live = read_log(path)
    dry_log = FlightLog(None)

    async def dry():
        ctl = Controller(
            fleet,
            demo_feed(fleet, 2, math.inf),
            DryFleet(fleet, dry_log),
            dry_log,
            RunOptions(periods=4, handle_signals=False),
        )
        return await ctl.run()

    asyncio.run(dry())
    dry_recs = {(r["type"], r.get("period")): r for r in dry_log.records}
    for p in live.of("prediction"):
        d = dry_recs[("prediction", p["period"])]
        assert p["feed_t"] == d["feed_t"]
        assert p["ue_ids"] == d["ue_ids"]
        np.testing.assert_allclose(np.array(p["predicted"]), np.array(d["predicted"]), atol=1e-7)
    for p in live.of("plan"):
        if p["period"] == 0:
            continue  # live plans its initial slot once airborne, dry-run at once: different instants
        d = dry_recs[("plan", p["period"])]
        got = np.array([[t["lat"], t["lon"]] for t in p["targets"]])
        want = np.array([[t["lat"], t["lon"]] for t in d["targets"]])
        np.testing.assert_allclose(got, want, atol=1e-9)
        assert p["coverage_ratio"] == pytest.approx(d["coverage_ratio"])
        # which UAV gets which target: the same whenever the live UAVs sat at the dry-run's assumed positions
        live_pos = np.array([p["uav_positions"][u] for u in sorted(p["uav_positions"])])
        dry_pos = np.array([d["uav_positions"][u] for u in sorted(d["uav_positions"])])
        if np.all(distance_m(live_pos[:, 0], live_pos[:, 1], dry_pos[:, 0], dry_pos[:, 1]) < 5.0):
            assert {q["uav"]: q["target"] for q in p["pairs"]} == {q["uav"]: q["target"] for q in d["pairs"]}
