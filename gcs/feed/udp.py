"""Live feed: one JSON fix per UDP datagram, ``{"ue_id": "u7", "t": 1718000000.0, "lat": 39.98, "lon": 116.31}``.

Bound to loopback by default (``127.0.0.1:47800``): a ground station should not
accept positions from the whole network unless the operator says so in the
fleet file. A datagram may carry several newline-separated JSON objects. Bad
JSON, bad fields and oversized datagrams are counted, never fatal. ``t``
may be omitted, in which case the receive time (Unix seconds) is used.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator
from typing import Any

from ..errors import InputError
from .base import Fix, FixFeed

MAX_DATAGRAM = 65507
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


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, feed: UdpFeed) -> None:
        self.feed = feed

    def datagram_received(self, data: bytes, addr: Any) -> None:  # noqa: D401 - asyncio callback
        self.feed._on_datagram(data)


class UdpFeed(FixFeed):
    """Fixes from UDP datagrams on ``bind`` (default loopback). Use ``await feed.start()`` or iterate."""

    name = "udp"

    def __init__(self, bind: str = "127.0.0.1:47800") -> None:
        super().__init__()
        self.host, self.port = parse_bind(bind)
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
        self._transport = transport  # type: ignore[assignment]
        self.port = transport.get_extra_info("sockname")[1]

    def _on_datagram(self, data: bytes) -> None:
        if len(data) > MAX_DATAGRAM:
            self.counter.drop("oversized")
            return
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            self.counter.drop("not_utf8")
            return
        for line in text.splitlines():
            line = line.strip()
            if not line:
                continue
            try:
                obj = json.loads(line)
            except (json.JSONDecodeError, RecursionError):
                self.counter.drop("bad_json")
                continue
            if isinstance(obj, dict) and "t" not in obj:
                obj = {**obj, "t": time.time()}
            if self._queue.full():
                self.counter.drop("queue_full")
                continue
            fix = self.counter.admit(obj)  # counted as it arrives, even if nobody reads the feed yet
            if fix is not None:
                self._queue.put_nowait(fix)

    async def __aiter__(self) -> AsyncIterator[Fix]:  # type: ignore[override]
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
        return {"kind": self.name, "bind": f"{self.host}:{self.port}"}


_END = object()
