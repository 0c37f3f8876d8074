"""Live feed: one JSON fix per UDP datagram, ``{"ue_id": "u7", "t": 1718000000.0, "lat": 39.98, "lon": 116.31}``.

Bound to loopback by default (``127.0.0.1:47800``): a ground station should not
accept positions from the whole network unless the operator says so in the
fleet file. A datagram may carry several newline-separated JSON objects. ``t``
is Unix time; it may be omitted, in which case the receive time is used.

Nothing a sender can put in a datagram is fatal, and everything dropped is
counted under a reason (:class:`~gcs.feed.base.DropCounter`):

* ``oversized`` -- longer than ``max_datagram_bytes`` (8 KiB by default; a fix
  is under 100 bytes): dropped unread, whatever the address family;
* ``not_utf8``, ``bad_json`` -- not text, or not JSON;
* ``clock_skew`` -- ``t`` further than ``max_clock_skew_s`` from this host's
  wall clock. A live feed's time *is* wall time, so a fix stamped an hour
  ahead (or at 0, 1970) is a broken or hostile sender; accepting it would jump
  the controller's decision time ahead or anchor it decades back;
* the field reasons of :func:`~gcs.feed.base.parse_fix` (``bad_id``,
  ``not_number``, ``non_finite``, ...), ``time_backwards``, ``queue_full``.

Integers in the JSON are read with a length bound: a 5000-digit number is a
float (infinite, so ``non_finite``), never a Python int conversion error.

What the feed trusts, and how to narrow it (docs/ops.md, "The UE feed"):

* ``implausible`` -- the plausibility gate: a fix further from the UE's previous one than
  ``prediction.max_ue_speed_m_s`` allows, or stamped more than ``feed.max_ahead_s`` further ahead
  of the receive clock than the previous one was, is dropped; one spoofed fix can neither teleport a
  UE nor freeze it (its true fixes dropped as ``time_backwards``);
* ``source_not_allowed`` -- ``feed.allow_from``: only datagrams from these addresses or networks;
* ``unsigned``, ``unknown_producer``, ``bad_mac``, ``replayed`` -- ``feed.key_file``: every datagram
  signed by a known producer (:func:`sign`), its counter higher than that producer's last one.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import ipaddress
import math
import re
import sys
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from ..errors import InputError
from .base import Fix, FixFeed
from .jsonfix import MAX_CLOCK_SKEW_S, MAX_DATAGRAM, JsonFixReader
from .registry import FeedKind, FeedRequest, register

__all__ = ["MAX_CLOCK_SKEW_S", "MAX_DATAGRAM", "UdpFeed", "is_loopback", "load_keys", "parse_bind", "sign"]

QUEUE_MAX = 100_000


def parse_bind(bind: str) -> tuple[str, int]:
    """``"HOST:PORT"`` -> (host, port); an :class:`InputError` naming the problem otherwise."""
    host, sep, port = bind.rpartition(":")
    if not sep or not host:
        raise InputError(f"feed.bind: expected HOST:PORT, got {bind!r}")
    try:
        p = int(port)
    except ValueError:
        raise InputError(f"feed.bind: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise InputError(f"feed.bind: port {p} out of range 0..65535")
    return host.strip("[]"), p


def is_loopback(host: str) -> bool:
    """``localhost`` or a loopback address; a host name is not (it may resolve anywhere)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


# -- signed datagrams ----------------------------------------------------------------------------------
MAGIC = b"gcs1"
_PRODUCER = re.compile(r"[A-Za-z0-9._-]{1,64}")
_HEX_KEY = re.compile(r"(?:[0-9a-fA-F]{2}){16,}")
_HEAD_MAX = 200  # "gcs1 PRODUCER COUNTER MAC" is under 160 bytes


def sign(producer: str, key: bytes, counter: int, body: bytes) -> bytes:
    """A signed datagram: ``gcs1 PRODUCER COUNTER MAC`` on the first line, then ``body`` (JSON fixes).

    ``MAC`` is the hex HMAC-SHA256 under the producer's key of the first line without the MAC plus a newline
    plus ``body``. ``counter`` must go up with every datagram of that producer, across its restarts too
    (Unix time in microseconds does).
    """
    signed = b"%s %s %d\n" % (MAGIC, producer.encode(), counter) + body
    mac = hmac.new(key, signed, hashlib.sha256).hexdigest().encode()
    return b"%s %s %d %s\n" % (MAGIC, producer.encode(), counter, mac) + body


def load_keys(path: str) -> dict[str, bytes]:
    """A key file: ``PRODUCER KEY`` per line (KEY: 32+ hex digits), ``#`` comments; one-line errors."""
    from ..textio import read_text

    keys: dict[str, bytes] = {}
    for n, raw in enumerate(read_text(path, what="feed.key_file", limit=1 << 20).splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise InputError(f"{path}: line {n}: expected PRODUCER KEY, got {len(parts)} field(s)")
        name, key = parts
        if not _PRODUCER.fullmatch(name):
            raise InputError(f"{path}: line {n}: producer {name[:40]!r}: use 1-64 of A-Z a-z 0-9 . _ -")
        if not _HEX_KEY.fullmatch(key):
            raise InputError(f"{path}: line {n}: {name}: the key must be 32 or more hex digits (16+ bytes)")
        if name in keys:
            raise InputError(f"{path}: line {n}: producer {name} listed twice")
        keys[name] = bytes.fromhex(key)
    if not keys:
        raise InputError(f"{path}: no PRODUCER KEY line")
    return keys


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, feed: UdpFeed) -> None:
        self.feed = feed

    def datagram_received(self, data: bytes, addr: Any) -> None:  # noqa: D401 - asyncio callback
        self.feed._on_datagram(data, addr)


class UdpFeed(FixFeed):
    """Fixes from UDP datagrams on ``bind`` (default loopback). Use ``await feed.start()`` or iterate.

    ``clock`` is the wall clock fixes are checked against (Unix seconds; a test may pass its own).
    """

    name = "udp"
    admits_on_arrival = True  # counted in _on_datagram, so a datagram counts even before anyone reads

    def __init__(
        self,
        bind: str = "127.0.0.1:47800",
        *,
        max_datagram_bytes: int = MAX_DATAGRAM,
        max_clock_skew_s: float = MAX_CLOCK_SKEW_S,
        clock: Callable[[], float] = time.time,
        max_ue_speed_m_s: float = math.inf,
        max_ahead_s: float = math.inf,
        keys: dict[str, bytes] | None = None,
        allow_from: list[str] | None = None,
    ) -> None:
        super().__init__()
        # the one reading of JSON fixes every live feed shares (it also sets counter.forget_s from the skew)
        self.reader = JsonFixReader(self.counter, max_bytes=max_datagram_bytes, max_clock_skew_s=max_clock_skew_s)
        self.host, self.port = parse_bind(bind)
        self.max_datagram_bytes = self.reader.max_bytes
        self.max_clock_skew_s: float | None = self.reader.max_clock_skew_s
        self.counter.max_speed_m_s, self.counter.max_ahead_s = float(max_ue_speed_m_s), float(max_ahead_s)
        self.keys = keys or {}
        self._counters: dict[str, int] = {}  # producer -> its last accepted counter
        self.allow_from = [ipaddress.ip_network(a, strict=False) for a in allow_from or []]
        self._clock = clock
        self._queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=QUEUE_MAX)
        self._transport: asyncio.DatagramTransport | None = None
        self._closed = False

    async def start(self) -> None:
        """Bind the socket (idempotent); ``port`` holds the bound port afterwards (0 picks a free one)."""
        if self._transport is not None:
            return
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=(self.host, self.port)
            )
        except OSError as err:
            raise InputError(f"feed.bind: cannot listen on {self.host}:{self.port}: {err.strerror or err}") from None
        self._transport = transport
        self.port = transport.get_extra_info("sockname")[1]

    def _allowed(self, addr: Any) -> bool:
        if not self.allow_from:
            return True
        try:
            ip = ipaddress.ip_address(addr[0])
        except (TypeError, ValueError, IndexError):
            return False
        if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped
        return any(ip in net for net in self.allow_from)

    def _verified(self, data: bytes) -> bytes | None:
        """The body of a datagram signed by a known producer with a fresh counter; None after counting why not."""
        head, nl, body = data.partition(b"\n")
        parts = head.split(b" ") if nl and len(head) <= _HEAD_MAX else []
        if len(parts) != 4 or parts[0] != MAGIC or not parts[2].isdigit() or len(parts[2]) > 20:
            self.counter.drop("unsigned")
            return None
        producer, counter = parts[1].decode("ascii", "replace"), int(parts[2])
        key = self.keys.get(producer)
        if key is None:
            self.counter.drop("unknown_producer")
            return None
        want = sign(producer, key, counter, body).partition(b"\n")[0].rsplit(b" ", 1)[1]
        if not hmac.compare_digest(want, parts[3]):
            self.counter.drop("bad_mac")
            return None
        if counter <= self._counters.get(producer, -1):
            self.counter.drop("replayed")
            return None
        self._counters[producer] = counter
        return body

    def _on_datagram(self, data: bytes, addr: Any = None) -> None:
        if self.reader.oversized(data):
            return
        if addr is not None and not self._allowed(addr):
            self.counter.drop("source_not_allowed")
            return
        if self.keys:
            body = self._verified(data)
            if body is None:
                return
            data = body
        # counted as it arrives, even if nobody reads yet
        for fix in self.reader.fixes(data, self._clock(), full=self._queue.full):
            self._queue.put_nowait(fix)

    async def _raw(self) -> AsyncIterator[Fix]:
        await self.start()
        while not self._closed:
            fix = await self._queue.get()
            if fix is _END:
                return
            yield fix

    def stop_reading(self) -> None:
        """Close the socket now (no more datagrams to parse); the queue is still delivered until ``aclose``."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    async def aclose(self) -> None:
        self._closed = True
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        try:
            self._queue.put_nowait(_END)
        except asyncio.QueueFull:
            pass

    def describe(self) -> dict[str, Any]:
        return {
            "kind": self.name,
            "bind": f"{self.host}:{self.port}",
            "max_clock_skew_s": self.max_clock_skew_s,
            "max_datagram_bytes": self.max_datagram_bytes,
            "max_ue_speed_m_s": self.counter.max_speed_m_s,
            "max_ahead_s": self.counter.max_ahead_s,
            "signed": sorted(self.keys),
            "allow_from": [str(n) for n in self.allow_from],
        }


_END = object()


def _open_udp(req: FeedRequest) -> UdpFeed:
    cfg = req.fleet.feed
    feed = UdpFeed(
        req.arg or cfg.bind,
        max_datagram_bytes=cfg.max_datagram_bytes,
        max_clock_skew_s=cfg.max_clock_skew_s,
        max_ue_speed_m_s=req.fleet.prediction.max_ue_speed_m_s,
        max_ahead_s=cfg.max_ahead_s,
        keys=load_keys(cfg.key_file) if cfg.key_file else None,
        allow_from=cfg.allow_from,
    )
    if not feed.keys and not is_loopback(feed.host):
        print(
            f"warning: the UE feed listens on {feed.host}:{feed.port} without feed.key_file: anyone who can reach"
            " it can move the UEs the fleet serves (docs/ops.md, 'The UE feed')",
            file=sys.stderr,
            flush=True,
        )
    return feed


register(FeedKind("udp", "udp[:HOST:PORT]", "JSON fixes, one per datagram (default: the fleet's feed.bind)", _open_udp))
