"""Issue 13 defects 3 and 5 through real MAVSDK on the built-in SITL: the simulator dies (as kill -9: its
sockets just stop) and a fresh one starts a few seconds later, its vehicles on the ground and disarmed.

* Each vehicle is reported: ``link_lost``, then ``link_back`` and ``grounded`` (with the operator's way
  back in the detail); it is not put back in the plan, and nothing is armed or launched by itself.
* The restarted vehicles send from new source ports: a ``second_source`` safety record warns that the
  system id is now heard from another address (what MAVLink spoofing looks like too).
"""

from __future__ import annotations

import asyncio

import pytest

from gcs.fly.demo import demo_feed, fly_against_sitl
from gcs.fly.log import FlightLog, read_log
from gcs.fly.vehicle import quiet_mavsdk

pytestmark = pytest.mark.sitl
SCALE = 5.0


def test_restarted_simulator_vehicles_are_reported_grounded_and_spoofing_warned(tmp_path):
    from gcs.config import parse_fleet
    from gcs.fly.demo import demo_fleet_dict, free_udp_ports
    from sitl.runner import SimFleet, specs_from_fleet

    quiet_mavsdk()  # the source-address watch reads libmavsdk's log
    d = demo_fleet_dict(free_udp_ports(2))
    fleet = parse_fleet(d, "<restart fleet>")
    log = FlightLog(tmp_path / "restart.jsonl")
    restarted: list = []

    def kinds() -> list[tuple[str, str]]:
        return [(r["uav"], r["kind"]) for r in log.records if r["type"] == "safety"]

    async def restart(sim, ctl):
        while not any(r["type"] == "plan" and r["period"] >= 1 for r in log.records):
            await asyncio.sleep(0.1)
        await sim.close()  # the whole simulator is gone at once, mid-flight
        while sum(k == "link_lost" for _, k in kinds()) < 2:
            await asyncio.sleep(0.1)
        await asyncio.sleep(2.0)
        async with SimFleet.start(vehicles=specs_from_fleet(fleet), time_scale=SCALE) as fresh:
            restarted.append(fresh)
            await asyncio.Event().wait()  # runs until the flight ends

    res = asyncio.run(
        fly_against_sitl(fleet, demo_feed(fleet, 4, SCALE), log, periods=4, time_scale=SCALE, during=restart)
    )
    c = read_log(tmp_path / "restart.jsonl")
    assert c.complete and c.bad_lines == 0
    got = [(e["uav"], e["kind"]) for e in c.of("safety")]
    for uav in ("uav1", "uav2"):
        seq = [k for u, k in got if u == uav]
        assert "link_lost" in seq and "grounded" in seq, got
        i = seq.index("link_lost")
        assert seq[i + 1 :][:2] == ["link_back", "grounded"] or seq[i + 1 :][1:3] == ["link_back", "grounded"], seq
        grounded = next(e for e in c.of("safety") if e["uav"] == uav and e["kind"] == "grounded")
        assert f"gcs ops takeoff --fleet F --only {uav} --yes" in grounded["detail"]
        assert (uav, "second_source") in got  # heard from a new source port after the restart
    t_grounded = max(e["wall_t"] for e in c.of("safety") if e["kind"] == "grounded")
    later = [p for p in c.of("plan") if p["wall_t"] > t_grounded]
    assert later and all(p["available"] == [] for p in later)  # not back in the plan by itself
    assert res.summary.periods >= 2
    for v in restarted[0].vehicles:  # the restarted vehicles: nobody armed, launched or sent them anywhere
        assert not [x.command for x in v.commands if x.command in (400, 22, 192)]
        assert not v.armed
