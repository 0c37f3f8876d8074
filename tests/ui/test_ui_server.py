"""The operator view's server without a browser: the bind/token rules, read-only routes, and the hub's
promise that a stuck browser never blocks the flight-log writer (plain HTTP client, real sockets)."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from gcs.errors import InputError
from gcs.fly.log import FlightLog, read_log
from gcs.geo import distance_m
from gcs.ui.hub import Hub, Subscriber
from gcs.ui.records import UE_COLUMNS, Frame, to_ui
from gcs.ui.server import parse_bind, ui_options


@pytest.fixture(scope="module")
def dry_log(tmp_path_factory) -> Path:
    """A real (dry-run) flight log of the sim-3 fleet: two periods."""
    path = tmp_path_factory.mktemp("ui") / "dry.jsonl"
    fleet = Path(__file__).resolve().parents[2] / "fleet_configs" / "sim-3.yaml"
    cmd = ["fly", "--fleet", str(fleet), "--dry-run", "--periods", "2", "--log", str(path), "--json"]
    subprocess.run([sys.executable, "-m", "gcs.cli", *cmd], check=True, stdout=subprocess.DEVNULL, timeout=120)
    return path


def test_bind_rules():
    assert parse_bind("8787") == ("127.0.0.1", 8787)
    assert parse_bind("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_bind("[::1]:80") == ("::1", 80)
    for bad in ("localhost:http", "1.2.3.4:70000"):
        with pytest.raises(InputError, match="--ui"):
            parse_bind(bad)
    assert ui_options("127.0.0.1:0", None, None).token is None  # loopback: no token needed
    assert ui_options("[::1]:0", None, None).loopback
    with pytest.raises(InputError, match="needs --ui-token"):
        ui_options("0.0.0.0:8787", None, None)
    with pytest.raises(InputError, match="needs --ui-token"):
        ui_options("gcs.example.org:8787", None, None)  # a name may resolve anywhere
    generated = ui_options("0.0.0.0:0", "auto", None, insecure=True).token
    assert (
        generated and len(generated) >= 20 and generated != ui_options("0.0.0.0:0", "auto", None, insecure=True).token
    )
    for weak in ("short", "has space in it", "semi;colon=cookie"):
        with pytest.raises(InputError, match="--ui-token"):
            ui_options("0.0.0.0:0", weak, None, insecure=True)
    with pytest.raises(InputError, match="--tiles"):
        ui_options("127.0.0.1:0", None, "file:///etc/passwd")
    with pytest.raises(InputError, match=r"\{y\}"):
        ui_options("127.0.0.1:0", None, "https://tiles.example.org/{z}/{x}.png")


def test_non_loopback_without_token_is_refused_at_startup(dry_log, capsys):
    assert main(["view", str(dry_log), "--ui", "0.0.0.0:0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --ui 0.0.0.0:0: binding a non-loopback address needs --ui-token")


def _get(url: str, headers: dict | None = None, method: str = "GET") -> tuple[int, bytes, dict]:
    req = urllib.request.Request(url, headers=headers or {}, method=method)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            body = r.read(4000) if "events" in url else r.read()
            return r.status, body, dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, e.read(), dict(e.headers)


def test_token_required_on_every_request(dry_log):
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "view",
            str(dry_log),
            "--ui",
            "0.0.0.0:0",
            "--ui-token",
            "s3cret-token",
            "--ui-insecure",  # plain HTTP off loopback, as behind a TLS reverse proxy
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        info = json.loads(proc.stdout.readline())
        port = int(info["url"].split(":")[2].split("/")[0])
        assert info["url"].endswith("/?token=s3cret-token") and info["complete"]
        base = f"http://127.0.0.1:{port}"
        for path in ("/", "/static/app.js", "/events", "/?token=wrong"):
            code, body, _ = _get(base + path)
            assert code == 401, (path, code)
        code, body, hdr = _get(base + "/?token=s3cret-token")
        assert code == 200 and b"operator view" in body
        assert "gcs_ui_token=s3cret-token" in hdr.get("Set-Cookie", "") and "HttpOnly" in hdr["Set-Cookie"]
        assert "default-src 'none'" in hdr["Content-Security-Policy"]
        code, _, _ = _get(base + "/static/app.js", {"Cookie": "gcs_ui_token=s3cret-token"})
        assert code == 200
        code, body, hdr = _get(base + "/events", {"Authorization": "Bearer s3cret-token"})
        assert code == 200 and hdr["Content-Type"].startswith("text/event-stream")
        first = json.loads(body.split(b"\n\n")[0].removeprefix(b"data: "))
        assert (
            first["type"] == "ui_hello"
            and first["mode"] == "replay"
            and first["backlog"] == len(read_log(dry_log).records)
        )
        # read-only and no file path from the request: other methods and names are refused
        auth = {"Authorization": "Bearer s3cret-token"}
        assert _get(base + "/static/..%2F..%2Fpyproject.toml", auth)[0] == 404
        assert _get(base + "/static/index.html.bak", auth)[0] == 404
        assert _get(base + "/events", auth, method="POST")[0] == 405
        assert _get(base + "/", auth, method="DELETE")[0] == 405
    finally:
        proc.terminate()
        proc.wait(10)
    assert proc.returncode == 0, proc.stderr.read()


def test_loopback_view_refuses_foreign_host_header(dry_log):
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "view", str(dry_log), "--ui", "127.0.0.1:0", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        url = json.loads(proc.stdout.readline())["url"]
        assert _get(url)[0] == 200
        assert _get(url, {"Host": "attacker.example:80"})[0] == 403  # DNS rebinding
    finally:
        proc.terminate()
        proc.wait(10)


def test_drop_oldest_never_blocks_the_writer():
    async def go():
        hub = Hub(queue_size=5, report=False)
        log = FlightLog(None)
        log.tap(hub.publish)
        hub.start()
        backlog, stuck = hub.subscribe()  # a browser that never reads
        for i in range(200):
            log.write("state", period=0, i=i)  # the control loop: never awaits the hub
        await hub.drained()
        assert len(hub.backlog) == 200  # late joiners get everything
        assert stuck.queue.qsize() == 5 and stuck.dropped == 195
        assert [json.loads(m)["i"] for m in await stuck.get_batch()] == [195, 196, 197, 198, 199]
        fresh_backlog, fresh = hub.subscribe()
        assert len(fresh_backlog) == 200 and fresh.queue.empty()
        await hub.stop()

    asyncio.run(go())
    s = Subscriber(2)
    for m in "abc":
        s.put(m)
    assert s.dropped == 1 and [s.queue.get_nowait(), s.queue.get_nowait()] == ["b", "c"]


def test_records_projected_in_the_planner_frame(dry_log):
    c = read_log(dry_log)
    frame = Frame.of_start(c.first("start"))
    start = to_ui(c.first("start"), frame)["ui"]
    # the fence corners, projected, keep their WGS84 geodesic distances (pyproj Geod, independent of the frame)
    inc = np.array(c.first("start")["fleet"]["geofence"]["inclusion"])
    xy = np.array(start["inclusion"])
    for i in range(len(inc) - 1):
        geo = float(distance_m(inc[i, 0], inc[i, 1], inc[i + 1, 0], inc[i + 1, 1]))
        assert np.hypot(*(xy[i + 1] - xy[i])) == pytest.approx(geo, rel=1e-3)
    margin = c.first("start")["fleet"]["geofence"]["margin_m"]
    assert start["margin_rings"] and np.abs(np.array(start["margin_rings"][0])).max() == pytest.approx(
        np.abs(xy).max() - margin, abs=1.0
    )
    ues = c.first("ues")
    ui = to_ui(ues, frame)
    assert ui["n_ues"] == len(ues["ue_ids"]) and 1 <= len(ui["cols"]) <= UE_COLUMNS
    assert ui["cols"][-1]["t"] == ues["t_s"][-1]  # the latest sample is always kept
    plan = to_ui(c.first("plan"), frame)
    assert all(t["x"] is not None and t["y"] is not None for t in plan["targets"])


def test_live_report_only_while_watched_and_same_numbers_as_gcs_report(dry_log):
    from gcs.fly.report import build_report

    records = read_log(dry_log).records
    expected = build_report(read_log(dry_log)).to_dict()

    async def go():
        hub = Hub(report_only_watched=True)
        hub.start()
        for r in records:
            hub.publish(r)
        await hub.drained()
        await asyncio.sleep(0.3)
        assert hub.report_msg is None  # nobody watching: no report computed
        _, sub = hub.subscribe()
        for _ in range(100):
            if hub.report_msg:
                break
            await asyncio.sleep(0.1)
        await hub.stop()
        return json.loads(hub.report_msg), sub

    got, sub = asyncio.run(go())
    assert got["type"] == "ui_report" and got["records"] == len(records)
    from gcs.fly.log import _clean

    assert got["coverage_over_time"] == _clean(expected["coverage_over_time"])  # NaN -> null, as in the log
    assert got["reactive"]["mean_coverage"] == pytest.approx(expected["reactive"]["mean_coverage"])


def test_view_bad_logs_are_one_line_errors(tmp_path, capsys):
    missing = tmp_path / "missing.jsonl"
    not_a_log = tmp_path / "other.jsonl"
    not_a_log.write_text('{"type": "ues", "t_s": []}\nnot json\n')
    for path, why in ((missing, "no such flight log"), (not_a_log, "no 'start' record")):
        assert main(["view", str(path), "--ui", "127.0.0.1:0"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0] and why in err[0], err
