"""One command path (issue 9): ``gcs fly``'s exit action and ``gcs ops`` send the dialect table's command.

The bug this catches: ``UavLink.exit_action("hold")`` used MAVSDK's ``Action.hold``,
which MAVSDK 4.1.0 sends to ArduCopter as DO_SET_MODE BRAKE (17; the test
failed with exactly that before the fix), while
``gcs ops hold`` sent GUIDED, which ``gcs/fly/dialect.py`` documents as right.
The simulated vehicle here announces itself as ArduPilot in its HEARTBEAT (so
real MAVSDK 4.1.0 treats it as one); what it *received* is the ground truth,
with the expected mode number from pymavlink's ArduPilot dialect, not from our code.
"""

from __future__ import annotations

import asyncio

import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from gcs import ops
from gcs.fly.demo import demo_fleet, free_udp_ports
from gcs.fly.vehicle import UavLink

pytestmark = pytest.mark.sitl


def _set_modes(vehicle) -> list[tuple[float, float]]:
    return [(c.params[0], c.params[1]) for c in vehicle.commands if c.command == apm.MAV_CMD_DO_SET_MODE]


def test_exit_hold_on_ardupilot_is_guided_like_ops_hold():
    from sitl.runner import SimFleet, specs_from_fleet

    fleet = demo_fleet(free_udp_ports(1))
    cfgs = specs_from_fleet(fleet)
    cfgs[0].autopilot = apm.MAV_AUTOPILOT_ARDUPILOTMEGA

    async def main():
        async with SimFleet.start(vehicles=cfgs) as sim:
            v = sim.vehicles[0]
            link = UavLink(fleet.vehicles[0], fleet)
            try:
                await link.connect(10)
                assert link.autopilot == "ardupilot"
                await link.exit_action("hold")  # what gcs fly sends on Ctrl-C with exit_action: hold
                await asyncio.sleep(0.3)
                fly_sent = _set_modes(v)
            finally:
                await link.close()
            session = await ops.open_session(fleet, list(fleet.vehicles), 10)
            try:
                await ops.act(session, "hold")  # gcs ops hold
            finally:
                await session.close()
            await asyncio.sleep(0.3)
            return fly_sent, _set_modes(v)[len(fly_sent) :]

    fly_sent, ops_sent = asyncio.run(main())
    guided = (float(apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(apm.COPTER_MODE_GUIDED))
    assert fly_sent and fly_sent[-1][1] == apm.COPTER_MODE_GUIDED, fly_sent  # before: BRAKE (17), MAVSDK's Action.hold
    assert fly_sent[-1] == guided and ops_sent and ops_sent[-1] == guided
