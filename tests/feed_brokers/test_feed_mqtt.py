"""The MQTT feed against a real mosquitto: values, hostile payloads (counted as the UDP feed counts them),
reconnect after the broker is SIGKILLed and restarted, a refused login as one line, and ``gcs fly --dry-run``
planning from a crowd published over MQTT.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from pathlib import Path

import numpy as np
import paho.mqtt.client as paho
import pytest
import yaml
from broker_harness import Broker, fix, payloads, udp_reference

from gcs.cli import main
from gcs.feed import Fix
from gcs.feed.broker import parse_url
from gcs.feed.mqtt import SCHEMES, MqttFeed
from gcs.fly.demo import CENTER, demo_fleet_dict, free_udp_ports

TOPIC = "site1/ues"


class Publisher:
    """A plain paho client (its own network thread), as a phone gateway would publish."""

    def __init__(self, port: int, username: str | None = None, password: str | None = None) -> None:
        self.c = paho.Client(paho.CallbackAPIVersion.VERSION2, client_id=f"pub-{time.monotonic_ns()}")
        if username:
            self.c.username_pw_set(username, password)
        self.c.connect("127.0.0.1", port, keepalive=10)
        self.c.loop_start()

    def send(self, payload: bytes | str, qos: int = 1, topic: str = TOPIC) -> None:
        self.c.publish(topic, payload, qos=qos).wait_for_publish(5)

    def close(self) -> None:
        self.c.disconnect()
        self.c.loop_stop()


def _feed(port: int, **kw) -> MqttFeed:
    url = parse_url(f"mqtt://127.0.0.1:{port}/site1/#", SCHEMES, "test")
    kw.setdefault("reconnect_max_s", 0.5)
    kw.setdefault("timeout_s", 3.0)
    return MqttFeed(url, qos=1, **kw)


async def _take(feed: MqttFeed, n: int, timeout_s: float = 10.0) -> list[Fix]:
    got: list[Fix] = []
    it = feed.__aiter__()
    async with asyncio.timeout(timeout_s):
        while len(got) < n:
            got.append(await it.__anext__())
    return got


def test_mqtt_fixes_arrive_and_hostile_payloads_are_counted_as_udp_counts_them(mosquitto: Broker):
    async def run() -> tuple[list[Fix], dict, float]:
        feed = _feed(mosquitto.port)
        await feed.start()
        await asyncio.wait_for(feed.connected.wait(), 10)
        now = time.time()
        data, want, drops = payloads(now)
        pub = Publisher(mosquitto.port)
        for d in data:
            await asyncio.to_thread(pub.send, d)
        pub.close()
        got = await _take(feed, len(want))
        deadline = time.monotonic() + 5
        while feed.counter.received < len(want) + sum(drops.values()) and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        await feed.aclose()
        return got, feed.counter.as_dict(), now

    got, counts, now = asyncio.run(run())
    data, want, drops = payloads(now)
    assert [(f.ue_id, f.lat, f.lon) for f in got] == want
    assert all(abs(f.t - now) < 5 for f in got) and got[0].t == now  # u1 keeps its t; u4 stamped on receipt
    assert counts["dropped"] == drops == udp_reference(data)  # the same reasons, under the same names
    assert counts["accepted"] == len(want) and counts["received"] == len(want) + sum(drops.values())


def test_mqtt_reconnects_after_the_broker_is_killed_and_restarted(mosquitto: Broker, capfd):
    async def run() -> tuple[list[Fix], MqttFeed]:
        feed = _feed(mosquitto.port)
        await feed.start()
        await asyncio.wait_for(feed.connected.wait(), 10)
        pub = Publisher(mosquitto.port)
        await asyncio.to_thread(pub.send, json.dumps(fix("before", time.time())))
        got = await _take(feed, 1)
        pub.close()
        mosquitto.kill()  # SIGKILL: no DISCONNECT, the TCP connection just dies
        await asyncio.sleep(0.5)
        assert not feed.connected.is_set()
        mosquitto.start()  # same port, a broker that knows nothing of the old subscription
        await asyncio.wait_for(feed.connected.wait(), 15)
        pub = Publisher(mosquitto.port)
        await asyncio.to_thread(pub.send, json.dumps(fix("after", time.time())))
        got += await _take(feed, 1)
        pub.close()
        await feed.aclose()
        return got, feed

    got, feed = asyncio.run(run())
    assert [f.ue_id for f in got] == ["before", "after"]
    assert feed.reconnects == 1 and feed.describe()["reconnects"] == 1
    err = capfd.readouterr().err
    assert "reconnected to" in err and "Traceback" not in err


def _fleet_file(tmp_path: Path, **feed) -> Path:
    d = demo_fleet_dict(free_udp_ports(3), period_s=2.0, sample_interval_s=0.5, sample_window_s=2.0)
    d["feed"] = feed
    p = tmp_path / "fleet.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


def test_mqtt_wrong_password_is_one_line_before_any_flight(mosquitto_auth: Broker, tmp_path: Path, capsys):
    port = mosquitto_auth.port
    (tmp_path / "bad.pw").write_text("wrong\n")
    (tmp_path / "good.pw").write_text("s3cret\n")
    url = f"mqtt://127.0.0.1:{port}/site1/#"
    bad = _fleet_file(tmp_path, kind="mqtt", path=url, username="bob", password_file=str(tmp_path / "bad.pw"))
    t0 = time.monotonic()
    assert main(["fly", "--fleet", str(bad), "--dry-run", "--periods", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert time.monotonic() - t0 < 10
    assert err.count("\n") == 0 and err.startswith("error: feed: the broker 127.0.0.1:")
    assert "refused the login of user 'bob'" in err and "Traceback" not in err and "wrong" not in err

    anon = _fleet_file(tmp_path, kind="mqtt", path=url)  # no login at all
    assert main(["fly", "--fleet", str(anon), "--dry-run", "--periods", "1"]) == 2
    assert "refused the login of an anonymous client" in capsys.readouterr().err

    # the right password, from the environment: the feed opens and reads
    from gcs.config import load_fleet
    from gcs.feed import open_feed

    good = _fleet_file(tmp_path, kind="mqtt", path=url, username="bob", password_env="GCS_TEST_MQTT_PW")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GCS_TEST_MQTT_PW", "s3cret")
        feed = open_feed(load_fleet(good), 10.0, source=str(good))
    assert "s3cret" not in json.dumps(feed.describe())

    async def run() -> list[Fix]:
        await feed.start()
        await asyncio.wait_for(feed.connected.wait(), 10)  # type: ignore[attr-defined]
        pub = Publisher(port, "bob", "s3cret")
        await asyncio.to_thread(pub.send, json.dumps(fix("authed", time.time())))
        pub.close()
        got = await _take(feed, 1)  # type: ignore[arg-type]
        await feed.aclose()
        return got

    assert [f.ue_id for f in asyncio.run(run())] == ["authed"]


def test_gcs_fly_dry_run_plans_from_a_crowd_published_over_mqtt(mosquitto: Broker, tmp_path: Path, capsys):
    n_ues, cap = 8, 8
    url = f"mqtt://127.0.0.1:{mosquitto.port}/site1/ues"
    fleet = _fleet_file(tmp_path, kind="synthetic", max_ues=cap)  # the kind comes from --feed
    log = tmp_path / "flight.jsonl"
    rng = np.random.default_rng(3)
    pos = np.column_stack(
        [CENTER[0] + rng.uniform(-0.002, 0.002, n_ues), CENTER[1] + rng.uniform(-0.002, 0.002, n_ues)]
    )
    halt = threading.Event()

    def crowd() -> None:
        pub = Publisher(mosquitto.port)
        k = 0
        while not halt.is_set():
            now = time.time()
            lines = [json.dumps(fix(f"ue{i}", now, float(lat), float(lon))) for i, (lat, lon) in enumerate(pos)]
            lines.append(json.dumps(fix(f"extra{k}", now)))  # a new id beyond max_ues: too_many_ues
            lines.append("\x00garbage")  # bad_json
            # one message per tick, several fixes in it as in one datagram: a feed that subscribes mid-way
            # sees whole ticks, so the crowd always fills max_ues before an extra id comes
            pub.send("\n".join(lines), qos=0)
            k += 1
            halt.wait(0.25)
        pub.close()

    th = threading.Thread(target=crowd, daemon=True)
    th.start()
    try:
        t0 = time.monotonic()
        argv = ["fly", "--fleet", str(fleet), "--dry-run", "--json", "--periods", "1", "--log", str(log)]
        rc = main([*argv, "--feed", f"mqtt:{url}"])
        took = time.monotonic() - t0
    finally:
        halt.set()
        th.join(5)
    assert rc == 0 and took < 20
    recs = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    assert [r["period"] for r in recs] == [0, 1]
    assert all(r["n_ues"] == n_ues for r in recs), [r["n_ues"] for r in recs]
    records = [json.loads(x) for x in log.read_text().splitlines()]
    start = next(r for r in records if r["type"] == "start")
    assert start["feed"]["kind"] == "mqtt" and start["feed"]["topic"] == "site1/ues"
    ues = [r for r in records if r["type"] == "ues"]
    assert ues and set(ues[-1]["ue_ids"]) == {f"ue{i}" for i in range(n_ues)}
    final = [r for r in records if r["type"] == "fixes" and r.get("final")][-1]
    assert final["accepted"] > n_ues and final["dropped"].get("too_many_ues", 0) >= 1
    assert final["dropped"].get("bad_json", 0) >= 1


def test_mqtts_verifies_the_broker_against_feed_tls_ca_file(tmp_path: Path, capsys):
    from broker_harness import mosquitto_tls

    from gcs.config import load_fleet
    from gcs.feed import open_feed

    broker = mosquitto_tls(tmp_path)
    broker.start()
    try:
        url = f"mqtts://127.0.0.1:{broker.port}/site1/#"
        # the system's CAs do not know a self-signed broker: one line, before any flight
        plain = _fleet_file(tmp_path, kind="mqtt", path=url)
        assert main(["fly", "--fleet", str(plain), "--dry-run", "--periods", "1"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "does not verify" in err and "feed.tls_ca_file" in err

        (tmp_path / "junk.pem").write_text("not a certificate\n")
        junk = _fleet_file(tmp_path, kind="mqtt", path=url, tls_ca_file=str(tmp_path / "junk.pem"))
        assert main(["fly", "--fleet", str(junk), "--dry-run", "--periods", "1"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "feed.tls_ca_file" in err and "not a PEM CA bundle" in err

        good = _fleet_file(tmp_path, kind="mqtt", path=url, tls_ca_file=str(tmp_path / "cert.pem"))
        feed = open_feed(load_fleet(good), 10.0, source=str(good))
        assert feed.describe()["tls"] is True

        async def run() -> list[Fix]:
            await feed.start()
            await asyncio.wait_for(feed.connected.wait(), 10)  # type: ignore[attr-defined]
            pub = paho.Client(paho.CallbackAPIVersion.VERSION2)
            pub.tls_set(ca_certs=str(tmp_path / "cert.pem"))
            pub.connect("127.0.0.1", broker.port)
            pub.loop_start()
            pub.publish(TOPIC, json.dumps(fix("over_tls", time.time())), qos=1).wait_for_publish(5)
            pub.disconnect()
            pub.loop_stop()
            got = await _take(feed, 1)  # type: ignore[arg-type]
            await feed.aclose()
            return got

        assert [f.ue_id for f in asyncio.run(run())] == ["over_tls"]
    finally:
        broker.stop()
