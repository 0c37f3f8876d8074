"""Feeds: validation and counting of bad fixes, the lambda/tau sampler, replay pacing, the UDP feed on loopback."""

from __future__ import annotations

import asyncio
import json
import math
import socket
import time

import numpy as np
import pytest

from gcs.feed import Collector, DropCounter, Fix, ReplayFeed, UdpFeed, collect, parse_fix
from gcs.feed.base import BadFix


def test_parse_fix_reasons():
    assert parse_fix({"ue_id": "a", "t": "1", "lat": "39.9", "lon": 116}) == Fix("a", 1.0, 39.9, 116.0)
    assert parse_fix({"id": 7, "t": 1, "lat": 0, "lon": 0}).ue_id == "7"
    cases = {
        "not_object": [1, 2],
        "missing_field": {"ue_id": "a", "t": 1, "lat": 2},
        "bad_id": {"ue_id": "", "t": 1, "lat": 2, "lon": 3},
        "not_number": {"ue_id": "a", "t": "x", "lat": 2, "lon": 3},
        "non_finite": {"ue_id": "a", "t": 1, "lat": float("nan"), "lon": 3},
        "lat_range": {"ue_id": "a", "t": 1, "lat": 91, "lon": 3},
        "lon_range": {"ue_id": "a", "t": 1, "lat": 9, "lon": -180.5},
    }
    for reason, raw in cases.items():
        with pytest.raises(BadFix) as e:
            parse_fix(raw)
        assert e.value.reason == reason


def test_drop_counter_time_order():
    c = DropCounter()
    assert c.admit({"ue_id": "a", "t": 10, "lat": 1, "lon": 1})
    assert c.admit({"ue_id": "a", "t": 9, "lat": 1, "lon": 1}) is None
    assert c.admit({"ue_id": "a", "t": 10, "lat": 1, "lon": 1}) is None
    assert c.admit({"ue_id": "b", "t": 9, "lat": 1, "lon": 1})  # other UE, own clock
    assert c.as_dict() == {"received": 4, "accepted": 2, "dropped": {"duplicate_time": 1, "time_backwards": 1}}


def test_collector_samples_on_grid_by_hand():
    # UE a reports at t=0, 1.5, 4; UE b only at t=2. Grid every 2 s from t=0, keep 4 s (3 samples).
    col = Collector(interval_s=2.0, window_s=4.0)
    for f in [
        Fix("a", 0.0, 1.0, 10.0),
        Fix("a", 1.5, 1.1, 10.1),
        Fix("b", 2.0, 2.0, 20.0),
        Fix("a", 4.0, 1.3, 10.3),
        Fix("a", 6.5, 1.4, 10.4),
    ]:
        col.add(f)
    w = col.window()
    # samples at t=2 (a=1.1 latest at or before 2, b=2.0), t=4 (a=1.3, b=2.0), t=6 (a=1.3, b=2.0); t=0 fell out
    assert w.t_s.tolist() == [2.0, 4.0, 6.0]
    assert w.ue_ids == ("a", "b")
    assert w.lat.tolist() == [[1.1, 1.3, 1.3], [2.0, 2.0, 2.0]]


def test_collector_stale_and_fill():
    col = Collector(interval_s=1.0, window_s=3.0, stale_s=1.5)
    col.add(Fix("a", 0.0, 1.0, 1.0))
    col.add(Fix("b", 1.0, 5.0, 5.0))
    col.add(Fix("b", 2.0, 6.0, 6.0))
    col.add(Fix("b", 3.0, 7.0, 7.0))
    col.advance(3.0)  # the clock reached 3 s: the sample at 3 s is due
    w = col.window()
    assert w.t_s.tolist() == [0.0, 1.0, 2.0, 3.0]
    # a is stale after 1.5 s: valid at t=0 and 1, NaN at 2 and 3 -> not present
    assert np.isnan(w.lat[0, 2:]).all() and w.lat[0, :2].tolist() == [1.0, 1.0]
    assert w.present().tolist() == [False, True]
    f = w.filled()
    assert f.ue_ids == ("b",)
    assert f.lat.tolist() == [[5.0, 5.0, 6.0, 7.0]]  # back-filled before its first fix


def _rows(n_ue: int, n_t: int, dt: float = 3.0) -> list[dict]:
    return [
        {"ue_id": f"u{i}", "t": k * dt, "lat": 39.98 + 1e-4 * k, "lon": 116.31 + 1e-4 * i}
        for k in range(n_t)
        for i in range(n_ue)
    ]


def test_replay_csv_garbage_lines_counted(tmp_path):
    good = _rows(3, 5)
    lines = ["ue_id,t,lat,lon"] + [f"{r['ue_id']},{r['t']},{r['lat']},{r['lon']}" for r in good]
    lines[3:3] = ["u9,abc,1,2", "u9,5,95,2", "garbage", "\x00\x01,,,", "u9,6,nan,3", ""]
    p = tmp_path / "fixes.csv"
    p.write_text("\n".join(lines) + "\n")
    feed = ReplayFeed.from_csv(p, speedup=math.inf)

    async def run():
        return [f async for f in feed]

    got = asyncio.run(run())
    assert len(got) == 15
    assert [f.t for f in got] == sorted(f.t for f in got)
    d = feed.counter.as_dict()
    assert d["accepted"] == 15 and sum(d["dropped"].values()) == 5
    # "garbage" has one column (missing_field); "\x00\x01,,," has four but an empty t (not_number)
    assert d["dropped"] == {"lat_range": 1, "missing_field": 1, "non_finite": 1, "not_number": 2}


def test_replay_pacing_speedup():
    feed = ReplayFeed.from_records(_rows(1, 4, dt=1.0), speedup=10.0)  # 3 s of record at 10x: 0.3 s wall

    async def run():
        t0 = time.monotonic()
        n = 0
        async for _ in feed:
            n += 1
        return n, time.monotonic() - t0

    n, dt = asyncio.run(run())
    assert n == 4 and 0.25 <= dt < 1.0


def test_collect_window():
    feed = ReplayFeed.from_records(_rows(2, 20), speedup=math.inf)
    w = asyncio.run(collect(feed, interval_s=3.0, window_s=9.0))
    assert w.t_s.tolist() == [0.0, 3.0, 6.0, 9.0]
    assert w.lat.shape == (2, 4)


def test_udp_feed_loopback_garbage():
    async def run():
        feed = UdpFeed("127.0.0.1:0", clock=lambda: 1.5)  # these fixes' t are seconds, not Unix time
        await feed.start()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        dst = ("127.0.0.1", feed.port)
        msgs = [
            json.dumps({"ue_id": "a", "t": 1, "lat": 39.9, "lon": 116.3}).encode(),
            b"{not json",
            b"\xff\xfe",
            json.dumps({"ue_id": "a", "t": 2, "lat": 99, "lon": 116.3}).encode(),
            (
                json.dumps({"ue_id": "b", "t": 1, "lat": 39.9, "lon": 116.3})
                + "\n"
                + json.dumps({"ue_id": "b", "t": 2, "lat": 39.9, "lon": 116.31})
            ).encode(),
            json.dumps([1, 2]).encode(),
        ]
        for m in msgs:
            sock.sendto(m, dst)
        sock.close()
        got = []

        async def take():
            async for f in feed:
                got.append(f)
                if len(got) == 3:
                    return

        await asyncio.wait_for(take(), 5.0)
        await asyncio.sleep(0.05)
        await feed.aclose()
        return got, feed.counter.as_dict()

    got, counts = asyncio.run(run())
    assert [(f.ue_id, f.t) for f in got] == [("a", 1.0), ("b", 1.0), ("b", 2.0)]
    assert counts["dropped"] == {"bad_json": 1, "lat_range": 1, "not_object": 1, "not_utf8": 1}


def test_udp_bind_errors():
    from gcs.errors import InputError

    for bad in ("nohostport", "127.0.0.1:x", "127.0.0.1:70000"):
        with pytest.raises(InputError):
            UdpFeed(bad)


def test_replay_counts_fixes_when_delivered_not_when_loaded():
    # 10 good records and 2 bad ones; the controller has taken 4 fixes so far. The log's
    # "received"/"accepted" must say 4 delivered (+2 bad counted at load), not the whole file.
    records = _rows(2, 5) + [
        {"ue_id": "x", "t": "soon", "lat": 1.0, "lon": 2.0},
        {"ue_id": "y", "t": 1.0, "lat": 99.0, "lon": 2.0},
    ]
    feed = ReplayFeed.from_records(records, speedup=math.inf)

    async def take(n: int) -> None:
        it = feed.__aiter__()
        for _ in range(n):
            await it.__anext__()

    asyncio.run(take(4))
    c = feed.counter.as_dict()
    assert c["accepted"] == 4 and sum(c["dropped"].values()) == 2 and c["received"] == 6


def test_a_feed_that_cannot_start_ends_gcs_fly_with_its_error(tmp_path, capsys):
    """The port is taken: the run stops with the feed's one-line error and exit 2, not "feed ended" and 0."""
    from pathlib import Path

    from gcs.cli import main
    from gcs.fly.log import read_log

    fleet = Path(__file__).resolve().parents[2] / "fleet_configs" / "sim-3.yaml"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        log = tmp_path / "busy.jsonl"
        argv = ["fly", "--dry-run", "--fleet", str(fleet), "--periods", "1", "--feed", f"udp:127.0.0.1:{port}"]
        rc = main([*argv, "--log", str(log)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err == f"error: feed.bind: cannot listen on 127.0.0.1:{port}: Address already in use\n"
    end = read_log(log).first("end")
    assert end is not None and end["reason"].startswith("error: feed.bind")
