"""MAVSDK 4.x helpers for end-to-end tests against the built-in SITL (also a reference for gcs/fly).

* One ``Mavsdk`` instance per vehicle, listening on ``udpin://127.0.0.1:PORT``
  (the simulator sends there); the autopilot found must carry the expected
  MAVLink system id.
* Plugins must be destroyed *before* their ``Mavsdk``, or libmavsdk aborts the
  process: :class:`Link` keeps them and :meth:`Link.close` tears down in order.
* :func:`run` runs a coroutine in a fresh loop whose executor is not joined at
  exit, so a wedged blocking MAVSDK call (see ``goto_location`` in
  ``sitl/README.md``) fails the test instead of freezing pytest.
* Free ports: bind port 0 and let the kernel choose (several tests run at once).
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
from collections.abc import Awaitable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.mavlink_direct import MavlinkMessage

GCS_SYSID, GCS_COMPID = 245, 190  # MAVSDK's ground-station identity


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct loopback UDP ports that were free a moment ago (all held until chosen)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def run(coro: Awaitable[Any], timeout_s: float) -> Any:
    """Run ``coro`` with a hard timeout; never joins executor threads MAVSDK may have wedged."""
    loop = asyncio.new_event_loop()
    executor = ThreadPoolExecutor(max_workers=16, thread_name_prefix="mavsdk-call")
    loop.set_default_executor(executor)
    try:
        return loop.run_until_complete(asyncio.wait_for(coro, timeout_s))
    finally:
        executor.shutdown(wait=False, cancel_futures=True)
        loop.close()


@dataclass
class Link:
    """One vehicle seen through its own Mavsdk instance."""

    mavsdk: Mavsdk
    system: Any
    system_id: int
    plugins: list = field(default_factory=list)

    def _plugin(self, cls):
        for p in self.plugins:
            if isinstance(p, cls):
                return p
        p = cls(self.system)
        self.plugins.append(p)
        return p

    @property
    def action(self) -> ActionAsync:
        return self._plugin(ActionAsync)

    @property
    def telemetry(self) -> TelemetryAsync:
        return self._plugin(TelemetryAsync)

    @property
    def geofence(self) -> GeofenceAsync:
        return self._plugin(GeofenceAsync)

    @property
    def param(self) -> ParamAsync:
        return self._plugin(ParamAsync)

    @property
    def direct(self) -> MavlinkDirectAsync:
        return self._plugin(MavlinkDirectAsync)

    def close(self) -> None:
        """Plugins first, then the Mavsdk instance."""
        while self.plugins:
            self.plugins.pop().destroy()
        self.mavsdk.destroy()

    async def wait_healthy(self, timeout_s: float = 15.0) -> None:
        async def wait() -> None:
            async for ok in self.telemetry.subscribe_health_all_ok():
                if ok:
                    return

        await asyncio.wait_for(wait(), timeout_s)

    async def command_int(self, command: int, frame: int, params: tuple, x: int, y: int, z: float) -> dict:
        """COMMAND_INT through MavlinkDirect; returns the final COMMAND_ACK's fields."""
        p = [None if (isinstance(v, float) and math.isnan(v)) else v for v in params]
        fields = dict(
            target_system=self.system_id,
            target_component=1,
            frame=frame,
            command=command,
            current=0,
            autocontinue=0,
            param1=p[0],
            param2=p[1],
            param3=p[2],
            param4=p[3],
            x=x,
            y=y,
            z=z,
        )
        msg = MavlinkMessage("COMMAND_INT", GCS_SYSID, GCS_COMPID, self.system_id, 1, json.dumps(fields))
        ack = await self.direct.send_command(msg)
        return json.loads(ack.fields_json)

    async def command_long(self, command: int, params: tuple) -> dict:
        p = [None if (isinstance(v, float) and math.isnan(v)) else v for v in params] + [0.0] * (7 - len(params))
        fields = dict(
            target_system=self.system_id,
            target_component=1,
            command=command,
            confirmation=0,
            **{f"param{i + 1}": p[i] for i in range(7)},
        )
        msg = MavlinkMessage("COMMAND_LONG", GCS_SYSID, GCS_COMPID, self.system_id, 1, json.dumps(fields))
        ack = await self.direct.send_command(msg)
        return json.loads(ack.fields_json)

    async def reposition(self, lat_deg: float, lon_deg: float, alt_amsl_m: float, speed_m_s: float = -1.0) -> int:
        """DO_REPOSITION the way current PX4 accepts it (COMMAND_INT, MAV_FRAME_GLOBAL_INT); MAV_RESULT."""
        ack = await self.command_int(
            192,
            5,
            (speed_m_s, 1.0, 0.0, float("nan")),
            int(round(lat_deg * 1e7)),
            int(round(lon_deg * 1e7)),
            alt_amsl_m,
        )
        return int(ack["result"])


async def connect(port: int, system_id: int, timeout_s: float = 15.0) -> Link:
    """A ground-station Mavsdk on udpin://127.0.0.1:PORT and its autopilot (checked system id)."""
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise TimeoutError(f"no autopilot on udp port {port} within {timeout_s} s")
        sid = await system.get_system_id()
        if sid != system_id:
            raise AssertionError(f"port {port}: expected system id {system_id}, got {sid}")
    except BaseException:
        m.destroy()
        raise
    return Link(m, system, sid)
