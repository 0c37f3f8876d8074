"""UE fix sources as async iterators: replay (CSV, GeoLife), the synthetic crowd, live UDP JSON lines.

:func:`open_feed` builds the one the fleet file (or the command line) asks for.
"""

from __future__ import annotations

from ..config import Fleet
from ..errors import InputError
from .base import BadFix, Collector, DropCounter, Fix, FixFeed, Window, collect, parse_fix
from .replay import ReplayFeed, geolife_feed
from .synthetic import SyntheticFeed, crowd_area
from .udp import UdpFeed

__all__ = [
    "BadFix",
    "Collector",
    "DropCounter",
    "Fix",
    "FixFeed",
    "ReplayFeed",
    "SyntheticFeed",
    "UdpFeed",
    "Window",
    "collect",
    "open_feed",
    "parse_fix",
]


def open_feed(
    fleet: Fleet,
    duration_s: float,
    *,
    kind: str | None = None,
    path: str | None = None,
    speedup: float | None = None,
    bind: str | None = None,
) -> FixFeed:
    """The feed of ``fleet.feed``, with command-line overrides; ``speedup=inf`` replays as fast as consumed."""
    cfg = fleet.feed
    kind = kind or cfg.kind
    path = path or cfg.path
    speed = cfg.speedup if speedup is None else speedup
    if kind == "synthetic":
        return SyntheticFeed(fleet, cfg.ues, duration_s, fleet.sample_interval_s, speed, seed=cfg.seed)
    if kind == "csv":
        if not path:
            raise InputError("feed: kind csv needs a path (--feed csv:PATH)")
        return ReplayFeed.from_csv(path, speed)
    if kind == "geolife":
        if not path:
            raise InputError("feed: kind geolife needs a path (--feed geolife:DIR)")
        lat, lon, side = crowd_area(fleet)
        return geolife_feed(path, speed, centre=(lat, lon) if cfg.recentre else None, area_m=side, seed=cfg.seed)
    if kind == "udp":
        return UdpFeed(
            bind or cfg.bind, max_datagram_bytes=cfg.max_datagram_bytes, max_clock_skew_s=cfg.max_clock_skew_s
        )
    raise InputError(f"feed: unknown kind {kind!r}; expected synthetic, csv, geolife or udp")


def parse_feed_arg(text: str) -> tuple[str, str | None]:
    """``--feed synthetic | csv:PATH | geolife:DIR | udp[:HOST:PORT]`` -> (kind, path-or-bind)."""
    kind, _, rest = text.partition(":")
    kind = kind.strip().lower()
    if kind not in ("synthetic", "csv", "geolife", "udp"):
        raise InputError(f"--feed: unknown kind {kind!r}; expected synthetic, csv:PATH, geolife:DIR or udp[:HOST:PORT]")
    return kind, (rest or None)
