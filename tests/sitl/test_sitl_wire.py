"""Wire-level checks with a raw pymavlink ground socket, and MAVSDK's goto_location in a child process.

Frames other than MAV_FRAME_GLOBAL_INT are answered 9 (COMMAND_UNSUPPORTED_MAV_FRAME), as current
PX4 does. MAVSDK 4.1.0 does not know result 9: it logs "Received unknown ack", reports an error and
keeps retransmitting, calling the result callback again on every ack; a blocking MavlinkDirect
send_command then aborts the process (std::future_error) and Action.goto_location reports UNKNOWN.
So frame probing goes over pymavlink here, and goto_location runs in a disposable child process.
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
import sys
import textwrap
import time

import pytest
from mavsdk_util import free_udp_ports, run
from pymavlink.dialects.v20 import common as mavlink
from sitl_harness import HOME

from sitl.runner import SimFleet

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


class Ground:
    """A minimal pymavlink ground station on a UDP port (what udpin:// does)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None

    async def recv(self, want: str, timeout_s: float = 3.0, pred=lambda m: True):
        loop = asyncio.get_running_loop()
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                data, self.peer = await asyncio.wait_for(loop.sock_recvfrom(self.sock, 4096), end - time.monotonic())
            except TimeoutError:
                break
            for m in self.mav.parse_buffer(data) or ():
                if m.get_type() == want and pred(m):
                    return m
        raise TimeoutError(want)

    def send(self, msg) -> None:
        assert self.peer is not None
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def close(self) -> None:
        self.sock.close()


def test_heartbeat_identity_and_command_int_frames() -> None:
    async def body() -> None:
        (port,) = free_udp_ports(1)
        g = Ground(port)
        try:
            async with SimFleet.start([HOME], ports=[port], system_ids=[7]) as fleet:
                hb = await g.recv("HEARTBEAT")
                assert hb.get_srcSystem() == 7 and hb.get_srcComponent() == 1
                assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
                assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO / LOITER (Hold)
                lat, lon = int(HOME[0] * 1e7), int(HOME[1] * 1e7)
                for frame in (0, 3, 6, 11, 5):
                    g.send(g.mav.command_int_encode(7, 1, frame, 192, 0, 0, -1.0, 1.0, 0.0, math.nan, lat, lon, 60.0))
                    ack = await g.recv("COMMAND_ACK", pred=lambda m: m.command == 192)
                    assert ack.result == (0 if frame == 5 else 9), frame
                    assert (ack.target_system, ack.target_component) == (245, 190)
                # PX4 commander: DO_REPOSITION must set exactly the change-mode bit in param2
                for param2 in (0.0, 3.0, math.nan):
                    g.send(g.mav.command_int_encode(7, 1, 5, 192, 0, 0, -1.0, param2, 0.0, math.nan, lat, lon, 60.0))
                    ack = await g.recv("COMMAND_ACK", pred=lambda m: m.command == 192)
                    assert ack.result == 3, param2  # UNSUPPORTED
                # TAKEOFF while disarmed is accepted (mode switch only) and nothing climbs until armed
                g.send(g.mav.command_long_encode(7, 1, 22, 0, math.nan, 0, 0, math.nan, math.nan, math.nan, math.nan))
                ack = await g.recv("COMMAND_ACK", pred=lambda m: m.command == 22)
                assert ack.result == 0
                hb = await g.recv("HEARTBEAT", timeout_s=2.5)
                assert hb.custom_mode == (4 << 16) | (2 << 24)  # AUTO / TAKEOFF
                assert fleet.vehicles[0].alt_rel_m == 0.0
                # request AUTOPILOT_VERSION: ACK then the message, with MISSION_INT + fence capabilities
                g.send(g.mav.command_long_encode(7, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
                ack = await g.recv("COMMAND_ACK", pred=lambda m: m.command == 512)
                assert ack.result == 0
                av = await g.recv("AUTOPILOT_VERSION")
                assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                # SET_MESSAGE_INTERVAL: GLOBAL_POSITION_INT at 20 Hz -> about 20 in one second
                g.send(g.mav.command_long_encode(7, 1, 511, 0, 33, 50_000, 0, 0, 0, 0, 0))
                await g.recv("COMMAND_ACK", pred=lambda m: m.command == 511 and m.result == 0)
                t0, n = time.monotonic(), 0
                while time.monotonic() - t0 < 1.0:
                    await g.recv("GLOBAL_POSITION_INT")
                    n += 1
                assert 15 <= n <= 25
                assert fleet.vehicles[0].kin.odometer_m == 0.0  # disarmed: reposition taken but not flown
                # garbage (a truncated MAVLink 2 frame) must not swallow the next datagram's packet;
                # a NaN float parameter is refused (echoed unchanged)
                g.sock.sendto(b"\xfd\x09\x00\x00\x07", g.peer)
                g.send(g.mav.param_set_encode(7, 1, b"SIM_BAT_DRAIN", math.nan, 9))
                pv = await g.recv("PARAM_VALUE", pred=lambda m: m.param_id == "SIM_BAT_DRAIN")
                assert pv.param_value == 1.0
                g.send(g.mav.param_set_encode(7, 1, b"MPC_XY_CRUISE", 7.0, 9))
                pv = await g.recv("PARAM_VALUE", pred=lambda m: m.param_id == "MPC_XY_CRUISE")
                assert pv.param_value == 7.0 and fleet.vehicles[0].params["MPC_XY_CRUISE"] == 7.0
        finally:
            g.close()

    run(body(), 30)


CHILD = textwrap.dedent("""
    import asyncio, json, os, sys
    from mavsdk.asyncio import Mavsdk, Configuration, ComponentType
    from mavsdk.asyncio.plugins.action import ActionAsync
    async def main():
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await m.add_any_connection("udpin://127.0.0.1:" + sys.argv[1])
        s = await m.first_autopilot(timeout_s=10)
        a = ActionAsync(s)
        try:
            await asyncio.wait_for(a.goto_location(float(sys.argv[2]), float(sys.argv[3]), 80.0, 0.0), 8)
            out = "SUCCESS"
        except asyncio.TimeoutError:
            out = "TIMEOUT"
        except Exception as e:
            out = getattr(getattr(e, "result", None), "name", type(e).__name__)
        print(json.dumps({"goto_location": out}), flush=True)
        await asyncio.sleep(2.5)  # watch the retransmissions
        os._exit(0)  # the plugin may be wedged: do not wait for it
    asyncio.run(main())
""")


def test_mavsdk_goto_location_sends_frame0_and_is_refused_with_9() -> None:
    """Issue 5's defect, reproduced: Action.goto_location is COMMAND_INT frame 0, answered 9, not flown."""

    async def body() -> None:
        (port,) = free_udp_ports(1)
        async with SimFleet.start([HOME], ports=[port]) as fleet:
            v = fleet.vehicles[0]
            v.set_param("COM_DISARM_PRFLT", 0.0)
            proc = await asyncio.create_subprocess_exec(
                sys.executable,
                "-c",
                CHILD,
                str(port),
                str(HOME[0] + 0.001),
                str(HOME[1]),
                stdout=asyncio.subprocess.PIPE,
                stderr=asyncio.subprocess.PIPE,
            )
            try:
                out, err = await asyncio.wait_for(proc.communicate(), 25)
            finally:
                if proc.returncode is None:
                    proc.kill()
            lines = [json.loads(x) for x in out.decode().splitlines() if x.startswith("{")]
            reposition = [c for c in v.commands if c.command == 192]
            assert reposition, err.decode()[-500:]
            assert all(c.msg_type == "COMMAND_INT" and c.frame == 0 and c.result == 9 for c in reposition)
            assert len(reposition) >= 2  # MAVSDK retransmits: result 9 is unknown to it
            assert lines and lines[0]["goto_location"] != "SUCCESS"
            assert "Received unknown ack" in err.decode()
            assert v.kin.odometer_m == 0.0

    run(body(), 40)
