"""SIGINT during a flood of bad UE datagrams: the exit action goes out within a second.

``gcs fly --feed udp`` flies the built-in SITL's three vehicles (this process, its own thread) from a small
crowd; a separate process floods the feed's port with bad datagrams (clock-skewed fixes and garbage) as fast
as it can, on loopback. SIGINT mid-period: the time from the signal to the ``exit`` record (every vehicle's
RTL acknowledged) must stay under 1 s, and the feed must close its port at the signal, before the end
record: it used to be read, sharing the loop and the GIL, until the very end of the shutdown. The
flooder's socket is connected, so it sees the port close (ICMP port unreachable) and says when.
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

from gcs.fly.demo import CENTER, free_udp_ports
from gcs.fly.log import read_log

pytestmark = pytest.mark.sitl

#: The flooder: 5 true fixes every 0.2 s; once ``go`` exists also bad datagrams as fast as one process sends
#: them, until the port closes.
FLOOD = r"""
import json, os, socket, sys, time
port, deadline, lat, lon, go = int(sys.argv[1]), time.time() + float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), sys.argv[5]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.connect(("127.0.0.1", port))  # connected: once the service closes its port, a send fails (ICMP unreachable)
one = lambda i: json.dumps({"ue_id": f"x{i}", "t": 1.0, "lat": lat, "lon": lon}).encode()
bad = [b"\n".join(one(i * 90 + k) for k in range(90)) for i in range(20)] + [b"{nope"] * 5  # 90 fixes a datagram
next_true, flooding = 0.0, False
while (now := time.time()) < deadline:
    try:
        if now >= next_true:
            for k in range(5):
                s.send(json.dumps({"ue_id": f"ue{k}", "t": now, "lat": lat + 1e-4 * k, "lon": lon}).encode())
            next_true = now + 0.2
        flooding = flooding or os.path.exists(go)
        if flooding:
            for d in bad:
                s.send(d)
        else:
            time.sleep(0.02)
    except ConnectionRefusedError:
        if flooding:
            print(time.time(), flush=True)  # when the feed's socket was found closed
            break
"""


def _records(path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip().endswith("}")]


def test_sigint_under_a_datagram_flood_reaches_the_exit_action_within_a_second(tmp_path):
    (feed_port,) = free_udp_ports(1)
    d = loopback_fleet_dict(3, period_s=3.0, sample_interval_s=0.5, sample_window_s=3.0, exit_action="rtl")
    d["feed"] = {"kind": "udp", "bind": f"127.0.0.1:{feed_port}"}
    cfg, fleet = write_fleet(tmp_path, d)
    log_path = tmp_path / "flight.jsonl"
    go = tmp_path / "flood"  # the flooder sends true fixes only until this file exists
    with SimThread(fleet, time_scale=5.0):
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "fly", "--fleet", str(cfg), "--log", str(log_path), "--json"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        flood = subprocess.Popen(
            [sys.executable, "-c", FLOOD, str(feed_port), "40", str(CENTER[0]), str(CENTER[1]), str(go)],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + 60  # (a loaded machine)
            while time.monotonic() < deadline:  # flying: period 1's repositions are out
                if any(r["type"] == "command" and r.get("period", 0) >= 1 for r in _records(log_path)):
                    break
                assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
                time.sleep(0.1)
            else:
                raise AssertionError("never reached period 1")
            go.touch()
            time.sleep(1.5)  # flooded for a while, mid-period
            t_sig = time.time()
            os.kill(proc.pid, signal.SIGINT)
            _, err = proc.communicate(timeout=30)
            exited_s = time.time() - t_sig
            out, _ = flood.communicate(timeout=10)  # it ends when the feed's port is closed
            closed_s = float(out) - t_sig
        finally:
            flood.kill()
            flood.wait(10)
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 0, err
    c = read_log(log_path)
    ex = c.first("exit")
    assert ex and all(r["ok"] for r in ex["results"].values()) and len(ex["results"]) == 3, ex
    dropped = [r for r in c.of("fixes") if r.get("final")][-1]["dropped"]
    latency = ex["wall_t"] - t_sig
    ended = c.first("end")["wall_t"] - t_sig
    print(
        f"SIGINT to exit action under a flood: {latency:.2f} s, to the end record {ended:.2f} s, feed closed {closed_s:.2f} s, to process exit {exited_s:.2f} s (dropped {dropped})"
    )
    assert sum(dropped.values()) > 1_000  # it was a flood (tens of thousands a second on an idle machine)
    assert latency < 1.0
    # the feed's port closes at the signal, before the exit action and the end record (it stayed open, read by
    # the loop, until after the vehicles' links were closed, the last step of the shutdown)
    assert closed_s < ended, (closed_s, ended)


def test_stop_reading_closes_the_feed_socket_and_keeps_what_is_queued():
    """What SIGINT does to a UDP feed at once: no more datagrams are read; fixes already queued still come."""
    import asyncio
    import socket

    from gcs.feed import UdpFeed

    async def main() -> tuple[int, int, list[str]]:
        feed = UdpFeed("127.0.0.1:0")
        await feed.start()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(json.dumps({"ue_id": "a", "lat": CENTER[0], "lon": CENTER[1]}).encode(), ("127.0.0.1", feed.port))
            for _ in range(50):
                await asyncio.sleep(0.01)
                if feed.counter.received:
                    break
            feed.stop_reading()
            before = feed.counter.received
            for _ in range(1000):
                try:
                    s.sendto(b"{nope", ("127.0.0.1", feed.port))
                except ConnectionRefusedError:
                    pass
            await asyncio.sleep(0.1)
            after = feed.counter.received
        got: list[str] = []

        async def take() -> None:
            async for f in feed:
                got.append(f.ue_id)

        reader = asyncio.create_task(take())
        await asyncio.sleep(0.1)
        await feed.aclose()
        await asyncio.wait_for(reader, 2)
        return before, after, got

    before, after, got = asyncio.run(main())
    assert before == after == 1 and got == ["a"]
