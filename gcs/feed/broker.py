"""What the broker feeds (:mod:`gcs.feed.mqtt`, :mod:`gcs.feed.nats`) share: the URL, the login, TLS, the backoff.

Everything here is read when the feed is opened, before the service connects to a
vehicle, so a typo in the URL, a missing password file or a CA bundle that is not
PEM is one line naming the field (``error: fleet.yaml: feed.tls_ca_file: ...``),
not a traceback minutes into a flight.
"""

from __future__ import annotations

import os
import random
import re
import ssl
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import InputError
from .udp import is_loopback

if TYPE_CHECKING:
    from ..config import Feed
    from .registry import FeedRequest

_HOST = re.compile(r"[A-Za-z0-9._-]{1,253}|\[[0-9A-Fa-f:.]{2,45}\]")


@dataclass(frozen=True)
class BrokerUrl:
    """``SCHEME://[USER[:PASSWORD]@]HOST[:PORT]/PATH``; ``path`` is the MQTT topic filter or NATS subject, verbatim."""

    scheme: str
    tls: bool
    host: str  # without brackets
    port: int
    path: str
    username: str | None = None
    password: str | None = None

    @property
    def server(self) -> str:
        """``HOST:PORT`` (IPv6 in brackets), for messages and the log: never the password."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"

    def display(self) -> str:
        """The URL as it may be logged: the password, if any, left out."""
        user = f"{self.username}@" if self.username else ""
        return f"{self.scheme}://{user}{self.server}/{self.path}"


def parse_url(text: str, schemes: dict[str, tuple[bool, int]], where: str) -> BrokerUrl:
    """Split a broker URL; ``schemes`` maps each accepted scheme to (TLS?, default port). One-line errors.

    Not :func:`urllib.parse.urlsplit`: an MQTT filter's ``#`` would become a URL fragment there.
    """
    want = " or ".join(f"{s}://" for s in schemes)
    scheme, sep, rest = text.strip().partition("://")
    scheme = scheme.lower()
    if not sep or scheme not in schemes:
        raise InputError(f"{where}: expected {want}HOST[:PORT]/..., got {text[:80]!r}")
    tls, default_port = schemes[scheme]
    netloc, slash, path = rest.partition("/")
    if not slash or not path:
        raise InputError(f"{where}: {text[:80]!r} names no topic or subject after HOST[:PORT]/")
    userinfo, at, hostport = netloc.rpartition("@")
    username = password = None
    if at:
        username, colon, pw = userinfo.partition(":")
        password = pw if colon else None
        if not username:
            raise InputError(f"{where}: an empty user name before '@'")
    if hostport.startswith("["):
        host, close, after = hostport.partition("]")
        host += close
        if after and not after.startswith(":"):
            raise InputError(f"{where}: expected [IPv6]:PORT, got {hostport[:60]!r}")
        port_text = after[1:] if after else ""
    else:
        host, _, port_text = hostport.partition(":")
    if not _HOST.fullmatch(host):
        raise InputError(f"{where}: {host[:60]!r} is not a host name or address")
    port = default_port
    if port_text:
        if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
            raise InputError(f"{where}: port {port_text[:20]!r} is not a number in 1..65535")
        port = int(port_text)
    return BrokerUrl(scheme, tls, host.strip("[]"), port, path, username, password)


def where_arg(req: FeedRequest) -> str:
    """Where the URL came from, for its errors: the fleet file's ``feed.path`` or ``--feed``."""
    cfg = req.fleet.feed
    if cfg.kind == req.kind and req.arg == cfg.path:
        return f"{req.source}: feed.path"
    return f"--feed {req.kind}:"


def password_of(url: BrokerUrl, cfg: Feed, source: str) -> tuple[str | None, str | None]:
    """(user name, password) from the fleet file (``password_file`` or ``password_env``) or, discouraged, the URL."""
    from ..textio import read_text

    username = cfg.username or url.username
    if cfg.username and url.username and cfg.username != url.username:
        raise InputError(f"{source}: feed.username: {cfg.username!r}, but the URL logs in as {url.username!r}")
    password: str | None = None
    if url.password is not None and (cfg.password_file or cfg.password_env):
        field = "password_file" if cfg.password_file else "password_env"
        raise InputError(f"{source}: feed.{field}: the URL carries a password too; give one of them (not the URL)")
    if cfg.password_file:
        text = read_text(cfg.password_file, what="feed.password_file", limit=64 * 1024)
        lines = text.splitlines()
        password = lines[0].strip() if lines else ""
        if not password:
            raise InputError(f"{source}: feed.password_file: {cfg.password_file}: the first line is empty")
    elif cfg.password_env:
        password = os.environ.get(cfg.password_env) or None
        if password is None:
            raise InputError(f"{source}: feed.password_env: the environment variable {cfg.password_env} is not set")
    elif url.password is not None:
        warn(
            f"the password of {url.display()} is in the URL, where process lists and shell history show it;"
            " use feed.password_file or feed.password_env"
        )
        password = url.password
    if password is not None and not username:
        raise InputError(f"{source}: feed.username: a password is given but no user name (feed.username)")
    return username, password


def tls_context(url: BrokerUrl, cfg: Feed, source: str) -> ssl.SSLContext | None:
    """The TLS context when the URL's scheme or a ``feed.tls_*`` file asks for TLS; None for plain TCP.

    Certificates are verified against ``feed.tls_ca_file`` (or the system's CAs) and the host name is
    checked: a broker feed that does not know whom it talks to is one anybody can feed.
    """
    if not (url.tls or cfg.tls_ca_file or cfg.tls_cert_file):
        return None
    ctx = ssl.create_default_context(ssl.Purpose.SERVER_AUTH)
    if cfg.tls_ca_file:
        try:
            ctx.load_verify_locations(cafile=cfg.tls_ca_file)
        except FileNotFoundError:
            raise InputError(f"{source}: feed.tls_ca_file: {cfg.tls_ca_file}: no such file") from None
        except (ssl.SSLError, OSError, ValueError) as err:
            raise InputError(
                f"{source}: feed.tls_ca_file: {cfg.tls_ca_file}: not a PEM CA bundle ({_reason(err)})"
            ) from None
    if cfg.tls_cert_file:
        try:
            ctx.load_cert_chain(cfg.tls_cert_file, cfg.tls_key_file)
        except FileNotFoundError as err:
            raise InputError(f"{source}: feed.tls_cert_file/tls_key_file: {err.filename}: no such file") from None
        except (ssl.SSLError, OSError, ValueError) as err:
            raise InputError(
                f"{source}: feed.tls_cert_file: {cfg.tls_cert_file} (key {cfg.tls_key_file or 'in the same file'}):"
                f" not a PEM certificate and its key ({_reason(err)})"
            ) from None
    return ctx


def _reason(err: BaseException) -> str:
    return str(getattr(err, "reason", None) or getattr(err, "strerror", None) or err)[:120]


def warn_if_clear(url: BrokerUrl, ctx: ssl.SSLContext | None, kind: str) -> None:
    """A broker off this host reached without TLS: fixes and the login cross the network readable."""
    if ctx is None and not is_loopback(url.host):
        warn(
            f"the {kind} feed reaches {url.server} without TLS: anyone on the path can read the login and"
            f" inject fixes (use {'mqtts' if kind == 'mqtt' else 'tls'}:// and feed.tls_ca_file; docs/inputs.md)"
        )


def warn(message: str) -> None:
    """One line on stderr: the service's journal (a feed has no flight-log handle)."""
    print(f"warning: feed: {' '.join(message.split())}", file=sys.stderr, flush=True)


class Backoff:
    """Exponential reconnect delays, capped, with jitter: ``first_s``, then doubling up to ``cap_s``.

    Each delay is drawn in [d/2, d] ("equal jitter"), so a fleet of services that lost one broker at
    the same moment do not all knock on its door again at the same moment.
    """

    def __init__(self, first_s: float = 0.2, cap_s: float = 30.0, rng: random.Random | None = None) -> None:
        self.first_s, self.cap_s = float(first_s), float(cap_s)
        self._rng = rng or random.Random()
        self._n = 0

    def next(self) -> float:
        d = min(self.cap_s, self.first_s * 2.0 ** min(self._n, 60))
        self._n += 1
        return d * (0.5 + 0.5 * self._rng.random())

    def reset(self) -> None:
        self._n = 0
