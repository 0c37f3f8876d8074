"""What carries a plan out: the :class:`Executor` contract, and :class:`DryFleet`, the executor with no vehicles.

The controller plans the same way for a dry run and a live flight; the only
difference is the executor object it is given. It talks to that object through
:class:`Executor` alone (no ``isinstance``, no reaching into vehicle links), so a
new way of flying (another autopilot bridge, a replay of recorded telemetry)
is one new class that implements this protocol. :class:`gcs.fly.live.LiveFleet`
is the real one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from ..config import Fleet
from ..energy import period_drain_pct
from .log import FlightLog
from .safety import Role
from .vehicle import CommandResult


@dataclass
class View:
    """What the controller knows of one vehicle when it plans."""

    id: str
    lat: float
    lon: float
    home_lat: float
    home_lon: float
    battery_pct: float
    role: Role


@dataclass
class Move:
    """One gated reposition: ``uav`` flies from (``from_lat``, ``from_lon``) to target ``target`` at (``lat``, ``lon``)."""

    uav: str
    target: int
    lat: float
    lon: float
    from_lat: float
    from_lon: float
    distance_m: float
    energy_j: float
    ues_covered: int


class Executor(Protocol):
    """The controller's only view of the fleet it flies.

    ``role`` is shared state: the controller moves a vehicle out of the plan
    (``RETURNING``, ``REFUSING``) and the executor's own safety watch (:meth:`tick`)
    moves it between ``ACTIVE``, ``LOST``, ``DEGRADED`` and ``WEDGED``.
    """

    live: bool  # real vehicles: the log says "live" and records telemetry ``state`` every lambda
    role: dict[str, Role]

    async def prepare(self) -> None:
        """Connect, preflight, take off; log a ``preflight`` record. Raises InfeasibleError if nothing can fly."""
        ...

    def views(self) -> list[View]:
        """Every vehicle's position, home, battery and role, right now."""
        ...

    async def send(self, moves: list[Move]) -> dict[str, CommandResult]:
        """Send every reposition at once; a result per vehicle (bounded by the command timeout)."""
        ...

    def target_amsl_m(self, vid: str) -> float | None:
        """The altitude a reposition of ``vid`` is sent at (AMSL), or None where nothing is sent."""
        ...

    async def rtl(self, vid: str) -> CommandResult | None:
        """Send ``vid`` home; None where there is no vehicle to command (nothing is logged then)."""
        ...

    async def watch_arrival(self, period: int, moves: list[Move], feed_t: Callable[[], float]) -> None:
        """Log an ``arrival`` record for every move (run in the background)."""
        ...

    def tick(self, period: int, feed_t: float) -> list[dict[str, Any]]:
        """Safety watch, called every 0.2 s: role changes as events to log (``"rtl": True`` asks for an RTL)."""
        ...

    def states(self) -> dict[str, Any]:
        """Every vehicle's telemetry and role, for the ``state`` and ``exit`` records."""
        ...

    async def exit(self, action: str) -> dict[str, Any]:
        """Send every airborne vehicle ``action`` (hold/rtl/land) and wait for the ACKs; results per vehicle."""
        ...

    async def close(self) -> None:
        """Release every connection."""
        ...


class DryFleet:
    """No vehicles: start at the configured homes, arrive at once, battery drained by the planner's energy model."""

    live = False

    def __init__(self, fleet: Fleet, log: FlightLog, start_battery_pct: float = 100.0) -> None:
        self.fleet, self.log = fleet, log
        self.pos = {v.id: (v.home.lat, v.home.lon) for v in fleet.vehicles}
        self.battery = {v.id: start_battery_pct for v in fleet.vehicles}
        self.role = {v.id: Role.ACTIVE for v in fleet.vehicles}

    async def prepare(self) -> None:
        self.log.write(
            "preflight",
            mode="dry-run",
            vehicles={v.id: {"ok": True, "note": "dry-run: assumed ready at home"} for v in self.fleet.vehicles},
        )

    def views(self) -> list[View]:
        return [
            View(v.id, *self.pos[v.id], v.home.lat, v.home.lon, self.battery[v.id], self.role[v.id])
            for v in self.fleet.vehicles
        ]

    async def send(self, moves: list[Move]) -> dict[str, CommandResult]:
        out = {}
        for m in moves:
            a = self.fleet.airframe_of(self.fleet.vehicle(m.uav))
            self.battery[m.uav] = max(0.0, self.battery[m.uav] - period_drain_pct(m.distance_m, a, self.fleet.period_s))
            self.pos[m.uav] = (m.lat, m.lon)
            out[m.uav] = CommandResult(m.uav, "reposition", True, "ASSUMED", 0.0)
        return out

    def target_amsl_m(self, vid: str) -> float | None:
        return None

    async def rtl(self, vid: str) -> CommandResult | None:
        return None

    async def watch_arrival(self, period: int, moves: list[Move], feed_t: Callable[[], float]) -> None:
        for m in moves:
            self.log.write("arrival", period=period, uav=m.uav, arrived=True, after_s=0.0, miss_m=0.0, assumed=True)

    def tick(self, period: int, feed_t: float) -> list[dict[str, Any]]:
        return []

    def states(self) -> dict[str, Any]:
        return {
            k: {"lat": p[0], "lon": p[1], "battery_pct": self.battery[k], "role": self.role[k].value}
            for k, p in self.pos.items()
        }

    async def exit(self, action: str) -> dict[str, Any]:
        return {}

    async def close(self) -> None:
        return None
