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


@asynccontextmanager
async def live_view(log: FlightLog, opts: UiOptions, title: str) -> AsyncIterator[str]:
    """While inside, every record ``log`` writes is also streamed to the page; yields the page's URL."""
    hub = Hub()
    log.tap(hub.publish)
    async with serve(hub, opts, mode="live", title=title) as url:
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
