"""Ctrl-C mid-period: SIGINT to a ``gcs fly`` subprocess leaves every vehicle in the exit action and a complete log.

The built-in SITL runs in this test process (its own event loop in a thread) so
the test can read the vehicles' true state afterwards; ``gcs fly`` talks to it
through real MAVSDK over loopback UDP, as it would to PX4.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import yaml

from gcs.fly.demo import demo_fleet, demo_fleet_dict, free_udp_ports
from gcs.fly.log import read_log

pytestmark = pytest.mark.sitl
SCALE = 5.0


class SitlThread:
    def __init__(self, fleet, time_scale):
        from sitl.runner import SimFleet, specs_from_fleet

        self.specs = specs_from_fleet(fleet)
        self.time_scale = time_scale
        self.sim = None
        self._ready = threading.Event()
        self._stop = None
        self._loop = None
        self._SimFleet = SimFleet
        self.thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)

    async def _main(self):
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with self._SimFleet.start(vehicles=self.specs, time_scale=self.time_scale) as sim:
            self.sim = sim
            self._ready.set()
            await self._stop.wait()

    def __enter__(self):
        self.thread.start()
        assert self._ready.wait(10)
        return self

    def __exit__(self, *exc):
        self._loop.call_soon_threadsafe(self._stop.set)
        self.thread.join(10)


def test_sigint_mid_period(tmp_path):
    ports = free_udp_ports(3)
    data = demo_fleet_dict(ports)
    data["feed"]["speedup"] = SCALE
    cfg = tmp_path / "fleet.yaml"
    cfg.write_text(yaml.safe_dump(data))
    fleet = demo_fleet(ports)
    log_path = tmp_path / "flight.jsonl"
    with SitlThread(fleet, SCALE) as sitl:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gcs.cli",
                "fly",
                "--fleet",
                str(cfg),
                "--log",
                str(log_path),
                "--json",
                "--duration",
                "300",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + 40
            periods = []
            while time.monotonic() < deadline:
                if log_path.exists():
                    recs = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
                    periods = [r["period"] for r in recs if r["type"] == "command"]
                    if any(p >= 1 for p in periods):
                        break
                assert proc.poll() is None, proc.stderr.read()
                time.sleep(0.1)
            assert any(p >= 1 for p in periods), "never reached period 1"
            time.sleep(1.0)  # mid-period: repositions under way
            os.kill(proc.pid, signal.SIGINT)
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0, err
        assert "stopped (SIGINT)" in err
        time.sleep(0.3)
        navs = {v.system_id: v.nav.name for v in sitl.sim.vehicles}
    assert navs == {1: "RTL", 2: "RTL", 3: "RTL"}  # the fleet's exit_action, as the simulator itself sees it
    c = read_log(log_path)
    assert c.complete and c.bad_lines == 0
    assert c.first("end")["reason"] == "SIGINT"
    ex = c.first("exit")
    assert ex["action"] == "rtl" and set(ex["results"]) == {"uav1", "uav2", "uav3"}
    assert all(r["ok"] and r["result"] == "ACCEPTED" for r in ex["results"].values())
    assert [json.loads(line)["period"] for line in out.splitlines()][:2] == sorted({r["period"] for r in c.of("plan")})[
        :2
    ]


def test_sigint_during_preflight_stops_at_once(tmp_path):
    """SIGINT while the vehicles take off: no plan, the exit action to every armed vehicle, a complete log.

    Before issue 13's fix the controller awaited the whole preflight (up to 2 x connect_s + takeoff_s + 30 s)
    before it looked at a stop request.
    """
    ports = free_udp_ports(3)
    data = demo_fleet_dict(ports)
    data["feed"]["speedup"] = 1.0
    data["timeouts"].update({"takeoff_s": 60.0, "command_s": 2.0})
    cfg = tmp_path / "fleet.yaml"
    cfg.write_text(yaml.safe_dump(data))
    log_path = tmp_path / "flight.jsonl"
    with SitlThread(demo_fleet(ports), 1.0) as sitl:  # real time: the climb to 20 m takes several seconds
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "fly", "--fleet", str(cfg), "--log", str(log_path), "--duration", "300"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + 40
            while time.monotonic() < deadline and not all(v.armed for v in sitl.sim.vehicles):
                assert proc.poll() is None, proc.stderr.read()
                time.sleep(0.05)
            assert all(v.armed for v in sitl.sim.vehicles), "never armed"
            t_sig = time.monotonic()
            os.kill(proc.pid, signal.SIGINT)
            _, err = proc.communicate(timeout=30)
            stop_s = time.monotonic() - t_sig
        finally:
            if proc.poll() is None:
                proc.kill()
        time.sleep(0.3)
        navs = {v.system_id: v.nav.name for v in sitl.sim.vehicles}
    assert proc.returncode == 0, err
    print(f"SIGINT during takeoff to process exit: {stop_s:.2f} s")
    assert stop_s < 8.0  # the exit action's ACKs (command_s = 2) and teardown, not the rest of the preflight
    assert navs == {1: "RTL", 2: "RTL", 3: "RTL"}  # taken out of the takeoff by the exit action
    c = read_log(log_path)
    assert c.complete and c.first("end")["reason"] == "SIGINT"
    assert c.of("plan") == []
    ex = c.first("exit")
    assert set(ex["results"]) == {"uav1", "uav2", "uav3"} and all(r["ok"] for r in ex["results"].values())
