"""Fault injection through MAVSDK: link loss, command rejection, GPS loss, never armable; params."""

from __future__ import annotations

import asyncio
import time

import pytest
from mavsdk.plugins.action import ActionError, ActionResult
from mavsdk_util import run
from sitl_harness import HOME, flying_fleet

from sitl.faults import Faults

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


async def _health(link):
    """Health once MAVSDK has seen SYS_STATUS (gyro flag) and HOME_POSITION."""

    async def wait():
        async for h in link.telemetry.subscribe_health():
            if h.is_gyrometer_calibration_ok and h.is_home_position_ok:
                return h

    return await asyncio.wait_for(wait(), 10)


def test_link_loss_seen_as_disconnect_and_recovered() -> None:
    async def body() -> None:
        async with flying_fleet([HOME]) as (fleet, (link,)):
            await link.wait_healthy()
            states: list[tuple[float, bool]] = []

            async def watch() -> None:
                async for c in link.system.is_connected_state():
                    states.append((time.monotonic(), c))

            task = asyncio.ensure_future(watch())
            t0 = time.monotonic()
            await link.param.set_param_float("SIM_LINK_LOSS_S", 6.0)  # echoed first, then silence
            assert not fleet.vehicles[0].link_up
            while not (states and states[-1][1] is False):
                await asyncio.sleep(0.1)
                assert time.monotonic() - t0 < 10, "MAVSDK never reported the link lost"
            lost_at = states[-1][0]
            while not states[-1][1]:
                await asyncio.sleep(0.1)
                assert time.monotonic() - t0 < 15, "MAVSDK never saw the link come back"
            back_at = states[-1][0]
            task.cancel()
            assert lost_at - t0 < 6.0  # MAVSDK's heartbeat timeout is shorter than the outage
            assert back_at - t0 >= 5.5  # and it comes back only when the simulator talks again
            await link.wait_healthy(5)
            await link.action.arm()  # commands work again

    run(body(), 40)


def test_command_rejection_at_run_time() -> None:
    async def body() -> None:
        async with flying_fleet([HOME]) as (fleet, (link,)):
            await link.wait_healthy()
            await link.param.set_param_int("SIM_CMD_REJECT", 400)
            with pytest.raises(ActionError) as err:
                await link.action.arm()
            assert err.value.result == ActionResult.COMMAND_DENIED
            assert not fleet.vehicles[0].armed
            await link.param.set_param_int("SIM_CMD_REJECT", 0)
            await link.action.arm()
            assert fleet.vehicles[0].armed

    run(body(), 30)


def test_gps_loss_from_start_and_never_armable() -> None:
    async def body() -> None:
        async with flying_fleet(
            [HOME, (HOME[0], HOME[1] + 0.0003, HOME[2])], faults=[Faults(gps_loss=True), Faults(no_arm=True)]
        ) as (fleet, (gps, noarm)):
            h = await _health(gps)
            assert not h.is_global_position_ok and not h.is_armable
            assert h.is_gyrometer_calibration_ok and h.is_home_position_ok
            raw = await gps.telemetry.gps_info()
            assert raw.num_satellites == 0
            h = await _health(noarm)
            assert h.is_global_position_ok and not h.is_armable
            for link in (gps, noarm):
                with pytest.raises(ActionError) as err:
                    await link.action.arm()
                assert err.value.result == ActionResult.COMMAND_DENIED
            assert not any(v.armed for v in fleet.vehicles)
            # both faults clear at run time
            await gps.param.set_param_int("SIM_GPS_LOSS", 0)
            await noarm.param.set_param_int("SIM_NO_ARM", 0)
            await gps.wait_healthy(5)
            await noarm.wait_healthy(5)

    run(body(), 40)


async def _airborne(link, v, alt_m: float) -> None:
    """Healthy, armed, taken off and at least ``alt_m`` above home (read from the simulator's own state)."""
    await link.wait_healthy()
    await link.action.arm()
    await link.action.takeoff()
    while v.alt_rel_m < alt_m:
        await asyncio.sleep(0.05)


@pytest.mark.parametrize("fault", [("SIM_GPS_LOSS", 1), ("SIM_GPS_USED", 0)])
def test_gps_loss_in_flight_lands(fault: tuple[str, int]) -> None:
    """The simulator's own fault, and PX4 SIH's way (its simulated GPS using no satellite): both land it."""

    async def body() -> None:
        async with flying_fleet([HOME], time_scale=5.0, params={"MIS_TAKEOFF_ALT": 5.0}) as (fleet, (link,)):
            v = fleet.vehicles[0]
            await _airborne(link, v, 4.8)
            v.set_param(*fault)  # in-process fault API
            await asyncio.sleep(0.3)
            assert v.nav.value == "land"
            while v.armed:
                await asyncio.sleep(0.1)
            assert v.alt_rel_m == 0.0

    run(body(), 40)


def test_params_through_mavsdk() -> None:
    async def body() -> None:
        async with flying_fleet([HOME]) as (fleet, (link,)):
            v = fleet.vehicles[0]
            assert await link.param.get_param_float("MPC_XY_CRUISE") == pytest.approx(10.0)  # airframe cruise
            assert await link.param.get_param_int("GF_ACTION") == 2  # PX4 default: hold
            await link.param.set_param_int("GF_ACTION", 3)
            assert v.params["GF_ACTION"] == 3
            await link.param.set_param_float("RTL_RETURN_ALT", 33.5)
            assert await link.action.get_return_to_launch_altitude() == pytest.approx(33.5)
            allp = await link.param.get_all_params()
            names = {p.name for p in allp.int_params} | {p.name for p in allp.float_params}
            assert {"MIS_TAKEOFF_ALT", "SIM_LINK_LOSS_S", "COM_LOW_BAT_ACT", "BAT1_N_CELLS"} <= names

    run(body(), 30)


def test_gcs_link_loss_failsafe_nav_dll_act_returns() -> None:
    """PX4's NAV_DLL_ACT: with 2 (return) and COM_DL_LOSS_T 1.5 s, a 4 s outage sends the vehicle home."""

    async def body() -> None:
        async with flying_fleet(
            [HOME], time_scale=5.0, params={"MIS_TAKEOFF_ALT": 5.0, "NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 1.5}
        ) as (fleet, (link,)):
            v = fleet.vehicles[0]
            await _airborne(link, v, 4.8)
            assert v.nav.value != "rtl"
            t0 = time.monotonic()
            v.set_param("SIM_LINK_LOSS_S", 4.0)
            while v.nav.value != "rtl":
                await asyncio.sleep(0.02)
                assert time.monotonic() - t0 < 3.0, "no link-loss failsafe"
            # not before COM_DL_LOSS_T after the last ground heartbeat (tick granularity 20 ms)
            assert time.monotonic() - v.gcs_heartbeat_wall_s >= 1.5 - 0.05
            assert v.failsafe == "Connection to ground station lost"
            while v.armed:  # home is within RTL_MIN_DIST: it lands where it is
                await asyncio.sleep(0.05)

    run(body(), 40)
