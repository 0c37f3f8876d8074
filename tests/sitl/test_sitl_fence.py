"""Geofence over the mission protocol (MAVSDK GeofenceAsync) and PX4's navigator behaviour."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.telemetry import FlightMode
from mavsdk_util import run
from sitl_harness import HOME, flying_fleet

from gcs.geo import destination, distance_m
from sitl.geofence import FenceItem, VehicleFence

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


def _square(center, half_m: float) -> list[tuple[float, float]]:
    """Square corners ``half_m`` east/west and north/south of a centre (via pyproj)."""
    out = []
    for az in (45.0, 135.0, 225.0, 315.0):
        lat, lon = destination(center[0], center[1], az, half_m * 2**0.5)
        out.append((float(lat), float(lon)))
    return out


async def _until(pred, timeout_s: float) -> None:
    async def loop() -> None:
        while not pred():
            await asyncio.sleep(0.05)

    await asyncio.wait_for(loop(), timeout_s)


def test_vehicle_fence_semantics_plain_data() -> None:
    """Inside some inclusion and outside every exclusion, as PX4's geofence.cpp."""
    sq = _square(HOME, 100.0)
    items = [FenceItem(5001, 0, 4, 0, la, lo, 0.0) for la, lo in sq]
    ex_lat, ex_lon = destination(HOME[0], HOME[1], 90.0, 50.0)
    items.append(FenceItem(5004, 0, 20.0, 0, float(ex_lat), float(ex_lon), 0.0))
    f = VehicleFence(items)
    assert f.contains(HOME[0], HOME[1])
    assert not f.contains(float(ex_lat), float(ex_lon))  # centre of the exclusion circle
    lat, lon = destination(HOME[0], HOME[1], 90.0, 75.0)  # 25 m from circle centre: outside it, inside square
    assert f.contains(float(lat), float(lon))
    lat, lon = destination(HOME[0], HOME[1], 0.0, 110.0)  # north of the square
    assert not f.contains(float(lat), float(lon))
    assert VehicleFence([]).contains(0.0, 0.0)  # no fence: anywhere


def test_upload_download_clear_and_reposition_outside_not_flown() -> None:
    async def body() -> None:
        async with flying_fleet([HOME], time_scale=4.0, params={"MIS_TAKEOFF_ALT": 10.0}) as (fleet, (link,)):
            v = fleet.vehicles[0]
            await link.wait_healthy()
            sq = _square(HOME, 100.0)
            c_lat, c_lon = destination(HOME[0], HOME[1], 270.0, 60.0)
            data = GeofenceData(
                [Polygon([Point(la, lo) for la, lo in sq], FenceType.INCLUSION)],
                [Circle(Point(float(c_lat), float(c_lon)), 15.0, FenceType.EXCLUSION)],
            )
            await link.geofence.upload_geofence(data)
            got = await link.geofence.download_geofence()
            assert len(got.polygons) == 1 and len(got.circles) == 1
            flat = [c for p in got.polygons[0].points for c in (p.latitude_deg, p.longitude_deg)]
            assert flat == pytest.approx([c for pt in sq for c in pt], abs=1e-7)  # 1e-7 deg wire resolution
            assert got.polygons[0].fence_type == FenceType.INCLUSION
            assert got.circles[0].radius == pytest.approx(15.0)
            assert got.circles[0].fence_type == FenceType.EXCLUSION
            assert v.fence.active

            texts: list[str] = []

            async def watch() -> None:
                async for st in link.telemetry.subscribe_status_text():
                    texts.append(st.text)

            task = asyncio.ensure_future(watch())
            await link.action.arm()
            await link.action.takeoff()
            await _until(lambda: v.alt_rel_m > 9.7 and v.nav.value == "hold", 20)
            here = v.lat_lon
            odo = v.kin.odometer_m
            out_lat, out_lon = destination(HOME[0], HOME[1], 0.0, 150.0)  # 50 m north of the fence
            assert await link.reposition(float(out_lat), float(out_lon), HOME[2] + 10.0) == 0  # ACK accepted, as PX4
            await asyncio.sleep(1.0)
            assert "Reposition is outside geofence" in texts
            assert float(distance_m(v.lat_lon[0], v.lat_lon[1], here[0], here[1])) < 0.5
            assert v.kin.odometer_m - odo < 0.5
            assert (await link.telemetry.flight_mode()) == FlightMode.HOLD
            # inside the exclusion circle: also refused
            assert await link.reposition(float(c_lat), float(c_lon), HOME[2] + 10.0) == 0
            await asyncio.sleep(0.5)
            assert texts.count("Reposition is outside geofence") == 2
            # an allowed target is flown
            in_lat, in_lon = destination(HOME[0], HOME[1], 0.0, 60.0)
            assert await link.reposition(float(in_lat), float(in_lon), HOME[2] + 10.0) == 0
            await _until(lambda: float(distance_m(v.lat_lon[0], v.lat_lon[1], in_lat, in_lon)) < 1.0, 20)
            task.cancel()
            await link.geofence.clear_geofence()
            got = await link.geofence.download_geofence()
            assert got.polygons == [] and got.circles == []
            assert not v.fence.active

    run(body(), 55)


def test_breach_in_flight_triggers_gf_action_return() -> None:
    async def body() -> None:
        async with flying_fleet(
            [HOME], time_scale=10.0, params={"MIS_TAKEOFF_ALT": 8.0, "GF_ACTION": 3, "RTL_RETURN_ALT": 15.0}
        ) as (fleet, (link,)):
            v = fleet.vehicles[0]
            await link.wait_healthy()
            await link.geofence.upload_geofence(
                GeofenceData([Polygon([Point(a, b) for a, b in _square(HOME, 100.0)], FenceType.INCLUSION)], [])
            )
            await link.action.arm()
            await link.action.takeoff()
            await _until(lambda: v.alt_rel_m > 7.7 and v.nav.value == "hold", 20)
            lat, lon = destination(HOME[0], HOME[1], 90.0, 80.0)
            assert await link.reposition(float(lat), float(lon), HOME[2] + 8.0) == 0
            await _until(lambda: float(distance_m(v.lat_lon[0], v.lat_lon[1], lat, lon)) < 1.0, 20)
            # shrink the fence so the vehicle is now 30 m outside it: breach -> GF_ACTION 3 (return)
            await link.geofence.upload_geofence(
                GeofenceData([Polygon([Point(a, b) for a, b in _square(HOME, 50.0)], FenceType.INCLUSION)], [])
            )
            await _until(lambda: v.nav.value == "rtl", 5)
            await asyncio.sleep(1.2)
            assert (await link.telemetry.flight_mode()) == FlightMode.RETURN_TO_LAUNCH
            await _until(lambda: not v.armed, 45)
            assert float(distance_m(v.lat_lon[0], v.lat_lon[1], HOME[0], HOME[1])) < 1.0

    run(body(), 58)
