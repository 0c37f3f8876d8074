"""ArduCopter: GUIDED for hold and takeoff, NAV_TAKEOFF above home, ArduPilot's parameter names.

Mode numbers (``ArduCopter/mode.h``, pymavlink ``COPTER_MODE_*``): STABILIZE 0, ALT_HOLD 2, AUTO 3,
GUIDED 4, LOITER 5, RTL 6, LAND 9, POSHOLD 16, BRAKE 17, SMART_RTL 21; ``custom_mode`` is the number.
DO_REPOSITION (``GCS_MAVLINK_Copter::handle_command_int_do_reposition``) is DENIED unless already in a
guided mode or param2 has MAV_DO_REPOSITION_FLAGS_CHANGE_MODE; the vehicle layer always sets the flag.
``FENCE_ACTION`` (``AC_Fence.cpp``, Copter): 0 report only, 1 RTL or land, 2 always land, 3 SmartRTL
or RTL or land, 4 brake or land, 5 SmartRTL or land. ``BATT_FS_LOW_ACT`` (wiki ``failsafe-battery``):
0 none, 1 land, 2 RTL; thresholds ``BATT_LOW_VOLT`` / ``BATT_LOW_MAH``, critical ``BATT_FS_CRT_ACT`` /
``BATT_CRT_VOLT`` / ``BATT_CRT_MAH``.
"""

from __future__ import annotations

from ...mavlink import COPTER_MODES, MAV_CMD_NAV_TAKEOFF
from ..dialect import NAN, Dialect, MavCommand, ParamNames, custom_mode_command


def mode_name(custom_mode: int) -> str:
    """ArduCopter's name for a mode number (``UNKNOWN(n)`` if not in the table)."""
    names = {v: k for k, v in COPTER_MODES.items()}
    return names.get(int(custom_mode), f"UNKNOWN({custom_mode})")


def set_mode(mode: str) -> MavCommand:
    """DO_SET_MODE with the ArduCopter mode number in param2."""
    return custom_mode_command(float(COPTER_MODES[mode]), 0.0, f"ArduCopter mode {mode}")


def takeoff(rel_alt_m: float, home_amsl_m: float) -> list[MavCommand]:
    """GUIDED first (NAV_TAKEOFF is refused outside it), then NAV_TAKEOFF with param7 in metres above home."""
    return [
        set_mode("GUIDED"),
        MavCommand(
            MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, NAN, 0.0, 0.0, rel_alt_m), note="NAV_TAKEOFF, param7 above home"
        ),
    ]


DIALECT = Dialect(
    name="ardupilot",
    autopilot="ardupilot",
    summary="ArduCopter (GUIDED hold, RTL, LAND)",
    # hold is GUIDED at the current position (entering GUIDED brakes to the stopping point and holds there
    # without any RC input). MAVSDK 4.1.0's Action.hold sends BRAKE (17) instead, which ends in a mode no
    # reposition can leave without a mode change; GUIDED takes the next DO_REPOSITION as it is.
    action_modes={"hold": "GUIDED", "rtl": "RTL", "land": "LAND", "takeoff": "GUIDED", "goto": "GUIDED"},
    set_mode=set_mode,
    mode_name=mode_name,
    takeoff=takeoff,
    params=ParamNames(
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
)
