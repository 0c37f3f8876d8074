"""SIGKILL of a ``gcs fly`` subprocess mid-period, then the field crew's recovery with ``gcs ops``.

The built-in SITL runs in this test process (a thread) so its true state is
readable; ``gcs fly`` and ``gcs ops`` are real subprocesses on real MAVSDK over
loopback UDP. A killed controller cannot send an exit action: the vehicles must
be found holding inside the fence, the log must be readable up to the kill, and
``gcs ops status`` / ``gcs ops rtl --yes`` must bring everyone home.
(SIGINT mid-period: ``tests/fly/test_sigint.py``, the controller's own test.)
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from harness import SimThread, loopback_fleet_dict, write_fleet

from gcs.cli import main
from gcs.fly.log import read_log

pytestmark = pytest.mark.sitl
SCALE = 5.0


def gcs(capsys, *argv: str) -> tuple[int, str]:
    """The CLI in this process (the simulator runs in its own thread): saves a Python start-up per call."""
    rc = main(list(argv))
    return rc, capsys.readouterr().out


def test_sigkill_mid_period_then_ops_recovery(tmp_path, capsys):
    d = loopback_fleet_dict(3)
    d["feed"]["speedup"] = SCALE
    path, fleet = write_fleet(tmp_path, d)
    log_path = tmp_path / "flight.jsonl"
    fence = fleet.geofence.fence()
    with SimThread(fleet, time_scale=SCALE) as sim:
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "fly", "--fleet", str(path), "--log", str(log_path), "--json"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            stdin=subprocess.DEVNULL,
        )
        try:
            deadline = time.monotonic() + 45
            while time.monotonic() < deadline:
                if log_path.exists():
                    lines = log_path.read_text().splitlines()
                    if sum('"type": "command"' in l or '"type":"command"' in l for l in lines) >= 3:
                        break  # the initial placement is acknowledged: the vehicles are on their way
                assert proc.poll() is None, proc.stderr.read()
                time.sleep(0.1)
            time.sleep(0.7)  # mid-period: the repositions are being flown
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == -signal.SIGKILL
        time.sleep(1.0)
        state = sim.do(lambda s: [(v.system_id, v.armed, v.landed, v.nav.name, *v.lat_lon) for v in s.vehicles])
        received = sim.do(
            lambda s: [
                (rx.params[4] / 1e7, rx.params[5] / 1e7) for v in s.vehicles for rx in v.commands if rx.command == 192
            ]
        )

        # the log: every complete line readable, the last one possibly torn; no "end" (nobody wrote it)
        c = read_log(log_path)
        assert c.bad_lines <= 1 and not c.complete
        assert c.first("preflight") and len(c.of("command")) >= 3

        # the vehicles: still airborne, holding, inside the fence; nothing outside was ever received
        assert all(armed and not landed and nav == "HOLD" for _, armed, landed, nav, _, _ in state), state
        assert all(bool(fence.contains(lat, lon)) for *_, lat, lon in state)
        assert received and all(bool(fence.contains(lat, lon)) for lat, lon in received)

        # recovery: a crew member checks the fleet and sends everyone home
        rc, out = gcs(capsys, "ops", "status", "--fleet", str(path), "--json")
        rows = json.loads(out)["vehicles"]
        assert rc == 0 and all(r["connected"] and r["armed"] and r["in_air"] for r in rows), out
        rc, out = gcs(capsys, "ops", "rtl", "--fleet", str(path), "--yes")
        assert rc == 0 and "3/3 acknowledged" in out, out
        assert sim.do(lambda s: {v.nav.name for v in s.vehicles}) == {"RTL"}
