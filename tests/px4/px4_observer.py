"""An observer on real PX4's side: a second ground station on PX4's GCS link (UDP 14550), written for the tests.

Every PX4 SITL instance sends its "normal" MAVLink stream to UDP 14550 besides the API link the service uses
(14540 + i). What the tests assert about a vehicle -- armed, mode, where it is, its fence, its battery -- is read
here, from PX4 itself, not from the service's log. It is plain pymavlink framing over one socket, with PX4's
custom-mode numbers written out from PX4's ``px4_custom_mode.h``, so it shares nothing with the code under test.

It can also act on PX4 the way an operator's second GCS would: set a parameter (``SIM_BAT_DRAIN``,
``SYS_FAILURE_EN``), send a command (``MAV_CMD_INJECT_FAILURE``, a reposition), download the fence.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

#: PX4 main modes and AUTO sub-modes (px4_custom_mode.h): custom_mode = main << 16 | sub << 24.
MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW", 9: "PRECLAND"}


def _as_int(wire: float) -> int:
    return int(struct.unpack("<i", struct.pack("<f", wire))[0])


def px4_mode(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = MAIN.get(main, f"MAIN{main}")
    return f"AUTO.{AUTO_SUB.get(sub, f'SUB{sub}')}" if name == "AUTO" else name


@dataclass
class Seen:
    """What PX4 told about one system id on its GCS link."""

    addr: tuple[str, int] | None = None
    heard_at: float = 0.0  # time.monotonic() of the latest message
    heartbeats: int = 0
    mode: str = ""
    armed: bool = False
    modes: list[str] = field(default_factory=list)  # every mode in order of change
    lat: float = math.nan
    lon: float = math.nan
    rel_alt_m: float = math.nan
    track: list[tuple[float, float, float, float]] = field(default_factory=list)  # (wall t, lat, lon, rel_alt_m)
    battery_pct: float = math.nan
    battery_min_pct: float = math.inf  # the lowest it was seen at (PX4's simulated battery refills on disarm)
    gps_fix: int = -1
    texts: list[str] = field(default_factory=list)
    acks: list[tuple[int, int]] = field(default_factory=list)  # (command, result)
    params: dict[str, float] = field(default_factory=dict)
    mission_count: dict[int, int] = field(default_factory=dict)  # mission_type -> count
    mission_items: dict[tuple[int, int], mavlink.MAVLink_mission_item_int_message] = field(default_factory=dict)


class Observer:
    """Listens on PX4's GCS port in a thread; :meth:`wait` polls what it saw, the senders act on one system."""

    def snapshot(self, ids: list[int]) -> dict[int, str]:
        """One line per system for an assertion message: armed, altitude, mode, last modes and texts."""
        out = {}
        for s in ids:
            v = self.get(s)
            out[s] = (
                f"armed={v.armed} rel_alt={v.rel_alt_m:.1f} mode={v.mode} modes={v.modes[-4:]} "
                f"acks={v.acks[-4:]} texts={v.texts[-4:]}"
            )
        return out

    def __init__(self, port: int = 14550, host: str = "127.0.0.1") -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind((host, port))
        self.sock.settimeout(0.2)
        self.seen: dict[int, Seen] = {}
        self._parsers: dict[tuple[str, int], mavlink.MAVLink] = {}
        self._out = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)  # not 255: the service is a GCS too
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="px4-observer", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    # ------------------------------------------------------------------ reading
    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            parser = self._parsers.get(addr)
            if parser is None:
                parser = self._parsers[addr] = mavlink.MAVLink(None)
                parser.robust_parsing = True
            try:
                msgs = parser.parse_buffer(data) or []
            except mavlink.MAVError:
                continue
            with self._lock:
                for m in msgs:
                    self._note(m, addr)

    def _note(self, m: mavlink.MAVLink_message, addr: tuple[str, int]) -> None:
        sid = m.get_srcSystem()
        if m.get_srcComponent() != mavlink.MAV_COMP_ID_AUTOPILOT1 or sid == 0:
            return
        s = self.seen.setdefault(sid, Seen())
        s.addr, s.heard_at = addr, time.monotonic()
        t = m.get_type()
        if t == "HEARTBEAT":
            s.heartbeats += 1
            s.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            s.mode = px4_mode(m.custom_mode)
            if not s.modes or s.modes[-1] != s.mode:
                s.modes.append(s.mode)
        elif t == "GLOBAL_POSITION_INT":
            s.lat, s.lon, s.rel_alt_m = m.lat * 1e-7, m.lon * 1e-7, m.relative_alt * 1e-3
            s.track.append((time.time(), s.lat, s.lon, s.rel_alt_m))
        elif t == "SYS_STATUS" and m.battery_remaining >= 0:
            s.battery_pct = float(m.battery_remaining)
            s.battery_min_pct = min(s.battery_min_pct, s.battery_pct)
        elif t == "GPS_RAW_INT":
            s.gps_fix = int(m.fix_type)
        elif t == "STATUSTEXT":
            s.texts.append(m.text)
        elif t == "COMMAND_ACK":
            s.acks.append((int(m.command), int(m.result)))
        elif t == "PARAM_VALUE":  # PX4 encodes integer parameters bytewise in the float field
            integer = m.param_type != mavlink.MAV_PARAM_TYPE_REAL32
            s.params[m.param_id] = float(_as_int(m.param_value)) if integer else float(m.param_value)
        elif t == "MISSION_COUNT":
            s.mission_count[int(m.mission_type)] = int(m.count)
        elif t == "MISSION_ITEM_INT":
            s.mission_items[(int(m.mission_type), int(m.seq))] = m

    def forget(self, system_ids: list[int]) -> None:
        """Drop what was seen of these systems (before their instances are started again)."""
        with self._lock:
            for sid in system_ids:
                self.seen.pop(sid, None)

    def get(self, system_id: int) -> Seen:
        with self._lock:
            return self.seen.setdefault(system_id, Seen())

    def wait(self, check: Callable[[], bool], timeout_s: float, poll_s: float = 0.1) -> bool:
        """Until ``check()`` holds or ``timeout_s`` passes (``check`` reads :meth:`get`)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if check():
                return True
            time.sleep(poll_s)
        return check()

    def wait_heard(self, system_ids: list[int], timeout_s: float) -> bool:
        """Every one of ``system_ids`` has sent heartbeats here (its GCS link is up)."""
        return self.wait(lambda: all(self.get(s).heartbeats >= 2 for s in system_ids), timeout_s)

    # ------------------------------------------------------------------ acting
    def send(self, system_id: int, msg: mavlink.MAVLink_message) -> None:
        addr = self.get(system_id).addr
        assert addr is not None, f"system {system_id} never heard on the GCS link"
        self.sock.sendto(msg.pack(self._out), addr)

    def command(self, system_id: int, command: int, params: tuple[float, ...], timeout_s: float = 5.0) -> int:
        """COMMAND_LONG to one system; its COMMAND_ACK result (-1: none within ``timeout_s``)."""
        s = self.get(system_id)
        before = len(s.acks)
        p = tuple(params) + (0.0,) * (7 - len(params))
        self.send(system_id, self._out.command_long_encode(system_id, 1, command, 0, *p))
        got: list[int] = []

        def acked() -> bool:
            with self._lock:
                got[:] = [r for c, r in s.acks[before:] if c == command]
            return bool(got)

        return got[0] if self.wait(acked, timeout_s, 0.05) else -1

    def set_param(self, system_id: int, name: str, value: float, timeout_s: float = 5.0) -> float:
        """PARAM_SET (an ``int`` value as PX4's INT32, bytewise; a ``float`` as REAL32); PX4's echoed value."""
        s = self.get(system_id)
        with self._lock:
            s.params.pop(name, None)
        if isinstance(value, int):
            wire, ptype = struct.unpack("<f", struct.pack("<i", value))[0], mavlink.MAV_PARAM_TYPE_INT32
        else:
            wire, ptype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
        deadline = time.monotonic() + timeout_s
        while name not in s.params and time.monotonic() < deadline:  # the parameter protocol: resend until echoed
            self.send(system_id, self._out.param_set_encode(system_id, 1, name.encode(), wire, ptype))
            self.wait(lambda: name in s.params, 0.5, 0.05)
        assert name in s.params, f"system {system_id}: no PARAM_VALUE for {name} within {timeout_s:g} s"
        return s.params[name]

    def fence(self, system_id: int, timeout_s: float = 10.0) -> list[tuple[float, float]]:
        """The geofence on board, downloaded with the mission protocol: the vertices of its polygons, in order."""
        ftype = mavlink.MAV_MISSION_TYPE_FENCE
        s = self.get(system_id)
        s.mission_count.pop(ftype, None)
        for key in [k for k in s.mission_items if k[0] == ftype]:
            del s.mission_items[key]
        deadline = time.monotonic() + timeout_s
        while ftype not in s.mission_count and time.monotonic() < deadline:
            self.send(system_id, self._out.mission_request_list_encode(system_id, 1, ftype))
            self.wait(lambda: ftype in s.mission_count, 1.0, 0.05)
        assert ftype in s.mission_count, f"system {system_id}: no MISSION_COUNT for its fence"
        for seq in range(s.mission_count[ftype]):
            while (ftype, seq) not in s.mission_items and time.monotonic() < deadline:
                self.send(system_id, self._out.mission_request_int_encode(system_id, 1, seq, ftype))
                self.wait(lambda q=seq: (ftype, q) in s.mission_items, 1.0, 0.05)
            assert (ftype, seq) in s.mission_items, f"system {system_id}: fence item {seq} not received"
        self.send(system_id, self._out.mission_ack_encode(system_id, 1, mavlink.MAV_MISSION_ACCEPTED, ftype))
        items = [s.mission_items[(ftype, q)] for q in range(s.mission_count[ftype])]
        return [(it.x * 1e-7, it.y * 1e-7) for it in items]
