"""Live feed: JSON fixes from a NATS JetStream subject (``--feed nats:nats://host:4222/ues.>``), through nats-py.

The feed reads through a *durable* pull consumer (``feed.durable``, default
``gcs-<fleet name>``) on the stream that holds the subject (``feed.stream``, or
found by the subject). JetStream keeps the consumer's place, so a service that
stops and starts again resumes at the first message it had not acknowledged:
nothing published meanwhile is lost, and nothing it had taken comes twice (a
message redelivered all the same -- an ack lost with the connection -- is
recognised by its stream sequence and skipped).

Each message is what one UDP datagram carries (one or more newline-separated
JSON fixes) and goes through the same reading as the UDP feed
(:class:`~gcs.feed.jsonfix.JsonFixReader`), with one difference: a message's
*receive time* is the time JetStream stored it, not the time this process
fetched it. A fix that sat in the stream for ten minutes while the service was
down is as fresh as it was when it was published, so ``clock_skew`` and the
plausibility gate judge it against its publication, not against now. (A stored
time further than ``max_clock_skew_s`` ahead of this host's clock is itself
``clock_skew``: the server's clock is wrong.) Every message is acknowledged once
it is read, fixes and drops alike.

The backlog. On start, the messages older than tau (``sample_window_s``)
before the newest one on the subject cannot enter any window the service will
plan on; a service that was away for a day must not spend minutes parsing them.
If the consumer's next message is older than that, the consumer is re-created
to start at that time (JetStream skips the old ones itself, none is read), and
the skipped messages are counted as ``stale_backlog``. The cut keeps a margin of
twice the clock-skew bound, so no fix whose own ``t`` is within tau of the
newest one is cut.

Reconnects are nats-py's own, with a bounded wait between attempts (at most
2 s, or ``feed.reconnect_max_s`` if less) and no limit on their number; each
loss and each reconnect is one stderr line, counted in
:attr:`NatsFeed.reconnects`. A first connection that fails is retried with a
capped, jittered backoff. What must be fixed by the operator (a refused login,
no stream for the subject) is one line when the feed opens (:func:`preflight`).
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import math
import re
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
    from nats.aio.client import Client as NatsClient
    from nats.aio.msg import Msg
    from nats.js import JetStreamContext

SCHEMES = {"nats": (False, 4222), "tls": (True, 4222)}
BATCH = 256  # messages per fetch: one round trip per batch, and at most one batch read ahead of the loop
FETCH_WAIT_S = 1.0  # a fetch waits this long for messages (then asks again): bounds how late a stop is seen
_TOKEN = re.compile(r"[^\s.*>]+")


def _nats() -> Any:
    """The nats package, or one line saying how to install it (it is in the ``brokers`` extra)."""
    try:
        import nats
        import nats.errors
        import nats.js.api
        import nats.js.errors
    except ImportError:
        raise InputError("feed kind nats needs the nats-py package: pip install 'uavbs-gcs[brokers]'") from None
    return nats


def check_subject(subject: str, where: str) -> str:
    """A NATS subject filter: dot-separated tokens, ``*`` a whole token, ``>`` the whole last one."""
    tokens = subject.split(".")
    for i, tok in enumerate(tokens):
        if tok == "*" or (tok == ">" and i == len(tokens) - 1) or _TOKEN.fullmatch(tok):
            continue
        raise InputError(
            f"{where}: subject {subject[:80]!r}: tokens are separated by '.', '*' is a whole token,"
            " '>' the whole last one, and there is no white space"
        )
    return subject


def default_durable(fleet_name: str) -> str:
    """``gcs-<fleet name>`` with what a consumer name may not hold (``.``) replaced."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", f"gcs-{fleet_name}")[:64]


class NatsFeed(FixFeed):
    """Fixes from a durable JetStream pull consumer on ``url.path``; resumes where the durable name left off.

    ``window_s``: tau; on start, messages older than that before the newest one are skipped unread.
    ``clock`` is the wall clock the servers' stored times are checked against (a test may pass its own).
    """

    name = "nats"
    admits_on_arrival = True  # validated in _raw, against the message's stored time

    def __init__(
        self,
        url: BrokerUrl,
        *,
        durable: str,
        window_s: float,
        stream: str | None = None,
        tls: Any = None,
        username: str | None = None,
        password: str | None = None,
        max_datagram_bytes: int = MAX_DATAGRAM,
        max_clock_skew_s: float = MAX_CLOCK_SKEW_S,
        clock: Callable[[], float] = time.time,
        max_ue_speed_m_s: float = math.inf,
        max_ahead_s: float = math.inf,
        timeout_s: float = 10.0,
        reconnect_max_s: float = 30.0,
        batch: int = BATCH,
    ) -> None:
        super().__init__()
        self.reader = JsonFixReader(self.counter, max_bytes=max_datagram_bytes, max_clock_skew_s=max_clock_skew_s)
        self.max_clock_skew_s: float | None = self.reader.max_clock_skew_s
        self.counter.max_speed_m_s, self.counter.max_ahead_s = float(max_ue_speed_m_s), float(max_ahead_s)
        self.url, self.subject = url, check_subject(url.path, "feed.path")
        self.durable, self.stream, self.window_s = durable, stream, float(window_s)
        self.tls, self.username, self._password = tls, username, password
        self.timeout_s, self.batch = float(timeout_s), int(batch)
        self.reconnect_wait_s = min(2.0, float(reconnect_max_s))
        self.backoff = Backoff(0.2, reconnect_max_s)
        self._clock = clock
        self._nc: NatsClient | None = None
        self._sub: JetStreamContext.PullSubscription | None = None
        self._stream_name: str | None = None  # the stream bound to
        self._checked = 0.0  # monotonic time the consumer was last known to exist
        self.check_every_s = 5.0  # an idle feed asks this often whether its consumer still exists
        self._in_hand: Msg | None = None  # the message whose fixes the loop is taking (acked after them)
        self._last_seq = 0  # stream sequence of the last message read: a redelivery of it or earlier is skipped
        self._stopped = False  # stop_reading: no more fetches
        self._closed = False
        self.reconnects = 0
        self.redelivered = 0  # messages skipped because they had been read already
        self.stale_skipped = 0  # messages skipped unread at start (also counted as stale_backlog)
        self.connected = asyncio.Event()  # set once the consumer is bound (tests wait on it)

    # -- connection ---------------------------------------------------------------------------------------
    def server(self) -> str:
        return f"{'tls' if self.tls is not None else 'nats'}://{self.url.server}"

    async def connect(self, *, allow_reconnect: bool = True) -> NatsClient:
        """A connected nats-py client, callbacks set: no traceback on stderr, one line per loss and reconnect."""
        nats = _nats()

        async def on_error(err: Exception) -> None:
            # a probe's errors are its outcome (one line), and a loss is reported by on_disconnect
            if allow_reconnect and not isinstance(err, (nats.errors.UnexpectedEOF, ConnectionError)):
                warn(f"nats: {self.url.server}: {type(err).__name__}: {err}")

        async def on_disconnect() -> None:
            if allow_reconnect and not self._closed:  # not a probe, nor our own close
                warn(f"nats: lost {self.url.server}; reconnecting every {self.reconnect_wait_s:g} s")

        async def on_reconnect() -> None:
            self.reconnects += 1
            warn(f"nats: reconnected to {self.url.server} (reconnect {self.reconnects})")

        client: NatsClient = await nats.connect(
            servers=[self.server()],
            name=f"gcs feed {self.durable}",
            user=self.username,
            password=self._password,
            tls=self.tls,
            connect_timeout=self.timeout_s,
            allow_reconnect=allow_reconnect,
            max_reconnect_attempts=-1 if allow_reconnect else 0,
            reconnect_time_wait=self.reconnect_wait_s,
            ping_interval=max(2.0, self.timeout_s),  # a silent dead link is noticed within 2 pings
            max_outstanding_pings=2,
            error_cb=on_error,
            disconnected_cb=on_disconnect,
            reconnected_cb=on_reconnect,
        )
        return client

    async def stream_name(self, js: JetStreamContext) -> str:
        """``feed.stream``, or the stream whose subjects hold ours; nats.js.errors.NotFoundError if none."""
        if self.stream:
            await js.stream_info(self.stream)
            return self.stream
        name: str = await js.find_stream_name_by_subject(self.subject)
        return name

    async def _bind(self, client: NatsClient) -> None:
        """Find the stream, set up the durable consumer (skipping a stale backlog), and subscribe to it."""
        nats = _nats()
        api, errors = nats.js.api, nats.js.errors
        js = client.jetstream(timeout=self.timeout_s)
        stream = await self.stream_name(js)
        last_seq = (await js.stream_info(stream)).state.last_seq
        if last_seq < self._last_seq:  # the stream was made anew (a server that lost its store): new numbers
            self._last_seq = 0
        try:
            newest = await js.get_last_msg(stream, self.subject)
        except errors.NotFoundError:
            newest = None
        cutoff = None
        if newest is not None and newest.time is not None:
            cutoff = newest.time - dt.timedelta(seconds=self.window_s + 2.0 * self.reader.max_clock_skew_s)
        try:
            info = await js.consumer_info(stream, self.durable)
        except errors.NotFoundError:
            info = None
        if info is not None and info.config.filter_subject != self.subject:
            warn(
                f"nats: consumer {self.durable} followed {info.config.filter_subject!r}, not {self.subject!r}:"
                " made anew for the new subject"
            )
            await js.delete_consumer(stream, self.durable)
            info = None
        pending_before = None
        if info is not None and cutoff is not None and (info.num_pending or 0) + (info.num_ack_pending or 0) > 0:
            floor = info.ack_floor.stream_seq if info.ack_floor is not None else 0
            try:
                nxt = await js.get_msg(stream, seq=floor + 1, subject=self.subject, next=True)
            except errors.NotFoundError:
                nxt = None
            if nxt is not None and nxt.time is not None and nxt.time < cutoff:
                pending_before = (info.num_pending or 0) + (info.num_ack_pending or 0)
                await js.delete_consumer(stream, self.durable)  # JetStream cannot move a consumer on: make it anew
                info = None
        if info is None:
            config = api.ConsumerConfig(
                durable_name=self.durable,
                filter_subject=self.subject,
                ack_policy=api.AckPolicy.EXPLICIT,
                deliver_policy=api.DeliverPolicy.BY_START_TIME if cutoff is not None else api.DeliverPolicy.ALL,
                opt_start_time=cutoff,
                ack_wait=max(30.0, 3.0 * self.timeout_s),
                max_ack_pending=max(1000, 4 * self.batch),
            )
            made = await js.add_consumer(stream, config)
            if pending_before is not None:
                skipped = max(0, pending_before - (made.num_pending or 0))
                self.stale_skipped += skipped
                if skipped:
                    self.counter.drop("stale_backlog", skipped)
                    warn(f"nats: {skipped} message(s) older than tau before the newest one skipped unread")
        if self._sub is not None:
            with contextlib.suppress(Exception):
                await self._sub.unsubscribe()
        self._sub = await js.pull_subscribe_bind(durable=self.durable, stream=stream)
        self._stream_name, self._checked = stream, time.monotonic()
        self.connected.set()

    async def _ensure(self) -> bool:
        """Connected and bound, retrying with backoff (forever) until then or a close; False if closed first."""
        nats = _nats()
        while not (self._closed or self._stopped):
            try:
                if self._nc is None or self._nc.is_closed:
                    self._nc = await self.connect()
                await self._bind(self._nc)
                self.backoff.reset()
                return True
            except nats.js.errors.NotFoundError:
                problem = (
                    f"stream {self.stream} not found" if self.stream else f"no stream holds {self.subject!r} (yet)"
                )
            except (nats.errors.Error, OSError, TimeoutError) as err:
                problem = describe_error(err)
            if self._closed or self._stopped:
                break
            delay = self.backoff.next()
            warn(f"nats: {self.url.server}: {problem}; trying again in {delay:.1f} s")
            await asyncio.sleep(delay)
        return False

    # -- messages -----------------------------------------------------------------------------------------
    def on_message(self, data: bytes, seq: int, stored_t: float) -> list[Fix]:
        """One message (stream sequence ``seq``, stored at Unix ``stored_t``): its admitted fixes, drops counted."""
        if seq <= self._last_seq:
            self.redelivered += 1
            return []
        self._last_seq = seq
        if self.reader.oversized(data):
            return []
        if stored_t > self._clock() + self.reader.max_clock_skew_s:  # the server's clock runs ahead of ours
            self.counter.drop("clock_skew")
            return []
        return list(self.reader.fixes(data, stored_t))

    async def _consumer_alive(self) -> bool:
        """False if the server no longer has our consumer (deleted, or a server that lost its store)."""
        nats = _nats()
        self._checked = time.monotonic()
        if self._nc is None or not self._nc.is_connected or self._stream_name is None:
            return True  # nats-py is reconnecting: nothing to judge yet
        try:
            await self._nc.jetstream(timeout=self.timeout_s).consumer_info(self._stream_name, self.durable)
        except nats.js.errors.NotFoundError:
            warn(f"nats: consumer {self.durable} is gone from {self.url.server}: making it again")
            return False
        except (nats.errors.Error, OSError, TimeoutError):
            return True
        return True

    def _read(self, msg: Msg) -> list[Fix]:
        try:
            md = msg.metadata
            seq, stored = md.sequence.stream, md.timestamp.timestamp()
        except Exception:  # not a JetStream message (cannot come from a pull consumer): not a fix
            self.counter.drop("not_jetstream")
            return []
        return self.on_message(bytes(msg.data), seq, stored)

    @staticmethod
    async def _ack(msg: Msg) -> None:
        with contextlib.suppress(Exception):  # a lost ack means a redelivery, which on_message skips
            await msg.ack()

    async def _raw(self) -> AsyncIterator[Fix]:
        nats = _nats()
        if not await self._ensure():
            return
        while not (self._closed or self._stopped):
            assert self._sub is not None and self._nc is not None
            try:
                msgs = await self._sub.fetch(self.batch, timeout=FETCH_WAIT_S)
            except nats.errors.TimeoutError:  # nothing new (or the link is down: nats-py reconnects)
                if time.monotonic() - self._checked > self.check_every_s and not await self._consumer_alive():
                    if not await self._ensure():  # a fetch on a deleted consumer only ever times out
                        break
                continue
            except (nats.errors.Error, OSError) as err:  # e.g. the consumer was deleted: bind it (anew) again
                if self._closed or self._stopped:
                    break
                delay = self.backoff.next()
                warn(f"nats: fetch: {describe_error(err)}; binding the consumer again in {delay:.1f} s")
                await asyncio.sleep(delay)
                if not await self._ensure():
                    break
                continue
            for msg in msgs:
                # Acked once read and its fixes taken by the loop (or at aclose, if the loop stopped while it
                # had them): a message is never acked before the service had it, so a stop loses none. One
                # held longer than ack_wait (the loop blocked) is resent and skipped by its sequence.
                self._in_hand = msg
                for fix in self._read(msg):
                    yield fix
                self._in_hand = None
                await self._ack(msg)

    def stop_reading(self) -> None:
        """Fetch no more (a stop was asked); the batch in hand is still delivered."""
        self._stopped = True

    async def aclose(self) -> None:
        self._closed = True
        msg, self._in_hand = self._in_hand, None
        if msg is not None:  # the loop took its fixes and stopped before asking for more: it was had
            await self._ack(msg)
        nc, self._nc = self._nc, None
        if nc is not None and not nc.is_closed:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(nc.close(), self.timeout_s)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": self.name,
            "broker": self.url.display(),  # never the password
            "subject": self.subject,
            "stream": self.stream,
            "durable": self.durable,
            "tls": self.tls is not None,
            "username": self.username,
            "window_s": self.window_s,
            "max_clock_skew_s": self.max_clock_skew_s,
            "max_datagram_bytes": self.reader.max_bytes,
            "max_ue_speed_m_s": self.counter.max_speed_m_s,
            "max_ahead_s": self.counter.max_ahead_s,
            "reconnects": self.reconnects,
        }


def describe_error(err: BaseException) -> str:
    text = str(err).strip()
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def preflight(feed: NatsFeed) -> None:
    """Connect once, now, in a thread of its own, and look for the stream: one line for what must be fixed.

    A refused login, or no stream holding the subject, is an :class:`InputError` before any vehicle is
    touched. A server that does not answer is a warning (the feed keeps trying when the service runs).
    """
    nats = _nats()
    outcome: list[BaseException | str | None] = []

    async def probe() -> None:
        client = await feed.connect(allow_reconnect=False)
        try:
            js = client.jetstream(timeout=feed.timeout_s)
            try:
                await feed.stream_name(js)
            except nats.js.errors.NotFoundError:
                where = f"stream {feed.stream}" if feed.stream else f"no stream holds subject {feed.subject!r}"
                outcome.append(
                    f"{feed.url.server}: {where} not found"
                    if feed.stream
                    else f"{feed.url.server}: {where} (create one, e.g. `nats stream add UES --subjects '{feed.subject}'`,"
                    " or name it in feed.stream)"
                )
        finally:
            with contextlib.suppress(Exception):
                await client.close()

    def run() -> None:
        try:
            asyncio.run(asyncio.wait_for(probe(), feed.timeout_s + 1.0))
            if not outcome:
                outcome.append(None)
        except Exception as err:  # reported below, never a traceback
            outcome.append(err)

    th = threading.Thread(target=run, name="nats-preflight", daemon=True)
    th.start()
    th.join(feed.timeout_s + 3.0)
    err = outcome[0] if outcome else TimeoutError(f"no answer in {feed.timeout_s:g} s")
    if err is None:
        return
    if isinstance(err, str):
        raise InputError(f"feed: {err}")
    text = str(err).lower()
    if isinstance(err, nats.errors.AuthorizationError) or "authorization" in text or "authentication" in text:
        who = f"user {feed.username!r}" if feed.username else "an anonymous client"
        raise InputError(
            f"feed: the NATS server {feed.url.server} refused the login of {who}: check feed.username and its password"
        )
    if "certificate verify failed" in text:
        raise InputError(
            f"feed: the TLS certificate of {feed.url.server} does not verify ({str(err)[:160]}): check feed.tls_ca_file"
        )
    warn(f"nats: {feed.url.server} not reachable now ({describe_error(err)}); the feed will keep trying")


def _open_nats(req: FeedRequest) -> NatsFeed:
    cfg = req.fleet.feed
    where = where_arg(req)
    url = parse_url(req.require_arg("URL"), SCHEMES, where)
    check_subject(url.path, where)
    username, password = password_of(url, cfg, req.source)
    ctx = tls_context(url, cfg, req.source)
    warn_if_clear(url, ctx, "nats")
    feed = NatsFeed(
        url,
        durable=cfg.durable or default_durable(req.fleet.name),
        window_s=req.fleet.sample_window_s,
        stream=cfg.stream,
        tls=ctx,
        username=username,
        password=password,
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
        "nats",
        "nats:URL",
        "JSON fixes from a JetStream subject (durable), URL nats|tls://[USER@]HOST[:PORT]/SUBJECT",
        _open_nats,
        needs_arg=True,
    )
)
