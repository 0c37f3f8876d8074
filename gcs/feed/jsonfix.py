"""The live feeds' one reading of a JSON fix payload: bytes in, admitted fixes out, every drop counted.

A UDP datagram, an MQTT message and a NATS message all carry the same thing: one
or more newline-separated JSON objects ``{"ue_id", "t", "lat", "lon"}``. They go
through :class:`JsonFixReader`, so a hostile payload is counted under the same
reason whichever transport brought it (``oversized``, ``not_utf8``,
``bad_json``, the :func:`~gcs.feed.base.parse_fix` reasons, ``clock_skew``,
``time_backwards``, ``implausible``, ...) and a fix the UDP feed refuses is
refused by the broker feeds too. What is particular to a transport (UDP's
sender allow-list and signatures, a broker's connection) stays in its module.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator

from ..errors import InputError
from .base import BadFix, DropCounter, Fix, parse_fix

MAX_DATAGRAM = 8192
MAX_CLOCK_SKEW_S = 10.0
_MAX_INT_DIGITS = 64  # longer integers are read as floats (huge ones as inf): no int-parsing limit to trip on


def _bounded_int(text: str) -> int | float:
    return int(text) if len(text) <= _MAX_INT_DIGITS else float(text)


def _never_full() -> bool:
    return False


class JsonFixReader:
    """Validates JSON fix payloads into ``counter``: size, text, JSON, fields, wall-clock skew, order, plausibility.

    ``max_clock_skew_s``: a fix whose ``t`` is further than this from the payload's receive time is
    ``clock_skew`` (a live feed's time *is* wall time: a fix stamped an hour ahead, or in 1970, is a
    broken or hostile sender). It is checked *before* the fix reaches the counter's time order, so a
    poisoned ``t`` never becomes a UE's last time (its honest fixes would all be ``time_backwards``).
    Setting it also sets the counter's ``forget_s`` to twice the skew: any fix of a forgotten UE
    that can still pass the skew check is later than the one forgotten.
    """

    def __init__(
        self,
        counter: DropCounter,
        *,
        max_bytes: int = MAX_DATAGRAM,
        max_clock_skew_s: float = MAX_CLOCK_SKEW_S,
    ) -> None:
        if not max_clock_skew_s > 0 or math.isnan(max_clock_skew_s):
            raise InputError(f"feed.max_clock_skew_s: must be positive, got {max_clock_skew_s}")
        self.counter = counter
        self.max_bytes = int(max_bytes)
        self.max_clock_skew_s = float(max_clock_skew_s)
        counter.forget_s = 2.0 * self.max_clock_skew_s

    def oversized(self, data: bytes) -> bool:
        """True (and counted) if ``data`` is longer than ``max_bytes``: such a payload is never parsed."""
        if len(data) > self.max_bytes:
            self.counter.drop("oversized")
            return True
        return False

    def fixes(self, data: bytes, now: float, full: Callable[[], bool] = _never_full) -> Iterator[Fix]:
        """The admitted fixes of one payload (size already checked), lazily: one per good line.

        ``now``: when the payload was received (Unix seconds; a fix without ``t`` is stamped with it).
        ``full``: the caller's queue has no room; asked before each fix is parsed, after the previous
        one was taken, and a line that finds it full is counted as ``queue_full``.
        """
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            self.counter.drop("not_utf8")
            return
        for line in text.splitlines():
            line = line.strip()
            if line:
                fix = self._line(line, now, full)
                if fix is not None:
                    yield fix

    def _line(self, line: str, now: float, full: Callable[[], bool]) -> Fix | None:
        try:
            obj = json.loads(line, parse_int=_bounded_int)
        except (ValueError, RecursionError):  # JSONDecodeError is a ValueError
            self.counter.drop("bad_json")
            return None
        if isinstance(obj, dict) and "t" not in obj:
            obj = {**obj, "t": now}
        if full():
            self.counter.drop("queue_full")
            return None
        try:
            fix = parse_fix(obj)
        except BadFix as err:
            self.counter.drop(err.reason)
            return None
        if abs(fix.t - now) > self.max_clock_skew_s:  # before admit: a poisoned t must not become the UE's last
            self.counter.drop("clock_skew")
            return None
        return self.counter.admit(fix, received_at=now)
