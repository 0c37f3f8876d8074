"""The operator view's web server: aiohttp in the controller's own event loop, read-only, loopback by default.

Routes (GET only; nothing on this server changes anything):

- ``/``: the page; ``/static/NAME``: its assets, from a fixed list shipped in the package (no
  request text ever reaches a file path or a shell);
- ``/events``: server-sent events, every record of the run as the page reads it
  (:mod:`gcs.ui.records`): first a ``ui_hello``, then the backlog, a ``ui_synced`` marker, then
  live records as they are logged and ``ui_report`` coverage updates.

Binding anything but a loopback address needs a token (``--ui-token TOKEN``, or ``auto`` for a
generated one printed once); every request without it, as ``?token=``, the cookie the page gets on
its first authorised load, or an ``Authorization: Bearer`` header, gets 401. Without a token (loopback
only) requests must name a loopback host, so a web page elsewhere cannot read the stream through DNS
rebinding.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import re
import resource
import secrets
import ssl
import sys
import time
from collections import OrderedDict
from collections.abc import AsyncIterator, Callable, Coroutine, Iterator
from contextlib import asynccontextmanager, contextmanager
from dataclasses import dataclass
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from aiohttp import web

from ..errors import InputError
from ..feed.udp import is_loopback
from ..textio import read_bytes
from .hub import Hub

DEFAULT_BIND = "127.0.0.1:8787"
COOKIE = "gcs_ui_token"
#: Every file the server can send: name -> content type. Nothing else is ever read from disk.
ASSETS = {"app.js": "text/javascript", "style.css": "text/css"}
_KEEPALIVE_S = 15.0
#: A connection must have sent a whole request head this soon after it opened, or it is closed (slowloris).
HEADER_TIMEOUT_S = 10.0
#: An idle keep-alive connection is closed after this long.
IDLE_TIMEOUT_S = 5.0
#: A stream write that cannot drain this long (a browser that stopped reading) ends that stream.
WRITE_TIMEOUT_S = 30.0
#: Open connections at most (also at most a quarter of this process's file-descriptor limit). When full, a
#: new connection closes the oldest one that has not sent a whole request head yet; if none, it is refused.
MAX_CONNECTIONS = 256
#: The backlog goes out in writes of about this size (not one copy of the whole run per browser).
CHUNK_BYTES = 256 * 1024
_TOKEN_CHARS = re.compile(r"[A-Za-z0-9._~-]+")  # safe in a URL query and a cookie as they are


@dataclass(frozen=True)
class UiOptions:
    host: str
    port: int
    token: str | None = None
    tiles: str | None = None
    tls: ssl.SSLContext | None = None  # HTTPS with --ui-cert/--ui-key

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)


_HOST_NAME = re.compile(r"[A-Za-z0-9.-]{1,253}")


def host_of(header: str) -> str | None:
    """The host of a ``Host`` header (``name``, ``name:port``, ``[v6]:port``); None if it is malformed.

    Strict, so that no header a client sends reaches a URL parser that raises (``::ffff:127.0.0.1``,
    unbracketed, was a 500 with a traceback per request).
    """
    h = header.strip()
    if h.startswith("["):
        name, sep, rest = h[1:].partition("]")
        try:
            ipaddress.IPv6Address(name)
        except ValueError:
            return None
        port_ok = sep and (rest == "" or (rest[:1] == ":" and rest[1:].isdigit() and int(rest[1:]) < 65536))
        return name if port_ok else None
    name, colon, port = h.partition(":")
    if colon and not (port.isdigit() and int(port) < 65536):
        return None
    return name if _HOST_NAME.fullmatch(name) else None


def parse_bind(text: str, flag: str = "--ui") -> tuple[str, int]:
    """``[HOST:]PORT`` (IPv6 as ``[::1]:PORT``) -> (host, port); a bare port binds loopback."""
    from ..feed.udp import parse_bind as host_port  # the one HOST:PORT parser (the UDP feed's bind)

    text = text.strip()
    try:
        return host_port(text if ":" in text else f"127.0.0.1:{text}")
    except InputError as err:
        raise InputError(f"{flag}: {str(err).removeprefix('feed.bind: ')}") from None


def check_tiles(template: str | None) -> str | None:
    """An XYZ tile URL template: http(s), with {z}, {x} and {y}."""
    if template is None:
        return None
    u = urlsplit(template)
    if u.scheme not in ("http", "https") or not u.netloc:
        raise InputError(f"--tiles: expected an http(s) URL template, got {template!r}")
    missing = [k for k in ("{z}", "{x}", "{y}") if k not in template]
    if missing:
        raise InputError(f"--tiles: URL template lacks {', '.join(missing)}: {template!r}")
    return template


def tls_context(cert: str | None, key: str | None) -> ssl.SSLContext | None:
    """A server TLS context from a PEM certificate (chain) and its private key; one-line errors."""
    if cert is None and key is None:
        return None
    if cert is None or key is None:
        raise InputError("--ui-cert and --ui-key go together (a PEM certificate and its private key)")
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    for flag, path in (("--ui-cert", cert), ("--ui-key", key)):
        read_bytes(path, flag, 1 << 20)  # missing, a directory, a FIFO nobody writes, huge: one line
    try:
        ctx.load_cert_chain(cert, key)
    except (ssl.SSLError, ValueError) as err:
        raise InputError(f"--ui-cert {cert} / --ui-key {key}: not a PEM certificate and its key ({err})") from None
    return ctx


def ui_options(
    bind: str,
    token: str | None,
    tiles: str | None,
    *,
    cert: str | None = None,
    key: str | None = None,
    insecure: bool = False,
) -> UiOptions:
    """Check the command-line choices (one line, exit 2).

    A non-loopback bind needs a token, and TLS (``--ui-cert``/``--ui-key``) unless ``insecure``: over plain
    HTTP the token, and the flight, cross the network readable by anyone on it.
    """
    host, port = parse_bind(bind)
    if token == "auto":
        token = secrets.token_urlsafe(18)
    elif token is not None and (len(token) < 8 or not _TOKEN_CHARS.fullmatch(token)):
        raise InputError("--ui-token: use at least 8 of A-Z a-z 0-9 - _ . ~ (or 'auto' for a generated one)")
    if token is None and not is_loopback(host):
        raise InputError(
            f"--ui {bind}: binding a non-loopback address needs --ui-token TOKEN (or --ui-token auto); refusing to serve the flight to the network unauthenticated"
        )
    tls = tls_context(cert, key)
    if tls is None and not insecure and not is_loopback(host):
        raise InputError(
            f"--ui {bind}: a non-loopback address needs TLS (--ui-cert FILE --ui-key FILE), or --ui-insecure behind a TLS reverse proxy or on a trusted network; the token would cross the network in clear"
        )
    return UiOptions(host, port, token, check_tiles(tiles), tls)


def options_of(args: Any) -> UiOptions:
    """:func:`ui_options` from the arguments :func:`add_arguments` defined."""
    return ui_options(args.ui, args.ui_token, args.tiles, cert=args.ui_cert, key=args.ui_key, insecure=args.ui_insecure)


def _asset(name: str) -> bytes:
    return (resources.files("gcs.ui") / "static" / name).read_bytes()


def build_app(hub: Hub, opts: UiOptions, *, mode: str, title: str) -> web.Application:
    page = _asset("index.html")
    assets = {name: _asset(name) for name in ASSETS}

    async def index(request: web.Request) -> web.Response:
        return web.Response(body=page, content_type="text/html", charset="utf-8")

    async def static(request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in assets:
            raise web.HTTPNotFound()
        return web.Response(body=assets[name], content_type=ASSETS[name], charset="utf-8")

    hello = {"type": "ui_hello", "mode": mode, "title": title, "tiles": opts.tiles}
    app = web.Application(middlewares=[_guard(opts)])
    app.on_response_prepare.append(_security_headers(opts, _csp(opts)))
    app.router.add_get("/", index)
    app.router.add_get("/static/{name}", static)
    app.router.add_get("/events", _event_stream(hub, hello))
    return app


def _csp(opts: UiOptions) -> str:
    """Content-Security-Policy: our own scripts, styles and stream only; images also from the tile server."""
    tile_origin = ""
    if opts.tiles:
        u = urlsplit(opts.tiles)
        tile_origin = f" {u.scheme}://{u.netloc.replace('{s}', '*')}"
    return (
        "default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; "
        f"img-src 'self' data:{tile_origin}; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
    )


def _guard(opts: UiOptions) -> Any:
    """Middleware: with a token, every request carries it (query, cookie or bearer); without, loopback Host only."""

    @web.middleware
    async def guard(request: web.Request, handler: Any) -> web.StreamResponse:
        host = host_of(request.headers.get("Host", ""))
        if host is None:
            return web.Response(status=400, text="400: malformed Host header\n")
        if opts.token is not None:
            auth = request.headers.get("Authorization", "")
            given = request.query.get("token") or request.cookies.get(COOKIE) or auth.removeprefix("Bearer ").strip()
            if not given or not hmac.compare_digest(given.encode(), opts.token.encode()):
                return web.Response(status=401, text="401: this operator view needs its token (?token=...)\n")
            request["set_cookie"] = request.query.get("token") is not None
        elif not is_loopback(host):
            return web.Response(status=403, text="403: loopback-only view; the Host header is not a loopback name\n")
        try:
            return await handler(request)
        except web.HTTPException:
            raise
        except Exception as err:  # one rate-limited line, never a traceback per request
            _log.error("operator view: %s %s: %s: %s", request.method, request.path[:80], type(err).__name__, err)
            return web.Response(status=500, text="500: internal error\n")

    return guard


def _security_headers(
    opts: UiOptions, csp: str
) -> Callable[[web.Request, web.StreamResponse], Coroutine[Any, Any, None]]:
    """Response hook: CSP, no sniffing, no referrer, no caching; the token cookie after a ?token= visit."""

    async def headers(request: web.Request, response: web.StreamResponse) -> None:
        response.headers["Content-Security-Policy"] = csp
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "no-referrer"
        response.headers["Cache-Control"] = "no-store"
        if request.get("set_cookie") and opts.token:  # (cookies proper are serialised before this hook runs)
            secure = "; Secure" if opts.tls else ""
            response.headers.add("Set-Cookie", f"{COOKIE}={opts.token}; HttpOnly; SameSite=Strict; Path=/{secure}")
        if opts.tls:
            response.headers["Strict-Transport-Security"] = "max-age=31536000"

    return headers


def _event_stream(hub: Hub, hello: dict[str, Any]) -> Callable[[web.Request], Coroutine[Any, Any, web.StreamResponse]]:
    """``/events``: server-sent events, the hub's backlog first, then live batches with keep-alives.

    The handler ends as soon as its browser goes (the server cancels it; a failed write ends it too), when
    a write cannot drain for ``WRITE_TIMEOUT_S``, and when the hub drops it for a newer browser.
    """

    async def events(request: web.Request) -> web.StreamResponse:
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "X-Accel-Buffering": "no"})
        await resp.prepare(request)
        backlog, sub = hub.subscribe()
        task = asyncio.current_task()
        sub.on_close = task.cancel if task is not None else None  # dropped for a newer browser: end now
        try:
            head = [json.dumps({**hello, "backlog": len(backlog)}), *backlog]
            del backlog
            if hub.report_msg:
                head.append(hub.report_msg)
            head.append('{"type":"ui_synced"}')
            await _send(resp, head)
            del head
            while not sub.closed:
                try:
                    batch = await asyncio.wait_for(sub.get_batch(), _KEEPALIVE_S)
                except TimeoutError:
                    await _write(resp, b": keep-alive\n\n")
                    continue
                if sub.dropped:
                    # this browser fell behind and lost records: tell it, end the stream; it reconnects
                    await _send(resp, [json.dumps({"type": "ui_gap", "dropped": sub.dropped})])
                    break
                await _send(resp, [m for m in batch if m])
        except (ConnectionError, TimeoutError, asyncio.CancelledError):
            pass  # the browser went, or stopped reading
        finally:
            hub.unsubscribe(sub)
            if sub.closed:
                resp.force_close()
        return resp

    return events


async def _write(resp: web.StreamResponse, data: bytes) -> None:
    await asyncio.wait_for(resp.write(data), WRITE_TIMEOUT_S)


async def _send(resp: web.StreamResponse, msgs: list[str]) -> None:
    """Messages as SSE ``data:`` lines, in writes of about ``CHUNK_BYTES`` (each drained before the next)."""
    part: list[bytes] = []
    size = 0
    for m in msgs:
        b = f"data: {m}\n\n".encode()
        part.append(b)
        size += len(b)
        if size >= CHUNK_BYTES:
            await _write(resp, b"".join(part))
            part, size = [], 0
    if part:
        await _write(resp, b"".join(part))


def url_of(opts: UiOptions, port: int) -> str:
    host = f"[{opts.host}]" if ":" in opts.host else opts.host
    scheme = "https" if opts.tls else "http"
    return f"{scheme}://{host}:{port}/" + (f"?token={opts.token}" if opts.token else "")


_log = logging.getLogger("gcs.ui")


class _RateLimit(logging.Filter):
    """At most ``per_window`` log lines per ``window_s`` through a logger, each one line (no traceback).

    A client can make the server log (a connection reset, an accept that failed for want of file
    descriptors); without a limit a flood of requests became megabytes of tracebacks.
    """

    def __init__(self, per_window: int = 5, window_s: float = 10.0) -> None:
        super().__init__()
        self.per_window, self.window_s = per_window, window_s
        self._start, self._n, self.suppressed = -1e18, 0, 0

    def filter(self, record: logging.LogRecord) -> bool:
        now = time.monotonic()
        if now - self._start > self.window_s:
            if self.suppressed:
                record.msg = f"{record.getMessage()} ({self.suppressed} similar line(s) suppressed)"
                record.args = None
            self._start, self._n, self.suppressed = now, 0, 0
        self._n += 1
        if self._n > self.per_window:
            self.suppressed += 1
            return False
        if record.exc_info and record.exc_info[1] is not None:
            err = record.exc_info[1]
            record.msg = f"{record.getMessage()}: {type(err).__name__}: {err}"
            record.args, record.exc_info, record.exc_text = None, None, None
        return True


@contextmanager
def _quiet_logs() -> Iterator[None]:
    """While serving: aiohttp's and asyncio's error lines rate-limited and one line each; ours on stderr."""
    limits = {name: _RateLimit() for name in ("aiohttp.server", "aiohttp.web", "aiohttp.access", "asyncio", "gcs.ui")}
    for name, f in limits.items():
        logging.getLogger(name).addFilter(f)
    handler = None
    if not _log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        _log.addHandler(handler)
        _log.propagate = False
    try:
        yield
    finally:
        for name, f in limits.items():
            logging.getLogger(name).removeFilter(f)
        if handler is not None:
            _log.removeHandler(handler)
            _log.propagate = True


def max_connections() -> int:
    """``MAX_CONNECTIONS``, or a quarter of the file-descriptor limit when that is lower (the flight needs fds too)."""
    soft, _hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    return max(8, min(MAX_CONNECTIONS, soft // 4)) if soft > 0 else MAX_CONNECTIONS


class _Conn(asyncio.Protocol):
    """One connection: aiohttp's handler behind a gate that times its request head and counts it."""

    def __init__(self, gate: ConnectionGate, inner: Any) -> None:
        self.gate, self.inner = gate, inner
        self.transport: asyncio.Transport | None = None
        self.headed = False  # a whole request head (CRLF CRLF) has arrived
        self._tail = b""
        self._timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        if not self.gate.admit(self):
            transport.abort()  # type: ignore[attr-defined]
            return
        self._timer = asyncio.get_running_loop().call_later(self.gate.header_timeout_s, self._too_slow)
        self.inner.connection_made(transport)

    def _too_slow(self) -> None:
        if not self.headed and self.transport is not None:
            self.gate.slow += 1
            self.transport.abort()

    def data_received(self, data: bytes) -> None:
        if not self.headed:
            seen = self._tail + data
            if b"\r\n\r\n" in seen:
                self.headed = True
                self.gate.headed(self)
            else:
                self._tail = seen[-3:]
        self.inner.data_received(data)

    def eof_received(self) -> bool | None:
        return bool(self.inner.eof_received())

    def connection_lost(self, exc: Exception | None) -> None:
        if self._timer is not None:
            self._timer.cancel()
        if self.gate.forget(self):
            self.inner.connection_lost(exc)

    def pause_writing(self) -> None:
        self.inner.pause_writing()

    def resume_writing(self) -> None:
        self.inner.resume_writing()


class ConnectionGate:
    """Protocol factory in front of aiohttp's: a cap on connections, a request-head deadline, counts.

    At the cap a new connection closes the oldest one still without a whole request head (``evicted``);
    with none of those it is refused (``refused``). A head not complete in ``header_timeout_s`` closes its
    connection (``slow``). So half-open connections can neither exhaust file descriptors nor lock out a
    client that sends a request.
    """

    def __init__(self, factory: Callable[[], Any], max_conns: int, header_timeout_s: float = HEADER_TIMEOUT_S) -> None:
        self.factory, self.max_conns, self.header_timeout_s = factory, max_conns, header_timeout_s
        self._pending: OrderedDict[_Conn, None] = OrderedDict()  # no request head yet, oldest first
        self._open: set[_Conn] = set()
        self.evicted = self.refused = self.slow = 0

    def __call__(self) -> _Conn:
        return _Conn(self, self.factory())

    @property
    def open(self) -> int:
        return len(self._open)

    def admit(self, conn: _Conn) -> bool:
        if len(self._open) >= self.max_conns:
            if not self._pending:
                self.refused += 1
                return False
            oldest, _ = self._pending.popitem(last=False)
            self.evicted += 1
            if oldest.transport is not None:
                oldest.transport.abort()
        self._open.add(conn)
        self._pending[conn] = None
        return True

    def headed(self, conn: _Conn) -> None:
        self._pending.pop(conn, None)

    def forget(self, conn: _Conn) -> bool:
        """Drop ``conn``; False if it was never admitted (its handler never saw the connection)."""
        self._pending.pop(conn, None)
        if conn in self._open:
            self._open.discard(conn)
            return True
        return False


class _GatedSite(web.BaseSite):
    """A TCP site whose connections go through a :class:`ConnectionGate` (and TLS when given a context)."""

    def __init__(self, runner: web.AppRunner, host: str, port: int, gate: ConnectionGate, **kw: Any) -> None:
        super().__init__(runner, **kw)
        self._host, self._port, self.gate = host, port, gate

    @property
    def name(self) -> str:
        scheme = "https" if self._ssl_context else "http"
        return f"{scheme}://{self._host}:{self._port}"

    async def start(self) -> None:
        await super().start()
        self._server = await asyncio.get_running_loop().create_server(
            self.gate, self._host, self._port, ssl=self._ssl_context, backlog=self._backlog, reuse_address=True
        )


@asynccontextmanager
async def serve(hub: Hub, opts: UiOptions, *, mode: str, title: str, announce: bool = True) -> AsyncIterator[str]:
    """Run the hub and the web server in this event loop; yields the page's URL (printed on stderr)."""
    hub.start()
    await (hub.settled() if mode == "replay" else hub.drained())  # a replayed log: backlog and report first
    runner = web.AppRunner(
        build_app(hub, opts, mode=mode, title=title),
        access_log=None,
        shutdown_timeout=1.0,
        handler_cancellation=True,  # a browser that goes ends its handler at once
        keepalive_timeout=IDLE_TIMEOUT_S,
    )
    await runner.setup()
    assert runner.server is not None
    gate = ConnectionGate(runner.server, max_connections())
    site = _GatedSite(runner, opts.host, opts.port, gate, ssl_context=opts.tls)
    try:
        await site.start()
    except OSError as err:
        await runner.cleanup()
        await hub.stop()
        raise InputError(f"--ui {opts.host}:{opts.port}: cannot listen: {err.strerror or err}") from None
    port = int(runner.addresses[0][1]) if runner.addresses else opts.port
    url = url_of(opts, port)
    if announce:
        print(f"operator view: {url}", file=sys.stderr, flush=True)
    try:
        with _quiet_logs():
            yield url
    finally:
        await runner.cleanup()
        await hub.stop()


def add_arguments(p: Any, *, live: bool) -> None:
    """``--ui``, ``--ui-token``, ``--ui-cert``/``--ui-key``, ``--ui-insecure`` and ``--tiles``, the same for
    ``gcs fly``, ``gcs demo`` and ``gcs view``."""
    if live:
        p.add_argument(
            "--ui",
            nargs="?",
            const=DEFAULT_BIND,
            default=None,
            metavar="[HOST:]PORT",
            help=f"serve the operator view while flying (default {DEFAULT_BIND} when given without a value)",
        )
    else:
        p.add_argument(
            "--ui", default=DEFAULT_BIND, metavar="[HOST:]PORT", help=f"where to serve (default {DEFAULT_BIND})"
        )
    p.add_argument(
        "--ui-token",
        default=None,
        metavar="TOKEN",
        help="require this token on every request (needed for a non-loopback --ui; 'auto' generates one and prints it)",
    )
    p.add_argument(
        "--ui-cert",
        default=None,
        metavar="FILE",
        help="serve the view over HTTPS with this PEM certificate (chain), with --ui-key; needed for a non-loopback --ui,"
        " e.g. --ui 0.0.0.0:8787 --ui-token auto --ui-cert gcs.crt --ui-key gcs.key",
    )
    p.add_argument("--ui-key", default=None, metavar="FILE", help="the private key of --ui-cert (PEM), e.g. gcs.key")
    p.add_argument(
        "--ui-insecure",
        action="store_true",
        help="allow a non-loopback --ui over plain HTTP (the token travels in clear): only behind a TLS reverse proxy"
        " or on a trusted network, e.g. --ui 10.0.0.5:8787 --ui-token auto --ui-insecure",
    )
    p.add_argument(
        "--tiles",
        default=None,
        metavar="URL_TEMPLATE",
        help="optional XYZ tile layer under the map, e.g. https://tile.example.org/{z}/{x}/{y}.png (default: none, works offline)",
    )
