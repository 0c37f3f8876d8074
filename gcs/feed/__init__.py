"""UE fix sources as async iterators: replay (CSV, GeoLife), the synthetic crowd, live UDP JSON lines.

Every module of this package that defines a feed registers its kind in
:mod:`gcs.feed.registry` when imported; importing the package imports them all,
so :func:`open_feed` knows every kind without a list to keep up to date.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import TYPE_CHECKING

from ..errors import InputError
from .base import BadFix, Collector, DropCounter, Fix, FixFeed, Window, collect, parse_fix
from .registry import KINDS, FeedRequest, parse_feed_arg, usage
from .replay import ReplayFeed, geolife_feed
from .synthetic import SyntheticFeed
from .udp import UdpFeed

if TYPE_CHECKING:
    from ..config import Fleet

for _mod in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_mod.name}")

__all__ = [
    "KINDS",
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
    "geolife_feed",
    "open_feed",
    "parse_feed_arg",
    "parse_fix",
    "usage",
    "FeedRequest",
]


def open_feed(
    fleet: Fleet,
    duration_s: float,
    *,
    kind: str | None = None,
    arg: str | None = None,
    speedup: float | None = None,
    source: str = "<fleet>",
) -> FixFeed:
    """The feed of ``fleet.feed`` (read from ``source``), or ``kind``/``arg`` from ``--feed``.

    ``speedup=inf`` replays as fast as the consumer takes fixes.
    """
    cfg = fleet.feed
    name = kind or cfg.kind
    if name not in KINDS:
        raise InputError(f"{source}: feed.kind: unknown kind {name!r}; expected {usage()}")
    if kind is None or kind == cfg.kind:
        arg = arg or cfg.path
    speed = cfg.speedup if speedup is None else speedup
    return KINDS[name].open(FeedRequest(name, fleet, arg, duration_s, speed, source))
