"""Faults on real PX4 during one ``gcs fly`` run, each made with PX4's own mechanisms, one period apart.

The flight (3 vehicles, 30 s periods) follows a script keyed on the service's log:

* after plan 0, uav2's px4 process is stopped (SIGSTOP) across the next decision and resumed (SIGCONT): a
  lost link, reported ``link_lost`` within ``link_lost_s`` + 1 s, plan 1 without uav2, then ``link_back``;
* after plan 1, uav3's simulated GPS loses every satellite (``SIM_GPS_USED`` 0: PX4 reports no fix and its
  estimator loses the global position): ``degraded``, out of plan 2; and uav1's simulated battery is drained
  (``SIM_BAT_DRAIN``, ``SIM_BAT_MIN_PCT``): ``low_battery``, RTL, out of plan 2. (``MAV_CMD_INJECT_FAILURE``
  for the GPS is not handled by PX4's SIH build: neither a MAVLink command nor ``failure gps off`` in the PX4
  shell is answered, since only the Gazebo-classic bridge implements it.)
* after plan 2, uav2's px4 is killed (SIGKILL) and, once the service has seen the link go, started again by
  the launcher, an autopilot reboot: it is heard again on the ground, ``link_back`` then ``grounded``.

Each outcome is checked in the log and on PX4's side (the observer): the fault really happened there, and
the vehicles left in the plan were really flown.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from conftest import ROOT, Px4Sitl, fresh_px4
from px4_observer import Observer
from test_px4_fly import FAST, fly_fleet

from gcs.geo import distance_m

pytestmark = pytest.mark.px4

IDS = [1, 2, 3]
LINK_LOST_S = 3.0


@dataclass
class Run:
    records: list[dict] = field(default_factory=list)
    marks: dict[str, float] = field(default_factory=dict)  # what the script did, when (wall time)
    returncode: int | None = None
    output: str = ""

    def of(self, rtype: str, uav: str | None = None, **match: object) -> list[dict]:
        """Records of one type (and vehicle), with these field values."""
        return [
            r
            for r in self.records
            if r["type"] == rtype
            and (uav is None or r.get("uav") == uav)
            and all(r.get(k) == v for k, v in match.items())
        ]

    def plans(self) -> list[dict]:
        """Reposition commands grouped by period, in order."""
        by: dict[int, list[dict]] = {}
        for r in self.of("command", cmd="reposition"):
            by.setdefault(r["period"], []).append(r)
        return [by[k] for k in sorted(by)]


def _records(log: Path) -> list[dict]:
    if not log.exists():
        return []
    out = []
    for line in log.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # the line being written
            break
    return out


def _wait(log: Path, check: Callable[[list[dict]], bool], timeout_s: float) -> list[dict]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        recs = _records(log)
        if check(recs):
            return recs
        time.sleep(0.1)
    raise AssertionError(f"the flight log never showed what the script waited for within {timeout_s:g} s")


def _planned(n: int) -> Callable[[list[dict]], bool]:
    """The log holds the commands of ``n`` plans."""
    return lambda recs: len({r["period"] for r in recs if r["type"] == "command" and r["cmd"] == "reposition"}) >= n


def _safety(kind: str, after: float = 0.0) -> Callable[[list[dict]], bool]:
    """The log holds a safety record of this kind written after ``after`` (wall time)."""
    return lambda recs: any(r["type"] == "safety" and r["kind"] == kind and r["wall_t"] > after for r in recs)


def _arrived(uavs: set[str], after: float) -> Callable[[list[dict]], bool]:
    """The service's arrival watch reported each of ``uavs`` at its target after ``after``."""
    return lambda recs: (
        uavs <= {r["uav"] for r in recs if r["type"] == "arrival" and r["arrived"] and r["wall_t"] > after}
    )


@pytest.fixture(scope="module")
def run(px4_build: Path, observer: Observer, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    tmp = tmp_path_factory.mktemp("px4-faults")
    sitl: Px4Sitl = fresh_px4(px4_build, tmp / "run", 3, observer, params=FAST)
    try:
        out = Run()
        fleet, log = fly_fleet(tmp, timeouts={"arrival_s": 60.0, "link_lost_s": LINK_LOST_S}), tmp / "flight.jsonl"
        cmd = [sys.executable, "-m", "gcs.cli", "fly", "--fleet", str(fleet), "--periods", "3", "--speedup", "4"]
        proc = subprocess.Popen([*cmd, "--log", str(log)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        reader = threading.Thread(target=lambda: setattr(out, "output", proc.stdout.read().decode()), daemon=True)
        reader.start()
        try:
            _script(sitl, observer, log, out)
            proc.send_signal(signal.SIGINT)  # nothing left to plan: Ctrl-C, as an operator would
            out.returncode = proc.wait(60)
        finally:
            if proc.poll() is None:
                proc.kill()
            reader.join(5)
        out.records = _records(log)
        yield out
    finally:
        sitl.stop()


def _script(sitl: Px4Sitl, observer: Observer, log: Path, out: Run) -> None:
    _wait(log, _planned(1), 90)
    # a lost link across the next decision: stopped 10 s after plan 0, resumed 5 s after plan 1 was sent
    time.sleep(10)
    out.marks["sigstop"] = time.time()
    sitl.signal(1, signal.SIGSTOP)
    try:
        recs = _wait(log, _planned(2), 60)
        time.sleep(5)
    finally:
        out.marks["sigcont"] = time.time()
        sitl.signal(1, signal.SIGCONT)
    _wait(log, _safety("link_back", out.marks["sigcont"]), 20)
    plan1 = Run(records=recs).plans()[1]
    sent = max(r["wall_t"] for r in plan1)
    _wait(log, _arrived({r["uav"] for r in plan1}, sent), 30)  # plan 1 flown, then the next faults
    # GPS gone on uav3 and uav1's battery drained, both before plan 2
    out.marks["gps_off"] = time.time()
    observer.set_param(3, "SIM_GPS_USED", 0)
    out.marks["battery"] = time.time()
    observer.set_param(1, "SIM_BAT_MIN_PCT", 5.0)
    observer.set_param(1, "SIM_BAT_DRAIN", 2.0)  # below low_pct within ~2 s: well before plan 2
    _wait(log, _planned(3), 60)
    # an autopilot reboot: killed, and started again on the ground once the service has seen the link go
    time.sleep(3)
    out.marks["sigkill"] = time.time()
    sitl.signal(1, signal.SIGKILL)
    _wait(log, _safety("link_lost", out.marks["sigkill"]), 10)
    sitl.launch(1, first=1)
    _wait(log, _safety("grounded", out.marks["sigkill"]), 60)


def test_the_run_ends_cleanly(run: Run) -> None:
    assert run.returncode == 0, run.output[-3000:]


def test_a_stopped_autopilot_is_a_lost_link_then_back(run: Run, observer: Observer) -> None:
    lost = run.of("safety", "uav2", kind="link_lost")
    back = run.of("safety", "uav2", kind="link_back")
    assert lost and back, [(r["uav"], r["kind"], r["detail"]) for r in run.of("safety")]
    assert run.marks["sigstop"] < lost[0]["wall_t"] <= run.marks["sigstop"] + LINK_LOST_S + 1.0
    assert back[0]["wall_t"] > run.marks["sigcont"]
    assert not [
        r
        for r in run.of("safety", "uav2")
        if run.marks["sigstop"] <= r["wall_t"] <= back[0]["wall_t"] and r["kind"] == "degraded"
    ]
    plan0, plan1 = run.plans()[:2]
    assert {r["uav"] for r in plan0} == {"uav1", "uav2", "uav3"}
    assert {r["uav"] for r in plan1} == {"uav1", "uav3"}  # out of the plan while silent
    for r in plan1:  # the others kept flying: PX4 took them to their plan-1 targets
        sid = int(r["uav"][-1])
        track = [(lat, lon) for t, lat, lon, _ in observer.get(sid).track if t >= r["wall_t"]]
        assert min(distance_m(lat, lon, r["lat"], r["lon"]) for lat, lon in track) < 5.0


def test_gps_failure_leaves_the_plan(run: Run, observer: Observer) -> None:
    degraded = run.of("safety", "uav3", kind="degraded")
    assert degraded and degraded[0]["wall_t"] > run.marks["gps_off"], run.of("safety", "uav3")
    assert "GPS" in degraded[0]["detail"] or "airborne" in degraded[0]["detail"]
    assert not run.of("safety", "uav3", kind="link_lost")  # telemetry kept coming: not a link loss
    assert observer.get(3).gps_fix < 3  # PX4 itself has no 3D fix any more
    assert "uav3" not in {r["uav"] for r in run.plans()[2]}


def test_drained_battery_goes_home_and_leaves_the_plan(run: Run, observer: Observer) -> None:
    low = run.of("safety", "uav1", kind="low_battery")
    assert low and low[0]["wall_t"] > run.marks["battery"], run.of("safety", "uav1")
    assert observer.get(1).battery_min_pct < 20.0  # PX4's battery did run low (it refills once disarmed)
    assert "AUTO.RTL" in observer.get(1).modes  # PX4 flew the return
    assert "uav1" not in {r["uav"] for r in run.plans()[2]}
    assert {r["uav"] for r in run.plans()[2]} == {"uav2"}  # re-planned with the one vehicle left


def test_a_rebooted_autopilot_is_back_on_the_ground_and_grounded(run: Run, observer: Observer) -> None:
    after = [r for r in run.of("safety", "uav2") if r["wall_t"] > run.marks["sigkill"]]
    kinds = [r["kind"] for r in after]
    assert kinds[:1] == ["link_lost"] and "grounded" in kinds, kinds
    assert kinds.index("link_back") < kinds.index("grounded")
    assert not observer.get(2).armed  # PX4 restarted disarmed on the ground
