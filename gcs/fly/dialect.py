"""Where PX4 and ArduPilot (ArduCopter) differ, as plain data and pure functions.

The vehicle layer talks MAVLink through MAVSDK to either flight stack, but it
does not let MAVSDK's ``Action`` plugin choose modes (its ``hold`` sends ArduCopter
BRAKE, observed with MAVSDK 4.1.0): every command ``gcs fly`` and ``gcs ops`` send
is built here, as a :class:`MavCommand`, and sent by ``UavLink.send_command``.
This module is the one place that says what each stack gets, so ``gcs ops``,
``gcs fly``, ``docs/ops.md`` and the tests read the same table.

Sources (checked, not guessed; see ``docs/ops.md`` for the list):

* PX4 custom mode: ``custom_mode = main << 16 | sub << 24`` with main AUTO=4,
  POSCTL=3 and AUTO sub-modes READY=1, TAKEOFF=2, LOITER=3, MISSION=4, RTL=5,
  LAND=6 (PX4 ``px4_custom_mode.h``; the same numbers in pymavlink's
  ``mavutil.PX4_CUSTOM_*`` and in MAVSDK ``SystemImpl::make_command_px4_mode``).
* ArduCopter mode numbers (``ArduCopter/mode.h``, pymavlink ``COPTER_MODE_*``):
  STABILIZE 0, ALT_HOLD 2, AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9, POSHOLD 16,
  BRAKE 17, SMART_RTL 21. On ArduPilot ``custom_mode`` is the mode number itself.
* ArduCopter DO_REPOSITION (``GCS_MAVLINK_Copter::handle_command_int_do_reposition``):
  DENIED unless already in a guided mode or param2 has
  MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (1); then sets the GUIDED destination
  and switches to GUIDED. :mod:`gcs.fly.vehicle` always sets the flag.
* Fence action ``FENCE_ACTION`` (``AC_Fence.cpp``, Copter): 0 report only,
  1 RTL or land, 2 always land, 3 SmartRTL or RTL or land, 4 brake or land,
  5 SmartRTL or land. PX4 ``GF_ACTION`` (``geofence_params.c``): 0 none,
  1 warning, 2 hold, 3 return, 4 terminate, 5 land.
* Low battery: ArduPilot ``BATT_FS_LOW_ACT`` (wiki ``failsafe-battery``): 0 none,
  1 land, 2 RTL (3.. SmartRTL variants); thresholds ``BATT_LOW_VOLT`` /
  ``BATT_LOW_MAH``, critical ``BATT_FS_CRT_ACT`` / ``BATT_CRT_VOLT`` /
  ``BATT_CRT_MAH``. PX4 ``COM_LOW_BAT_ACT``: 0 warning, 2 land at critical,
  3 return at critical and land at emergency; thresholds ``BAT_LOW_THR``,
  ``BAT_CRIT_THR``, ``BAT_EMERGEN_THR`` (fractions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..mavlink import (
    COPTER_MODES,
    FORCE_DISARM_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_REPOSITION,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
    MAV_FRAME_GLOBAL_INT,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_NAMES,
    PX4_AUTO_SUB,
    PX4_MAIN,
    result_name,
)

__all__ = ["COPTER_MODES", "MAV_RESULT_NAMES", "PX4_AUTO_SUB", "PX4_MAIN", "MavCommand", "result_name"]


def px4_custom_mode(main: str, sub: str | None = None) -> int:
    """HEARTBEAT ``custom_mode`` of a PX4 mode, e.g. ``px4_custom_mode("AUTO", "LOITER")``."""
    m = PX4_MAIN[main]
    s = PX4_AUTO_SUB[sub] if sub is not None else 0
    return (m << 16) | (s << 24)


def px4_mode_name(custom_mode: int) -> str:
    """``AUTO.LOITER``-style name of a PX4 ``custom_mode`` (``UNKNOWN(n)`` if not in the table)."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    mains = {v: k for k, v in PX4_MAIN.items()}
    subs = {v: k for k, v in PX4_AUTO_SUB.items()}
    if main not in mains:
        return f"UNKNOWN({custom_mode})"
    if mains[main] == "AUTO":
        return f"AUTO.{subs.get(sub, f'SUB{sub}')}"
    return mains[main]


def copter_mode_name(custom_mode: int) -> str:
    names = {v: k for k, v in COPTER_MODES.items()}
    return names.get(int(custom_mode), f"UNKNOWN({custom_mode})")


def mode_name(autopilot: str, custom_mode: int) -> str:
    """The flight-stack's own name for a HEARTBEAT ``custom_mode``."""
    return copter_mode_name(custom_mode) if autopilot == "ardupilot" else px4_mode_name(custom_mode)


@dataclass(frozen=True)
class MavCommand:
    """One MAVLink command as it goes on the wire: COMMAND_LONG unless ``frame`` is set (COMMAND_INT)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None = None
    note: str = ""

    def message(self, target_system: int, target_component: int = 1) -> tuple[str, dict[str, Any]]:
        """(message name, fields) of the COMMAND_LONG / COMMAND_INT that carries this command.

        NaN ("unset") parameters become ``None``: MAVSDK's MavlinkDirect JSON
        reads ``null`` as NaN. In COMMAND_INT, x/y are the 1e7 integers.
        """
        p = [None if isinstance(v, float) and math.isnan(v) else v for v in self.params]
        head = {"target_system": target_system, "target_component": target_component, "command": self.command}
        if self.frame is None:
            return "COMMAND_LONG", {**head, "confirmation": 0, **{f"param{i + 1}": p[i] for i in range(7)}}
        return "COMMAND_INT", {
            **head,
            "frame": self.frame,
            "current": 0,
            "autocontinue": 0,
            **{f"param{i + 1}": p[i] for i in range(4)},
            "x": int(self.params[4]),
            "y": int(self.params[5]),
            "z": p[6],
        }


def set_mode_command(autopilot: str, mode: str) -> MavCommand:
    """MAV_CMD_DO_SET_MODE for a named mode: PX4 ``AUTO.LOITER`` / ``POSCTL``, ArduCopter ``GUIDED``."""
    base = float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if autopilot == "ardupilot":
        return MavCommand(
            MAV_CMD_DO_SET_MODE,
            (base, float(COPTER_MODES[mode]), 0.0, 0.0, 0.0, 0.0, 0.0),
            note=f"ArduCopter mode {mode}",
        )
    main, _, sub = mode.partition(".")
    return MavCommand(
        MAV_CMD_DO_SET_MODE,
        (base, float(PX4_MAIN[main]), float(PX4_AUTO_SUB[sub]) if sub else 0.0, 0.0, 0.0, 0.0, 0.0),
        note=f"PX4 mode {mode}",
    )


#: What each action becomes on each stack: the mode the vehicle ends up in, and how we get it there.
ACTION_MODES: dict[str, dict[str, str]] = {
    "px4": {
        "hold": "AUTO.LOITER",
        "rtl": "AUTO.RTL",
        "land": "AUTO.LAND",
        "takeoff": "AUTO.TAKEOFF",
        "goto": "AUTO.LOITER",
    },
    # ArduCopter: hold is GUIDED at the current position (entering GUIDED brakes to the stopping point and
    # holds there without any RC input). MAVSDK 4.1.0's Action.hold sends BRAKE (17) instead, which ends in a
    # mode no reposition can leave without a mode change; GUIDED takes the next DO_REPOSITION as it is.
    "ardupilot": {"hold": "GUIDED", "rtl": "RTL", "land": "LAND", "takeoff": "GUIDED", "goto": "GUIDED"},
}


NAN = math.nan


def action_command(autopilot: str, action: str) -> MavCommand:
    """The one command that carries out hold / rtl / land on this stack (``gcs fly`` and ``gcs ops`` alike)."""
    if action == "land":
        # Both stacks take NAV_LAND (ArduCopter switches to LAND; PX4 to AUTO.LAND). NaN = keep / current.
        return MavCommand(MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, NAN, NAN, NAN, NAN), note="NAV_LAND")
    if action in ("rtl", "hold"):
        return set_mode_command(_stack(autopilot), ACTION_MODES[_stack(autopilot)][action])
    raise ValueError(f"unknown action {action!r}; expected hold, rtl or land")


def arm_command(arm: bool = True, force: bool = False) -> MavCommand:
    """COMPONENT_ARM_DISARM (the same on both stacks); ``force`` is the in-flight disarm magic number."""
    return MavCommand(
        MAV_CMD_COMPONENT_ARM_DISARM,
        (1.0 if arm else 0.0, float(FORCE_DISARM_MAGIC) if force else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        note="arm" if arm else "disarm",
    )


def takeoff_sequence(autopilot: str, rel_alt_m: float, home_amsl_m: float) -> list[MavCommand]:
    """Commands of a takeoff after arming: ArduCopter needs GUIDED and an explicit altitude, PX4 neither.

    PX4 NAV_TAKEOFF param7 is AMSL (NaN would mean ``MIS_TAKEOFF_ALT`` above home;
    we always give the fleet altitude); ArduCopter NAV_TAKEOFF param7 is the
    altitude *above home* and is refused outside GUIDED (and with 0).
    """
    if not rel_alt_m > 0:
        raise ValueError(f"takeoff altitude must be positive, got {rel_alt_m}")
    if _stack(autopilot) == "ardupilot":
        return [
            set_mode_command("ardupilot", ACTION_MODES["ardupilot"]["takeoff"]),
            MavCommand(
                MAV_CMD_NAV_TAKEOFF,
                (0.0, 0.0, 0.0, NAN, 0.0, 0.0, float(rel_alt_m)),
                note="NAV_TAKEOFF, param7 above home",
            ),
        ]
    return [
        MavCommand(
            MAV_CMD_NAV_TAKEOFF,
            (0.0, 0.0, 0.0, NAN, NAN, NAN, float(home_amsl_m + rel_alt_m)),
            note="NAV_TAKEOFF, param7 AMSL",
        )
    ]


def reposition_command(lat_deg: float, lon_deg: float, alt_amsl_m: float, speed_m_s: float = -1.0) -> MavCommand:
    """DO_REPOSITION as COMMAND_INT in MAV_FRAME_GLOBAL_INT, CHANGE_MODE set: the same bytes for both stacks.

    PX4 switches to AUTO.LOITER and flies there; ArduCopter accepts it only
    with the CHANGE_MODE flag (or already in GUIDED) and switches to GUIDED.
    """
    return MavCommand(
        MAV_CMD_DO_REPOSITION,
        (
            float(speed_m_s),
            float(MAV_DO_REPOSITION_FLAGS_CHANGE_MODE),
            0.0,
            NAN,  # yaw: keep
            int(round(lat_deg * 1e7)),
            int(round(lon_deg * 1e7)),
            float(alt_amsl_m),
        ),
        frame=MAV_FRAME_GLOBAL_INT,
        note="COMMAND_INT frame GLOBAL_INT, lat/lon 1e7, alt AMSL",
    )


# ---------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class ParamNames:
    """Names (and the value meaning an action) of the autopilot's own safety parameters."""

    fence_action: str
    fence_action_values: dict[str, int]
    fence_enable: str | None
    fence_alt_max: str
    battery_action: str
    battery_action_values: dict[str, int]
    battery_low: tuple[str, ...]
    battery_critical: tuple[str, ...]
    takeoff_alt: str | None  # None: given per command (ArduCopter NAV_TAKEOFF param7)
    rtl_alt: str


PARAMS: dict[str, ParamNames] = {
    "px4": ParamNames(
        fence_action="GF_ACTION",
        fence_action_values={"none": 0, "warning": 1, "hold": 2, "rtl": 3, "terminate": 4, "land": 5},
        fence_enable=None,  # PX4: a fence is active as soon as one is uploaded
        fence_alt_max="GF_MAX_VER_DIST",
        battery_action="COM_LOW_BAT_ACT",
        battery_action_values={"warning": 0, "land": 2, "rtl": 3},
        battery_low=("BAT_LOW_THR",),
        battery_critical=("BAT_CRIT_THR", "BAT_EMERGEN_THR"),
        takeoff_alt="MIS_TAKEOFF_ALT",
        rtl_alt="RTL_RETURN_ALT",
    ),
    "ardupilot": ParamNames(
        fence_action="FENCE_ACTION",
        fence_action_values={"none": 0, "rtl": 1, "land": 2, "smartrtl": 3, "hold": 4, "smartrtl_or_land": 5},
        fence_enable="FENCE_ENABLE",  # plus FENCE_TYPE bit 2 (inclusion/exclusion polygons) for an uploaded polygon
        fence_alt_max="FENCE_ALT_MAX",
        battery_action="BATT_FS_LOW_ACT",
        battery_action_values={"none": 0, "land": 1, "rtl": 2},
        battery_low=("BATT_LOW_VOLT", "BATT_LOW_MAH"),
        battery_critical=("BATT_CRT_VOLT", "BATT_CRT_MAH", "BATT_FS_CRT_ACT"),
        takeoff_alt=None,
        rtl_alt="RTL_ALT",
    ),
}


def fence_action_param(autopilot: str, action: str) -> tuple[str, int]:
    """(parameter, value) that makes the autopilot's own fence breach action match the fleet's ``geofence.action``.

    ArduCopter has no plain "hold" on breach: 4 is "brake or land".
    """
    p = PARAMS[_stack(autopilot)]
    return p.fence_action, p.fence_action_values[action]


def battery_action_param(autopilot: str, action: str) -> tuple[str, int]:
    """(parameter, value) of the autopilot's low-battery action for ``rtl`` or ``land``."""
    p = PARAMS[_stack(autopilot)]
    if action not in p.battery_action_values:
        raise ValueError(
            f"{autopilot}: no low-battery action {action!r}; choose from {', '.join(p.battery_action_values)}"
        )
    return p.battery_action, p.battery_action_values[action]


def _stack(autopilot: str) -> str:
    if autopilot not in PARAMS:
        raise ValueError(f"unknown autopilot {autopilot!r}; expected px4 or ardupilot")
    return autopilot
