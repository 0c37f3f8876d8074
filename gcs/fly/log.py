"""The flight log: JSON lines, one record per event, flushed and fsync'd as it is written.

Crash safety is the point: a run killed with SIGKILL or a power cut leaves a
log whose every complete line is a valid record (a half-written last line is
skipped by :func:`read_log` and counted). Every record has ``type``,
``wall_t`` (Unix seconds) and, when the controller knows it, ``feed_t`` (the
feed's clock) and ``period``. The record types are listed in
``docs/controller.md``; :mod:`gcs.fly.report` reads them back.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

LOG_VERSION = 1


def _clean(obj: Any) -> Any:
    """JSON-safe copy: numpy to Python, NaN/inf to None (strict JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if hasattr(obj, "to_dict"):
        return _clean(obj.to_dict())
    return obj


class FlightLog:
    """Append-only JSON-lines writer. ``path=None`` keeps records in memory only (tests, dry-run without --log).

    ``keep_records=False``: do not also keep every record in :attr:`records` (a service running for
    days would grow without bound; ``gcs fly`` reads nothing back).
    """

    def __init__(self, path: str | Path | None, fsync: bool = True, keep_records: bool = True) -> None:
        self.path = Path(path) if path is not None else None
        self.fsync = fsync
        self.keep_records = keep_records
        self.records: list[dict[str, Any]] = []
        self._taps: list[Callable[[dict[str, Any]], None]] = []
        self._fh = None
        if self.path is not None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._fh = open(self.path, "w", encoding="utf-8")
            except OSError as err:
                raise InputError(f"{self.path}: cannot write flight log: {err.strerror or err}") from None

    def write(self, type_: str, **fields: Any) -> dict[str, Any]:
        rec = _clean({"type": type_, "wall_t": round(time.time(), 3), **fields})
        if self.keep_records:
            self.records.append(rec)
        if self._fh is not None:
            self._fh.write(json.dumps(rec, separators=(",", ":"), allow_nan=False) + "\n")
            self._fh.flush()
            if self.fsync:
                os.fsync(self._fh.fileno())
        for tap in self._taps:
            tap(rec)
        return rec

    def tap(self, fn: Callable[[dict[str, Any]], None]) -> None:
        """Call ``fn(record)`` after each record is on disk (the operator view's feed). ``fn`` must not block:
        :class:`gcs.ui.hub.Hub` only enqueues."""
        self._taps.append(fn)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    @property
    def closed(self) -> bool:
        return self._fh is None

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class LogContents:
    """Records of a log plus how many lines could not be read (a torn last line after a crash)."""

    records: list[dict[str, Any]]
    bad_lines: int = 0
    bad_line_numbers: list[int] = field(default_factory=list)

    def of(self, type_: str) -> list[dict[str, Any]]:
        return [r for r in self.records if r.get("type") == type_]

    def first(self, type_: str) -> dict[str, Any] | None:
        return next((r for r in self.records if r.get("type") == type_), None)

    @property
    def complete(self) -> bool:
        """True when the run closed its log normally (an ``end`` record is present)."""
        return self.first("end") is not None


def iter_log(path: str | Path) -> Iterator[tuple[int, dict[str, Any] | None]]:
    """(line number, record or None if unreadable) for every non-blank line."""
    path = Path(path)
    try:
        fh = open(path, "rb")
    except OSError as err:
        raise InputError(f"{path}: cannot read flight log: {err.strerror or err}") from None
    with fh:
        for n, raw in enumerate(fh, start=1):
            if not raw.strip():
                continue
            try:
                rec = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError):
                yield n, None
                continue
            yield n, rec if isinstance(rec, dict) and "type" in rec else None


def read_log(path: str | Path) -> LogContents:
    """All readable records of a flight log; unreadable lines are counted, not fatal."""
    out = LogContents([])
    for n, rec in iter_log(path):
        if rec is None:
            out.bad_lines += 1
            out.bad_line_numbers.append(n)
        else:
            out.records.append(rec)
    if not out.records:
        raise InputError(f"{path}: no readable flight-log records")
    return out
