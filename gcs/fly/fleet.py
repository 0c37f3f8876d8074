"""Concurrent calls over the fleet: one task per vehicle, each with its own timeout.

``await each(links, fn, timeout_s)`` returns a result per vehicle id; a vehicle
that hangs past its timeout or raises gets a failed :class:`CommandResult` and
never delays the others beyond that timeout (the calls run concurrently and
each vehicle's MAVSDK calls use its own threads, see :mod:`gcs.fly.vehicle`).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Iterable
from typing import Any

from .vehicle import CommandResult, UavLink


async def _one(link: UavLink, name: str, fn: Callable[[UavLink], Awaitable[Any]], timeout_s: float) -> Any:
    t0 = time.monotonic()
    try:
        return await asyncio.wait_for(fn(link), timeout_s)
    except TimeoutError:
        return CommandResult(
            link.id, name, False, "TIMEOUT", time.monotonic() - t0, detail=f"no result within {timeout_s:g} s"
        )
    except asyncio.CancelledError:
        raise
    except Exception as err:  # one vehicle's error is its own result, never the fleet's
        return CommandResult(link.id, name, False, type(err).__name__, time.monotonic() - t0, detail=str(err)[:300])


async def each(
    links: Iterable[UavLink], fn: Callable[[UavLink], Awaitable[Any]], timeout_s: float, name: str = "call"
) -> dict[str, Any]:
    """Run ``fn(link)`` for every link at once; ``{vehicle id: result or failed CommandResult}``."""
    links = list(links)
    results = await asyncio.gather(*(_one(link, name, fn, timeout_s) for link in links))
    return {link.id: r for link, r in zip(links, results)}
