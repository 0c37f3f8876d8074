"""The live executor: real vehicles through MAVSDK, one :class:`~gcs.fly.vehicle.UavLink` each.

It implements :class:`gcs.fly.executor.Executor`: preflight and takeoff of every
vehicle at once, repositions, arrival watching, the per-vehicle safety watch
(link loss and return, GPS loss, low battery, wedged MAVSDK calls) and the exit
action. Every vehicle call is bounded by a timeout and runs on that vehicle's
own threads, so one stuck vehicle never holds up the others.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Any

from ..config import Fleet
from ..errors import InfeasibleError
from ..geo import distance_m
from .executor import Move, View
from .fleet import each
from .log import FlightLog
from .safety import Role, battery_low, may_rejoin
from .vehicle import CommandResult, Telemetry, UavLink, VehicleError, open_links

#: Roles the safety watch leaves alone: out of the plan for good, or never in it.
_SETTLED = (Role.GROUNDED, Role.RETURNING, Role.WEDGED, Role.REFUSING)


def _on_the_ground(tel: Telemetry) -> bool:
    """Disarmed (a processed HEARTBEAT says so) and landed (EXTENDED_SYS_STATE says so): two messages agree, so
    a state MAVSDK reset on a reconnection (disarmed, landed state unknown) is not taken for a landing."""
    return tel.armed_known() and not tel.armed and tel.landed_state == "ON_GROUND"


def alt_ok_m(alt_result: CommandResult, fleet: Fleet) -> float:
    """The height a takeoff climbs to: the fleet altitude if MIS_TAKEOFF_ALT was set, else PX4's default 2.5 m."""
    return fleet.altitude_m if alt_result.ok else 2.5


def _failed(steps: dict[str, Any], step: str, note: str) -> dict[str, Any]:
    return {**steps, "ok": False, "failed": step, "note": note}


class LiveFleet:
    """Real vehicles through MAVSDK, one :class:`UavLink` each."""

    live = True

    def __init__(self, fleet: Fleet, log: FlightLog, threads_per_link: int | None = None) -> None:
        self.fleet, self.log = fleet, log
        self.links = open_links(fleet.vehicles, fleet, threads_per_link)  # vehicles on one URL share a link
        self.role = {v.id: Role.GROUNDED for v in fleet.vehicles}
        self.goal: dict[str, tuple[int, float, float]] = {}
        # Vehicles an arm command went to, and whether prepare() ran to its end. A stop during preflight
        # cancels it mid-step: telemetry may not show an arm that was just accepted, so the exit action
        # goes to every vehicle we tried to arm, not only to those telemetry already calls armed.
        self._arm_sent: set[str] = set()
        self._prepared = False

    # -- preparation ---------------------------------------------------------
    async def _preflight_checks(self, link: UavLink, steps: dict[str, Any]) -> dict[str, Any] | None:
        """Connect, health, home, battery, fence; the failure record, or None when all passed."""
        fleet, to = self.fleet, self.fleet.timeouts
        try:
            await link.connect(to.connect_s)
        except VehicleError as err:
            return {"ok": False, "failed": "connect", "note": str(err)}
        steps["connect"] = {"ok": True, "system_id": link.system_id, "autopilot": link.autopilot}
        if link.link.shared:  # only what the service reads: one port or radio carries the whole fleet
            streams = await link.lean_streams()
            steps["streams"] = streams.to_dict()  # not a reason to stay on the ground: it flies on full rates
        healthy = await link.wait_for(
            lambda t: t.health_ok and t.armable and math.isfinite(t.battery_pct) and math.isfinite(t.home_lat),
            to.connect_s,
        )
        tel = link.tel
        steps["health"] = {"ok": healthy, "health_ok": tel.health_ok, "armable": tel.armable}
        if not healthy:
            return _failed(steps, "health", f"{link.id}: not healthy/armable within {to.connect_s:g} s")
        home_off = float(distance_m(tel.home_lat, tel.home_lon, link.cfg.home.lat, link.cfg.home.lon))
        steps["home"] = {
            "ok": True,
            "lat": tel.home_lat,
            "lon": tel.home_lon,
            "alt_amsl_m": tel.home_amsl_m,
            "offset_from_config_m": round(home_off, 1),
        }
        if tel.battery_pct < fleet.battery.min_start_pct:
            note = f"{link.id}: battery {tel.battery_pct:.0f}% below min_start_pct {fleet.battery.min_start_pct:g}%"
            return _failed(steps, "battery", note)
        steps["battery"] = {"ok": True, "pct": tel.battery_pct}
        fence = await link.upload_fence()
        steps["fence"] = fence.to_dict()
        if not fence.ok:
            return _failed(steps, "fence", f"{link.id}: geofence {fence.result}: {fence.detail}")
        return None

    async def _launch(self, link: UavLink, steps: dict[str, Any]) -> dict[str, Any] | None:
        """Takeoff altitude, arm, take off, climb; the failure record, or None once airborne."""
        fleet = self.fleet
        alt = await link.set_takeoff_altitude(fleet.altitude_m)
        steps["takeoff_altitude"] = alt.to_dict()
        self._arm_sent.add(link.id)
        arm = await link.arm()
        steps["arm"] = arm.to_dict()
        if not arm.ok:
            self._arm_sent.discard(link.id)
            return _failed(steps, "arm", f"{link.id}: arm {arm.result} {arm.detail}")
        tko = await link.takeoff()
        steps["takeoff"] = tko.to_dict()
        if not tko.ok:
            return _failed(steps, "takeoff", f"{link.id}: takeoff {tko.result} {tko.detail}")
        # MIS_TAKEOFF_ALT may be lower than the fleet altitude: the placement's reposition climbs the rest.
        up = await link.wait_for(
            lambda t: t.in_air and t.rel_alt_m >= 0.9 * min(fleet.altitude_m, max(alt_ok_m(alt, fleet), 1.0)),
            fleet.timeouts.takeoff_s,
        )
        steps["airborne"] = {"ok": up, "rel_alt_m": link.tel.rel_alt_m}
        if not up:
            return _failed(steps, "takeoff", f"{link.id}: not airborne within {fleet.timeouts.takeoff_s:g} s")
        return None

    async def _prepare_one(self, link: UavLink) -> dict[str, Any]:
        steps: dict[str, Any] = {}
        failed = await self._preflight_checks(link, steps) or await self._launch(link, steps)
        return failed if failed is not None else {**steps, "ok": True}

    async def prepare(self) -> None:
        t = self.fleet.timeouts
        fence_s = max((link.fence_budget_s() for link in self.links.values()), default=0.0)
        results = await each(
            self.links.values(), self._prepare_one, t.connect_s * 2 + fence_s + t.takeoff_s + 30, "prepare"
        )
        out = {}
        for vid, r in results.items():
            if isinstance(r, CommandResult):
                r = {"ok": False, "failed": r.command, "note": f"{r.result} {r.detail}"}
            out[vid] = r
            self.role[vid] = Role.ACTIVE if r.get("ok") else Role.GROUNDED
        self._prepared = True
        self.log.write("preflight", mode="live", vehicles=out)
        if not any(role is Role.ACTIVE for role in self.role.values()):
            raise InfeasibleError(
                "no vehicle passed preflight: "
                + "; ".join(f"{k}: {v.get('note', v.get('failed'))}" for k, v in out.items())
            )

    # -- state ---------------------------------------------------------------
    def views(self) -> list[View]:
        out = []
        for vid, link in self.links.items():
            t = link.tel
            out.append(
                View(
                    vid,
                    t.lat,
                    t.lon,
                    t.home_lat if math.isfinite(t.home_lat) else link.cfg.home.lat,
                    t.home_lon if math.isfinite(t.home_lon) else link.cfg.home.lon,
                    t.battery_pct,
                    self.role[vid],
                )
            )
        return out

    def states(self) -> dict[str, Any]:
        return {
            vid: {**link.tel.snapshot(), "role": self.role[vid].value, "busy_threads": link.busy_threads}
            for vid, link in self.links.items()
        }

    def _event(self, vid: str, link: UavLink, role: Role, tel: Telemetry) -> dict[str, Any] | None:
        """The safety event for one vehicle now (its role updated), or None."""
        if link.wedged:
            self.role[vid] = Role.WEDGED
            return {"uav": vid, "kind": "wedged", "detail": f"{link.busy_threads} MAVSDK calls never returned"}
        if role is Role.ACTIVE and not link.link_ok():
            self.role[vid] = Role.LOST
            why = f"nothing heard for {tel.link_age_s():.1f} s" + ("" if tel.connected else " (MAVSDK: disconnected)")
            return {"uav": vid, "kind": "link_lost", "detail": why}
        if role in (Role.ACTIVE, Role.DEGRADED) and link.telemetry_fresh() and _on_the_ground(tel):
            self.role[vid] = Role.GROUNDED  # landed and disarmed, or an autopilot that restarted between heartbeats
            return {"uav": vid, "kind": "grounded", "detail": f"disarmed on the ground: {self._relaunch(vid)}"}
        if role is Role.ACTIVE and not (tel.health_ok and tel.in_air) and link.telemetry_fresh():
            self.role[vid] = Role.DEGRADED
            why = "no valid global position (GPS lost)" if not tel.health_ok else "no longer airborne"
            return {"uav": vid, "kind": "degraded", "detail": f"{why}: leaves the plan until healthy and airborne"}
        if role in (Role.LOST, Role.DEGRADED):
            if not may_rejoin(link.link_ok(), tel.health_ok, tel.in_air, tel.battery_pct, self.fleet):
                return None
            self.role[vid] = Role.ACTIVE
            kind = "link_back" if role is Role.LOST else "recovered"
            return {"uav": vid, "kind": kind, "detail": "link up, healthy and airborne: rejoins the plan"}
        if battery_low(self.fleet, tel.battery_pct):
            self.role[vid] = Role.RETURNING
            detail = f"battery {tel.battery_pct:.1f}% < low_pct {self.fleet.battery.low_pct:g}%: RTL"
            return {"uav": vid, "kind": "low_battery", "detail": detail, "rtl": True}
        return None

    def _back_on_the_ground(self, vid: str, link: UavLink, tel: Telemetry) -> list[dict[str, Any]]:
        """A lost vehicle heard again but landed and disarmed (its autopilot restarted): report it, grounded.

        It is never relaunched automatically: the operator decides (the detail says how).
        """
        if not (link.link_ok() and not tel.armed):  # disarmed: on the ground (the heartbeat says so at once)
            return []
        self.role[vid] = Role.GROUNDED
        return [
            {
                "uav": vid,
                "kind": "link_back",
                "detail": "heard again, on the ground and disarmed (autopilot restarted?)",
            },
            {"uav": vid, "kind": "grounded", "detail": self._relaunch(vid)},
        ]

    @staticmethod
    def _relaunch(vid: str) -> str:
        """What an operator does to bring a grounded vehicle back (the service never relaunches one itself)."""
        return (
            f"out of the plan until relaunched: `gcs ops preflight --fleet F --only {vid}`, then "
            f"`gcs ops fence --fleet F --only {vid} --yes` and `gcs ops takeoff --fleet F --only {vid} --yes` "
            "(from a ground station that can reach the link: this service holds its port)"
        )

    def tick(self, period: int, feed_t: float) -> list[dict[str, Any]]:
        """Safety watch, run often: link loss/return, low battery, wedged vehicles. Returns events to log."""
        events = []
        for vid, link in self.links.items():
            role = self.role[vid]
            warning = link.source_warning()  # MAVLink from a second address: restart or spoofing
            if warning:
                events.append({"uav": vid, "kind": "second_source", "detail": warning})
            if role in _SETTLED:
                continue
            if role is Role.LOST and (grounded := self._back_on_the_ground(vid, link, link.tel)):
                events += grounded
                continue
            ev = self._event(vid, link, role, link.tel)
            if ev is not None:
                events.append(ev)
        return events

    # -- commands ------------------------------------------------------------
    def target_amsl_m(self, vid: str) -> float | None:
        return self.links[vid].target_amsl_m()

    async def rtl(self, vid: str) -> CommandResult | None:
        return await self.links[vid].rtl()

    async def send(self, moves: list[Move]) -> dict[str, CommandResult]:
        by_id = {m.uav: m for m in moves}
        links = [self.links[m.uav] for m in moves]
        res = await each(
            links,
            lambda l: l.reposition(by_id[l.id].lat, by_id[l.id].lon),
            self.fleet.timeouts.command_s + 1.0,
            "reposition",
        )
        return {k: v for k, v in res.items()}

    async def watch_arrival(self, period: int, moves: list[Move], feed_t: Callable[[], float]) -> None:
        radius = max(3.0, 2.0 * 2.0)  # NAV_ACC_RAD-like acceptance plus GPS noise

        for m in moves:
            self.goal[m.uav] = (period, m.lat, m.lon)

        async def one(m: Move) -> None:
            link = self.links[m.uav]
            t0 = time.monotonic()
            mine = (period, m.lat, m.lon)

            def done(t: Any) -> bool:
                return (
                    link.distance_to_m(m.lat, m.lon) <= radius
                    or self.goal.get(m.uav) != mine
                    or self.role[m.uav] is not Role.ACTIVE
                )

            await link.wait_for(done, self.fleet.timeouts.arrival_s, poll_s=0.2)
            miss = link.distance_to_m(m.lat, m.lon)
            extra = {}
            if miss > radius:
                extra["why"] = (
                    "new target"
                    if self.goal.get(m.uav) != mine
                    else (self.role[m.uav].value if self.role[m.uav] is not Role.ACTIVE else "timeout")
                )
            self.log.write(
                "arrival",
                period=period,
                uav=m.uav,
                arrived=miss <= radius,
                after_s=round(time.monotonic() - t0, 2),
                miss_m=round(miss, 2),
                feed_t=feed_t(),
                **extra,
            )

        await asyncio.gather(*(one(m) for m in moves))

    def _may_fly(self, link: UavLink) -> bool:
        """Airborne or armed, as telemetry says, or (preflight cut short) an arm command went to it."""
        return link.tel.in_air or link.tel.armed or (not self._prepared and link.id in self._arm_sent)

    async def exit(self, action: str) -> dict[str, Any]:
        airborne = [
            l
            for l in self.links.values()
            if l.connected and not l.wedged and self._may_fly(l) and self.role[l.id] is not Role.RETURNING
        ]
        res = await each(airborne, lambda l: l.exit_action(action), self.fleet.timeouts.command_s + 1.0, action)
        return {k: (v.to_dict() if isinstance(v, CommandResult) else v) for k, v in res.items()}

    async def close(self) -> None:
        await asyncio.gather(*(l.close() for l in self.links.values()), return_exceptions=True)
