"""PX4-named parameters of a simulated vehicle and the MAVLink parameter protocol.

The controller reads and writes the same names on a real PX4 (``MIS_TAKEOFF_ALT``,
``RTL_RETURN_ALT``, ``MPC_XY_CRUISE``, ``GF_ACTION`` ...), so the simulator keeps
those names and PX4's units. Simulator-only knobs (fault injection) use the
``SIM_`` prefix as PX4's own SITL does. Integers travel with PX4's byte-wise
encoding (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``, advertised in
AUTOPILOT_VERSION): the int32 bits are reinterpreted as the float field.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass
class Param:
    name: str
    value: float | int
    is_int: bool
    doc: str


#: name -> (default, is_int, meaning). PX4 defaults unless the note says otherwise.
DEFAULTS: dict[str, tuple[float | int, bool, str]] = {
    # flight
    "MIS_TAKEOFF_ALT": (2.5, False, "takeoff altitude above home, m (used when TAKEOFF param7 is NaN)"),
    "MPC_XY_CRUISE": (5.0, False, "horizontal cruise speed in auto modes, m/s (airframe cruise_speed_m_s when given)"),
    "MPC_XY_VEL_MAX": (12.0, False, "maximum horizontal speed, m/s (airframe max_speed_m_s when given)"),
    "MPC_ACC_HOR": (3.0, False, "horizontal acceleration limit, m/s^2"),
    "MPC_Z_VEL_MAX_UP": (3.0, False, "maximum climb rate, m/s (airframe climb_rate_m_s when given)"),
    "MPC_Z_VEL_MAX_DN": (1.5, False, "maximum descent rate, m/s (airframe descent_rate_m_s when given)"),
    "MPC_TKO_SPEED": (1.5, False, "takeoff climb rate, m/s"),
    "MPC_LAND_SPEED": (0.7, False, "landing descent rate near the ground, m/s"),
    "MPC_LAND_ALT1": (10.0, False, "below this height landing slows to MPC_LAND_SPEED, m"),
    "NAV_ACC_RAD": (2.0, False, "acceptance radius for reaching a position, m"),
    "COM_DISARM_LAND": (2.0, False, "disarm this many seconds after landing, s"),
    "COM_DISARM_PRFLT": (10.0, False, "disarm if armed and not taken off for this long, s"),
    # return to launch
    "RTL_RETURN_ALT": (60.0, False, "RTL climbs to at least this height above home, m"),
    "RTL_DESCEND_ALT": (30.0, False, "RTL descends to this height above home before landing, m"),
    "RTL_LAND_DELAY": (0.0, False, "RTL loiters this long at RTL_DESCEND_ALT before landing, s"),
    "RTL_MIN_DIST": (10.0, False, "closer than this to home, RTL returns at the current altitude, m"),
    # data link loss failsafe (GCS heartbeats)
    "NAV_DLL_ACT": (0, True, "GCS link loss action: 0 off, 1 hold, 2 return, 3 land (PX4 default 0)"),
    "COM_DL_LOSS_T": (10.0, False, "GCS heartbeat timeout before NAV_DLL_ACT, wall-clock s"),
    # geofence
    "GF_ACTION": (2, True, "geofence breach action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land"),
    "GF_MAX_HOR_DIST": (0.0, False, "maximum horizontal distance from home, m (0 = off)"),
    "GF_MAX_VER_DIST": (0.0, False, "maximum height above home, m (0 = off)"),
    # battery
    "BAT1_N_CELLS": (4, True, "number of cells"),
    "BAT1_V_CHARGED": (4.05, False, "cell voltage when full, V"),
    "BAT1_V_EMPTY": (3.6, False, "cell voltage when empty, V"),
    "BAT1_R_INTERNAL": (0.005, False, "internal resistance per cell, ohm"),
    "BAT_LOW_THR": (0.15, False, "low-battery warning threshold, fraction"),
    "BAT_CRIT_THR": (0.07, False, "critical threshold (COM_LOW_BAT_ACT applies), fraction"),
    "BAT_EMERGEN_THR": (0.05, False, "emergency threshold (land), fraction"),
    "COM_LOW_BAT_ACT": (
        3,
        True,
        "0 warning, 2 land at critical, 3 return at critical and land at emergency "
        "(PX4 default is 0; 3 here so the simulated vehicles protect themselves)",
    ),
    "SYS_HITL": (0, True, "hardware-in-the-loop (MAVSDK reads it; always 0)"),
    # simulator and faults (see sitl/faults.py)
    "SIM_BAT_DRAIN": (
        1.0,
        False,
        "multiplier on the energy-model drain (PX4's SIM_BAT_DRAIN is a drain time in s; here a factor)",
    ),
    "SIM_BAT_MIN_PCT": (0.0, False, "the simulated battery never drops below this percentage (PX4 SITL default 50)"),
    "SIM_BAT_STEP": (0.0, False, "fault: writing X > 0 removes X percent of charge at once, then reads back 0"),
    "SIM_LINK_LOSS_S": (0.0, False, "fault: writing X > 0 silences the link (both ways) for X wall-clock seconds"),
    "SIM_CMD_REJECT": (0, True, "fault: 0 off, -1 deny every command, N deny MAV_CMD N (COMMAND_ACK DENIED)"),
    "SIM_GPS_LOSS": (0, True, "fault: 1 = GPS lost (no fix, unhealthy, not armable; lands if airborne)"),
    # PX4's own (sensor_gps_sim): satellites the simulated GPS uses; 0 -> no fix, as PX4 SIH reports it
    "SIM_GPS_USED": (10, True, "simulated GPS number of satellites used (0: no fix, as SIM_GPS_LOSS)"),
    "SIM_NO_ARM": (0, True, "fault: 1 = never armable (pre-arm check fails, arming denied)"),
    "SIM_MIS_DROP": (0, True, "fault: the next N mission-protocol messages received are lost (counts down to 0)"),
}


def encode_value(value: float | int, is_int: bool) -> float:
    """The PARAM_VALUE float field: ints are sent bit-for-bit (byte-wise encoding)."""
    if is_int:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(raw: float, param_type: int, is_int: bool) -> float | int:
    """Value from a PARAM_SET float field, accepting either type the ground sends."""
    if param_type in (1, 2, 3, 4, 5, 6):  # (u)int8..int32 byte-wise
        as_int = struct.unpack("<i", struct.pack("<f", raw))[0]
        return as_int if is_int else float(as_int)
    return int(round(raw)) if is_int else float(raw)


class ParamStore:
    """Ordered parameter table with change hooks (how faults take effect at run time)."""

    def __init__(self, overrides: dict[str, float | int] | None = None) -> None:
        self._params: dict[str, Param] = {n: Param(n, d, i, doc) for n, (d, i, doc) in DEFAULTS.items()}
        self._names = list(self._params)
        self._hooks: list[Callable[[str, float | int], None]] = []
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def on_change(self, hook: Callable[[str, float | int], None]) -> None:
        self._hooks.append(hook)

    def __contains__(self, name: str) -> bool:
        return name in self._params

    def __getitem__(self, name: str) -> float | int:
        return self._params[name].value

    def get(self, name: str) -> float | int:
        return self._params[name].value

    def set(self, name: str, value: float | int, notify: bool = True) -> float | int:
        """Set a known parameter (unknown names raise KeyError); returns the stored value."""
        p = self._params[name]
        p.value = int(value) if p.is_int else float(value)
        if notify:
            for hook in self._hooks:
                hook(name, p.value)
        return p.value

    def count(self) -> int:
        return len(self._names)

    def index_of(self, name: str) -> int:
        return self._names.index(name)

    def by_index(self, index: int) -> Param | None:
        return self._params[self._names[index]] if 0 <= index < len(self._names) else None

    def param(self, name: str) -> Param | None:
        return self._params.get(name)

    def items(self) -> list[Param]:
        return [self._params[n] for n in self._names]

    def value_fields(self, p: Param) -> tuple[bytes, float, int, int, int]:
        """Arguments for ``param_value_encode``."""
        return (
            p.name.encode("ascii"),
            encode_value(p.value, p.is_int),
            MAV_PARAM_TYPE_INT32 if p.is_int else MAV_PARAM_TYPE_REAL32,
            self.count(),
            self.index_of(p.name),
        )
