"""``--ui`` for a live run: tap the flight log into a :class:`~gcs.ui.hub.Hub` and serve it beside the flight."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from typing import Any

from ..fly.controller import Controller, RunSummary, default_executor_threads
from ..fly.log import FlightLog
from .hub import Hub
from .server import UiOptions, serve

#: Live records reach the page this much later than the log (a burst is projected in one go, after the tick).
LIVE_DEFER_S = 0.25


@asynccontextmanager
async def live_view(
    log: FlightLog, opts: UiOptions, title: str, *, hub: Hub | None = None, announce: bool = True
) -> AsyncIterator[str]:
    """While inside, every record ``log`` writes is also streamed to the page; yields the page's URL."""
    hub = hub or Hub(report_only_watched=True, defer_s=LIVE_DEFER_S, report_path=log.path)
    log.tap(hub.publish)
    async with serve(hub, opts, mode="live", title=title, announce=announce) as url:
        yield url


def run_with_view(controller: Controller, opts: UiOptions, title: str) -> RunSummary:
    """:func:`gcs.fly.controller.run` with the operator view served in the same event loop."""

    async def main() -> Any:
        asyncio.get_running_loop().set_default_executor(
            ThreadPoolExecutor(default_executor_threads(len(controller.fleet.vehicles)))
        )
        async with live_view(controller.log, opts, title):
            return await controller.run()

    summary: RunSummary = asyncio.run(main())
    return summary


@asynccontextmanager
async def watched_by_browser(log: FlightLog) -> AsyncIterator[Hub]:
    """Serve ``log`` on a free loopback port with a headless chromium connected (benchmarks); yields the hub."""
    from .browser import headless_chromium

    hub = Hub(report_only_watched=True, defer_s=LIVE_DEFER_S, report_path=log.path)
    async with live_view(log, UiOptions("127.0.0.1", 0), "bench", hub=hub, announce=False) as url:
        with headless_chromium(url):
            for _ in range(200):  # until the page has subscribed (at most ~20 s on a loaded machine)
                if hub.subscribers:
                    break
                await asyncio.sleep(0.1)
            yield hub
