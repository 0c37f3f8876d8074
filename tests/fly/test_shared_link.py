"""Shared links (issue 10): a mixed fleet -- three vehicles on one UDP port, two on their own -- flown
through real MAVSDK on the built-in SITL.

* Each vehicle gets *its* repositions: what every simulated vehicle received (it acts only on
  commands whose target system is its own, as PX4's ``evaluate_target_ok``) is exactly what the
  log says was sent to the fleet-file vehicle with that system id.
* The service's UDP router (gcs/fly/router.py) delivers a message only to its target: no simulated
  vehicle hears a datagram addressed to another system, and none hears MAVSDK's broadcast PINGs.
* Vehicles on the shared link are asked for lean stream rates (SET_MESSAGE_INTERVAL, checked on the
  simulator side); vehicles on their own link keep PX4's default rates.
* Silencing the shared link (all three of its vehicles at once) takes out exactly those three:
  ``link_lost`` for uav1..uav3, none for uav4/uav5, which stay in every plan; all come back.
"""

from __future__ import annotations

import asyncio

import pytest

from gcs.config import parse_fleet
from gcs.fly.demo import demo_feed, demo_fleet_dict, fly_against_sitl, free_udp_ports
from gcs.fly.log import FlightLog, read_log

pytestmark = pytest.mark.sitl
SCALE = 5.0
SHARED = ("uav1", "uav2", "uav3")


def mixed_fleet():
    shared, own4, own5 = free_udp_ports(3)
    d = demo_fleet_dict([shared, shared, shared, own4, own5], period_s=30.0)
    return parse_fleet(d, "<mixed fleet>")


def test_mixed_fleet_right_vehicle_right_reposition_and_shared_link_isolation(tmp_path):
    fleet = mixed_fleet()
    assert len({v.connection for v in fleet.vehicles}) == 3
    log = FlightLog(tmp_path / "mixed.jsonl")

    def plans() -> list[dict]:
        return [r for r in log.records if r["type"] == "plan"]

    async def silence_shared_link(sim, ctl):
        while not any(p["period"] >= 1 for p in plans()):
            await asyncio.sleep(0.1)
        for sid in (1, 2, 3):  # the whole shared link goes quiet, both ways
            sim.vehicle(sid).set_param("SIM_LINK_LOSS_S", 7.0)

    res = asyncio.run(
        fly_against_sitl(
            fleet, demo_feed(fleet, 4, SCALE), log, periods=4, time_scale=SCALE, during=silence_shared_link
        )
    )
    c = read_log(tmp_path / "mixed.jsonl")
    assert c.complete and c.bad_lines == 0
    pre = c.first("preflight")["vehicles"]
    assert all(v["ok"] for v in pre.values()), pre

    # right vehicle, right reposition: simulator side, by target system
    cmds = [x for x in c.of("command") if x["cmd"] == "reposition" and x["ok"]]
    by_sid = {v.system_id: v.id for v in fleet.vehicles}
    for v in res.sim.vehicles:
        # compared on the wire's integers (degE7): rounding both sides to 6 decimals differs at a ...5 digit
        got = [(int(r.params[4]), int(r.params[5])) for r in v.commands if r.command == 192]
        sent = [(round(x["lat"] * 1e7), round(x["lon"] * 1e7)) for x in cmds if x["uav"] == by_sid[v.system_id]]
        assert got == sent and sent, (v.system_id, got, sent)
    assert len(cmds) >= 10

    # routed by target system: nothing for another system reached a vehicle, and no MAVSDK ping storm
    for v, ep in zip(res.sim.vehicles, res.sim.endpoints):
        assert ep.foreign == 0 and v.rx_counts["PING"] == 0, (v.system_id, ep.foreign, v.rx_counts)
        assert v.rx_counts["HEARTBEAT"] > 0  # the GCS heartbeat (a broadcast) still reaches every vehicle

    # lean streams on the shared link only (PX4 normal-mode defaults: ATTITUDE 15 Hz, GLOBAL_POSITION_INT 5 Hz)
    from pymavlink.dialects.v20 import common as m

    for v in res.sim.vehicles:
        uav = by_sid[v.system_id]
        att, pos = v.intervals_s[m.MAVLINK_MSG_ID_ATTITUDE], v.intervals_s[m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT]
        if uav in SHARED:
            assert pre[uav]["streams"]["ok"], pre[uav]
            assert att == float("inf") and pos == pytest.approx(0.5), (uav, att, pos)
        else:
            assert "streams" not in pre[uav]
            assert att == pytest.approx(1 / 15) and pos == pytest.approx(0.2), (uav, att, pos)

    # the silenced shared link takes out exactly its vehicles
    lost = {e["uav"] for e in c.of("safety") if e["kind"] == "link_lost"}
    back = {e["uav"] for e in c.of("safety") if e["kind"] == "link_back"}
    assert lost == set(SHARED), c.of("safety")
    assert back == set(SHARED)
    t_lost = min(e["wall_t"] for e in c.of("safety") if e["kind"] == "link_lost")
    t_back = max(e["wall_t"] for e in c.of("safety") if e["kind"] == "link_back")
    during = [p for p in c.of("plan") if t_lost < p["wall_t"] < t_back]
    assert during and all(p["available"] == ["uav4", "uav5"] for p in during), during
    later = [p for p in c.of("plan") if p["wall_t"] > t_back]
    assert not later or all(set(SHARED) <= set(p["available"]) for p in later)
