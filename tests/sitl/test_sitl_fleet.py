"""Several vehicles in one simulator process, each flown through its own Mavsdk instance."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk_util import connect, free_udp_ports, run
from sitl_harness import HOME

from gcs.config import load_fleet
from gcs.geo import destination, distance_m
from sitl.runner import SimFleet, port_of, specs_from_fleet, spread_homes

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


def test_spread_homes_and_fleet_file_mapping(tmp_path) -> None:
    homes = spread_homes(*HOME, 4, 20.0)
    d = distance_m(
        [h[0] for h in homes[:-1]], [h[1] for h in homes[:-1]], [h[0] for h in homes[1:]], [h[1] for h in homes[1:]]
    )
    assert d == pytest.approx([20.0] * 3, abs=1e-6)
    assert port_of("udpin://0.0.0.0:14541") == 14541
    with pytest.raises(ValueError):
        port_of("udpin://0.0.0.0")
    from pathlib import Path

    fleet = load_fleet(Path(__file__).resolve().parents[2] / "fleet_configs" / "sim-3.yaml")
    cfgs = specs_from_fleet(fleet)
    assert [(c.system_id, c.port) for c in cfgs] == [(1, 14540), (2, 14541), (3, 14542)]
    assert cfgs[1].home_lon_deg == fleet.vehicles[1].home.lon


def test_three_vehicles_distinct_ids_fly_concurrently() -> None:
    async def body() -> None:
        ids = [11, 12, 13]
        homes = spread_homes(*HOME, 3, 10.0)
        ports = free_udp_ports(3)
        links = []
        async with SimFleet.start(
            homes, ports=ports, system_ids=ids, time_scale=5.0, params={"MIS_TAKEOFF_ALT": 6.0}
        ) as fleet:
            try:
                links = list(await asyncio.gather(*(connect(p, i) for p, i in zip(ports, ids))))
                assert [lk.system_id for lk in links] == ids
                await asyncio.gather(*(lk.wait_healthy() for lk in links))
                await asyncio.gather(*(lk.action.arm() for lk in links))
                await asyncio.gather(*(lk.action.takeoff() for lk in links))
                while not all(v.alt_rel_m > 5.8 and v.nav.value == "hold" for v in fleet.vehicles):
                    await asyncio.sleep(0.05)
                targets = [destination(h[0], h[1], 30.0 * (k + 1), 60.0) for k, h in enumerate(homes)]
                results = await asyncio.gather(
                    *(
                        lk.reposition(float(t[0]), float(t[1]), HOME[2] + 15.0 + k)
                        for k, (lk, t) in enumerate(zip(links, targets))
                    )
                )
                assert results == [0, 0, 0]
                while not all(
                    float(distance_m(v.lat_lon[0], v.lat_lon[1], t[0], t[1])) < 1.0
                    for v, t in zip(fleet.vehicles, targets)
                ):
                    await asyncio.sleep(0.05)
                await asyncio.sleep(0.5)
                for k, (lk, t) in enumerate(zip(links, targets)):
                    pos = await lk.telemetry.position()  # each Mavsdk sees its own vehicle only
                    assert float(distance_m(pos.latitude_deg, pos.longitude_deg, t[0], t[1])) < 2.0
                    assert pos.absolute_altitude_m == pytest.approx(HOME[2] + 15.0 + k, abs=0.5)
                    assert await lk.mavsdk.system_count() == 1
            finally:
                for lk in links:
                    lk.close()

    run(body(), 50)
