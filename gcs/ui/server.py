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
import re
import secrets
import sys
from collections.abc import AsyncIterator, Callable, Coroutine
from contextlib import asynccontextmanager
from dataclasses import dataclass
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from aiohttp import web

from ..errors import InputError
from .hub import Hub

DEFAULT_BIND = "127.0.0.1:8787"
COOKIE = "gcs_ui_token"
#: Every file the server can send: name -> content type. Nothing else is ever read from disk.
ASSETS = {"app.js": "text/javascript", "style.css": "text/css"}
_KEEPALIVE_S = 15.0
_TOKEN_CHARS = re.compile(r"[A-Za-z0-9._~-]+")  # safe in a URL query and a cookie as they are


@dataclass(frozen=True)
class UiOptions:
    host: str
    port: int
    token: str | None = None
    tiles: str | None = None

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: it may resolve anywhere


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


def ui_options(bind: str, token: str | None, tiles: str | None) -> UiOptions:
    """Check the command-line choices; refuse a non-loopback bind without a token (one line, exit 2)."""
    host, port = parse_bind(bind)
    if token == "auto":
        token = secrets.token_urlsafe(18)
    elif token is not None and (len(token) < 8 or not _TOKEN_CHARS.fullmatch(token)):
        raise InputError("--ui-token: use at least 8 of A-Z a-z 0-9 - _ . ~ (or 'auto' for a generated one)")
    if token is None and not is_loopback(host):
        raise InputError(
            f"--ui {bind}: binding a non-loopback address needs --ui-token TOKEN (or --ui-token auto); refusing to serve the flight to the network unauthenticated"
        )
    return UiOptions(host, port, token, check_tiles(tiles))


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
        if opts.token is not None:
            auth = request.headers.get("Authorization", "")
            given = request.query.get("token") or request.cookies.get(COOKIE) or auth.removeprefix("Bearer ").strip()
            if not given or not hmac.compare_digest(given.encode(), opts.token.encode()):
                return web.Response(status=401, text="401: this operator view needs its token (?token=...)\n")
            request["set_cookie"] = request.query.get("token") is not None
        elif not is_loopback(request.url.host or ""):
            return web.Response(status=403, text="403: loopback-only view; the Host header is not a loopback name\n")
        return await handler(request)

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
            response.headers.add("Set-Cookie", f"{COOKIE}={opts.token}; HttpOnly; SameSite=Strict; Path=/")

    return headers


def _event_stream(hub: Hub, hello: dict[str, Any]) -> Callable[[web.Request], Coroutine[Any, Any, web.StreamResponse]]:
    """``/events``: server-sent events, the hub's backlog first, then live batches with keep-alives."""

    async def events(request: web.Request) -> web.StreamResponse:
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "X-Accel-Buffering": "no"})
        await resp.prepare(request)
        backlog, sub = hub.subscribe()
        try:
            head = [json.dumps({**hello, "backlog": len(backlog)}), *backlog]
            if hub.report_msg:
                head.append(hub.report_msg)
            head.append('{"type":"ui_synced"}')
            await _send(resp, head)
            while True:
                try:
                    batch = await asyncio.wait_for(sub.get_batch(), _KEEPALIVE_S)
                except TimeoutError:
                    await resp.write(b": keep-alive\n\n")
                    continue
                if sub.dropped:
                    # this browser fell behind and lost records: tell it, end the stream; it reconnects
                    await _send(resp, [json.dumps({"type": "ui_gap", "dropped": sub.dropped})])
                    break
                await _send(resp, batch)
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            hub.unsubscribe(sub)
        return resp

    return events


async def _send(resp: web.StreamResponse, msgs: list[str]) -> None:
    chunk = "".join(f"data: {m}\n\n" for m in msgs).encode()
    await resp.write(chunk)


def url_of(opts: UiOptions, port: int) -> str:
    host = f"[{opts.host}]" if ":" in opts.host else opts.host
    return f"http://{host}:{port}/" + (f"?token={opts.token}" if opts.token else "")


@asynccontextmanager
async def serve(hub: Hub, opts: UiOptions, *, mode: str, title: str, announce: bool = True) -> AsyncIterator[str]:
    """Run the hub and the web server in this event loop; yields the page's URL (printed on stderr)."""
    hub.start()
    await (hub.settled() if mode == "replay" else hub.drained())  # a replayed log: backlog and report first
    runner = web.AppRunner(build_app(hub, opts, mode=mode, title=title), access_log=None, shutdown_timeout=1.0)
    await runner.setup()
    site = web.TCPSite(runner, opts.host, opts.port, reuse_address=True)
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
        yield url
    finally:
        await runner.cleanup()
        await hub.stop()


def add_arguments(p: Any, *, live: bool) -> None:
    """``--ui``, ``--ui-token`` and ``--tiles``, the same for ``gcs fly``, ``gcs demo`` and ``gcs view``."""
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
        "--tiles",
        default=None,
        metavar="URL_TEMPLATE",
        help="optional XYZ tile layer under the map, e.g. https://tile.example.org/{z}/{x}/{y}.png (default: none, works offline)",
    )
