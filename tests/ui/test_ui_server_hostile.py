"""The operator view's server under attack from this host, over real loopback sockets (bounded loops).

* ``/events`` connect-and-close churn: the server's RSS comes back within 50 MB of its baseline, with no
  traceback (handlers end when their browser goes; the backlog goes out in bounded writes);
* more SSE clients than the cap: the oldest stream is ended;
* 1100 half-open connections (a byte every 2 s) under ``ulimit -n 1024``: authorised requests are still
  answered quickly, and no EMFILE traceback is written;
* a malformed ``Host`` header is 400, not a 500 with a traceback.
"""

from __future__ import annotations

import json
import queue
import resource
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gcs.ui.hub import MAX_SUBSCRIBERS

pytestmark = pytest.mark.sitl


@pytest.fixture(scope="module")
def big_log(demo_dry_log, tmp_path_factory) -> Path:
    """A real dry-run log plus 4000 safety records with 1.5 KB details: a ~6 MB backlog for every browser."""
    path = tmp_path_factory.mktemp("hostile-server") / "big.jsonl"
    lines = demo_dry_log.read_text().splitlines()
    wall = json.loads(lines[-1])["wall_t"]
    extra = [
        json.dumps(
            {"type": "safety", "wall_t": wall, "kind": "fence_moved", "uav": "uav1", "detail": f"{i} " + "x" * 1500}
        )
        for i in range(4000)
    ]
    path.write_text("\n".join(lines[:-1] + extra + lines[-1:]) + "\n")
    return path


class Server:
    """``gcs view LOG`` on a free loopback port, its stderr collected; optionally under a file-descriptor limit."""

    def __init__(self, log: Path, nofile: int | None = None) -> None:
        def limit() -> None:
            if nofile:
                resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile))

        self.proc = subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "view", str(log), "--ui", "127.0.0.1:0"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            preexec_fn=limit,
        )
        self.err: list[bytes] = []
        lines: queue.Queue = queue.Queue()

        def pump() -> None:
            assert self.proc.stderr is not None
            for line in self.proc.stderr:
                self.err.append(line)
                lines.put(line)

        threading.Thread(target=pump, daemon=True).start()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.2).decode()
            except queue.Empty:
                assert self.proc.poll() is None, b"".join(self.err).decode()
                continue
            if line.startswith("operator view: http://"):
                self.port = int(line.rsplit(":", 1)[1].strip().strip("/"))
                return
        raise AssertionError(f"no URL: {b''.join(self.err).decode()}")

    def rss_mb(self) -> float:
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        raise AssertionError("no VmRSS")

    def stderr(self) -> str:
        return b"".join(self.err).decode(errors="replace")

    def connect(self) -> socket.socket:
        return socket.create_connection(("127.0.0.1", self.port), timeout=5)

    def get(self, path: str = "/", host: str = "127.0.0.1") -> tuple[int, float]:
        """One request on its own connection: (status, seconds to the status line)."""
        t = time.perf_counter()
        with self.connect() as s:
            s.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n".encode())
            head = s.recv(64)
        return int(head.split()[1]), time.perf_counter() - t

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)


def _events(srv: Server, until: bytes | None = b'"ui_synced"', nbytes: int = 0) -> socket.socket:
    """Open ``/events`` and read until ``until`` arrives (or ``nbytes`` are read); the socket is left open."""
    s = srv.connect()
    s.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    got, tail = 0, b""
    while True:
        chunk = s.recv(1 << 18)
        if not chunk:
            break
        got += len(chunk)
        if (until and until in tail + chunk) or (nbytes and got >= nbytes):
            break
        tail = chunk[-64:]
    return s


@pytest.fixture(scope="module")
def server(big_log):
    """One ``gcs view`` of the big log for the tests that need no limit of their own (churn runs first)."""
    srv = Server(big_log)
    yield srv
    srv.close()


def test_events_reconnect_churn_returns_to_baseline_rss(server):
    srv = server
    _events(srv).close()  # one full backlog, then the baseline
    time.sleep(0.5)
    base = peak = srv.rss_mb()
    n = 300
    for i in range(n):
        _events(srv, until=None, nbytes=64 * 1024).close()  # reads the start of the backlog, then goes
        if i % 10 == 0:
            peak = max(peak, srv.rss_mb())
            if peak - base > 500:  # bounded: a leaking server is stopped well before it hurts the machine
                n = i + 1
                break
    time.sleep(1.0)
    after = srv.rss_mb()
    print(f"RSS after {n} /events reconnects: baseline {base:.0f} MB, peak {peak:.0f} MB, after {after:.0f} MB")
    assert after - base < 50, (base, peak, after)
    assert "Traceback" not in srv.stderr(), srv.stderr()[-2000:]
    assert srv.get()[0] == 200


def test_more_sse_clients_than_the_cap_drop_the_oldest(server):
    srv = server
    streams: list[socket.socket] = []
    try:
        for _ in range(MAX_SUBSCRIBERS + 1):
            streams.append(_events(srv, until=b'"ui_hello"'))
        first = streams[0]
        first.settimeout(5)
        deadline = time.monotonic() + 5
        ended = False
        while time.monotonic() < deadline and not ended:
            ended = first.recv(1 << 16) == b""
        assert ended, "the oldest stream was not ended"
        newest, tail = streams[-1], b""
        while b'"ui_synced"' not in tail:  # the newest gets its whole backlog ...
            chunk = newest.recv(1 << 18)
            assert chunk, "the newest stream ended"
            tail = tail[-64:] + chunk
        newest.settimeout(0.3)  # ... and stays open
        with pytest.raises(TimeoutError):
            newest.recv(1)
    finally:
        for s in streams:
            s.close()


def test_half_open_connections_do_not_lock_out_requests(big_log):
    need = 1100 + 200
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < need:
        pytest.skip(f"this test opens {need} sockets; the hard fd limit is {hard}")
    resource.setrlimit(resource.RLIMIT_NOFILE, (max(soft, need), hard))
    srv = Server(big_log, nofile=1024)
    held: list[socket.socket] = []
    try:
        for _ in range(1100):
            try:
                s = srv.connect()
                s.setblocking(False)
                s.send(b"G")
                held.append(s)
            except OSError:
                pass  # refused or reset by the server's cap: the attacker just loses that one
        latencies: list[float] = []
        statuses: list[int] = []
        t_end = time.monotonic() + 4.5
        next_drip = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            status, dt = srv.get()
            statuses.append(status)
            latencies.append(dt)
            if time.monotonic() > next_drip:  # one more byte on every half-open connection
                for s in held:
                    try:
                        s.send(b"E")
                    except OSError:
                        pass
                next_drip += 2.0
            time.sleep(0.1)
        lat_ms = sorted(1000 * x for x in latencies)
        p95 = lat_ms[int(0.95 * (len(lat_ms) - 1))]
        print(
            f"authorised GET / under 1100 half-open connections: {len(lat_ms)} requests, "
            f"median {statistics.median(lat_ms):.1f} ms, p95 {p95:.1f} ms, max {lat_ms[-1]:.1f} ms"
        )
        assert statuses == [200] * len(statuses), statuses
        assert p95 < 100, lat_ms
        err = srv.stderr()
        assert "Traceback" not in err and len(err) < 4000, err[-2000:]
    finally:
        for s in held:
            s.close()
        srv.close()


def test_malformed_host_header_is_400_without_a_traceback(server):
    srv = server
    bad = ["::ffff:127.0.0.1", "127.0.0.1:x", "127.0.0.1:99999", "[::1", "a b", ""]
    for i in range(300):
        status, _ = srv.get(host=bad[i % len(bad)])
        assert status == 400, (bad[i % len(bad)], status)
    assert srv.get(host="[::1]:80")[0] == 200 and srv.get(host="localhost")[0] == 200
    assert srv.get(host="gcs.example.org")[0] == 403
    assert "Traceback" not in srv.stderr() and len(srv.stderr()) < 2000, srv.stderr()[-2000:]
