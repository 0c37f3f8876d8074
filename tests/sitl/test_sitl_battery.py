"""Battery: drain follows the rotary-wing power model; low battery returns the vehicle home."""

from __future__ import annotations

import asyncio
import math

import pytest
from mavsdk.plugins.telemetry import FlightMode
from mavsdk_util import run
from sitl_harness import HOME, flying_fleet

from gcs.config import Airframe
from gcs.geo import destination, distance_m
from sitl.battery import Battery

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


def zeng_power_w(v: float) -> float:
    """Zeng, Xu, Zhang (TWC 2019) eq. (12) with Table I, written out here independently of gcs.energy."""
    delta, rho, s, A, omega, R, U_tip, k, W, v0, d0 = 0.012, 1.225, 0.05, 0.503, 300.0, 0.4, 120.0, 0.1, 20.0, 4.03, 0.6
    P0 = delta / 8 * rho * s * A * omega**3 * R**3
    Pi = (1 + k) * W**1.5 / math.sqrt(2 * rho * A)
    return (
        P0 * (1 + 3 * v**2 / U_tip**2)
        + Pi * math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2))
        + 0.5 * d0 * rho * s * A * v**3
    )


def test_battery_unit_hover_and_floor() -> None:
    b = Battery(Airframe(battery_wh=100.0))
    assert zeng_power_w(0.0) == pytest.approx(168.49, abs=0.05)  # the paper's hover power
    p = b.power_w(armed=True, airborne=True, ground_speed_m_s=0.0, climb_m_s=0.0)
    assert p == pytest.approx(zeng_power_w(0.0), rel=1e-9)
    b.drain(600.0, p)  # ten minutes of hover: 168.5 W * 600 s = 101 kJ of 360 kJ
    assert b.remaining_pct == pytest.approx(100 * (1 - zeng_power_w(0.0) * 600 / 360_000), abs=1e-6)
    b.min_pct = 50.0
    b.step_pct(90.0)
    assert b.remaining_pct == pytest.approx(50.0)
    assert b.power_w(armed=False, airborne=False, ground_speed_m_s=0.0, climb_m_s=0.0) == 0.0


def test_drain_with_distance_matches_power_model_and_telemetry() -> None:
    async def body() -> None:
        async with flying_fleet(
            [HOME], time_scale=8.0, params={"SIM_BAT_DRAIN": 20.0, "MIS_TAKEOFF_ALT": 10.0, "MPC_XY_CRUISE": 10.0}
        ) as (fleet, (link,)):
            v = fleet.vehicles[0]
            await link.wait_healthy()
            await link.action.arm()
            await link.action.takeoff()
            while not (v.alt_rel_m > 9.7 and v.nav.value == "hold"):
                await asyncio.sleep(0.05)
            await link.telemetry.set_rate_battery(5.0)  # SET_MESSAGE_INTERVAL(BATTERY_STATUS)
            await asyncio.sleep(0.5)
            pct_before = (await link.telemetry.battery()).remaining_percent
            used0, odo0 = v.battery.used_j, v.kin.odometer_m
            lat, lon = destination(HOME[0], HOME[1], 90.0, 500.0)
            assert await link.reposition(float(lat), float(lon), HOME[2] + 10.0) == 0
            while float(distance_m(v.lat_lon[0], v.lat_lon[1], lat, lon)) > 0.5 or v.kin.ground_speed_m_s > 0.1:
                await asyncio.sleep(0.02)
            flown = v.kin.odometer_m - odo0
            used = v.battery.used_j - used0
            assert flown == pytest.approx(500.0, abs=1.0)
            # Hand calculation: accelerate 0 -> 10 m/s and brake at MPC_ACC_HOR = 3 m/s^2 (16.7 m each,
            # energy = integral of P(v)/a dv), cruise the remaining 466.7 m at P(10) (about 126 W); x20.
            a, vc = 3.0, 10.0
            ramp_j = sum(zeng_power_w((i + 0.5) * vc / 1000) * (vc / 1000) / a for i in range(1000))
            cruise_m = 500.0 - 2 * vc**2 / (2 * a)
            expected = 20.0 * (2 * ramp_j + zeng_power_w(vc) * cruise_m / vc)
            assert used == pytest.approx(expected, rel=0.03)
            await link.param.set_param_float("SIM_BAT_DRAIN", 0.0)  # freeze the battery, then compare
            await asyncio.sleep(0.6)
            pct_after = (await link.telemetry.battery()).remaining_percent
            assert pct_after == pytest.approx(v.battery.remaining_pct, abs=0.6)  # integer percent on the wire
            assert pct_before - pct_after >= 100 * used / (150 * 3600) - 1.0

    run(body(), 50)


def test_critical_battery_returns_home_and_disarms() -> None:
    async def body() -> None:
        async with flying_fleet(
            [HOME], time_scale=10.0, params={"SIM_BAT_DRAIN": 0.0, "MIS_TAKEOFF_ALT": 8.0, "RTL_RETURN_ALT": 12.0}
        ) as (fleet, (link,)):
            v = fleet.vehicles[0]
            await link.wait_healthy()
            await link.action.arm()
            await link.action.takeoff()
            while not (v.alt_rel_m > 7.7 and v.nav.value == "hold"):
                await asyncio.sleep(0.05)
            lat, lon = destination(HOME[0], HOME[1], 0.0, 80.0)
            assert await link.reposition(float(lat), float(lon), HOME[2] + 8.0) == 0
            while float(distance_m(v.lat_lon[0], v.lat_lon[1], lat, lon)) > 1.0:
                await asyncio.sleep(0.05)
            texts: list[str] = []

            async def watch() -> None:
                async for st in link.telemetry.subscribe_status_text():
                    texts.append(st.text)

            task = asyncio.ensure_future(watch())
            await link.param.set_param_float("SIM_BAT_STEP", 93.5)  # 6.5 % left: below BAT_CRIT_THR (7 %)
            assert await link.param.get_param_float("SIM_BAT_STEP") == 0.0  # one-shot
            await asyncio.sleep(1.5)
            assert (await link.telemetry.flight_mode()) == FlightMode.RETURN_TO_LAUNCH
            assert any("Critical battery" in t for t in texts)
            while v.armed:
                await asyncio.sleep(0.1)
            task.cancel()
            assert float(distance_m(v.lat_lon[0], v.lat_lon[1], HOME[0], HOME[1])) < 1.0
            assert (await link.telemetry.battery()).remaining_percent == pytest.approx(6.5, abs=1.0)

    run(body(), 55)
