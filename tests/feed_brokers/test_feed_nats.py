"""The NATS JetStream feed against a real nats-server: values, hostile payloads (counted as the UDP feed counts
them), a durable consumer that resumes after the service side closes (every fix inside tau once, none twice),
a stale backlog skipped unread, reconnect after the server is SIGKILLed and restarted, and one-line errors
for what the operator must fix.
"""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path

import nats
import pytest
import yaml
from broker_harness import Broker, fix, payloads, udp_reference

from gcs.cli import main
from gcs.feed import Fix
from gcs.feed.broker import parse_url
from gcs.feed.nats import SCHEMES, NatsFeed
from gcs.fly.demo import demo_fleet_dict, free_udp_ports

SUBJECT = "site1.ues"


async def _publisher(port: int, stream: bool = True) -> nats.aio.client.Client:
    nc = await nats.connect(f"nats://127.0.0.1:{port}", connect_timeout=5, allow_reconnect=False)
    if stream:
        await nc.jetstream().add_stream(name="UES", subjects=["site1.>"])
    return nc


async def _publish(nc: nats.aio.client.Client, payloads: list[bytes]) -> None:
    js = nc.jetstream()
    for p in payloads:
        await js.publish(SUBJECT, p)  # stored (and acknowledged by the server) before the next


def _feed(port: int, durable: str = "gcs-test", **kw) -> NatsFeed:
    url = parse_url(f"nats://127.0.0.1:{port}/site1.>", SCHEMES, "test")
    kw.setdefault("window_s", 60.0)
    kw.setdefault("timeout_s", 3.0)
    kw.setdefault("reconnect_max_s", 0.5)
    return NatsFeed(url, durable=durable, **kw)


async def _take(it, n: int, timeout_s: float = 10.0) -> list[Fix]:
    got: list[Fix] = []
    async with asyncio.timeout(timeout_s):
        while len(got) < n:
            got.append(await it.__anext__())
    return got


async def _nothing_more(it, wait_s: float) -> list[Fix]:
    """Whatever else arrives within ``wait_s`` (should be nothing)."""
    extra: list[Fix] = []
    try:
        async with asyncio.timeout(wait_s):
            while True:
                extra.append(await it.__anext__())
    except TimeoutError:
        return extra


def test_nats_fixes_arrive_and_hostile_payloads_are_counted_as_udp_counts_them(nats_server: Broker):
    async def run() -> tuple[list[Fix], dict, float]:
        pub = await _publisher(nats_server.port)
        now = time.time()
        data, want, drops = payloads(now)
        await _publish(pub, data)
        feed = _feed(nats_server.port)
        got = await _take(feed.__aiter__(), len(want))
        await feed.aclose()
        await pub.close()
        return got, feed.counter.as_dict(), now

    got, counts, now = asyncio.run(run())
    data, want, drops = payloads(now)
    assert [(f.ue_id, f.lat, f.lon) for f in got] == want
    assert got[0].t == now and abs(got[3].t - now) < 5  # u4 had no t: stamped with the message's stored time
    assert counts["dropped"] == drops == udp_reference(data)
    assert counts["accepted"] == len(want) and counts["received"] == len(want) + sum(drops.values())


def test_nats_durable_consumer_resumes_after_the_service_side_closes(nats_server: Broker):
    async def run() -> tuple[list[Fix], list[Fix], list[Fix], NatsFeed]:
        pub = await _publisher(nats_server.port)
        t0 = time.time()
        await _publish(pub, [json.dumps(fix(f"early{i}", t0)).encode() for i in range(3)])
        first = _feed(nats_server.port)
        it = first.__aiter__()
        before = await _take(it, 3)
        await first.aclose()  # the service stops; the durable consumer stays on the server
        n = 40
        t1 = time.time()
        await _publish(pub, [json.dumps(fix(f"while_away{i}", t1 + 0.01 * i)).encode() for i in range(n)])
        again = _feed(nats_server.port)  # same durable name: a restarted service
        it = again.__aiter__()
        resumed = await _take(it, n)
        extra = await _nothing_more(it, 1.5)  # FETCH_WAIT_S is 1 s: at least one more fetch came back empty
        await again.aclose()
        await pub.close()
        return before, resumed, extra, again

    before, resumed, extra, again = asyncio.run(run())
    assert [f.ue_id for f in before] == ["early0", "early1", "early2"]
    assert [f.ue_id for f in resumed] == [f"while_away{i}" for i in range(40)]  # all, in order
    assert extra == [] and again.redelivered == 0  # none of the first three again, none twice
    assert again.counter.as_dict()["dropped"] == {}


def test_nats_stale_backlog_is_skipped_unread_and_nothing_inside_tau_is_lost(nats_server: Broker, capfd):
    tau, skew = 1.0, 0.5  # the cut keeps tau + 2 * skew = 2 s before the newest message

    async def run() -> tuple[list[Fix], float, NatsFeed]:
        pub = await _publisher(nats_server.port)
        first = _feed(nats_server.port, window_s=tau, max_clock_skew_s=skew)
        await _publish(pub, [json.dumps(fix("seen", time.time())).encode()])
        await _take(first.__aiter__(), 1)
        await first.aclose()
        stale = 20_000  # the service is away while a crowd keeps publishing
        t_stale = time.time()
        for k in range(stale):
            await pub.publish(SUBJECT, json.dumps(fix(f"old{k % 500}", t_stale + 0.0001 * k)).encode())
        await pub.flush()
        async with asyncio.timeout(20):  # stored, all of them (a loaded server may lag behind the sender)
            while (await pub.jetstream().stream_info("UES")).state.messages < 1 + stale:
                await asyncio.sleep(0.05)
        await asyncio.sleep(3.0)  # now the whole backlog is older than tau + 2 * skew before what comes next
        t_fresh = time.time()
        fresh = [json.dumps(fix(f"fresh{i}", t_fresh + 0.01 * i)).encode() for i in range(10)]
        await _publish(pub, fresh)
        again = _feed(nats_server.port, window_s=tau, max_clock_skew_s=skew)
        start = time.monotonic()
        got = await _take(again.__aiter__(), 10)
        took = time.monotonic() - start
        await again.aclose()
        await pub.close()
        return got, took, again

    got, took, again = asyncio.run(run())
    assert [f.ue_id for f in got] == [f"fresh{i}" for i in range(10)]  # every fix inside tau, and only those
    assert took < 3.0, took  # 20,000 stale messages did not have to be read
    c = again.counter.as_dict()
    assert c["dropped"] == {"stale_backlog": 20_000} and again.stale_skipped == 20_000
    assert c["accepted"] == 10
    assert "20000 message(s) older than tau" in capfd.readouterr().err


def test_nats_reconnects_after_the_server_is_killed_and_restarted(nats_server: Broker, capfd):
    async def run() -> tuple[list[Fix], NatsFeed]:
        pub = await _publisher(nats_server.port)
        feed = _feed(nats_server.port)
        it = feed.__aiter__()
        await _publish(pub, [json.dumps(fix("before", time.time())).encode()])
        got = await _take(it, 1)
        await pub.close()
        nats_server.kill()  # SIGKILL; JetStream's file store survives in the same directory
        taking = asyncio.ensure_future(_take(it, 2, timeout_s=20.0))
        await asyncio.sleep(0.5)
        nats_server.start()  # same port, same store
        pub = await _publisher(nats_server.port, stream=False)
        await _publish(pub, [json.dumps(fix(f"after{i}", time.time())).encode() for i in range(2)])
        got += await taking
        await pub.close()
        await feed.aclose()
        return got, feed

    got, feed = asyncio.run(run())
    assert [f.ue_id for f in got] == ["before", "after0", "after1"]
    assert feed.reconnects == 1
    err = capfd.readouterr().err
    assert "reconnected to" in err and "Traceback" not in err


def test_nats_missing_stream_is_one_line(nats_server: Broker, tmp_path: Path, capsys):
    d = demo_fleet_dict(free_udp_ports(3), period_s=2.0, sample_interval_s=0.5, sample_window_s=2.0)
    d["feed"] = {"kind": "nats", "path": f"nats://127.0.0.1:{nats_server.port}/nowhere.ues"}
    p = tmp_path / "fleet.yaml"
    p.write_text(yaml.safe_dump(d))
    assert main(["fly", "--fleet", str(p), "--dry-run", "--periods", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no stream holds subject 'nowhere.ues'" in err and "Traceback" not in err
    for bad, says in [
        ("nats:nats://127.0.0.1/a..b", "subject 'a..b'"),
        ("nats:nats://127.0.0.1/a.>.b", "'>' the whole last one"),
        ("nats:http://127.0.0.1/a", "expected nats:// or tls://"),
        ("nats:nats://127.0.0.1:99999/a", "port '99999'"),
    ]:
        assert main(["fly", "--fleet", str(p), "--dry-run", "--periods", "1", "--feed", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: --feed nats:") and says in err and "\n" not in err, err


@pytest.mark.parametrize("name", ["site.one", "fleet"])
def test_nats_default_durable_name_is_a_valid_consumer_name(name):
    from gcs.feed.nats import default_durable

    assert default_durable(name) in {"gcs-site_one", "gcs-fleet"}


def test_nats_consumer_deleted_under_the_feed_is_made_again(nats_server: Broker, capfd):
    async def run() -> list[Fix]:
        pub = await _publisher(nats_server.port)
        feed = _feed(nats_server.port)
        feed.check_every_s = 1.0
        it = feed.__aiter__()
        await _publish(pub, [json.dumps(fix("before", time.time())).encode()])
        got = await _take(it, 1)
        taking = asyncio.ensure_future(_take(it, 1, timeout_s=10.0))
        await asyncio.sleep(0.2)
        await pub.jetstream().delete_consumer("UES", "gcs-test")  # an operator's mistake, or a server reset
        await asyncio.sleep(1.5)
        await _publish(pub, [json.dumps(fix("after", time.time())).encode()])
        got += await taking
        await feed.aclose()
        await pub.close()
        return got

    assert [f.ue_id for f in asyncio.run(run())] == ["before", "after"]
    err = capfd.readouterr().err
    assert "consumer gcs-test is gone" in err and "Traceback" not in err


def test_nats_wrong_password_is_one_line(tmp_path: Path, capsys):
    from broker_harness import _binary, free_tcp_port

    port = free_tcp_port()
    server = Broker(
        [_binary("nats-server"), "-js", "-a", "127.0.0.1", "-p", str(port), "-sd", str(tmp_path / "js")]
        + ["--user", "bob", "--pass", "s3cret"],
        port,
        tmp_path / "nats.log",
    )
    server.start()
    try:
        (tmp_path / "pw").write_text("wrong\n")
        d = demo_fleet_dict(free_udp_ports(3), period_s=2.0, sample_interval_s=0.5, sample_window_s=2.0)
        d["feed"] = {"kind": "nats", "path": f"nats://127.0.0.1:{port}/site1.>", "username": "bob"}
        d["feed"]["password_file"] = str(tmp_path / "pw")
        p = tmp_path / "fleet.yaml"
        p.write_text(yaml.safe_dump(d))
        assert main(["fly", "--fleet", str(p), "--dry-run", "--periods", "1"]) == 2
        err = capsys.readouterr().err.strip()
        assert err == (
            f"error: feed: the NATS server 127.0.0.1:{port} refused the login of user 'bob':"
            " check feed.username and its password"
        )
    finally:
        server.stop()
