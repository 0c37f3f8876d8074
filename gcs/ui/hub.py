"""Fan-out of flight-log records to browsers: never blocks the writer, never lets one browser slow another.

:meth:`Hub.publish` is what :meth:`gcs.fly.log.FlightLog.tap` calls inside the control loop: it only
appends the record to a list and sets an event. The hub's own task does the work later -- projects
the records for the page (:func:`gcs.ui.records.to_ui`, in a worker thread when a record carries
per-UE arrays), serialises each once, keeps it in the backlog a new browser is sent first, and puts
it on every subscriber's queue. Each queue is bounded and drops its *oldest* entry when full: a stuck
browser loses records (it is told, and reconnects to get the backlog again); the control loop and
the other browsers lose nothing.

After every ``plan`` record (and at ``end``) the hub recomputes the report of the records so far
(:func:`gcs.fly.report.build_report`, the numbers ``gcs report`` prints) in a worker thread, at most
one at a time, and sends its coverage series as a ``ui_report`` message.
"""

from __future__ import annotations

import asyncio
import json
import multiprocessing
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..fly.log import LogContents, _clean, read_log
from ..fly.report import build_report
from .records import Frame, to_ui

#: Records kept per browser before the oldest is dropped (a period of a 50-vehicle run is ~200 records).
QUEUE_SIZE = 2000
#: Browsers streamed to at once; one more drops the oldest (counted in ``Hub.evicted``).
MAX_SUBSCRIBERS = 32
_HEAVY = frozenset({"ues", "prediction", "start"})
_REPORT_AFTER = frozenset({"plan", "end"})


def _dumps(rec: dict[str, Any]) -> str:
    return json.dumps(rec, separators=(",", ":"), allow_nan=False)


class Subscriber:
    """One browser: a bounded queue of serialised records that drops its oldest entry when full."""

    def __init__(self, maxsize: int) -> None:
        self.queue: asyncio.Queue[str] = asyncio.Queue(maxsize)
        self.dropped = 0
        self.closed = False  # dropped by the hub (too many browsers): its stream ends
        self.on_close: Callable[[], object] | None = None  # the server's way to end the stream at once

    def close(self) -> None:
        """End this browser's stream: its reader wakes (an empty message) and sees ``closed``."""
        self.closed = True
        self.put("")
        if self.on_close is not None:
            self.on_close()

    def put(self, msg: str) -> None:
        while self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(msg)

    async def get_batch(self) -> list[str]:
        """Everything queued, waiting for at least one message."""
        out = [await self.queue.get()]
        while not self.queue.empty():
            out.append(self.queue.get_nowait())
        return out


class Hub:
    """Records in (``publish``), projected and serialised records out (``subscribe``)."""

    def __init__(
        self,
        *,
        queue_size: int = QUEUE_SIZE,
        max_subscribers: int = MAX_SUBSCRIBERS,
        report: bool = True,
        report_only_watched: bool = False,
        defer_s: float = 0.0,
        report_path: str | Path | None = None,
    ) -> None:
        self.queue_size = queue_size
        self.max_subscribers = max_subscribers
        self.evicted = 0  # browsers dropped to make room for a newer one
        # live runs: start projecting a burst of records (a period boundary: ues, prediction, plan, commands)
        # this long after its first record, so the hub's work falls after the period's commands are out
        self.defer_s = defer_s
        # the log on disk, when there is one: the report is then `gcs report` of the file, in a worker process
        self.report_path = Path(report_path) if report_path is not None else None
        self._pool: Any = None
        self.report_enabled = report
        # live runs: recompute the report only while a browser is connected (it costs a worker thread)
        self.report_only_watched = report_only_watched
        self._watched = asyncio.Event()
        self.raw: list[dict[str, Any]] = []  # as logged, for the report
        self.backlog: list[str] = []  # as the page reads them
        self.report_msg: str | None = None
        self.frame: Frame | None = None
        self.published = 0
        self._pending: list[dict[str, Any]] = []
        self._wake = asyncio.Event()
        self._subs: dict[Subscriber, None] = {}  # oldest first
        self._report_dirty = asyncio.Event()
        self._report_idle = asyncio.Event()
        self._report_idle.set()
        self._idle = asyncio.Event()
        self._idle.set()
        self._tasks: list[asyncio.Task[None]] = []
        self._warned = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread = 0

    # -- writer side (the control loop) ------------------------------------------
    def publish(self, rec: dict[str, Any]) -> None:
        """Hand over one record. O(1), never blocks, never raises; safe from another thread too."""
        self._pending.append(rec)  # atomic under the GIL
        self.published += 1
        if self._loop is not None and threading.get_ident() != self._loop_thread:
            self._loop.call_soon_threadsafe(self._poke)
        else:
            self._poke()

    def _poke(self) -> None:
        self._idle.clear()
        self._wake.set()

    # -- reader side -------------------------------------------------------------
    def subscribe(self) -> tuple[list[str], Subscriber]:
        """The backlog so far and a queue of everything after it (no gap, no overlap: no await in between)."""
        sub = Subscriber(self.queue_size)
        while len(self._subs) >= self.max_subscribers:
            oldest = next(iter(self._subs))
            self.unsubscribe(oldest)
            oldest.close()
            self.evicted += 1
        self._subs[sub] = None
        self._watched.set()
        return list(self.backlog), sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self._subs.pop(sub, None)
        if not self._subs:
            self._watched.clear()

    @property
    def subscribers(self) -> int:
        return len(self._subs)

    async def drained(self) -> None:
        """Wait until every published record is in the backlog (tests, ``gcs view``)."""
        await self._idle.wait()

    async def settled(self) -> None:
        """Drained, and the report of everything published so far is computed (``gcs view`` serves only then)."""
        await self.drained()
        if self.report_enabled:
            await self._report_idle.wait()

    # -- the hub's own work ---------------------------------------------------------
    def start(self) -> None:
        self._loop, self._loop_thread = asyncio.get_running_loop(), threading.get_ident()
        self._tasks = [asyncio.create_task(self._run(), name="ui-hub")]
        if self.report_enabled:
            self._tasks.append(asyncio.create_task(self._reports(), name="ui-report"))

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self._pool is not None:
            self._pool.terminate()  # a report still running is of no use any more
            self._pool = None

    def _project(self, batch: list[dict[str, Any]]) -> list[str]:
        out = []
        for rec in batch:
            if rec.get("type") == "start" and self.frame is None:
                try:
                    self.frame = Frame.of_start(rec)
                except InputError as err:
                    self._warn(f"operator view: {err}")
            ui = to_ui(rec, self.frame) if self.frame is not None else rec
            out.append(_dumps(ui))
        return out

    async def _run(self) -> None:
        while True:
            await self._wake.wait()
            if self.defer_s:
                await asyncio.sleep(self.defer_s)
            self._wake.clear()
            batch, self._pending = self._pending, []
            if not batch:
                continue
            heavy = any(r.get("type") in _HEAVY for r in batch)
            msgs = await asyncio.to_thread(self._project, batch) if heavy else self._project(batch)
            if self.report_path is None:  # otherwise the report reads the file: no copy kept here
                self.raw.extend(batch)
            self.backlog.extend(msgs)
            for sub in list(self._subs):
                for m in msgs:
                    sub.put(m)
            if self.report_enabled and any(r.get("type") in _REPORT_AFTER for r in batch):
                self._report_idle.clear()
                self._report_dirty.set()
            if not self._pending:
                self._idle.set()

    async def _reports(self) -> None:
        while True:
            await self._report_dirty.wait()
            if self.report_only_watched:
                await self._watched.wait()
            await asyncio.sleep(4 * self.defer_s)  # after the period's commands and their first arrivals
            self._report_dirty.clear()
            try:
                if self.report_path is not None:
                    d = await asyncio.to_thread(
                        self._worker().apply_async(report_of_file, (str(self.report_path),)).get
                    )
                else:
                    d = await asyncio.to_thread(report_summary, LogContents(list(self.raw)))
            except Exception as err:  # a report bug must not take the flight's view down with it
                self._warn(f"operator view: coverage report failed: {type(err).__name__}: {err}")
                d = None
            if d is not None:
                self.report_msg = _dumps(d)
                for sub in list(self._subs):
                    sub.put(self.report_msg)
            if not self._report_dirty.is_set():
                self._report_idle.set()

    def _worker(self) -> Any:
        """One spawned, niced process for the reports: the report's CPU stays out of the controller's GIL."""
        if self._pool is None:
            self._pool = multiprocessing.get_context("spawn").Pool(1, initializer=os.nice, initargs=(10,))
        return self._pool

    def _warn(self, line: str) -> None:
        if not self._warned:
            print(line, file=sys.stderr, flush=True)
            self._warned = True


def report_summary(contents: LogContents) -> dict[str, Any] | None:
    """The ``ui_report`` message: the coverage series and means of :func:`build_report` (None: nothing yet)."""
    try:
        d = build_report(contents).to_dict()
    except InputError:
        return None  # no UE samples or no plan yet
    keys = ("coverage_over_time", "predictive", "reactive", "per_period", "n_ues", "complete")
    out: dict[str, Any] = _clean({"type": "ui_report", "records": len(contents.records), **{k: d[k] for k in keys}})
    return out


def report_of_file(path: str) -> dict[str, Any] | None:
    """:func:`report_summary` of a log file (what the worker process runs)."""
    return report_summary(read_log(path))
