"""Hostile input to the feed layer (issue 13, defects 1, 2, 4), on plain data and a real loopback UDP socket.

* the UDP feed: oversized datagrams dropped unread (IPv4 too), 400/5000-digit
  integers counted instead of raising in the asyncio callback, fixes far from
  the wall clock (``t = 0``, ``t = now + 1e9``) dropped as ``clock_skew``;
* the collector: UEs silent for longer than the window are freed, live UEs are
  capped (``max_ues``), and a jump of the feed clock costs one window of samples;
* the controller (dry run): a jump of the feed clock skips to the current
  period once instead of planning every missed one.
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
import time

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.feed import Collector, DropCounter, Fix, ReplayFeed, UdpFeed
from gcs.fly.controller import Controller, DryFleet, RunOptions
from gcs.fly.demo import CENTER, demo_fleet
from gcs.fly.gate import FeedGate
from gcs.fly.log import FlightLog

NOW = 1_700_000_000.0


def _fix(ue: str, t: float, lat: float = 39.98, lon: float = 116.31) -> bytes:
    return json.dumps({"ue_id": ue, "t": t, "lat": lat, "lon": lon}).encode()


def _through_socket(datagrams: list[bytes], expect_fixes: int, **kw) -> tuple[list[Fix], dict, list]:
    """Send datagrams to a UdpFeed on a loopback port; (fixes delivered, counts, loop exceptions)."""

    async def run() -> tuple[list[Fix], dict, list]:
        errors: list = []
        asyncio.get_running_loop().set_exception_handler(lambda loop, ctx: errors.append(ctx))
        feed = UdpFeed("127.0.0.1:0", clock=lambda: NOW, **kw)
        await feed.start()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        for d in datagrams:
            sock.sendto(d, ("127.0.0.1", feed.port))
        sock.close()
        got: list[Fix] = []

        async def take() -> None:
            async for f in feed:
                got.append(f)
                if len(got) == expect_fixes:
                    return

        if expect_fixes:
            await asyncio.wait_for(take(), 5.0)
        deadline = time.monotonic() + 5.0
        while feed.counter.received < len(datagrams) and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        await feed.aclose()
        return got, feed.counter.as_dict(), errors

    return asyncio.run(run())


def test_udp_huge_integers_and_oversized_datagrams_are_counted_not_raised():
    datagrams = [
        b'{"ue_id": "a", "t": ' + b"1" * 400 + b', "lat": 39.98, "lon": 116.31}',  # 400 digits: inf as a float
        b'{"ue_id": "b", "t": 1700000000, "lat": ' + b"9" * 5000 + b', "lon": 116.31}',  # past int parsing limit
        b'{"ue_id": ' + b"7" * 5000 + b', "t": 1700000000, "lat": 39.98, "lon": 116.31}',  # a 5000-digit id
        b'{"ue_id": 12345, "t": 1700000000, "lat": 39.98, "lon": 116.31}',  # a short integer id is fine
        b"[" + b" " * 60_000 + b"]",  # 60 KB: IPv4 carries it, the feed must not parse it
        _fix("c", NOW) + b" " * 8200,  # just over 8 KiB
        _fix("d", NOW),
    ]
    got, counts, errors = _through_socket(datagrams, expect_fixes=2)
    assert errors == []  # no "Exception in callback"
    assert sorted(f.ue_id for f in got) == ["12345", "d"]
    assert counts["dropped"] == {"non_finite": 2, "bad_id": 1, "oversized": 2}
    assert counts["received"] == 7 and counts["accepted"] == 2


def test_udp_fixes_far_from_the_wall_clock_are_clock_skew():
    datagrams = [
        _fix("epoch", 0.0),  # a first fix in 1970
        _fix("poison", NOW + 1e9),
        _fix("late", NOW - 11.0),
        _fix("early", NOW + 11.0),
        _fix("ok1", NOW - 9.0),
        _fix("ok2", NOW + 9.0),
        b'{"ue_id": "no_t", "lat": 39.98, "lon": 116.31}',  # no t: stamped on receipt
    ]
    got, counts, errors = _through_socket(datagrams, expect_fixes=3, max_clock_skew_s=10.0)
    assert errors == []
    assert [(f.ue_id, f.t) for f in got] == [("ok1", NOW - 9.0), ("ok2", NOW + 9.0), ("no_t", NOW)]
    assert counts["dropped"] == {"clock_skew": 4}


def test_udp_clock_skew_comes_before_time_order():
    # A poisoned t must not become the UE's "last time": its next honest fix would be time_backwards forever.
    feed = UdpFeed("127.0.0.1:0", clock=lambda: NOW)
    feed._on_datagram(_fix("u", NOW + 1e9))
    feed._on_datagram(_fix("u", NOW))
    assert feed.counter.accepted == 1 and dict(feed.counter.dropped) == {"clock_skew": 1}


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_udp_any_bytes_are_counted_never_raised(data):
    feed = UdpFeed("127.0.0.1:0", clock=lambda: NOW)
    feed._on_datagram(data)
    c = feed.counter
    assert c.received == c.accepted + sum(c.dropped.values())


_json_value = st.one_of(
    st.integers(min_value=-(10**600), max_value=10**600),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=80),
    st.booleans(),
    st.none(),
    st.lists(st.integers(), max_size=3),
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["ue_id", "id", "t", "lat", "lon", "x"]), _json_value, max_size=6))
def test_udp_any_json_object_is_counted_never_raised(obj):
    feed = UdpFeed("127.0.0.1:0", clock=lambda: NOW)
    feed._on_datagram(json.dumps(obj).encode())  # Python's json writes huge ints in full, as a sender could
    c = feed.counter
    assert c.received == 1 and c.received == c.accepted + sum(c.dropped.values())


def test_drop_counter_forgets_silent_ues():
    c = DropCounter(forget_s=20.0)
    for i in range(20_000):  # one new id every 0.01 s of feed time: 200 s of id spam
        assert c.admit(Fix(f"spam{i}", 0.01 * i, 39.98, 116.31)) is not None
    assert c.tracked <= 20.0 / 0.01 + 2  # only the ids heard within forget_s are remembered
    assert c.admit(Fix("spam19999", 0.0, 39.98, 116.31)) is None  # a remembered UE still may not go back
    assert dict(c.dropped) == {"time_backwards": 1}


def test_collector_frees_ues_silent_for_longer_than_the_window():
    lam, tau = 1.0, 5.0
    full, alone = Collector(lam, tau), Collector(lam, tau)
    logged = []
    for k in range(30):
        t = float(k)
        if k < 8:
            full.add(Fix("leaver", t, 39.90 + 1e-4 * k, 116.30))
        for c in (full, alone):
            c.add(Fix("stayer", t, 39.98, 116.31 + 1e-4 * k))
        if k % 5 == 4:
            logged.append(full.drain().observed())  # what the controller logs every period
    # the leaver's last fix was at t = 7: it reads NaN from t = 13 on and no kept sample (t >= 24) has it
    assert full.n_ues == 1 and full.window().ue_ids == ("stayer",)
    leaver_t = [w.t_s[np.isfinite(w.lat[w.ue_ids.index("leaver")])] for w in logged if "leaver" in w.ue_ids]
    assert np.concatenate(leaver_t).tolist() == [float(k) for k in range(13)]  # every sample it was in, logged
    assert [("leaver" in w.ue_ids) for w in logged] == [True, True, True, False, False, False]
    w, ref = full.window(), alone.window()  # the survivor's history is exactly as if the leaver never came
    assert np.array_equal(w.t_s, ref.t_s) and np.array_equal(w.lat, ref.lat) and np.array_equal(w.lon, ref.lon)


def test_collector_keeps_a_silent_ue_while_a_kept_sample_still_has_it():
    c = Collector(1.0, 5.0)
    c.add(Fix("leaver", 0.0, 39.9, 116.3))
    for k in range(1, 9):
        c.add(Fix("stayer", float(k), 39.98, 116.31))
    w = c.window()  # 6 samples, t = 2..7; the leaver is fresh (within 5 s of its fix at 0) at t = 2..5
    assert w.t_s.tolist() == [2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    assert w.ue_ids == ("leaver", "stayer")
    assert np.isfinite(w.lat[0]).tolist() == [True, True, True, True, False, False]
    assert w.since(5.0).observed().ue_ids == ("stayer",)  # what a log record of t > 5 lists


def test_collector_caps_live_ues():
    c = Collector(1.0, 5.0, max_ues=3)
    assert all(c.add(Fix(u, 0.0, 39.98, 116.31)) for u in ("a", "b", "c"))
    assert not c.add(Fix("d", 0.5, 39.98, 116.31))
    assert c.add(Fix("a", 0.6, 39.98, 116.31))  # a known UE is never refused
    assert c.refused == 1
    for k in range(1, 12):  # a, b, c fall silent; only "a" keeps reporting
        c.add(Fix("a", float(k), 39.98, 116.31))
    assert c.add(Fix("e", 12.0, 39.98, 116.31))  # b and c are no longer live: room again
    assert c.refused == 1


def test_collector_jump_costs_one_window():
    c = Collector(1.0, 5.0)
    c.add(Fix("a", 0.0, 39.98, 116.31))
    t0 = time.perf_counter()
    c.add(Fix("a", 1e9 + 0.5, 39.98, 116.31))  # a billion grid points passed
    assert time.perf_counter() - t0 < 1.0
    w = c.window()
    # grid times before 1e9 + 0.5 are 0, 1, ..., 1e9; the window keeps the last n_keep = 6 of them
    assert w.t_s.tolist() == [1e9 - 5, 1e9 - 4, 1e9 - 3, 1e9 - 2, 1e9 - 1, 1e9]
    assert np.isnan(w.lat).all()  # the fix at 0 is stale long before, the new one lands after these samples
    c.advance(1e9 + 3.0)
    assert c.window().t_s.tolist() == [1e9 - 2, 1e9 - 1, 1e9, 1e9 + 1, 1e9 + 2, 1e9 + 3]


def test_gate_bounds_a_wall_clock_feed():
    g = FeedGate(False, wall_skew_s=10.0, grace_s=1.0)
    assert g.clock(NOW + 1e9, wall_t=NOW) == NOW + 10.0  # never ahead of the wall clock by more than the skew
    assert g.clock(-math.inf, wall_t=NOW) == NOW - 1.0  # a silent feed moves on with the wall clock
    assert g.clock(NOW - 0.5, wall_t=NOW) == NOW - 0.5
    assert g.wall_wait_s(NOW + 3.0, wall_t=NOW) == 4.0  # decision time NOW + 3 is passed at NOW + 3 + grace
    replay = FeedGate(True)
    assert replay.clock(1e12, wall_t=NOW) == 1e12 and replay.wall_wait_s(5.0, NOW) is None


def test_dry_run_skips_to_the_current_period_after_a_clock_jump():
    fleet = demo_fleet([14540, 14541, 14542], period_s=10.0)  # nothing connects in a dry run
    rng = np.random.default_rng(1)
    lat = CENTER[0] + rng.uniform(-0.001, 0.001, 20)
    lon = CENTER[1] + rng.uniform(-0.001, 0.001, 20)
    rows = [
        {"ue_id": f"u{i}", "t": t, "lat": lat[i], "lon": lon[i]}
        for t in [*np.arange(0.0, 45.0, 1.0), *np.arange(1e6, 1e6 + 45.0, 1.0)]  # 1e6 s (1e5 periods) of silence
        for i in range(20)
    ]
    log = FlightLog(None)
    ctl = Controller(fleet, ReplayFeed.from_records(rows, math.inf), DryFleet(fleet, log), log, RunOptions(periods=7))
    t0 = time.perf_counter()
    summary = asyncio.run(ctl.run())
    assert time.perf_counter() - t0 < 30.0
    skips = [r for r in log.records if r["type"] == "skip"]
    assert len(skips) == 1 and skips[0]["periods_skipped"] > 90_000
    periods = [r["period"] for r in log.records if r["type"] == "plan"]
    assert len(periods) == 8 and periods[-1] == summary.periods  # initial slot + 7 periods, not 100,000
    assert log.records[-1]["type"] == "end" and log.records[-1]["reason"] == "7 period(s) done"


def test_id_spam_over_udp_leaves_collector_and_log_bounded():
    """20,000 new ids over a real socket into a dry run: rows held, ids remembered and ``ues`` records stay bounded."""
    import threading

    from gcs.config import parse_fleet
    from gcs.fly.demo import demo_fleet_dict, free_udp_ports

    cap, n_crowd = 100, 20
    (port,) = free_udp_ports(1)
    d = demo_fleet_dict([14540, 14541, 14542], period_s=2.0, sample_interval_s=0.5, sample_window_s=2.0)
    d["feed"] = {"kind": "udp", "bind": f"127.0.0.1:{port}", "max_ues": cap}
    fleet = parse_fleet(d)
    feed = UdpFeed(f"127.0.0.1:{port}", max_clock_skew_s=1.0)  # last times forgotten after 2 s
    log = FlightLog(None)
    seen: list[tuple[int, int]] = []
    ctl: Controller

    def probe(rec: dict) -> None:
        seen.append((ctl.collector.n_ues, feed.counter.tracked))

    ctl = Controller(fleet, feed, DryFleet(fleet, log), log, RunOptions(periods=5, on_period=probe))
    halt = threading.Event()

    def sender() -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        spam = 0
        while not halt.is_set():
            now = time.time()
            for i in range(n_crowd):
                sock.sendto(_fix(f"ue{i}", now, CENTER[0] + 1e-4 * i, CENTER[1]), ("127.0.0.1", port))
            for _ in range(1000):  # 1000 new ids per 0.25 s until 20,000 have been sent
                if spam < 20_000:
                    sock.sendto(_fix(f"spam{spam}", now, CENTER[0], CENTER[1]), ("127.0.0.1", port))
                    spam += 1
            halt.wait(0.25)

    th = threading.Thread(target=sender, daemon=True)

    async def run():
        th.start()
        return await ctl.run()

    try:
        asyncio.run(run())
    finally:
        halt.set()
        th.join(5)
    ues = [r for r in log.records if r["type"] == "ues"]
    assert len(seen) == 6 and ues
    assert max(n for n, _ in seen) <= 2 * cap  # live (<= cap) plus the ones still in a kept sample
    assert max(len(r["ue_ids"]) for r in ues) <= 2 * cap
    final = [r for r in log.records if r["type"] == "fixes"][-1]["dropped"]
    assert final.get("too_many_ues", 0) >= 5_000, final  # most of the spam was turned away, and counted
    assert max(t for _, t in seen) <= 10_000  # at most 2 s (+ a sender tick) of 4000 new ids per second
