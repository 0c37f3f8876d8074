"""The operator view in real headless Chromium: a live ``gcs fly --ui`` on the built-in SITL, then
``gcs view`` of that same run's log after it was SIGKILLed.

``gcs fly`` is a real subprocess on real MAVSDK over loopback UDP (the SITL runs in a thread of this
process, as in the fault tests); the page's state is read through ``window.gcsui.snapshot()`` and the DOM.
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time

import pytest
from harness import SimThread, loopback_fleet_dict, write_fleet

pytestmark = pytest.mark.sitl
SCALE = 5.0


def start_gcs(*argv: str) -> tuple[subprocess.Popen, queue.Queue]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(l) for l in proc.stderr], daemon=True).start()
    return proc, lines


def wait_url(proc: subprocess.Popen, lines: queue.Queue, timeout_s: float = 30.0) -> str:
    deadline = time.monotonic() + timeout_s
    seen = []
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.2)
        except queue.Empty:
            assert proc.poll() is None, f"exited {proc.returncode}: {''.join(seen)}"
            continue
        seen.append(line)
        if line.startswith("operator view: http://"):
            return line.split(": ", 1)[1].strip()
    raise AssertionError(f"no URL printed: {''.join(seen)}")


def snap(page) -> dict:
    return page.evaluate("gcsui.snapshot()")


def test_live_view_then_replay_of_the_killed_run(tmp_path, page):
    d = loopback_fleet_dict(3)
    d["feed"]["speedup"] = SCALE
    path, fleet = write_fleet(tmp_path, d)
    log_path = tmp_path / "flight.jsonl"
    with SimThread(fleet, time_scale=SCALE):
        proc, lines = start_gcs("fly", "--fleet", str(path), "--log", str(log_path), "--json", "--ui", "127.0.0.1:0")
        try:
            url = wait_url(proc, lines)
            page.goto(url)
            # 3 UAV-BSs with telemetry (a state record), the fence and this period's targets drawn
            page.wait_for_function(
                "(() => { const s = gcsui.snapshot(); return s.synced && s.mode === 'live' &&"
                " s.uavs.filter(u => u.alt != null && u.x != null).length === 3 && s.stats.targetsDrawn === 3 })()",
                timeout=45_000,
            )
            first = snap(page)
            assert first["stats"]["fenceDrawn"]
            assert sorted(u["id"] for u in first["uavs"]) == ["uav1", "uav2", "uav3"]
            assert page.locator("#fleet tbody tr").count() == 3
            # they move between two updates (the initial placement's repositions are being flown)
            page.wait_for_function(
                f"(() => {{ const s = gcsui.snapshot(); return s.records > {first['records']} && s.uavs.some(u => {{"
                f" const a = {json.dumps({u['id']: [u['x'], u['y']] for u in first['uavs']})}[u.id];"
                " return Math.hypot(u.x - a[0], u.y - a[1]) > 2 }) })()",
                timeout=20_000,
            )
            # the coverage chart has points (the report's series, predictive and reactive)
            page.wait_for_function("gcsui.snapshot().stats.chartPoints > 0", timeout=30_000)
            later = snap(page)
            assert later["stats"]["uesDrawn"] > 0 and later["gaps"] == 0
            page.screenshot(path=str(tmp_path / "ui-live.png"))
            assert not page.errors, page.errors
        finally:
            os.kill(proc.pid, signal.SIGKILL)  # a crash: no exit action, no 'end' record
            proc.wait(10)
    assert proc.returncode == -signal.SIGKILL

    # gcs view on the log the killed run left: loads, scrubs to the start and back to the last record
    complete_lines = [l for l in log_path.read_text().splitlines() if l.strip()]
    last = json.loads(complete_lines[-1]) if complete_lines[-1].endswith("}") else json.loads(complete_lines[-2])
    proc, lines = start_gcs("view", str(log_path), "--ui", "127.0.0.1:0")
    try:
        url = wait_url(proc, lines)
        page.goto(url)
        page.wait_for_function("gcsui.snapshot().synced", timeout=20_000)
        s = snap(page)
        assert s["mode"] == "replay" and s["records"] >= len(complete_lines) - 1
        assert s["cursor"] == s["records"] - 1 and s["lastType"] == last["type"]
        scrub = page.locator("#scrub")
        scrub.fill("0")  # the range input: the cursor goes to the first record (start)
        s0 = snap(page)
        assert s0["cursor"] == 0 and s0["lastType"] == "start" and s0["period"] is None
        scrub.fill(str(s["records"] - 1))
        s1 = snap(page)
        assert s1["cursor"] == s["records"] - 1 and s1["lastType"] == last["type"]
        assert len(s1["uavs"]) == 3 and all(math.isfinite(u["x"]) for u in s1["uavs"])
        assert not page.evaluate("gcsui.live.end")  # no 'end' record: the run was killed
        page.screenshot(path=str(tmp_path / "ui-replay.png"))
        assert not page.errors, page.errors
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    assert proc.returncode == 0
