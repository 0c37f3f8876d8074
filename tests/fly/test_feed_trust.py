"""What the UDP UE feed trusts, over real loopback sockets: the plausibility gate, signed datagrams, the
source allow-list, and the warning on a non-loopback bind without a key.

The spoofed-fix case: a UE reports at 20 Hz; one datagram for its id stamped 9.5 s ahead (at its own
position: the freeze) and one stamped now but 5 km away (the teleport). Both are dropped as
``implausible`` and every true fix after them is still delivered.
"""

from __future__ import annotations

import asyncio
import json
import socket
import time

import pytest

from gcs.config import parse_fleet
from gcs.errors import InputError
from gcs.feed.registry import KINDS, FeedRequest
from gcs.feed.udp import UdpFeed, load_keys, sign
from gcs.fly.demo import CENTER, demo_fleet_dict

KEY = bytes.fromhex("00112233445566778899aabbccddeeff")


def _fix(ue: str, t: float, lat: float = CENTER[0], lon: float = CENTER[1]) -> bytes:
    return json.dumps({"ue_id": ue, "t": t, "lat": lat, "lon": lon}).encode()


def _open(**feed) -> UdpFeed:
    d = demo_fleet_dict([14540])
    d["feed"] = {"kind": "udp", **feed}
    fleet = parse_fleet(d, "<fleet>")
    return KINDS["udp"].open(FeedRequest("udp", fleet, "127.0.0.1:0", 60.0, 1.0))


def _run(feed: UdpFeed, send) -> list:
    """Start ``feed``, run ``send(port)`` in a thread (real time), collect what the feed delivers."""

    async def main() -> list:
        await feed.start()
        got: list = []

        async def take() -> None:
            async for f in feed:
                got.append(f)

        reader = asyncio.create_task(take())
        await asyncio.to_thread(send, feed.port)
        await asyncio.sleep(0.2)
        reader.cancel()
        await feed.aclose()
        return got

    return asyncio.run(main())


def test_one_spoofed_fix_neither_freezes_nor_teleports_a_ue():
    feed = _open()
    sent_true: list[float] = []

    def send(port: int) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for k in range(50):  # 2.5 s of a walker at 1.5 m/s east, 20 fixes a second
                t = time.time()
                lon = CENTER[1] + 1.5 * 0.05 * k / 85_000
                s.sendto(_fix("u1", t, lon=lon), ("127.0.0.1", port))
                sent_true.append(t)
                if k == 10:  # the attacker, with the same id
                    s.sendto(_fix("u1", t + 9.5, lon=lon), ("127.0.0.1", port))  # ahead: would freeze it
                    s.sendto(_fix("u1", t + 0.01, lat=CENTER[0] + 0.045, lon=lon), ("127.0.0.1", port))  # 5 km
                time.sleep(0.05)

    got = _run(feed, send)
    c = feed.counter.as_dict()
    print(f"spoofed fixes: {c}")
    assert [f.t for f in got] == sent_true  # every true fix, in order, and nothing else
    assert c["dropped"] == {"implausible": 2}


def test_signed_feed_reads_only_fresh_datagrams_of_known_producers(tmp_path):
    keys = tmp_path / "feed.keys"
    keys.write_text(f"# producer key\ngw1 {KEY.hex()}\n")
    feed = _open(key_file=str(keys))
    now = time.time()

    def send(port: int) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            ok = sign("gw1", KEY, 1000, _fix("a", now))
            for d in (
                ok,
                ok,  # replayed
                _fix("b", now),  # unsigned
                sign("gw2", KEY, 1001, _fix("c", now)),  # unknown producer
                sign("gw1", b"\x01" * 16, 1002, _fix("d", now)),  # wrong key
                sign("gw1", KEY, 1003, _fix("e", now))[:-3] + b"99}",  # body changed after signing
                sign("gw1", KEY, 999, _fix("f", now)),  # an older counter
                sign("gw1", KEY, 1004, _fix("g", now)),
            ):
                s.sendto(d, ("127.0.0.1", port))

    got = _run(feed, send)
    assert [f.ue_id for f in got] == ["a", "g"]
    assert feed.counter.as_dict()["dropped"] == {"replayed": 2, "unsigned": 1, "unknown_producer": 1, "bad_mac": 2}


def test_source_allow_list():
    feed = _open(allow_from=["127.0.0.2/32"])
    now = time.time()

    def send(port: int) -> None:
        for src, ue in (("127.0.0.1", "from1"), ("127.0.0.2", "from2")):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind((src, 0))
                s.sendto(_fix(ue, now), ("127.0.0.1", port))

    got = _run(feed, send)
    assert [f.ue_id for f in got] == ["from2"]
    assert feed.counter.as_dict()["dropped"] == {"source_not_allowed": 1}


def test_non_loopback_bind_without_a_key_warns_once(capsys, tmp_path):
    d = demo_fleet_dict([14540])
    d["feed"] = {"kind": "udp", "bind": "0.0.0.0:0"}
    fleet = parse_fleet(d, "<fleet>")
    KINDS["udp"].open(FeedRequest("udp", fleet, None, 60.0, 1.0))  # not started: nothing is bound
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("warning: the UE feed listens on 0.0.0.0:0 without feed.key_file")
    keys = tmp_path / "k"
    keys.write_text(f"gw1 {KEY.hex()}\n")
    d["feed"]["key_file"] = str(keys)
    KINDS["udp"].open(FeedRequest("udp", parse_fleet(d, "<fleet>"), None, 60.0, 1.0))
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("gw1\n", "line 1: expected PRODUCER KEY, got 1 field(s)"),
        ("gw1 abcd\n", "line 1: gw1: the key must be 32 or more hex digits"),
        (f"gw1 {KEY.hex()}\ngw1 {KEY.hex()}\n", "line 2: producer gw1 listed twice"),
        (f"g/w {KEY.hex()}\n", "line 1: producer 'g/w'"),
        ("# nothing\n", "no PRODUCER KEY line"),
    ],
)
def test_bad_key_files_are_one_line_errors(tmp_path, text, problem):
    path = tmp_path / "feed.keys"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        load_keys(str(path))
    assert str(err.value).startswith(f"{path}: {problem}") and "\n" not in str(err.value)


def test_bad_allow_from_names_the_field():
    d = demo_fleet_dict([14540])
    d["feed"] = {"kind": "udp", "allow_from": ["10.1.0.0/24", "not-a-net"]}
    with pytest.raises(InputError, match=r"feed.allow_from.*allow_from\[1\]: 'not-a-net' is not an IP address"):
        parse_fleet(d, "fleet.yaml")
