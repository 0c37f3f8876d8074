"""``gcs ops`` end to end: the real CLI, real MAVSDK, the built-in SITL over loopback UDP (no mocks).

What the simulator *received* is the ground truth: a refused action must leave
no command on the vehicle side, an action on ``--only uav1`` must reach uav1 and
nobody else, and the fence the vehicle stores must be the fleet file's.
"""

from __future__ import annotations

import json
import time

import pytest
import yaml
from faults.harness import SimThread, loopback_fleet_dict, write_fleet

from gcs.cli import main
from gcs.errors import InputError
from gcs.fly.link import MAVSDK_TIMEOUT_S
from gcs.ops import select

MAV_CMD_ARM = 400
MAV_CMD_TAKEOFF = 22
MAV_CMD_SET_MODE = 176
MAV_CMD_LAND = 21
MOVING = {MAV_CMD_ARM, MAV_CMD_TAKEOFF, MAV_CMD_SET_MODE, MAV_CMD_LAND, 20, 192}
POLY_IN = 5001


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def moving_commands(sim: SimThread, system_id: int) -> list[int]:
    return sim.do(lambda s: [c.command for c in s.vehicle(system_id).commands if c.command in MOVING])


# ---------------------------------------------------------------------------- bad input: nothing sent
def test_unknown_only_id_is_an_input_error(tmp_path, capsys):
    path, fleet = write_fleet(tmp_path, loopback_fleet_dict(2))
    with pytest.raises(InputError, match="unknown vehicle id uav9; the fleet has uav1, uav2"):
        select(fleet, "uav1,uav9")
    rc, out, err = run(capsys, "ops", "rtl", "--fleet", str(path), "--only", "uav9", "--yes")
    assert rc == 2 and out == ""
    assert err.strip() == "error: --only: unknown vehicle id uav9; the fleet has uav1, uav2"


def test_bad_fleet_file_same_message_as_gcs_fly(tmp_path, capsys):
    d = loopback_fleet_dict(2)
    d["vehicles"][1]["system_id"] = 1  # duplicate system id on one connection
    d["vehicles"][1]["connection"] = d["vehicles"][0]["connection"]
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(d), encoding="utf-8")
    rc_fly, _, err_fly = run(capsys, "fly", "--fleet", str(path), "--dry-run", "--periods", "0")
    for op in ("preflight", "status", "takeoff", "hold", "rtl", "land", "fence"):
        rc, out, err = run(capsys, "ops", op, "--fleet", str(path), "--yes")
        assert (rc, out) == (2, ""), op
        assert err == err_fly, op
    assert rc_fly == 2 and "vehicles[1].system_id: duplicate system id 1" in err_fly and err_fly.count("\n") == 1


def test_no_tty_no_yes_refuses_and_sends_nothing(tmp_path, capsys):
    path, fleet = write_fleet(tmp_path, loopback_fleet_dict(2))
    with SimThread(fleet) as sim:
        for op in ("takeoff", "rtl", "land", "fence"):
            rc, out, err = run(capsys, "ops", op, "--fleet", str(path))  # pytest's stdin is not a terminal
            assert rc == 2 and out == "", op
            assert "refusing to act without confirmation" in err and "--yes" in err, op
        time.sleep(0.3)
        assert moving_commands(sim, 1) == [] and moving_commands(sim, 2) == []
        assert sim.do(lambda s: [len(v.fence.items) for v in s.vehicles]) == [0, 0]


# ---------------------------------------------------------------------------- preflight
@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    """uav1 healthy, uav2 battery 45 %, uav3 never armable, uav4 configured but not there at all."""
    d = loopback_fleet_dict(4)
    path, fleet = write_fleet(tmp_path_factory.mktemp("ops"), d)
    sim = SimThread(
        fleet, sim_params=[{}, {"SIM_BAT_STEP": 55.0}, {"SIM_NO_ARM": 1}, {}], only=["uav1", "uav2", "uav3"]
    )
    with sim:
        yield path, fleet, sim


def test_preflight_table_and_exit_code(faulty, capsys):
    path, fleet, sim = faulty
    t0 = time.monotonic()
    rc, out, err = run(
        capsys, "ops", "preflight", "--fleet", str(path), "--json", "--connect-timeout", "3", "--wait", "6"
    )
    took = time.monotonic() - t0
    assert rc == 1
    rep = json.loads(out)
    by = {v["id"]: {c["name"]: c for c in v["checks"]} for v in rep["vehicles"]}
    assert rep["ok"] is False and [v["id"] for v in rep["vehicles"]] == ["uav1", "uav2", "uav3", "uav4"]
    # no fence uploaded yet: every reachable vehicle fails the fence check, with the fix in the message
    assert all(
        by[v]["fence"]["ok"] is False and "gcs ops fence" in by[v]["fence"]["detail"] for v in ("uav1", "uav2", "uav3")
    )
    assert by["uav2"]["battery"]["ok"] is False and "45% < min_start_pct 60%" in by["uav2"]["battery"]["detail"]
    assert by["uav3"]["armable"]["ok"] is False and by["uav3"]["battery"]["ok"] is True
    assert by["uav4"]["connection"]["ok"] is False and by["uav4"]["battery"]["ok"] is None
    for v in ("uav1", "uav2", "uav3"):
        assert by[v]["system_id"]["ok"] and by[v]["gps"]["ok"] and by[v]["home"]["ok"] and by[v]["health"]["ok"]
    assert took < 12.0  # uav4's connect timeout runs alongside, not after, the others

    rc, out, _ = run(capsys, "ops", "fence", "--fleet", str(path), "--only", "uav1,uav2,uav3", "--yes", "--json")
    assert rc == 0 and all(v["ok"] and v["result"] == "SUCCESS" for v in json.loads(out)["vehicles"])
    # simulator side: the stored inclusion polygon is the fleet file's ring (open, int32 1e-7 encoding)
    want = [tuple(p) for p in fleet.geofence.inclusion[:-1]]
    for sid in (1, 2, 3):
        items = sim.do(lambda s, sid=sid: [(i.command, i.lat_deg, i.lon_deg) for i in s.vehicle(sid).fence.items])
        assert [c for c, _, _ in items] == [POLY_IN] * len(want)
        assert [(round(a, 6), round(b, 6)) for _, a, b in items] == [(round(a, 6), round(b, 6)) for a, b in want]
    # and the breach action is the fleet file's: geofence.action rtl is PX4's GF_ACTION 3 (geofence_params.c)
    assert fleet.geofence.action == "rtl"
    assert sim.do(lambda s: [int(s.vehicle(sid).params["GF_ACTION"]) for sid in (1, 2, 3)]) == [3, 3, 3]

    rc, out, _ = run(capsys, "ops", "preflight", "--fleet", str(path), "--only", "uav1,uav2,uav3", "--wait", "6")
    assert rc == 1
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith("uav")}
    assert rows["uav1"][-1] == "PASS" and rows["uav2"][-1] == "FAIL" and rows["uav3"][-1] == "FAIL"
    assert "uav2 battery: 45% < min_start_pct 60%" in out and "DO NOT FLY" in out and "1/3 vehicle(s) ready" in out


def test_wrong_system_id_fails_preflight(tmp_path, capsys):
    d = loopback_fleet_dict(1)
    path, fleet = write_fleet(tmp_path, d)
    d2 = json.loads(json.dumps(d))
    d2["vehicles"][0]["system_id"] = 7  # the fleet file says 7, the vehicle on that port is 1
    path2, _ = write_fleet(tmp_path, d2, "wrong.yaml")
    with SimThread(fleet):
        rc, out, _ = run(capsys, "ops", "preflight", "--fleet", str(path2), "--json")
    checks = {c["name"]: c for c in json.loads(out)["vehicles"][0]["checks"]}
    assert rc == 1 and checks["connection"]["ok"] is True and checks["system_id"]["ok"] is False
    assert "system id 1, fleet file says 7" in checks["system_id"]["detail"]


# ---------------------------------------------------------------------------- actions
def test_actions_reach_only_the_chosen_vehicles(faulty, capsys):
    path, fleet, sim = faulty
    run(capsys, "ops", "fence", "--fleet", str(path), "--only", "uav1,uav2,uav3", "--yes")
    rc, out, _ = run(capsys, "ops", "takeoff", "--fleet", str(path), "--only", "uav1,uav2", "--yes", "--json")
    rows = {r["id"]: r for r in json.loads(out)["vehicles"]}
    assert rc == 1  # uav2 refused by preflight
    assert rows["uav1"]["ok"] and rows["uav1"]["result"] == "ACCEPTED"
    assert rows["uav2"]["result"] == "PREFLIGHT_FAIL" and "battery" in rows["uav2"]["detail"]
    assert MAV_CMD_ARM in moving_commands(sim, 1) and MAV_CMD_TAKEOFF in moving_commands(sim, 1)
    assert moving_commands(sim, 2) == [] and moving_commands(sim, 3) == []  # never armed, never touched
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and sim.do(lambda s: s.vehicle(1).alt_rel_m) < 5.0:
        time.sleep(0.2)
    assert sim.do(lambda s: s.vehicle(1).armed and not s.vehicle(1).landed)

    rc, out, _ = run(capsys, "ops", "status", "--fleet", str(path), "--json", "--connect-timeout", "3")
    st = {r["id"]: r for r in json.loads(out)["vehicles"]}
    assert rc == 1 and st["uav4"]["connected"] is False  # unreachable vehicle makes --json status exit 1
    assert st["uav1"]["armed"] and st["uav1"]["in_air"] and st["uav1"]["rel_alt_m"] > 4.0 and st["uav1"]["link_ok"]
    assert st["uav2"]["battery_pct"] == pytest.approx(45.0, abs=1.0) and not st["uav2"]["armed"]
    true_lat, true_lon = sim.do(lambda s: s.vehicle(1).lat_lon)
    assert st["uav1"]["lat"] == pytest.approx(true_lat, abs=2e-6) and st["uav1"]["lon"] == pytest.approx(
        true_lon, abs=2e-6
    )

    rc, out, _ = run(capsys, "ops", "hold", "--fleet", str(path), "--only", "uav1")  # no --yes needed: hold never moves
    assert rc == 0 and "1/1 acknowledged" in out
    assert sim.do(lambda s: s.vehicle(1).nav.name) == "HOLD"

    rc, out, _ = run(capsys, "ops", "rtl", "--fleet", str(path), "--only", "uav1", "--yes", "--json")
    assert rc == 0 and json.loads(out)["vehicles"][0]["result"] == "ACCEPTED"
    assert sim.do(lambda s: s.vehicle(1).nav.name) == "RTL"

    rc, out, _ = run(capsys, "ops", "land", "--fleet", str(path), "--only", "uav1", "--yes")
    assert rc == 0 and sim.do(lambda s: s.vehicle(1).nav.name) == "LAND"
    assert moving_commands(sim, 2) == [] and moving_commands(sim, 3) == []


def test_rejected_command_is_reported_per_vehicle(tmp_path, capsys):
    d = loopback_fleet_dict(2)
    path, fleet = write_fleet(tmp_path, d)
    with SimThread(fleet, sim_params=[{}, {"SIM_CMD_REJECT": -1}]) as sim:
        rc, out, _ = run(capsys, "ops", "hold", "--fleet", str(path), "--json")
        rows = {r["id"]: r for r in json.loads(out)["vehicles"]}
        assert rc == 1
        assert rows["uav1"]["ok"] is True
        assert rows["uav2"]["ok"] is False and rows["uav2"]["result"] in ("COMMAND_DENIED", "DENIED")
        assert sim.do(lambda s: [c.result for c in s.vehicle(2).commands if c.command == MAV_CMD_SET_MODE]) and all(
            r == 2 for r in sim.do(lambda s: [c.result for c in s.vehicle(2).commands if c.command == MAV_CMD_SET_MODE])
        )


def test_every_subcommand_has_help_with_examples(capsys):
    for op in ("preflight", "status", "takeoff", "hold", "rtl", "land", "fence"):
        with pytest.raises(SystemExit) as ex:
            main(["ops", op, "--help"])
        out = capsys.readouterr().out
        assert ex.value.code == 0 and "examples:" in out and f"gcs ops {op} --fleet" in out, op


def test_dialect_command_path_over_real_mavlink(tmp_path):
    """The path ArduCopter's hold takes (our own COMMAND_LONG through MavlinkDirect), exercised on the PX4-like SITL."""
    import asyncio

    from gcs import ops
    from gcs.fly import dialect

    path, fleet = write_fleet(tmp_path, loopback_fleet_dict(1))
    with SimThread(fleet) as sim:

        async def go():
            s = await ops.open_session(fleet, list(fleet.vehicles))
            try:
                link = s.links["uav1"]
                rtl = await link.send_command("rtl", dialect.action_command("px4", "rtl"))
                bad = await link.send_command("mode", dialect.MavCommand(176, (1.0, 4.0, 99.0, 0, 0, 0, 0)))
                return rtl, bad
            finally:
                await s.close()

        rtl, bad = asyncio.run(go())
        rx = sim.do(
            lambda s: [
                (c.msg_type, c.command, c.params[:3], c.result) for c in s.vehicle(1).commands if c.command == 176
            ]
        )
    assert rtl.ok and rtl.result == "ACCEPTED" and rtl.mav_result == 0
    assert not bad.ok and bad.mav_result == 1  # AUTO with an unknown sub-mode: TEMPORARILY_REJECTED, reported as such
    assert rx[0] == ("COMMAND_LONG", 176, (1.0, 4.0, 5.0), 0)  # what the vehicle received: PX4 AUTO.RTL


def test_armed_is_unknown_until_a_heartbeat_period_after_telemetry_started() -> None:
    """MAVSDK's Telemetry has its own armed flag, false until it processes a HEARTBEAT (1 Hz): `gcs ops status`
    says "?" until one period of link has been heard after the plugin started, not "not armed"."""
    from gcs.fly.vehicle import HEARTBEAT_PERIOD_S, Telemetry

    t = Telemetry()
    assert not t.armed_known()  # never connected
    t.telemetry_since = t.heartbeat_at = 100.0  # discovery: the plugin starts
    assert not t.armed_known()
    t.heartbeat_at = 100.0 + HEARTBEAT_PERIOD_S / 2
    assert not t.armed_known()
    t.heartbeat_at = 100.0 + HEARTBEAT_PERIOD_S
    assert t.armed_known()


# ---------------------------------------------------------------------------- fence over a lossy link
def test_fence_upload_survives_lost_mission_packets_and_says_when_it_gives_up(tmp_path, capsys):
    """MAVSDK gives a transfer up after a few lost packets; the service sends it again, a bounded number of times.

    uav1 loses its next 12 mission messages (more than MAVSDK's own retries cover), uav2 loses every one.
    """
    path, fleet = write_fleet(tmp_path, loopback_fleet_dict(2))
    with SimThread(fleet, sim_params=[{"SIM_MIS_DROP": 12}, {"SIM_MIS_DROP": 100000}]) as sim:
        rc, out, _ = run(capsys, "ops", "fence", "--fleet", str(path), "--yes", "--json")
        rows = {v["id"]: v for v in json.loads(out)["vehicles"]}
        assert rc == 1
        assert rows["uav1"]["ok"] and rows["uav1"]["result"] == "SUCCESS", rows["uav1"]
        assert rows["uav2"]["result"] == "TIMEOUT" and "after 3 attempt(s)" in rows["uav2"]["detail"], rows["uav2"]
        # the lost packets really were lost, all of them on uav1; uav1 stores the fleet's ring, uav2 nothing
        assert sim.do(lambda s: int(s.vehicle(1).params["SIM_MIS_DROP"])) == 0
        # uav2's three attempts each sent MISSION_COUNT and resent it after MAVSDK's own timeout, which the
        # service sets to MAVSDK_TIMEOUT_S (libmavsdk's default 0.5 s would give up twice as fast)
        lost = 100000 - sim.do(lambda s: int(s.vehicle(2).params["SIM_MIS_DROP"]))
        assert lost % 3 == 0 and lost >= 6, lost
        assert rows["uav2"]["latency_s"] >= 0.9 * (lost - 3) * MAVSDK_TIMEOUT_S, (lost, rows["uav2"])
        assert sim.do(lambda s: [len(v.fence.items) for v in s.vehicles]) == [len(fleet.geofence.inclusion) - 1, 0]
