"""Hostile UDP feed against a live ``gcs fly`` (issue 13, defects 1, 2 and 4), through real MAVSDK on the built-in SITL.

One ``gcs fly --feed udp`` subprocess flies three vehicles of the built-in SITL
(in this process, its own thread and loop) while a sender thread plays a crowd
of 30 UEs over loopback UDP, stamped with the wall clock as a phone gateway
would. Into that stream go, in order:

* a *first* fix stamped ``t = 0`` (1970), before any good fix;
* once period 1 is planned, the poison fix ``t = now + 1e9``;
* datagrams with 400- and 5000-digit integers and one of 60 KB;
* a burst of 20,000 distinct UE ids, one fix each (``feed.max_ues`` is 50).

Then SIGINT. Before the fix, the poison made the loop run empty periods as fast
as it could and ignore SIGINT. Here the service must go on planning on the wall
clock's periods with state records every second, count every bad datagram by
reason, keep the per-period ``ues`` records to the live UEs, and end on SIGINT
with the exit action acknowledged by every vehicle within a few seconds.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from harness import SimThread, loopback_fleet_dict, write_fleet

from gcs.fly.demo import CENTER, free_udp_ports
from gcs.fly.log import read_log

pytestmark = pytest.mark.sitl
PERIOD_S = 3.0
LAMBDA_S = 0.5
N_UES = 30
MAX_UES = 50
SPAM_IDS = 20_000


class Crowd(threading.Thread):
    """N_UES walkers around CENTER, every UE's fix every LAMBDA_S, ``t`` = this host's wall clock."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.dst = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = np.random.default_rng(7)
        self.pos = np.column_stack(
            [CENTER[0] + rng.uniform(-0.002, 0.002, N_UES), CENTER[1] + rng.uniform(-0.002, 0.002, N_UES)]
        )
        self.vel = rng.normal(0.0, 2e-6, (N_UES, 2))  # degrees per tick, a walker's pace
        self.halt = threading.Event()

    def send(self, obj: object) -> None:
        self.sock.sendto(obj if isinstance(obj, bytes) else json.dumps(obj).encode(), self.dst)

    def run(self) -> None:
        while not self.halt.is_set():
            now = time.time()
            self.pos += self.vel
            for i, (lat, lon) in enumerate(self.pos):
                self.send({"ue_id": f"ue{i}", "t": now, "lat": float(lat), "lon": float(lon)})
            self.halt.wait(LAMBDA_S)


def _records(path) -> list[dict]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # a line being written right now
            pass
    return out


def _wait_for(path, proc, pred, timeout_s: float) -> list[dict]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        recs = _records(path)
        if pred(recs):
            return recs
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s")


def _plans(recs: list[dict]) -> list[dict]:
    return [r for r in recs if r["type"] == "plan"]


def test_poison_datagrams_do_not_wedge_a_live_flight(tmp_path):
    (feed_port,) = free_udp_ports(1)
    d = loopback_fleet_dict(
        3, period_s=PERIOD_S, sample_interval_s=LAMBDA_S, sample_window_s=PERIOD_S, exit_action="rtl"
    )
    d["feed"] = {"kind": "udp", "bind": f"127.0.0.1:{feed_port}", "max_ues": MAX_UES}
    cfg, fleet = write_fleet(tmp_path, d)
    log_path = tmp_path / "flight.jsonl"
    crowd = Crowd(feed_port)
    with SimThread(fleet, time_scale=5.0) as sim:
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "fly", "--fleet", str(cfg), "--log", str(log_path), "--json"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            _wait_for(log_path, proc, lambda r: any(x["type"] == "start" for x in r), 20)
            time.sleep(0.5)  # the pump binds the socket right after the start record
            crowd.send({"ue_id": "epoch", "t": 0, "lat": CENTER[0], "lon": CENTER[1]})  # the first fix it sees
            time.sleep(0.2)
            crowd.start()
            recs = _wait_for(log_path, proc, lambda r: any(p["period"] >= 1 for p in _plans(r)), 60)
            poisoned_wall = time.time()
            poisoned_period = max(p["period"] for p in _plans(recs))
            crowd.send({"ue_id": "poison", "t": time.time() + 1e9, "lat": CENTER[0], "lon": CENTER[1]})
            crowd.send(b'{"ue_id": "big", "t": ' + b"1" * 400 + b', "lat": 39.98, "lon": 116.31}')
            crowd.send(b'{"ue_id": "huge", "t": 1.0, "lat": ' + b"9" * 5000 + b', "lon": 116.31}')
            crowd.send(b'{"ue_id": ' + b"7" * 5000 + b', "t": 1.0, "lat": 39.98, "lon": 116.31}')
            crowd.send(b"[" + b" " * 60_000 + b"]")
            spam_t = time.time()
            for i in range(SPAM_IDS):
                crowd.send({"ue_id": f"spam{i}", "t": spam_t, "lat": CENTER[0], "lon": CENTER[1]})
                if i % 100 == 99:
                    time.sleep(0.005)  # paced so the kernel's socket buffer does not drop most of them
            time.sleep(5 * PERIOD_S)  # five more periods of wall time
            recs = _records(log_path)
            log_bytes = log_path.stat().st_size
            t_sig = time.monotonic()
            os.kill(proc.pid, signal.SIGINT)
            out, err = proc.communicate(timeout=30)
            sigint_to_exit_s = time.monotonic() - t_sig
        finally:
            crowd.halt.set()
            if proc.poll() is None:
                proc.kill()
        time.sleep(0.3)
        navs = {v.system_id: v.nav.name for v in sim.sim.vehicles}

    assert proc.returncode == 0, err
    assert "Exception in callback" not in err and "Traceback" not in err, err
    # Decision times are on the wall clock: t = 0 anchored nothing, the poison moved nothing.
    plans = [p for p in _plans(recs) if p["period"] >= 1]
    assert all(abs(p["feed_t"] - p["wall_t"]) < PERIOD_S for p in plans), [(p["feed_t"], p["wall_t"]) for p in plans]
    after = [p for p in plans if p["wall_t"] > poisoned_wall]
    print(f"periods planned in {5 * PERIOD_S:g} s after the poison: {len(after)}; log {log_bytes} bytes")
    assert 4 <= len(after) <= 6, [p["period"] for p in plans]  # the wedge planned thousands in this time
    assert [p["period"] for p in after] == list(range(poisoned_period + 1, poisoned_period + 1 + len(after)))
    gaps = np.diff([p["wall_t"] for p in after])
    assert np.all(np.abs(gaps - PERIOD_S) < 1.5), gaps  # one plan per period of wall time, no burst (loaded CI)
    states = [r["wall_t"] for r in recs if r["type"] == "state" and r["wall_t"] > poisoned_wall]
    assert len(states) >= 4 * PERIOD_S and np.max(np.diff(states)) < 3.0  # the 1 Hz telemetry record went on
    assert log_bytes < 5_000_000
    # Every bad datagram counted by its reason; the spam beyond max_ues turned away.
    c = read_log(log_path)
    final = [r for r in c.of("fixes") if r.get("final")][-1]["dropped"]
    assert final["clock_skew"] == 2  # t = 0 and t = now + 1e9
    assert final["non_finite"] == 2 and final["bad_id"] == 1 and final["oversized"] == 1, final
    print("dropped:", final)
    assert final["too_many_ues"] >= SPAM_IDS // 2, final  # the rest, if any, the kernel dropped under load
    ues = [r for r in c.of("ues") if r["wall_t"] > poisoned_wall]
    # at most MAX_UES live at once; a period's record may also list ones that went silent during it
    assert ues and max(len(r["ue_ids"]) for r in ues) <= 2 * MAX_UES, [len(r["ue_ids"]) for r in ues]
    assert not any(u.startswith(("poison", "epoch")) for r in c.of("ues") for u in r["ue_ids"])
    # SIGINT: the exit action to every vehicle, acknowledged, and a complete log, within a few seconds.
    print(f"SIGINT to process exit: {sigint_to_exit_s:.2f} s")
    assert sigint_to_exit_s < 10.0
    assert c.complete and c.first("end")["reason"] == "SIGINT"
    ex = c.first("exit")
    assert ex["action"] == "rtl" and set(ex["results"]) == {"uav1", "uav2", "uav3"}
    assert all(r["ok"] for r in ex["results"].values()), ex["results"]
    assert navs == {1: "RTL", 2: "RTL", 3: "RTL"}, navs  # as the simulator itself sees it
    assert math.isfinite(c.first("end")["periods"])
