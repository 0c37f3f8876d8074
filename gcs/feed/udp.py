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
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from ..errors import InputError
from .base import BadFix, Fix, FixFeed, parse_fix
from .registry import FeedKind, FeedRequest, register

MAX_DATAGRAM = 8192
MAX_CLOCK_SKEW_S = 10.0
QUEUE_MAX = 100_000
_MAX_INT_DIGITS = 64  # longer integers are read as floats (huge ones as inf): no int-parsing limit to trip on


def _bounded_int(text: str) -> int | float:
    return int(text) if len(text) <= _MAX_INT_DIGITS else float(text)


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


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, feed: UdpFeed) -> None:
        self.feed = feed

    def datagram_received(self, data: bytes, addr: Any) -> None:  # noqa: D401 - asyncio callback
        self.feed._on_datagram(data)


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
    ) -> None:
        super().__init__()
        if not max_clock_skew_s > 0 or math.isnan(max_clock_skew_s):
            raise InputError(f"feed.max_clock_skew_s: must be positive, got {max_clock_skew_s}")
        self.host, self.port = parse_bind(bind)
        self.max_datagram_bytes = int(max_datagram_bytes)
        self.max_clock_skew_s: float | None = float(max_clock_skew_s)
        # Forget a UE silent for twice the skew: any fix of it that can still pass the skew check is later
        # than the one forgotten, so no fix going back in time slips through (see DropCounter.forget_s).
        self.counter.forget_s = 2.0 * self.max_clock_skew_s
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

    def _on_datagram(self, data: bytes) -> None:
        if len(data) > self.max_datagram_bytes:
            self.counter.drop("oversized")
            return
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            self.counter.drop("not_utf8")
            return
        now = self._clock()
        for line in text.splitlines():
            line = line.strip()
            if line:
                self._on_line(line, now)

    def _on_line(self, line: str, now: float) -> None:
        try:
            obj = json.loads(line, parse_int=_bounded_int)
        except (ValueError, RecursionError):  # JSONDecodeError is a ValueError
            self.counter.drop("bad_json")
            return
        if isinstance(obj, dict) and "t" not in obj:
            obj = {**obj, "t": now}
        if self._queue.full():
            self.counter.drop("queue_full")
            return
        try:
            fix = parse_fix(obj)
        except BadFix as err:
            self.counter.drop(err.reason)
            return
        assert self.max_clock_skew_s is not None
        if abs(fix.t - now) > self.max_clock_skew_s:  # before admit: a poisoned t must not become the UE's last
            self.counter.drop("clock_skew")
            return
        admitted = self.counter.admit(fix)  # counted as it arrives, even if nobody reads the feed yet
        if admitted is not None:
            self._queue.put_nowait(admitted)

    async def _raw(self) -> AsyncIterator[Fix]:
        await self.start()
        while not self._closed:
            fix = await self._queue.get()
            if fix is _END:
                return
            yield fix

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
        }


_END = object()


def _open_udp(req: FeedRequest) -> UdpFeed:
    cfg = req.fleet.feed
    return UdpFeed(
        req.arg or cfg.bind, max_datagram_bytes=cfg.max_datagram_bytes, max_clock_skew_s=cfg.max_clock_skew_s
    )


register(FeedKind("udp", "udp[:HOST:PORT]", "JSON fixes, one per datagram (default: the fleet's feed.bind)", _open_udp))
