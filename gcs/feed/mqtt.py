"""Live feed: JSON fixes from an MQTT topic filter (``--feed mqtt:mqtt://broker:1883/ues/#``), through aiomqtt.

Each message's payload is what one UDP datagram carries: one JSON fix, or
several newline-separated ones. It goes through the same reading as the UDP
feed (:class:`~gcs.feed.jsonfix.JsonFixReader`): ``oversized`` (longer than
``feed.max_datagram_bytes``), ``not_utf8``, ``bad_json``, the field reasons,
``clock_skew`` (``t`` further than ``feed.max_clock_skew_s`` from this host's
clock on receipt), ``time_backwards``, ``implausible``, ``queue_full``; a fix
without ``t`` is stamped on receipt. Nothing a publisher sends is fatal.

The session is a clean one (MQTT 3.1.1, ``clean_session``): fixes sent while the
service was away are not kept for it (they would be older than the clock-skew
bound when they came). The subscription's QoS (``feed.qos``, 0 by default) is what
the broker guarantees while connected; a fix resent under QoS 1 is dropped as
``duplicate_time``.

When the broker goes away the feed reconnects, with delays doubling from 0.2 s up
to ``feed.reconnect_max_s`` (jittered), forever; each loss and each reconnect is
one stderr line, and :attr:`MqttFeed.reconnects` counts them. Only what the
operator must fix is fatal, and it is found when the feed opens, before any
vehicle is touched (:func:`preflight`): the broker refusing the login, a TLS
certificate that does not verify. A broker that is down at that moment is a
warning; the feed keeps trying.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import secrets
import ssl
import threading
import time
from collections.abc import AsyncIterator, Callable
from typing import TYPE_CHECKING, Any

from ..errors import InputError
from .base import Fix, FixFeed
from .broker import Backoff, BrokerUrl, parse_url, password_of, tls_context, warn, warn_if_clear, where_arg
from .jsonfix import MAX_CLOCK_SKEW_S, MAX_DATAGRAM, JsonFixReader
from .registry import FeedKind, FeedRequest, register

if TYPE_CHECKING:
    import aiomqtt

SCHEMES = {"mqtt": (False, 1883), "mqtts": (True, 8883)}
# paho logs socket errors of its own ("failed to receive on socket"); the feed reports each loss in one line
_QUIET = logging.getLogger("gcs.feed.mqtt.client")
_QUIET.addHandler(logging.NullHandler())
_QUIET.propagate = False
QUEUE_MAX = 100_000
_LOGIN_REFUSED = {4, 5, 134, 135}  # MQTT 3.1.1 CONNACK 4/5, as paho reports them (MQTT 5 codes 0x86/0x87)


def _aiomqtt() -> Any:
    """The aiomqtt module, or one line saying how to install it (it is in the ``brokers`` extra)."""
    try:
        import aiomqtt
    except ImportError:
        raise InputError("feed kind mqtt needs the aiomqtt package: pip install 'uavbs-gcs[brokers]'") from None
    return aiomqtt


def check_topic(topic: str, where: str) -> str:
    """An MQTT topic filter: ``+`` only as a whole level, ``#`` only as the whole last level; one-line errors."""
    if not topic or len(topic.encode()) > 65535 or "\x00" in topic:
        raise InputError(f"{where}: {topic[:60]!r} is not an MQTT topic filter")
    levels = topic.split("/")
    for i, level in enumerate(levels):
        if ("+" in level and level != "+") or ("#" in level and (level != "#" or i != len(levels) - 1)):
            raise InputError(
                f"{where}: topic filter {topic[:80]!r}: '+' must be a whole level and '#' the whole last level"
            )
    return topic


class MqttFeed(FixFeed):
    """Fixes from the MQTT messages on ``url.path`` (a topic filter). Use ``await feed.start()`` or iterate.

    ``clock`` is the wall clock fixes are checked against (Unix seconds; a test may pass its own).
    Messages are read and counted as they arrive, even while nobody iterates (as the UDP feed's datagrams).
    """

    name = "mqtt"
    admits_on_arrival = True

    def __init__(
        self,
        url: BrokerUrl,
        *,
        qos: int = 0,
        tls: ssl.SSLContext | None = None,
        username: str | None = None,
        password: str | None = None,
        client_id: str | None = None,
        max_datagram_bytes: int = MAX_DATAGRAM,
        max_clock_skew_s: float = MAX_CLOCK_SKEW_S,
        clock: Callable[[], float] = time.time,
        max_ue_speed_m_s: float = math.inf,
        max_ahead_s: float = math.inf,
        timeout_s: float = 10.0,
        reconnect_first_s: float = 0.2,
        reconnect_max_s: float = 30.0,
    ) -> None:
        super().__init__()
        self.reader = JsonFixReader(self.counter, max_bytes=max_datagram_bytes, max_clock_skew_s=max_clock_skew_s)
        self.max_clock_skew_s: float | None = self.reader.max_clock_skew_s
        self.counter.max_speed_m_s, self.counter.max_ahead_s = float(max_ue_speed_m_s), float(max_ahead_s)
        self.url, self.topic = url, check_topic(url.path, "feed.path")
        if qos not in (0, 1, 2):
            raise InputError(f"feed.qos: must be 0, 1 or 2, got {qos!r}")
        self.qos, self.tls = qos, tls
        self.username, self._password = username, password
        self.client_id = client_id or f"gcs-{secrets.token_hex(6)}"
        self.timeout_s = float(timeout_s)
        self.backoff = Backoff(reconnect_first_s, reconnect_max_s)
        self._clock = clock
        self._queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=QUEUE_MAX)
        self._task: asyncio.Task[None] | None = None
        self._closed = False
        self.connects = 0  # successful connections (subscribed)
        self.reconnects = 0  # of them, the ones after a loss
        self.connected = asyncio.Event()  # set while subscribed (tests wait on it)

    def client(self) -> aiomqtt.Client:
        """A new aiomqtt client for this feed (one per connection attempt: a failed one is not reused)."""
        mod = _aiomqtt()
        client: aiomqtt.Client = mod.Client(
            self.url.host,
            self.url.port,
            username=self.username,
            password=self._password,
            identifier=self.client_id,
            logger=_QUIET,
            clean_session=True,
            timeout=self.timeout_s,
            keepalive=max(5, int(2 * self.timeout_s)),  # a silent dead link is noticed within 1.5 keepalives
            tls_context=self.tls,
        )
        return client

    async def start(self) -> None:
        """Start the connection task (idempotent); it connects, subscribes and reconnects on its own."""
        if self._task is None and not self._closed:
            self._task = asyncio.create_task(self._run(), name="mqtt-feed")

    async def _run(self) -> None:
        mod = _aiomqtt()
        while not self._closed:
            problem = "the connection ended"
            try:
                async with self.client() as client:
                    await client.subscribe(self.topic, qos=self.qos, timeout=self.timeout_s)
                    if self.connects:
                        self.reconnects += 1
                        warn(f"mqtt: reconnected to {self.url.server} (reconnect {self.reconnects})")
                    self.connects += 1
                    self.connected.set()
                    self.backoff.reset()
                    async for message in client.messages:
                        self.on_payload(message.payload)
            except mod.MqttError as err:
                problem = describe_error(err)
            except Exception as err:  # a bug in a client library must not end the feed: report and reconnect
                problem = f"{type(err).__name__}: {err}"
            finally:
                self.connected.clear()
            if self._closed:
                return
            delay = self.backoff.next()
            warn(f"mqtt: {self.url.server}: {problem}; reconnecting in {delay:.1f} s")
            await asyncio.sleep(delay)

    def on_payload(self, payload: Any) -> None:
        """One message: validated and counted now (so counts are right even while nobody reads)."""
        if isinstance(payload, str):
            data = payload.encode("utf-8", "surrogatepass")
        elif isinstance(payload, (bytes, bytearray, memoryview)):
            data = bytes(payload)
        else:  # aiomqtt only hands out bytes for received messages; anything else is not a fix
            data = str(payload).encode()
        if self.reader.oversized(data):
            return
        for fix in self.reader.fixes(data, self._clock(), full=self._queue.full):
            self._queue.put_nowait(fix)

    async def _raw(self) -> AsyncIterator[Fix]:
        await self.start()
        while not self._closed:
            fix = await self._queue.get()
            if fix is _END:
                return
            yield fix

    async def _stop_task(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await asyncio.wait_for(task, self.timeout_s)

    def stop_reading(self) -> None:
        """Disconnect now (no more messages to parse); what is queued is still delivered until ``aclose``."""
        if self._task is not None:
            self._task.cancel()

    async def aclose(self) -> None:
        self._closed = True
        await self._stop_task()
        with contextlib.suppress(asyncio.QueueFull):
            self._queue.put_nowait(_END)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": self.name,
            "broker": self.url.display(),  # never the password
            "topic": self.topic,
            "qos": self.qos,
            "tls": self.tls is not None,
            "username": self.username,
            "client_id": self.client_id,
            "max_clock_skew_s": self.max_clock_skew_s,
            "max_datagram_bytes": self.reader.max_bytes,
            "max_ue_speed_m_s": self.counter.max_speed_m_s,
            "max_ahead_s": self.counter.max_ahead_s,
            "reconnects": self.reconnects,
        }


_END = object()


def describe_error(err: BaseException) -> str:
    """An aiomqtt/paho error as a short phrase (no traceback)."""
    rc = getattr(err, "rc", None)
    text = f"{rc} (code {getattr(rc, 'value', rc)})" if rc is not None else (str(err) or type(err).__name__)
    cause = err.__cause__
    return f"{text}: {describe_error(cause)}" if cause is not None and cause is not err else text


def _fatal(err: BaseException, feed: MqttFeed) -> str | None:
    """Why ``err`` is a mistake to fix before flying (a refused login, a failed TLS check); None if transient."""
    rc = getattr(err, "rc", None)
    code = getattr(rc, "value", rc)
    if isinstance(code, int) and code in _LOGIN_REFUSED:
        who = f"user {feed.username!r}" if feed.username else "an anonymous client"
        return f"the broker {feed.url.server} refused the login of {who} ({rc}): check feed.username and its password"
    text = str(err)
    if "CERTIFICATE_VERIFY_FAILED" in text or "certificate verify failed" in text:
        return f"the TLS certificate of {feed.url.server} does not verify ({text[:160]}): check feed.tls_ca_file"
    if "SSL" in text and feed.tls is not None:
        return f"TLS with {feed.url.server} failed ({text[:160]}): is it a TLS listener?"
    return None


def preflight(feed: MqttFeed) -> None:
    """Connect and subscribe once, now, in a thread of its own: one line for a refused login or a bad certificate.

    Run when the feed opens, before the service connects to a vehicle, so a wrong password is found at
    the start and not as an empty window mid-flight. A broker that does not answer is a warning only
    (it may come up later; the feed keeps trying).
    """
    mod = _aiomqtt()
    outcome: list[BaseException | None] = []

    async def probe() -> None:
        async with feed.client() as client:
            await client.subscribe(feed.topic, qos=feed.qos, timeout=feed.timeout_s)

    def run() -> None:
        try:
            asyncio.run(asyncio.wait_for(probe(), feed.timeout_s + 1.0))
            outcome.append(None)
        except (mod.MqttError, OSError, TimeoutError) as err:
            outcome.append(err)
        except Exception as err:  # reported, never a traceback
            outcome.append(err)

    th = threading.Thread(target=run, name="mqtt-preflight", daemon=True)
    th.start()
    th.join(feed.timeout_s + 3.0)
    err = outcome[0] if outcome else TimeoutError(f"no answer in {feed.timeout_s:g} s")
    if err is None:
        return
    fatal = _fatal(err, feed)
    if fatal is not None:
        raise InputError(f"feed: {fatal}")
    warn(f"mqtt: {feed.url.server} not reachable now ({describe_error(err)}); the feed will keep trying")


def _open_mqtt(req: FeedRequest) -> MqttFeed:
    cfg = req.fleet.feed
    where = where_arg(req)
    url = parse_url(req.require_arg("URL"), SCHEMES, where)
    check_topic(url.path, where)
    username, password = password_of(url, cfg, req.source)
    ctx = tls_context(url, cfg, req.source)
    warn_if_clear(url, ctx, "mqtt")
    feed = MqttFeed(
        url,
        qos=cfg.qos,
        tls=ctx,
        username=username,
        password=password,
        client_id=cfg.client_id or f"gcs-{req.fleet.name}-{secrets.token_hex(4)}",
        max_datagram_bytes=cfg.max_datagram_bytes,
        max_clock_skew_s=cfg.max_clock_skew_s,
        max_ue_speed_m_s=req.fleet.prediction.max_ue_speed_m_s,
        max_ahead_s=cfg.max_ahead_s,
        timeout_s=cfg.broker_timeout_s,
        reconnect_max_s=cfg.reconnect_max_s,
    )
    preflight(feed)
    return feed


register(
    FeedKind(
        "mqtt",
        "mqtt:URL",
        "JSON fixes from an MQTT topic filter, URL mqtt[s]://[USER@]HOST[:PORT]/TOPIC",
        _open_mqtt,
        needs_arg=True,
    )
)
