"""Connecting to a vehicle that is still booting (real MAVSDK, built-in SITL).

Real PX4 streams telemetry from its autopilot component before MAVSDK has read its first HEARTBEAT, so
``System.has_autopilot()`` turns true while ``autopilot_type()`` still reads GENERIC. A service started before
(or together with) its vehicles then judged every PX4 vehicle "autopilot generic" and refused it. The built-in
simulator shows the same when the service listens first and the vehicle boots after: a vehicle is connected
only once its autopilot's type is known.
"""

from __future__ import annotations

import asyncio

import pytest

from gcs.config import parse_fleet
from gcs.fly.demo import demo_fleet_dict, free_udp_ports
from gcs.fly.vehicle import UavLink

pytestmark = pytest.mark.sitl


@pytest.mark.parametrize("autopilot", ["px4", "auto"])
def test_a_vehicle_booting_after_the_service_listens_is_known_as_px4(autopilot: str) -> None:
    from sitl.runner import SimFleet, specs_from_fleet

    spec = demo_fleet_dict(free_udp_ports(3))
    for v in spec["vehicles"]:
        v["autopilot"] = autopilot
    fleet = parse_fleet(spec, "<race fleet>")

    async def main() -> list[str]:
        links = [UavLink(v, fleet) for v in fleet.vehicles]
        connecting = asyncio.gather(*(link.connect(10.0) for link in links))
        await asyncio.sleep(0.3)  # the service listens before the vehicles boot
        try:
            async with SimFleet.start(vehicles=specs_from_fleet(fleet)):
                await connecting
                return [link.autopilot for link in links]
        finally:
            for link in links:
                await link.close()

    assert asyncio.run(main()) == ["px4", "px4", "px4"]
