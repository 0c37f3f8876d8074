"""Concurrent calls over the fleet: one task per vehicle, each with its own timeout.

``await each(links, fn, timeout_s)`` returns a result per vehicle id; a vehicle
that hangs past its timeout or raises gets a failed
:class:`~gcs.fly.vehicle.CommandResult` (:func:`gcs.fly.vehicle.failed`) and never
delays the others beyond that timeout (the calls run concurrently; commands need
no thread, and each link has its own MAVSDK instance, see :mod:`gcs.fly.vehicle`).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Iterable
from typing import Any

from .vehicle import UavLink, failed


async def _one(link: UavLink, name: str, fn: Callable[[UavLink], Awaitable[Any]], timeout_s: float) -> Any:
    t0 = time.monotonic()
    try:
        return await asyncio.wait_for(fn(link), timeout_s)
    except asyncio.CancelledError:
        raise
    except Exception as err:  # one vehicle's error (or timeout) is its own result, never the fleet's
        return failed(link.id, name, err, t0)


async def each(
    links: Iterable[UavLink], fn: Callable[[UavLink], Awaitable[Any]], timeout_s: float, name: str = "call"
) -> dict[str, Any]:
    """Run ``fn(link)`` for every link at once; ``{vehicle id: result or failed CommandResult}``."""
    links = list(links)
    results = await asyncio.gather(*(_one(link, name, fn, timeout_s) for link in links))
    return {link.id: r for link, r in zip(links, results)}
