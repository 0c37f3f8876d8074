"""Safety rules the controller applies right before anything leaves for a vehicle (pure functions).

The planner already moves targets inside the fence and excludes pairs the
battery cannot afford; these checks run *again* at the moment of sending, on
the live state, because the live state is what the vehicle will fly with:

* **fence** -- every target is tested against the inclusion polygon and
  exclusion zones; one outside is moved to the nearest allowed point (kept
  ``margin_m`` inside) or, if even that fails, dropped. Nothing outside is ever
  sent.
* **battery** -- reaching the target, hovering one period, flying home and
  keeping the reserve must fit in the *live* remaining charge (the planner's
  model, :func:`gcs.plan.feasibility.battery_check`); otherwise the vehicle
  returns to launch and leaves the plan. A battery report below
  ``battery.low_pct`` does the same at any time.
* **link** -- no heartbeat for ``timeouts.link_lost_s`` takes a vehicle out of
  the plan at once; it rejoins once heartbeats are back and it is healthy and
  airborne.
* **refusal** -- a vehicle that rejects its reposition ``MAX_REFUSALS`` periods
  in a row (DENIED, FAILED, no answer, ...) leaves the plan for good and is
  reported; it is not commanded anything else, since it is not obeying.
* **position** -- a vehicle whose global position is no longer valid (GPS lost)
  or that is no longer airborne (the autopilot landed it) leaves the plan too:
  MAVSDK keeps reporting its last position, so without this check it would keep
  a cluster whose users nobody serves. It rejoins on the same terms as a lost link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from ..config import Airframe, Fleet
from ..fence import Fence
from ..geo import distance_m
from ..plan.feasibility import battery_check


class Role(str, Enum):  # noqa: UP042 - str() of a member is kept as the log writes it
    """Where a vehicle stands with respect to the plan."""

    ACTIVE = "active"  # in the plan: gets a target every period
    RETURNING = "returning"  # sent home (battery); out of the plan for good
    LOST = "lost"  # no heartbeat; out of the plan until it is back and healthy
    DEGRADED = (
        "degraded"  # link up but no global position (GPS lost) or landed by itself; out until healthy and airborne
    )
    WEDGED = "wedged"  # MAVSDK calls never return; out of the plan for good
    REFUSING = "refusing"  # rejected MAX_REFUSALS repositions in a row; out of the plan until an operator looks
    GROUNDED = "grounded"  # failed preflight / never took off


#: Consecutive periods a vehicle may reject its reposition before it leaves the plan. One rejection
#: can be a mode switch in progress; two in a row mean its cluster's users are not being served, so
#: the next period re-plans them over the vehicles that do fly.
MAX_REFUSALS = 2


@dataclass(frozen=True)
class FenceDecision:
    ok: bool  # may be sent
    lat: float
    lon: float
    moved_m: float
    note: str


def fence_gate(fence: Fence, lat: float, lon: float) -> FenceDecision:
    """Allow, move (nearest allowed point) or drop one target. Never returns ``ok`` for a point outside."""
    if not (math.isfinite(lat) and math.isfinite(lon)):
        return FenceDecision(False, lat, lon, 0.0, "target has non-finite coordinates: dropped")
    if bool(fence.contains(lat, lon)):
        return FenceDecision(True, lat, lon, 0.0, "")
    nlat, nlon = fence.nearest_allowed(lat, lon)
    if bool(fence.contains(nlat, nlon)):
        moved = float(distance_m(lat, lon, nlat, nlon))
        return FenceDecision(
            True,
            nlat,
            nlon,
            moved,
            f"target ({lat:.6f}, {lon:.6f}) outside the geofence: moved {moved:.0f} m to ({nlat:.6f}, {nlon:.6f})",
        )
    return FenceDecision(
        False, lat, lon, 0.0, f"target ({lat:.6f}, {lon:.6f}) outside the geofence and no allowed point found: dropped"
    )


@dataclass(frozen=True)
class BatteryDecision:
    ok: bool
    need_wh: float
    have_wh: float
    note: str


def battery_gate(
    fleet: Fleet,
    airframe: Airframe,
    battery_pct: float,
    cur: tuple[float, float],
    target: tuple[float, float],
    home: tuple[float, float],
) -> BatteryDecision:
    """Can this vehicle, with its live charge, fly to ``target``, hover a period, fly home and keep the reserve?"""
    if not math.isfinite(battery_pct):
        return BatteryDecision(False, math.nan, math.nan, "battery state unknown")
    d_out = float(distance_m(cur[0], cur[1], target[0], target[1]))
    d_back = float(distance_m(target[0], target[1], home[0], home[1]))
    chk = battery_check([battery_pct], [[d_out]], [[d_back]], [airframe], fleet.period_s, fleet.battery.reserve_pct)
    need, have = float(chk.need_j[0, 0]) / 3600.0, float(chk.have_j[0]) / 3600.0
    ok = bool(chk.allowed[0, 0])
    note = (
        ""
        if ok
        else f"battery {battery_pct:.1f}% ({have:.1f} Wh) cannot fly {d_out:.0f} m out, a period, {d_back:.0f} m home and keep {fleet.battery.reserve_pct:g}% (needs {need:.1f} Wh)"
    )
    return BatteryDecision(ok, need, have, note)


def battery_low(fleet: Fleet, battery_pct: float) -> bool:
    """A report below ``battery.low_pct`` sends the vehicle home."""
    return math.isfinite(battery_pct) and battery_pct < fleet.battery.low_pct


def may_rejoin(link_ok: bool, health_ok: bool, in_air: bool, battery_pct: float, fleet: Fleet) -> bool:
    """A lost vehicle rejoins once its link is back, it is healthy, airborne and not low on battery."""
    return link_ok and health_ok and in_air and not battery_low(fleet, battery_pct)
