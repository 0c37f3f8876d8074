"""Fault injection: what a test or a demo can break, at start or while flying.

Every fault is a ``SIM_*`` parameter, so it can be set before start
(:class:`Faults` -> parameter overrides, or ``gcs sim`` flags) and at run
time through the ordinary MAVLink parameter protocol (MAVSDK ``ParamAsync``)
or directly on the in-process vehicle (``SimVehicle.set_param``).

=================  ======  ===============================================================
parameter          type    effect
=================  ======  ===============================================================
SIM_LINK_LOSS_S    float   X > 0: no MAVLink in or out for X wall-clock seconds (then 0)
SIM_BAT_DRAIN      float   multiplier on the energy-model drain (1 = model, 0 = no drain)
SIM_BAT_STEP       float   X > 0: lose X percent of capacity at once (then reads back 0)
SIM_BAT_MIN_PCT    float   the battery never falls below this percentage
SIM_CMD_REJECT     int32   0 off, -1 every COMMAND_LONG/INT denied, N only MAV_CMD N denied
SIM_GPS_LOSS       int32   1: no GPS fix, GPS unhealthy, not armable; airborne -> lands
SIM_NO_ARM         int32   1: pre-arm check never passes, arming is denied
SIM_MIS_DROP       int32   N > 0: the next N mission-protocol messages received are lost (a lossy link)
=================  ======  ===============================================================
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

FAULT_PARAMS = (
    "SIM_LINK_LOSS_S",
    "SIM_BAT_DRAIN",
    "SIM_BAT_STEP",
    "SIM_BAT_MIN_PCT",
    "SIM_CMD_REJECT",
    "SIM_GPS_LOSS",
    "SIM_NO_ARM",
    "SIM_MIS_DROP",
)


@dataclass(frozen=True)
class Faults:
    """Faults present from the start (the same knobs as the ``SIM_*`` parameters)."""

    link_loss_s: float = 0.0
    bat_drain: float = 1.0
    bat_step_pct: float = 0.0
    bat_min_pct: float = 0.0
    cmd_reject: int = 0
    gps_loss: bool = False
    no_arm: bool = False

    def to_params(self) -> dict[str, float | int]:
        return {
            "SIM_LINK_LOSS_S": self.link_loss_s,
            "SIM_BAT_DRAIN": self.bat_drain,
            "SIM_BAT_STEP": self.bat_step_pct,
            "SIM_BAT_MIN_PCT": self.bat_min_pct,
            "SIM_CMD_REJECT": self.cmd_reject,
            "SIM_GPS_LOSS": int(self.gps_loss),
            "SIM_NO_ARM": int(self.no_arm),
        }


def add_fault_arguments(p: argparse.ArgumentParser) -> None:
    """The fault flags shared by ``gcs sim`` (applied to every vehicle)."""
    g = p.add_argument_group("faults (all vehicles; also settable at run time as SIM_* parameters)")
    g.add_argument(
        "--link-loss-s", type=float, default=0.0, metavar="S", help="silence the link for S seconds at start"
    )
    g.add_argument("--bat-drain", type=float, default=1.0, metavar="X", help="battery drain multiplier (SIM_BAT_DRAIN)")
    g.add_argument("--bat-step-pct", type=float, default=0.0, metavar="P", help="start with P percent already used")
    g.add_argument(
        "--bat-min-pct", type=float, default=0.0, metavar="P", help="battery floor in percent (SIM_BAT_MIN_PCT)"
    )
    g.add_argument("--cmd-reject", type=int, default=0, metavar="CMD", help="deny MAV_CMD CMD (-1: every command)")
    g.add_argument("--gps-loss", action="store_true", help="no GPS fix")
    g.add_argument("--no-arm", action="store_true", help="never armable")


def faults_from_args(args: argparse.Namespace) -> Faults:
    return Faults(
        args.link_loss_s,
        args.bat_drain,
        args.bat_step_pct,
        args.bat_min_pct,
        args.cmd_reject,
        args.gps_loss,
        args.no_arm,
    )
