"""PX4: AUTO sub-modes for hold / return / land, NAV_TAKEOFF to an AMSL altitude, PX4's parameter names.

PX4 custom mode: ``custom_mode = main << 16 | sub << 24`` with main AUTO=4, POSCTL=3 and AUTO
sub-modes READY=1, TAKEOFF=2, LOITER=3, MISSION=4, RTL=5, LAND=6 (PX4 ``px4_custom_mode.h``; the
same numbers in pymavlink's ``mavutil.PX4_CUSTOM_*`` and MAVSDK ``SystemImpl::make_command_px4_mode``).
PX4 ``GF_ACTION`` (``geofence_params.c``): 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land.
``COM_LOW_BAT_ACT``: 0 warning, 2 land at critical, 3 return at critical and land at emergency;
thresholds ``BAT_LOW_THR``, ``BAT_CRIT_THR``, ``BAT_EMERGEN_THR`` (fractions).
"""

from __future__ import annotations

from ...mavlink import MAV_CMD_NAV_TAKEOFF, PX4_AUTO_SUB, PX4_MAIN
from ..dialect import NAN, Dialect, MavCommand, ParamNames, custom_mode_command


def custom_mode(main: str, sub: str | None = None) -> int:
    """HEARTBEAT ``custom_mode`` of a PX4 mode, e.g. ``custom_mode("AUTO", "LOITER")``."""
    m = PX4_MAIN[main]
    s = PX4_AUTO_SUB[sub] if sub is not None else 0
    return (m << 16) | (s << 24)


def mode_name(custom_mode: int) -> str:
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


def set_mode(mode: str) -> MavCommand:
    """DO_SET_MODE for ``AUTO.LOITER``, ``POSCTL``, ...: main mode in param2, AUTO sub-mode in param3."""
    main, _, sub = mode.partition(".")
    return custom_mode_command(float(PX4_MAIN[main]), float(PX4_AUTO_SUB[sub]) if sub else 0.0, f"PX4 mode {mode}")


def takeoff(rel_alt_m: float, home_amsl_m: float) -> list[MavCommand]:
    """NAV_TAKEOFF alone; param7 is AMSL (NaN would mean ``MIS_TAKEOFF_ALT`` above home: we always give ours)."""
    return [
        MavCommand(
            MAV_CMD_NAV_TAKEOFF,
            (0.0, 0.0, 0.0, NAN, NAN, NAN, home_amsl_m + rel_alt_m),
            note="NAV_TAKEOFF, param7 AMSL",
        )
    ]


DIALECT = Dialect(
    name="px4",
    autopilot="px4",
    summary="PX4 multicopter (AUTO.LOITER hold, AUTO.RTL, AUTO.LAND)",
    action_modes={
        "hold": "AUTO.LOITER",
        "rtl": "AUTO.RTL",
        "land": "AUTO.LAND",
        "takeoff": "AUTO.TAKEOFF",
        "goto": "AUTO.LOITER",
    },
    set_mode=set_mode,
    mode_name=mode_name,
    takeoff=takeoff,
    params=ParamNames(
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
)
