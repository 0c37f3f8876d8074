"""Real brokers for the broker-feed tests (mosquitto, nats-server as subprocesses on free loopback ports), and payloads.

Each broker is started from a temporary config, waited for until it accepts a
connection, and stopped (or SIGKILLed, to test reconnects) by its own PID. A
broker binary that is not installed skips its tests with the reason; .ci/run
installs both, so in CI they run.
"""

from __future__ import annotations

import getpass
import json
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from gcs.fly.demo import CENTER


def free_tcp_port() -> int:
    """A loopback TCP port free right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _binary(name: str) -> str:
    found = shutil.which(name) or next(
        (p for p in (f"/usr/sbin/{name}", f"/usr/bin/{name}") if os.path.exists(p)), None
    )
    if found is None:
        pytest.skip(f"{name} is not installed (apt-get install {name}; .ci/run installs it)")
    return found


class Broker:
    """One broker process: ``start()``, ``kill()`` (SIGKILL by PID), ``start()`` again on the same port."""

    def __init__(self, argv: list[str], port: int, log: Path) -> None:
        self.argv, self.port, self.log = argv, port, log
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 10.0) -> None:
        assert self.proc is None
        with open(self.log, "ab") as out:
            self.proc = subprocess.Popen(self.argv, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"{self.argv[0]} exited {self.proc.returncode}: {self.log.read_text()[-2000:]}")
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.5).close()
                return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError(f"{self.argv[0]} not listening on {self.port} after {timeout_s} s")

    def kill(self) -> None:
        """SIGKILL, as a crash or a pulled power cord: no goodbye to the clients."""
        if self.proc is not None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
            self.proc = None

    def stop(self) -> None:
        if self.proc is not None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
            self.proc = None


def _mosquitto(tmp_path: Path, users: dict[str, str] | None = None) -> Broker:
    exe = _binary("mosquitto")
    port = free_tcp_port()
    # as root, mosquitto drops to user "mosquitto", who cannot read a private temp dir: stay who we are
    lines = [f"user {getpass.getuser()}", f"listener {port} 127.0.0.1", "persistence false"]
    if users:
        pw = tmp_path / "mosquitto.passwd"
        pw.write_text("")
        for user, password in users.items():
            subprocess.run([_binary("mosquitto_passwd"), "-b", str(pw), user, password], check=True)
        lines += ["allow_anonymous false", f"password_file {pw}"]
    else:
        lines.append("allow_anonymous true")
    conf = tmp_path / "mosquitto.conf"
    conf.write_text("\n".join(lines) + "\n")
    return Broker([exe, "-c", str(conf)], port, tmp_path / "mosquitto.log")


@pytest.fixture
def mosquitto(tmp_path: Path) -> Iterator[Broker]:
    """An anonymous mosquitto on a free loopback port."""
    b = _mosquitto(tmp_path)
    b.start()
    try:
        yield b
    finally:
        b.stop()


@pytest.fixture
def mosquitto_auth(tmp_path: Path) -> Iterator[Broker]:
    """A mosquitto that lets only user ``bob`` (password ``s3cret``) in."""
    b = _mosquitto(tmp_path, users={"bob": "s3cret"})
    b.start()
    try:
        yield b
    finally:
        b.stop()


@pytest.fixture
def nats_server(tmp_path: Path) -> Iterator[Broker]:
    """nats-server with JetStream (file store in tmp_path, kept across a kill and restart) on a free port."""
    exe = _binary("nats-server")
    port = free_tcp_port()
    store = tmp_path / "js"
    store.mkdir()
    b = Broker([exe, "-js", "-a", "127.0.0.1", "-p", str(port), "-sd", str(store)], port, tmp_path / "nats.log")
    b.start()
    try:
        yield b
    finally:
        b.stop()


# -- the payloads every live feed must read alike ---------------------------------------------------------
def fix(ue: str, t: float | None, lat: float = CENTER[0], lon: float = CENTER[1]) -> dict[str, object]:
    d: dict[str, object] = {"ue_id": ue, "lat": lat, "lon": lon}
    if t is not None:
        d["t"] = t
    return d


def payloads(now: float) -> tuple[list[bytes], list[tuple[str, float, float]], dict[str, int]]:
    """Normal and hostile payloads: (payloads, the fixes to come out as (ue_id, lat, lon), the drops by reason)."""
    enc = lambda o: json.dumps(o).encode()  # noqa: E731
    good = [
        enc(fix("u1", now, 39.9801, 116.3101)),
        enc(fix("u2", now, 39.9802, 116.3102)) + b"\n" + enc(fix("u3", now, 39.9803, 116.3103)),  # two lines
        enc(fix("u4", None, 39.9804, 116.3104)),  # no t: stamped on receipt
    ]
    hostile = [
        b"{not json",  # bad_json
        b"\xff\xfe\x00",  # not_utf8
        enc({"ue_id": "x1", "t": "soon", "lat": 39.98, "lon": 116.31}),  # not_number
        enc({"ue_id": "x2", "t": now, "lat": True, "lon": 116.31}),  # not_number (a bool is no number)
        enc({"ue_id": ["x3"], "t": now, "lat": 39.98, "lon": 116.31}),  # bad_id
        enc({"ue_id": "x4", "t": now, "lat": float("nan"), "lon": 116.31}),  # NaN: non_finite
        b'{"ue_id": "x5", "t": 1, "lat": ' + b"9" * 5000 + b', "lon": 116.31}',  # 5000 digits: non_finite
        enc({"ue_id": "x6", "t": now, "lat": 95.0, "lon": 116.31}),  # lat_range
        enc([1, 2]),  # not_object
        enc({"ue_id": "x7", "t": now}),  # missing_field
        enc(fix("x8", now)) + b" " * 9000,  # oversized (8 KiB by default)
        enc(fix("x9", now + 1e9)),  # clock_skew: stamped 30 years ahead
        enc(fix("x10", 0.0)),  # clock_skew: 1970
    ]
    want = [("u1", 39.9801, 116.3101), ("u2", 39.9802, 116.3102), ("u3", 39.9803, 116.3103), ("u4", 39.9804, 116.3104)]
    drops = {
        "bad_json": 1,
        "not_utf8": 1,
        "not_number": 2,
        "bad_id": 1,
        "non_finite": 2,
        "lat_range": 1,
        "not_object": 1,
        "missing_field": 1,
        "oversized": 1,
        "clock_skew": 2,
    }
    # interleaved, so a hostile payload between good ones must not cost the next good one
    mixed = [hostile[0], good[0], *hostile[1:7], good[1], *hostile[7:], good[2]]
    return mixed, want, drops


def udp_reference(data: list[bytes]) -> dict[str, int]:
    """What the UDP feed counts for the same payloads (one datagram each): the names the broker feeds must use."""
    from gcs.feed import UdpFeed

    feed = UdpFeed("127.0.0.1:0")
    for d in data:
        feed._on_datagram(d)
    return dict(feed.counter.dropped)


def self_signed(tmp_path: Path) -> tuple[Path, Path]:
    """A certificate for 127.0.0.1 and its key (openssl; the test skips without it): (cert, key), world-readable."""
    exe = _binary("openssl")
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        [exe, "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=127.0.0.1"]
        + ["-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(cert)],
        check=True,
        capture_output=True,
    )
    cert.chmod(0o644)
    key.chmod(0o644)
    return cert, key


def mosquitto_tls(tmp_path: Path) -> Broker:
    """A mosquitto whose only listener is TLS, with a self-signed certificate for 127.0.0.1."""
    cert, key = self_signed(tmp_path)
    b = _mosquitto(tmp_path)
    conf = tmp_path / "mosquitto.conf"
    conf.write_text(conf.read_text() + f"certfile {cert}\nkeyfile {key}\n")
    return b
