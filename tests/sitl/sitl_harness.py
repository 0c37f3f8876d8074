"""Shared pieces of the SITL end-to-end tests: the home and a fleet + MAVSDK harness.

A plain module (not conftest) so that ``from sitl_harness import ...`` cannot pick up another
directory's conftest when the whole suite runs in one pytest process.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator, Sequence

from mavsdk_util import Link, connect, free_udp_ports

from sitl.runner import SimFleet

HOME = (39.98450, 116.31550, 50.0)  # sim-3.yaml's first home (Tsinghua, Beijing)


@contextlib.asynccontextmanager
async def flying_fleet(
    homes: Sequence[tuple[float, float, float]] = (HOME,), **kwargs
) -> AsyncIterator[tuple[SimFleet, list[Link]]]:
    """Start a fleet on free ports, connect one Mavsdk per vehicle, tear down in order."""
    ports = free_udp_ports(len(homes))
    links: list[Link] = []
    async with SimFleet.start(list(homes), ports=ports, **kwargs) as fleet:
        try:
            for port, v in zip(ports, fleet.vehicles):
                links.append(await connect(port, v.system_id))
            yield fleet, links
        finally:
            for link in links:
                link.close()
