"""``gcs ops`` against three real PX4 SIH instances, each result checked on PX4's own GCS link.

The instances boot fresh (empty dataman: no fence on board), so the fence read back by the observer is the one
``gcs ops fence`` uploaded. The flight sequence is takeoff, status, rtl, hold, land: hold is asked while PX4 is
returning, so its AUTO.LOITER is the service's doing and not PX4's own state after a takeoff. Then, on the
same landed vehicles, ``gcs fly`` is interrupted with Ctrl-C while PX4 is still climbing.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from conftest import QUICK, ROOT, Px4Sitl, fleet_file, fresh_px4, gcs
from px4_observer import Observer

from gcs.geo import distance_m

pytestmark = pytest.mark.px4

IDS = [1, 2, 3]
ALT_M = 15.0
MAV_CMD_DO_REPOSITION = 192


@pytest.fixture(scope="module")
def fleet(px4_build: Path, observer: Observer, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    tmp = tmp_path_factory.mktemp("px4-ops")
    sitl: Px4Sitl = fresh_px4(px4_build, tmp / "run", 3, observer, params=QUICK)
    try:
        yield fleet_file(tmp, "px4-sitl-3.yaml", altitude_m=ALT_M)
    finally:
        sitl.stop()


#: what the service saw of each ``gcs ops`` step on PX4, in order, for the differential test at the end
SEEN_ON_PX4: list[tuple[str, list[tuple]]] = []


def ops(op: str, fleet: Path, *extra: str, record: list[tuple[str, list[tuple]]] | None = SEEN_ON_PX4) -> dict:
    out = json.loads(gcs("ops", op, "--fleet", str(fleet), "--json", *extra).stdout)
    if record is not None and "--only" not in extra:
        record.append((op, observed(op, out)))
    return out


def observed(op: str, out: dict) -> list[tuple]:
    """The part of a ``gcs ops --json`` answer the autopilot decides, per vehicle: results, modes, checks."""
    if op == "preflight":
        return [(v["id"], v["ok"], tuple(c["name"] for c in v["checks"] if c["ok"])) for v in out["vehicles"]]
    if op == "status":
        return [(v["id"], v["connected"], v["autopilot"], v["armed"], v["in_air"], v["mode"]) for v in out["vehicles"]]
    return [(v["id"], v["ok"], v["result"], v["mode_after"], v["detail"]) for v in out["vehicles"]]


def ops_result(op: str, fleet: Path, *extra: str) -> dict:
    """Like :func:`ops`, for a command expected to fail (exit 1, the rows say why)."""
    out = gcs("ops", op, "--fleet", str(fleet), "--json", *extra, check=False)
    assert out.returncode == 1, (out.returncode, out.stdout[-1000:], out.stderr[-1000:])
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
    ), observer.snapshot(IDS)

    status = ops("status", fleet)
    for v, s in zip(status["vehicles"], IDS):
        seen = observer.get(s)
        assert v["armed"] is True and v["in_air"] is True and v["link_ok"] is True
        assert distance_m(v["lat"], v["lon"], seen.lat, seen.lon) < 3.0  # the same place PX4 says it is
        assert abs(v["rel_alt_m"] - seen.rel_alt_m) < 2.0

    breach_is_pxs_own_rtl(fleet, observer)

    for op, mode in (("rtl", "AUTO.RTL"), ("hold", "AUTO.LOITER")):
        res = ops(op, fleet, "--yes")
        assert res["ok"] and all(v["result"] == "ACCEPTED" for v in res["vehicles"]), res
        assert observer.wait(lambda m=mode: all(observer.get(s).mode == m for s in IDS), 10), [
            observer.get(s).modes[-4:] for s in IDS
        ]

    res = ops("land", fleet, "--yes")
    assert res["ok"], res
    assert observer.wait(lambda: all(observer.get(s).mode == "AUTO.LAND" for s in IDS), 10)
    assert observer.wait(lambda: not any(observer.get(s).armed for s in IDS), 60), observer.snapshot(IDS)
    for s in IDS:  # on the ground: PX4 SIH's altitude estimate drifts there (1.45 m seen), never a hover height
        assert observer.get(s).rel_alt_m < 3.0


def breach_is_pxs_own_rtl(fleet: Path, observer: Observer) -> None:
    """A geofence breach is PX4's to act on, with the action the fleet file gives (``gcs ops fence`` sets it).

    PX4 will not be led out of its fence: it refuses a reposition outside it ("Reposition is outside geofence")
    and ignores a fence uploaded around a vehicle already outside ("Geofence invalid, doesn't contain current
    vehicle position"), which is why ``gcs ops fence`` refuses that upload. So the breach is made with PX4's own
    horizontal limit: uav1 is flown 120 m north by the observer (a second GCS), then ``GF_MAX_HOR_DIST`` is set to
    60 m, and PX4 itself switches to AUTO.RTL: ``GF_ACTION`` 3, from ``geofence.action: rtl`` (PX4's default
    would be 2, hold).
    """
    home = observer.get(1)
    lat_n = home.lat + 120.0 / 111_320.0
    done = observer.command(1, MAV_CMD_DO_REPOSITION, (-1.0, 1.0, 0.0, math.nan, lat_n, home.lon, 50.0 + ALT_M))
    assert done == 0  # MAV_RESULT_ACCEPTED
    assert observer.wait(lambda: distance_m(observer.get(1).lat, observer.get(1).lon, lat_n, home.lon) < 5.0, 40)
    d_lat, d_lon = 60.0 / 111_320.0, 60.0 / 85_300.0
    lat0, lon0 = 39.9845, 116.31606
    box = [[lat0 - d_lat, lon0 - d_lon], [lat0 - d_lat, lon0 + d_lon], [lat0 + d_lat, lon0 + d_lon]]
    ring = [*box, [lat0 + d_lat, lon0 - d_lon], list(box[0])]
    small = fleet_file(
        fleet.parent, "px4-sitl-3.yaml", name="small.yaml", altitude_m=ALT_M, geofence={"inclusion": ring}
    )
    res = ops_result("fence", small, "--yes", "--only", "uav1")
    assert res["vehicles"][0]["result"] == "VEHICLE_OUTSIDE", res  # refused: PX4 would not enforce it
    try:
        assert observer.set_param(1, "GF_MAX_HOR_DIST", 60.0) == 60.0
        assert observer.wait(lambda: observer.get(1).mode == "AUTO.RTL", 10), observer.get(1).modes[-4:]
        assert observer.get(2).mode != "AUTO.RTL" and observer.get(3).mode != "AUTO.RTL"  # only the one outside
    finally:
        observer.set_param(1, "GF_MAX_HOR_DIST", 0.0)


def test_sigint_during_takeoff_leaves_every_armed_vehicle_returning(fleet: Path, observer: Observer) -> None:
    """Ctrl-C while PX4 is still climbing: the exit action (rtl) is acknowledged by, and flown on, every vehicle."""
    landed = observer.wait(lambda: not any(observer.get(s).armed for s in IDS), 30)  # by the test before
    assert landed, observer.snapshot(IDS)
    log = fleet.parent / "sigint.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "fly", "--fleet", str(fleet), "--log", str(log)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        climbing = observer.wait(
            lambda: all(observer.get(s).armed and observer.get(s).rel_alt_m > 2.0 for s in IDS), 60
        )
        assert climbing and all(observer.get(s).rel_alt_m < 0.8 * ALT_M for s in IDS)  # still taking off
        t_int = time.time()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out[-2000:]
    assert observer.wait(lambda: all(observer.get(s).mode == "AUTO.RTL" for s in IDS), 10)
    recs = [json.loads(line) for line in log.read_text().splitlines()]
    exit_rec = next(r for r in recs if r["type"] == "exit")
    assert exit_rec["action"] == "rtl" and exit_rec["wall_t"] - t_int < 5.0
    assert sorted(exit_rec["results"]) == ["uav1", "uav2", "uav3"]
    assert all(v["result"] == "ACCEPTED" for v in exit_rec["results"].values())
    assert recs[-1]["type"] == "end"  # the log was closed, nothing lost


def test_differential_the_built_in_simulator_answers_as_px4_did(
    fleet: Path, observer: Observer, tmp_path: Path
) -> None:
    """The same ``gcs ops`` sequence (fence, preflight, takeoff, status, rtl, hold, land) against the built-in
    simulator, on the same fleet file moved to free ports: every result, mode and check the service saw must be
    what it saw on PX4 above. (The breach and Ctrl-C steps are PX4-only: the simulator's are in tests/fly.)"""
    from gcs.fly.demo import free_udp_ports

    assert observer.wait(lambda: not any(observer.get(s).armed for s in IDS), 60), observer.snapshot(IDS)
    assert [op for op, _ in SEEN_ON_PX4] == ["fence", "preflight", "takeoff", "status", "rtl", "hold", "land"]
    spec = yaml.safe_load(fleet.read_text())
    for v, port in zip(spec["vehicles"], free_udp_ports(3)):
        v["connection"] = f"udpin://127.0.0.1:{port}"
    sim_fleet = tmp_path / "sim.yaml"
    sim_fleet.write_text(yaml.safe_dump(spec, sort_keys=False))
    # four simulated seconds a wall second: what the service sees at each step does not depend on how fast
    sim = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "sim", "--fleet", str(sim_fleet), "--time-scale", "4"], cwd=ROOT
    )
    seen: list[tuple[str, list[tuple]]] = []

    def status() -> list[dict]:
        return ops("status", sim_fleet, record=None)["vehicles"]

    def until(check, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not check(status()):
            assert time.monotonic() < deadline, status()
            time.sleep(0.5)

    try:
        time.sleep(1.0)
        ops("fence", sim_fleet, "--yes", record=seen)
        ops("preflight", sim_fleet, record=seen)
        ops("takeoff", sim_fleet, "--yes", record=seen)
        until(lambda vs: all(v["rel_alt_m"] and v["rel_alt_m"] > 0.9 * ALT_M for v in vs), 45)
        ops("status", sim_fleet, record=seen)
        for op in ("rtl", "hold", "land"):
            ops(op, sim_fleet, "--yes", record=seen)
            time.sleep(0.5)
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(10)
    for (op, px4), (_, mine) in zip(SEEN_ON_PX4, seen):
        assert mine == px4, f"{op}: PX4 {px4}, built-in simulator {mine}"
