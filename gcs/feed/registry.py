"""The feed kinds: one :class:`FeedKind` per module of :mod:`gcs.feed`, registered when the module is imported.

Adding a feed kind is one new module ``gcs/feed/<kind>.py`` (plus its test)::

    from .base import FixFeed
    from .registry import FeedKind, FeedRequest, register

    class KafkaFeed(FixFeed):
        name = "kafka"
        def __init__(self, url: str) -> None: ...
        async def _raw(self): ...          # yield {"ue_id", "t", "lat", "lon"} mappings

    def _open(req: FeedRequest) -> KafkaFeed:
        return KafkaFeed(req.require_arg("URL"))

    register(FeedKind("kafka", "kafka:URL", "a Kafka topic of JSON fixes", _open, needs_arg=True))

:mod:`gcs.feed` imports every module of the package, so ``gcs fly --feed
kafka:...``, the fleet file's ``feed.kind: kafka`` (with ``feed.path`` as the
argument) and the help text pick the new kind up without another edit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import InputError

if TYPE_CHECKING:
    from ..config import Fleet
    from .base import FixFeed


@dataclass(frozen=True)
class FeedRequest:
    """What a kind's opener gets: the fleet, the argument of ``--feed kind:ARG`` (or the fleet file's), and pacing."""

    kind: str
    fleet: Fleet
    arg: str | None
    duration_s: float
    speedup: float
    source: str = "<fleet>"  # the fleet file, for errors about its feed section

    def require_arg(self, what: str) -> str:
        """The argument, or one line saying how to give it."""
        if not self.arg:
            raise InputError(
                f"{self.source}: feed.path: kind {self.kind} needs {what} (feed.path, or --feed {self.kind}:{what})"
            )
        return self.arg


@dataclass(frozen=True)
class FeedKind:
    """A feed kind: its name, its ``--feed`` usage, one line of help, and how to open it."""

    name: str
    usage: str
    help: str
    open: Callable[[FeedRequest], FixFeed]
    needs_arg: bool = False  # the kind needs feed.path (or --feed kind:ARG)


KINDS: dict[str, FeedKind] = {}


def register(kind: FeedKind) -> FeedKind:
    """Make ``kind`` available to ``--feed`` and the fleet file (one name, one kind)."""
    if kind.name in KINDS and KINDS[kind.name].open is not kind.open:
        raise ValueError(f"feed kind {kind.name!r} registered twice")
    KINDS[kind.name] = kind
    return kind


def usage() -> str:
    """``synthetic | csv:PATH | ...`` for help texts and errors."""
    return " | ".join(k.usage for k in KINDS.values())


def parse_feed_arg(text: str) -> tuple[str, str | None]:
    """``--feed KIND[:ARG]`` -> (kind, arg or None); an unknown kind is one line listing the known ones."""
    kind, _, rest = text.partition(":")
    kind = kind.strip().lower()
    if kind not in KINDS:
        raise InputError(f"--feed: unknown kind {kind!r}; expected {usage()}")
    return kind, (rest or None)
