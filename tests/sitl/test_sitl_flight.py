"""End-to-end: MAVSDK 4.x connects to the built-in SITL, sees it healthy, flies it (loopback UDP)."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.plugins.telemetry import FlightMode, LandedState
from mavsdk_util import run
from sitl_harness import HOME, flying_fleet

from gcs.geo import destination, distance_m

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


async def _until(pred, timeout_s: float, poll_s: float = 0.05) -> None:
    async def loop() -> None:
        while not pred():
            await asyncio.sleep(poll_s)

    await asyncio.wait_for(loop(), timeout_s)


def test_connect_health_home_and_identity() -> None:
    async def body() -> None:
        async with flying_fleet([HOME]) as (fleet, (link,)):
            await link.wait_healthy()
            home = await link.telemetry.home()
            assert home.latitude_deg == pytest.approx(HOME[0], abs=1e-7)
            assert home.longitude_deg == pytest.approx(HOME[1], abs=1e-7)
            assert home.absolute_altitude_m == pytest.approx(HOME[2], abs=0.01)
            assert link.system_id == 1
            assert await link.system.is_connected()
            assert (await link.telemetry.landed_state()) == LandedState.ON_GROUND
            assert not await link.telemetry.armed()
            bat = await link.telemetry.battery()
            assert bat.remaining_percent == pytest.approx(100.0, abs=1.0)
            # BAT1_N_CELLS=4 full at BAT1_V_CHARGED=4.05 V/cell, no load on the ground
            assert bat.voltage_v == pytest.approx(4 * 4.05, abs=0.05)

    run(body(), 40)


def test_arm_takeoff_reposition_frame5_arrives_then_rtl_disarms() -> None:
    async def body() -> None:
        async with flying_fleet([HOME], time_scale=10.0) as (fleet, (link,)):
            v = fleet.vehicles[0]
            await link.wait_healthy()
            await link.action.arm()
            assert await link.action.get_takeoff_altitude() == pytest.approx(2.5)  # PX4 MIS_TAKEOFF_ALT default
            await link.action.set_takeoff_altitude(10.0)
            await link.action.takeoff()
            await _until(lambda: v.alt_rel_m > 9.7 and v.nav.value == "hold", 20)
            await asyncio.sleep(0.5)  # GLOBAL_POSITION_INT streams at 5 Hz
            pos = await link.telemetry.position()
            assert pos.relative_altitude_m == pytest.approx(10.0, abs=0.5)
            # 120 m north-east, 20 m above home, at the fleet's cruise of 10 m/s (Airframe default)
            lat, lon = destination(HOME[0], HOME[1], 45.0, 120.0)
            result = await link.reposition(float(lat), float(lon), HOME[2] + 20.0)
            assert result == 0  # MAV_RESULT_ACCEPTED
            await _until(
                lambda: float(distance_m(v.lat_lon[0], v.lat_lon[1], lat, lon)) < 1.0 and v.kin.ground_speed_m_s < 0.2,
                30,
            )
            assert v.alt_amsl_m == pytest.approx(HOME[2] + 20.0, abs=0.3)
            await asyncio.sleep(0.5)
            pos = await link.telemetry.position()
            assert float(distance_m(pos.latitude_deg, pos.longitude_deg, lat, lon)) < 1.5
            assert pos.absolute_altitude_m == pytest.approx(HOME[2] + 20.0, abs=0.5)
            assert (await link.telemetry.flight_mode()) == FlightMode.HOLD
            await link.action.return_to_launch()
            await _until(lambda: not v.armed, 60)
            assert float(distance_m(v.lat_lon[0], v.lat_lon[1], HOME[0], HOME[1])) < 1.0
            assert v.alt_rel_m == pytest.approx(0.0, abs=0.05)
            await asyncio.sleep(1.2)  # HEARTBEAT / EXTENDED_SYS_STATE at 1 Hz
            assert not await link.telemetry.armed()
            assert (await link.telemetry.landed_state()) == LandedState.ON_GROUND

    run(body(), 55)


def test_speed_and_climb_limits_hold_during_a_long_leg() -> None:
    """A 300 m leg at MPC_XY_CRUISE=8 takes at least 300/8 s simulated, and no sample exceeds 8 m/s."""

    async def body() -> None:
        async with flying_fleet([HOME], time_scale=8.0, params={"MPC_XY_CRUISE": 8.0, "MIS_TAKEOFF_ALT": 5.0}) as (
            fleet,
            (link,),
        ):
            v = fleet.vehicles[0]
            await link.wait_healthy()
            await link.action.arm()
            await link.action.takeoff()
            await _until(lambda: v.alt_rel_m > 4.8 and v.nav.value == "hold", 20)
            lat, lon = destination(HOME[0], HOME[1], 180.0, 300.0)
            t0 = v.t_sim_s
            max_v, max_vz = 0.0, 0.0

            def sample() -> bool:
                nonlocal max_v, max_vz
                max_v = max(max_v, v.kin.ground_speed_m_s)
                max_vz = max(max_vz, v.kin.vz_m_s)
                return float(distance_m(v.lat_lon[0], v.lat_lon[1], lat, lon)) < 1.0

            assert await link.reposition(float(lat), float(lon), HOME[2] + 35.0) == 0
            await _until(sample, 40, poll_s=0.01)
            elapsed = v.t_sim_s - t0
            assert max_v <= 8.0 + 1e-6
            assert max_vz <= 3.0 + 1e-6  # MPC_Z_VEL_MAX_UP = airframe climb_rate_m_s
            # lower bound: cruise the whole way; upper: plus accelerating/braking at 3 m/s^2 (8/3 s each)
            assert 300.0 / 8.0 <= elapsed <= 300.0 / 8.0 + 2 * 8.0 / 3.0 + 1.0
            assert v.kin.odometer_m == pytest.approx(300.0, abs=1.0)

    run(body(), 55)


def test_nan_as_int_denied_and_unknown_command_unsupported() -> None:
    async def body() -> None:
        async with flying_fleet([HOME]) as (fleet, (link,)):
            v = fleet.vehicles[0]
            await link.wait_healthy()
            lon = int(HOME[1] * 1e7)
            ack = await link.command_int(192, 5, (-1.0, 1.0, 0.0, float("nan")), 0x7FFFFFFF, lon, 60.0)
            assert ack["result"] == 2  # x = INT32_MAX (NaN as int): DENIED
            ack = await link.command_long(31010, (1.0,))  # MAV_CMD_USER_1: nobody implements it
            assert ack["result"] == 3  # UNSUPPORTED, not silence
            assert [c.result for c in v.commands if c.command in (192, 31010)] == [2, 3]

    run(body(), 40)


def test_land_command_and_landed_state_sequence() -> None:
    async def body() -> None:
        async with flying_fleet([HOME], time_scale=4.0, params={"MIS_TAKEOFF_ALT": 6.0}) as (fleet, (link,)):
            v = fleet.vehicles[0]
            await link.wait_healthy()
            await link.action.arm()
            await link.action.takeoff()
            seen = []

            async def watch() -> None:
                async for s in link.telemetry.subscribe_landed_state():
                    if not seen or seen[-1] != s:
                        seen.append(s)

            task = asyncio.ensure_future(watch())
            await _until(lambda: v.alt_rel_m > 5.8, 20)
            await asyncio.sleep(1.2)
            await link.action.land()
            await _until(lambda: not v.armed, 40)
            await asyncio.sleep(1.5)
            task.cancel()
            assert LandedState.IN_AIR in seen and LandedState.LANDING in seen
            assert seen[-1] == LandedState.ON_GROUND
            assert seen.index(LandedState.IN_AIR) < seen.index(LandedState.LANDING)

    run(body(), 55)
