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


def png_1px() -> bytes:
    """A valid 1x1 RGBA PNG (what a tile server answers), built with zlib."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", 1, 1, 8, 6, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\x00\x30\x50\x70\xff"))
        + chunk(b"IEND", b"")
    )


def test_replay_with_exclusion_zone_and_optional_tiles(tmp_path, page):
    """An exclusion zone is drawn; ``--tiles`` asks a (local) XYZ server for the tile under the fence centre."""
    import http.server

    from pyproj import Transformer

    from gcs.config import parse_fleet

    d = loopback_fleet_dict(3)  # the demo's fleet: T = 30 s, a dry run takes a second or two
    d["geofence"]["exclusions"] = [
        [[39.9870, 116.3100], [39.9870, 116.3125], [39.9882, 116.3125], [39.9882, 116.3100], [39.9870, 116.3100]]
    ]
    fleet_path, _ = write_fleet(tmp_path, d)
    log_path = tmp_path / "dry.jsonl"
    subprocess.run(
        [sys.executable, "-m", "gcs.cli", "fly", "--fleet", str(fleet_path), "--dry-run", "--periods", "1"]
        + ["--log", str(log_path), "--json"],
        check=True,
        stdout=subprocess.DEVNULL,
        timeout=120,
    )
    asked: list[str] = []

    class Tiles(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            asked.append(self.path)
            self.send_response(200)
            self.send_header("Content-Type", "image/png")
            self.end_headers()
            self.wfile.write(png_1px())

        def log_message(self, *a):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Tiles)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    tpl = f"http://127.0.0.1:{srv.server_address[1]}/{{z}}/{{x}}/{{y}}.png"
    proc, lines = start_gcs("view", str(log_path), "--ui", "127.0.0.1:0", "--tiles", tpl)
    try:
        page.goto(wait_url(proc, lines))
        page.wait_for_function("gcsui.snapshot().synced && gcsui.snapshot().stats.fenceDrawn", timeout=20_000)
        deadline = time.monotonic() + 10
        while not asked and time.monotonic() < deadline:
            time.sleep(0.1)
        page.screenshot(path=str(tmp_path / "ui-exclusion-tiles.png"))
        ui = page.evaluate("gcsui.state.ui")
        assert len(ui["exclusions"]) == 1 and len(ui["exclusions"][0]) == 5
    finally:
        proc.terminate()
        proc.wait(10)
        srv.shutdown()
    # the tile under the fence centre at the zoom the page chose, by pyproj's Web Mercator (not the page's maths)
    fleet = parse_fleet(d, "fleet")
    ref = fleet.geofence.fence().local
    mx, my = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True).transform(ref.ref_lon_deg, ref.ref_lat_deg)
    zooms = {int(p.split("/")[1]) for p in asked}
    assert len(zooms) == 1, asked
    z = zooms.pop()
    assert 13 <= z <= 18  # a ~900 m fence on a 1000 px map
    size = 2 * 20037508.342789244 / 2**z
    centre = f"/{z}/{int((mx + 20037508.342789244) // size)}/{int((20037508.342789244 - my) // size)}.png"
    assert centre in asked, (centre, asked)
