"""Isolation: a vehicle whose MAVSDK calls never return cannot stall the others (real MAVSDK, built-in SITL).

uav1's worker threads are all blocked in calls that never return (what MAVSDK
4.1.0's goto_location does to its caller); uav2 and uav3 must still be commanded
through the fleet layer within their normal latency, and uav1's further calls
must fail fast as WEDGED instead of queueing.
"""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from gcs.fly.demo import demo_fleet, free_udp_ports
from gcs.fly.fleet import each
from gcs.fly.vehicle import UavLink

pytestmark = pytest.mark.sitl


def test_wedged_vehicle_does_not_stall_fleet():
    from sitl.runner import SimFleet, specs_from_fleet

    fleet = demo_fleet(free_udp_ports(3))
    never = threading.Event()

    async def main():
        # the loop's default executor is tiny, as on a 2-core machine: per-vehicle pools must not need it
        from concurrent.futures import ThreadPoolExecutor

        asyncio.get_running_loop().set_default_executor(ThreadPoolExecutor(1))
        async with SimFleet.start(vehicles=specs_from_fleet(fleet)):
            links = [UavLink(v, fleet, threads=2) for v in fleet.vehicles]
            await asyncio.gather(*(l.connect(10) for l in links))
            stuck = links[0]
            hung = [asyncio.ensure_future(stuck._blocking(never.wait, timeout_s=0.2)) for _ in range(2)]
            done = await asyncio.gather(*hung, return_exceptions=True)
            assert all(isinstance(d, asyncio.TimeoutError) for d in done)
            assert stuck.wedged and stuck.busy_threads == 2
            t0 = time.monotonic()
            res = await each(links, lambda l: l.hold(), timeout_s=3.0, name="hold")
            elapsed = time.monotonic() - t0
            never.set()
            await asyncio.sleep(0.1)
            for l in links:
                await l.close()
            return res, elapsed

    res, elapsed = asyncio.run(main())
    assert res["uav1"].result == "WEDGED" and not res["uav1"].ok
    assert res["uav2"].ok and res["uav3"].ok
    assert elapsed < 1.0  # nobody waited for uav1


def test_wedged_shared_link_takes_out_exactly_its_vehicles():
    """Issue 10: isolation is per link. uav1+uav2 share one connection (one Mavsdk); wedge it."""
    from gcs.config import parse_fleet
    from gcs.fly.demo import demo_fleet_dict
    from gcs.fly.vehicle import open_links
    from sitl.runner import SimFleet, specs_from_fleet

    shared, own3, own4 = free_udp_ports(3)
    d = demo_fleet_dict([shared, shared, own3, own4])
    fleet = parse_fleet(d)
    never = threading.Event()

    async def main():
        from concurrent.futures import ThreadPoolExecutor

        asyncio.get_running_loop().set_default_executor(ThreadPoolExecutor(1))
        async with SimFleet.start(vehicles=specs_from_fleet(fleet)):
            links = open_links(fleet.vehicles, fleet, threads=2)
            assert links["uav1"].link is links["uav2"].link and links["uav3"].link is not links["uav4"].link
            await asyncio.gather(*(l.connect(10) for l in links.values()))
            shared_link = links["uav1"].link
            hung = [asyncio.ensure_future(shared_link.blocking(never.wait, timeout_s=0.2)) for _ in range(2)]
            await asyncio.gather(*hung, return_exceptions=True)
            t0 = time.monotonic()
            res = await each(links.values(), lambda l: l.hold(), timeout_s=3.0, name="hold")
            elapsed = time.monotonic() - t0
            wedged = {vid for vid, l in links.items() if l.wedged}
            never.set()
            await asyncio.sleep(0.1)
            for l in links.values():
                await l.close()
            return res, elapsed, wedged

    res, elapsed, wedged = asyncio.run(main())
    assert wedged == {"uav1", "uav2"}
    assert res["uav1"].result == res["uav2"].result == "WEDGED"
    assert res["uav3"].ok and res["uav4"].ok
    assert elapsed < 1.0
