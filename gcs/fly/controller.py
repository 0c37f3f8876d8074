"""The period loop (the paper's Algorithm 1) and the two ways of carrying a plan out: live and dry-run.

Loop, as :meth:`Controller.run` does it:

1. start the feed pump (fixes -> :class:`~gcs.feed.base.Collector`, sampled every lambda);
2. *prepare* the fleet -- live: connect every vehicle concurrently on its own
   MAVSDK instance, check its system id, preflight (health, home, battery above
   ``battery.min_start_pct``), upload the geofence and read it back, arm, take
   off; dry-run: nothing;
3. *initial placement*: K-means + density-aware placement on the current fixes
   (no prediction yet), Kuhn-Munkres from the vehicles' positions, command;
4. every period T of feed time: take the last tau of samples, predict each UE's
   mid-period position (:mod:`gcs.fly.predict`), plan with one cluster per
   *available* UAV-BS (:func:`gcs.plan.plan_period`), gate every target through
   the fence and the live battery (:mod:`gcs.fly.safety`), send all repositions
   concurrently, and watch arrival in the background;
5. on Ctrl-C / SIGTERM, the end of the feed, or after ``--periods``: stop
   planning, send every airborne vehicle the exit action, wait for the
   acknowledgements (bounded), write ``end`` and close the log.

Dry-run and live differ only in the :class:`DryFleet` / :class:`LiveFleet`
object that carries the plan out; the planning path is the same code.
"""

from __future__ import annotations

import asyncio
import math
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import Fleet
from ..energy import battery_energy_j, flight_energy_j, hover_power_w
from ..errors import InfeasibleError, InputError
from ..feed.base import Collector, FixFeed
from ..geo import distance_m
from ..plan import Plan, UavState, plan_period
from .fleet import each
from .log import FlightLog
from .predict import predict_window, prepare_model, step_ratio
from .safety import MAX_REFUSALS, Role, battery_gate, battery_low, fence_gate, may_rejoin
from .vehicle import CommandResult, UavLink, VehicleError, open_links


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
    uav: str
    target: int
    lat: float
    lon: float
    from_lat: float
    from_lon: float
    distance_m: float
    energy_j: float
    ues_covered: int


# ---------------------------------------------------------------------------- executors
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
            used_j = float(flight_energy_j(m.distance_m, a)) + hover_power_w(a) * self.fleet.period_s
            self.battery[m.uav] = max(0.0, self.battery[m.uav] - 100.0 * used_j / battery_energy_j(a))
            self.pos[m.uav] = (m.lat, m.lon)
            out[m.uav] = CommandResult(m.uav, "reposition", True, "ASSUMED", 0.0)
        return out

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


class LiveFleet:
    """Real vehicles through MAVSDK, one :class:`UavLink` each."""

    live = True

    def __init__(self, fleet: Fleet, log: FlightLog, threads_per_link: int | None = None) -> None:
        self.fleet, self.log = fleet, log
        self.links = open_links(fleet.vehicles, fleet, threads_per_link)  # vehicles on one URL share a link
        self.role = {v.id: Role.GROUNDED for v in fleet.vehicles}
        self.fence = fleet.geofence.fence()
        self.goal: dict[str, tuple[int, float, float]] = {}

    # -- preparation ---------------------------------------------------------
    async def _prepare_one(self, link: UavLink) -> dict[str, Any]:
        fleet, to = self.fleet, self.fleet.timeouts
        steps: dict[str, Any] = {}
        try:
            await link.connect(to.connect_s)
        except VehicleError as err:
            return {"ok": False, "failed": "connect", "note": str(err)}
        steps["connect"] = {"ok": True, "system_id": link.system_id, "autopilot": link.autopilot}
        healthy = await link.wait_for(
            lambda t: t.health_ok and t.armable and math.isfinite(t.battery_pct) and math.isfinite(t.home_lat),
            to.connect_s,
        )
        tel = link.tel
        steps["health"] = {"ok": healthy, "health_ok": tel.health_ok, "armable": tel.armable}
        if not healthy:
            return {
                **steps,
                "ok": False,
                "failed": "health",
                "note": f"{link.id}: not healthy/armable within {to.connect_s:g} s",
            }
        home_off = float(distance_m(tel.home_lat, tel.home_lon, link.cfg.home.lat, link.cfg.home.lon))
        steps["home"] = {
            "ok": True,
            "lat": tel.home_lat,
            "lon": tel.home_lon,
            "alt_amsl_m": tel.home_amsl_m,
            "offset_from_config_m": round(home_off, 1),
        }
        if tel.battery_pct < fleet.battery.min_start_pct:
            return {
                **steps,
                "ok": False,
                "failed": "battery",
                "note": f"{link.id}: battery {tel.battery_pct:.0f}% below min_start_pct {fleet.battery.min_start_pct:g}%",
            }
        steps["battery"] = {"ok": True, "pct": tel.battery_pct}
        fence = await link.upload_fence()
        steps["fence"] = fence.to_dict()
        if not fence.ok:
            return {
                **steps,
                "ok": False,
                "failed": "fence",
                "note": f"{link.id}: geofence {fence.result}: {fence.detail}",
            }
        alt = await link.set_takeoff_altitude(fleet.altitude_m)
        steps["takeoff_altitude"] = alt.to_dict()
        arm = await link.arm()
        steps["arm"] = arm.to_dict()
        if not arm.ok:
            return {**steps, "ok": False, "failed": "arm", "note": f"{link.id}: arm {arm.result} {arm.detail}"}
        tko = await link.takeoff()
        steps["takeoff"] = tko.to_dict()
        if not tko.ok:
            return {**steps, "ok": False, "failed": "takeoff", "note": f"{link.id}: takeoff {tko.result} {tko.detail}"}
        # MIS_TAKEOFF_ALT may be lower than the fleet altitude: the placement's reposition climbs the rest.
        up = await link.wait_for(
            lambda t: t.in_air and t.rel_alt_m >= 0.9 * min(fleet.altitude_m, max(alt_ok_m(alt, fleet), 1.0)),
            to.takeoff_s,
        )
        steps["airborne"] = {"ok": up, "rel_alt_m": link.tel.rel_alt_m}
        if not up:
            return {
                **steps,
                "ok": False,
                "failed": "takeoff",
                "note": f"{link.id}: not airborne within {to.takeoff_s:g} s",
            }
        return {**steps, "ok": True}

    async def prepare(self) -> None:
        results = await each(
            self.links.values(),
            self._prepare_one,
            self.fleet.timeouts.connect_s * 2 + self.fleet.timeouts.takeoff_s + 30,
            "prepare",
        )
        out = {}
        for vid, r in results.items():
            if isinstance(r, CommandResult):
                r = {"ok": False, "failed": r.command, "note": f"{r.result} {r.detail}"}
            out[vid] = r
            self.role[vid] = Role.ACTIVE if r.get("ok") else Role.GROUNDED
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

    def tick(self, period: int, feed_t: float) -> list[dict[str, Any]]:
        """Safety watch, run often: link loss/return, low battery, wedged vehicles. Returns events to log."""
        events = []
        for vid, link in self.links.items():
            role, tel = self.role[vid], link.tel
            if role in (Role.GROUNDED, Role.RETURNING, Role.WEDGED, Role.REFUSING):
                continue
            if link.wedged:
                self.role[vid] = Role.WEDGED
                events.append(
                    {"uav": vid, "kind": "wedged", "detail": f"{link.busy_threads} MAVSDK calls never returned"}
                )
                continue
            if role is Role.ACTIVE and not link.link_ok():
                self.role[vid] = Role.LOST
                events.append({"uav": vid, "kind": "link_lost", "detail": f"no heartbeat for {tel.link_age_s():.1f} s"})
                continue
            if role is Role.ACTIVE and not (tel.health_ok and tel.in_air):
                self.role[vid] = Role.DEGRADED
                why = "no valid global position (GPS lost)" if not tel.health_ok else "no longer airborne"
                events.append(
                    {"uav": vid, "kind": "degraded", "detail": f"{why}: leaves the plan until healthy and airborne"}
                )
                continue
            if role in (Role.LOST, Role.DEGRADED):
                if may_rejoin(link.link_ok(), tel.health_ok, tel.in_air, tel.battery_pct, self.fleet):
                    self.role[vid] = Role.ACTIVE
                    kind = "link_back" if role is Role.LOST else "recovered"
                    events.append(
                        {"uav": vid, "kind": kind, "detail": "link up, healthy and airborne: rejoins the plan"}
                    )
                continue
            if battery_low(self.fleet, tel.battery_pct):
                self.role[vid] = Role.RETURNING
                events.append(
                    {
                        "uav": vid,
                        "kind": "low_battery",
                        "detail": f"battery {tel.battery_pct:.1f}% < low_pct {self.fleet.battery.low_pct:g}%: RTL",
                        "rtl": True,
                    }
                )
        return events

    async def rtl(self, vid: str) -> CommandResult:
        return await self.links[vid].rtl()

    # -- commands ------------------------------------------------------------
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

    async def exit(self, action: str) -> dict[str, Any]:
        airborne = [
            l
            for l in self.links.values()
            if l.connected and not l.wedged and (l.tel.in_air or l.tel.armed) and self.role[l.id] is not Role.RETURNING
        ]
        res = await each(airborne, lambda l: l.exit_action(action), self.fleet.timeouts.command_s + 1.0, action)
        return {k: (v.to_dict() if isinstance(v, CommandResult) else v) for k, v in res.items()}

    async def close(self) -> None:
        await asyncio.gather(*(l.close() for l in self.links.values()), return_exceptions=True)


def alt_ok_m(alt_result: CommandResult, fleet: Fleet) -> float:
    """The height a takeoff climbs to: the fleet altitude if MIS_TAKEOFF_ALT was set, else PX4's default 2.5 m."""
    return fleet.altitude_m if alt_result.ok else 2.5


# ---------------------------------------------------------------------------- the loop
@dataclass
class RunOptions:
    periods: int | None = None  # stop after this many periods (None: until the feed ends or a signal)
    cost: str = "distance"
    predictor: str | None = None  # override fleet.prediction.model
    on_period: Callable[[dict[str, Any]], None] | None = None  # printer for tables / JSON lines
    handle_signals: bool = True


@dataclass
class RunSummary:
    periods: int = 0
    reason: str = ""
    exit_results: dict[str, Any] = field(default_factory=dict)
    tick_latency_s: list[float] = field(default_factory=list)  # fixes in -> all commands acknowledged
    plan_time_s: list[float] = field(default_factory=list)


class Controller:
    def __init__(
        self,
        fleet: Fleet,
        feed: FixFeed,
        executor: DryFleet | LiveFleet,
        log: FlightLog,
        options: RunOptions | None = None,
    ) -> None:
        from ..predict.model_io import load_predictor  # the prediction engineer's factory

        self.fleet, self.feed, self.ex, self.log = fleet, feed, executor, log
        self.opt = options or RunOptions()
        step_ratio(fleet)  # fail early on an impossible lambda/step combination
        self.predictor_spec = self.opt.predictor or fleet.prediction.model
        self.model = prepare_model(load_predictor(self.predictor_spec), fleet)
        self.collector = Collector(fleet.sample_interval_s, fleet.sample_window_s)
        self.fence = fleet.geofence.fence()
        self.frame = self.fence.frame
        self._feed_done = asyncio.Event()
        self._progress = asyncio.Event()
        self._stop = asyncio.Event()
        self.stop_reason = ""
        self.summary = RunSummary()
        self._bg: list[asyncio.Task] = []
        self._boundary_wall: float | None = None
        self._boundary_t: float = math.inf
        self._hold_t: float | None = None if not executor.live else math.inf
        self._held_t: float = -math.inf
        self._resume = asyncio.Event()
        self.t_first: float | None = None
        self._refusals: dict[str, int] = {}  # consecutive rejected repositions per vehicle

    # -- feed ------------------------------------------------------------------
    async def _pump(self) -> None:
        """Feed -> collector. Holds a fix beyond the next decision time until the controller took its window,
        so an unpaced (dry-run) replay cannot run ahead and leak future fixes into a period's window."""
        try:
            async for fix in self.feed:
                if self._hold_t is None:  # dry-run: period 0 is planned on the very first fixes
                    self._hold_t = fix.t
                if self.t_first is None:
                    self.t_first = fix.t
                if fix.t > self._hold_t:
                    if self._boundary_wall is None and fix.t >= self._boundary_t:
                        self._boundary_wall = time.monotonic()  # the fix that completes the period arrived now
                    self._held_t = fix.t
                    self._progress.set()
                    while fix.t > self._hold_t:
                        self._resume.clear()
                        await self._resume.wait()
                    self._held_t = -math.inf
                self.collector.add(fix)
                self._progress.set()
        finally:
            self._feed_done.set()
            self._progress.set()

    def feed_clock(self) -> float:
        """Latest feed time seen, including a fix held back at a period boundary."""
        return max(self.collector.clock, self._held_t)

    def _release_until(self, t: float) -> None:
        self._hold_t = t
        self._resume.set()

    async def _wait_feed(self, cond: Callable[[], bool]) -> bool:
        """Wait until ``cond()`` (on the feed clock) holds; False if the feed ended or a stop came first."""
        while not cond():
            if self._stop.is_set() or self._feed_done.is_set():
                return cond()
            self._progress.clear()
            stop = asyncio.ensure_future(self._stop.wait())
            prog = asyncio.ensure_future(self._progress.wait())
            await asyncio.wait({stop, prog}, return_when=asyncio.FIRST_COMPLETED)
            for f in (stop, prog):
                f.cancel()
        return True

    def request_stop(self, reason: str) -> None:
        if not self._stop.is_set():
            self.stop_reason = reason
            self._stop.set()

    # -- one period ------------------------------------------------------------
    def _available(self) -> list[View]:
        return [v for v in self.ex.views() if v.role is Role.ACTIVE and math.isfinite(v.lat) and math.isfinite(v.lon)]

    def _gate(self, period: int, plan: Plan, views: dict[str, View]) -> tuple[list[Move], list[str]]:
        """Fence and live-battery checks of every pair, right before sending."""
        moves, sent_home = [], []
        for p in plan.pairs:
            tgt = plan.targets[p.target]
            v = views[p.uav]
            fd = fence_gate(self.fence, tgt.lat, tgt.lon)
            if fd.note:
                self.log.write(
                    "safety", period=period, uav=p.uav, kind="fence_moved" if fd.ok else "fence_dropped", detail=fd.note
                )
            if not fd.ok:
                continue
            a = self.fleet.airframe_of(self.fleet.vehicle(p.uav))
            bd = battery_gate(self.fleet, a, v.battery_pct, (v.lat, v.lon), (fd.lat, fd.lon), (v.home_lat, v.home_lon))
            if not bd.ok:
                self.log.write(
                    "safety",
                    period=period,
                    uav=p.uav,
                    kind="battery_infeasible",
                    detail=bd.note,
                    need_wh=bd.need_wh,
                    have_wh=bd.have_wh,
                )
                sent_home.append(p.uav)
                continue
            d = float(distance_m(v.lat, v.lon, fd.lat, fd.lon))
            moves.append(
                Move(p.uav, p.target, fd.lat, fd.lon, v.lat, v.lon, d, float(flight_energy_j(d, a)), tgt.ues_covered)
            )
        return moves, sent_home

    async def _period(
        self, period: int, ue_latlon: np.ndarray, predicted: dict[str, Any] | None, t_decide: float
    ) -> None:
        t_plan0 = time.perf_counter()
        avail = self._available()
        views = {v.id: v for v in avail}
        if not avail:
            self.log.write(
                "plan",
                period=period,
                feed_t=t_decide,
                available=[],
                skipped="no available UAV-BS",
                targets=[],
                pairs=[],
            )
            self._emit(
                {"period": period, "feed_t": t_decide, "rows": [], "coverage_ratio": 0.0, "note": "no available UAV-BS"}
            )
            return
        states = [
            UavState(v.id, v.lat, v.lon, v.home_lat, v.home_lon, v.battery_pct if math.isfinite(v.battery_pct) else 0.0)
            for v in avail
        ]
        plan = plan_period(ue_latlon, states, self.fleet, cost=self.opt.cost)
        plan_s = time.perf_counter() - t_plan0
        self.summary.plan_time_s.append(plan_s)
        self.log.write(
            "plan",
            period=period,
            feed_t=t_decide,
            available=[v.id for v in avail],
            plan_ms=round(plan_s * 1e3, 2),
            uav_positions={v.id: [v.lat, v.lon] for v in avail},
            **plan.to_dict(),
        )
        moves, sent_home = self._gate(period, plan, views)
        for vid in sent_home:  # cannot afford its target and the way home: RTL, out of the plan
            self._set_role(vid, Role.RETURNING)
            if isinstance(self.ex, LiveFleet):
                r = await self.ex.rtl(vid)
                self.log.write("command", period=period, uav=vid, cmd="rtl", reason="battery_infeasible", **_cmd(r))
        results = await self.ex.send(moves)
        done_wall = time.monotonic()
        if self._boundary_wall is not None:
            self.summary.tick_latency_s.append(done_wall - self._boundary_wall)
        for m in moves:
            r = results.get(m.uav)
            self.log.write(
                "command",
                period=period,
                uav=m.uav,
                cmd="reposition",
                target=m.target,
                lat=m.lat,
                lon=m.lon,
                from_latlon=[m.from_lat, m.from_lon],
                distance_m=m.distance_m,
                energy_j=m.energy_j,
                alt_amsl_m=self.ex.links[m.uav].target_amsl_m() if isinstance(self.ex, LiveFleet) else None,
                **_cmd(r),
            )
        acked = [m for m in moves if results.get(m.uav) is not None and results[m.uav].ok]
        for m in moves:
            self._refusals[m.uav] = 0 if m in acked else self._refusals.get(m.uav, 0) + 1
            if self._refusals[m.uav] >= MAX_REFUSALS and self.ex.role[m.uav] is Role.ACTIVE:
                self._set_role(m.uav, Role.REFUSING)
                r = results.get(m.uav)
                self.log.write(
                    "safety",
                    period=period,
                    uav=m.uav,
                    kind="refusing",
                    detail=f"rejected {self._refusals[m.uav]} repositions in a row (last: {r.result if r else 'NOT_SENT'}): "
                    "leaves the plan; needs an operator",
                )
        self._bg.append(asyncio.create_task(self.ex.watch_arrival(period, acked, lambda: self.collector.clock)))
        rows = [
            {
                "uav": m.uav,
                "from": [m.from_lat, m.from_lon],
                "to": [m.lat, m.lon],
                "distance_m": m.distance_m,
                "energy_j": m.energy_j,
                "ues_covered": m.ues_covered,
                "result": results[m.uav].result if m.uav in results else "NOT_SENT",
            }
            for m in moves
        ]
        self._emit(
            {
                "period": period,
                "feed_t": t_decide,
                "rows": rows,
                "coverage_ratio": plan.coverage_ratio,
                "n_ues": int(len(ue_latlon)),
                "available": [v.id for v in avail],
                "unassigned": list(plan.unassigned),
                "notes": list(plan.notes),
                "prediction": predicted,
                "plan_ms": round(plan_s * 1e3, 2),
            }
        )

    def _set_role(self, vid: str, role: Role) -> None:
        self.ex.role[vid] = role

    def _emit(self, rec: dict[str, Any]) -> None:
        if self.opt.on_period:
            self.opt.on_period(rec)

    async def _watch(self) -> None:
        """Safety watch and state log: every 0.2 s wall for safety, a state record every lambda of wall time."""
        next_state = 0.0
        while True:
            for ev in self.ex.tick(self.summary.periods, self.collector.clock):
                rtl = ev.pop("rtl", False)
                self.log.write("safety", period=self.summary.periods, feed_t=self.collector.clock, **ev)
                if rtl and isinstance(self.ex, LiveFleet):
                    r = await self.ex.rtl(ev["uav"])
                    self.log.write(
                        "command", period=self.summary.periods, uav=ev["uav"], cmd="rtl", reason=ev["kind"], **_cmd(r)
                    )
            now = time.monotonic()
            if self.ex.live and now >= next_state:
                self.log.write(
                    "state", period=self.summary.periods, feed_t=self.collector.clock, vehicles=self.ex.states()
                )
                next_state = now + min(1.0, self.fleet.sample_interval_s)
            await asyncio.sleep(0.2)

    # -- run -------------------------------------------------------------------
    async def run(self) -> RunSummary:
        loop = asyncio.get_running_loop()
        installed = []
        if self.opt.handle_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.add_signal_handler(sig, self.request_stop, signal.Signals(sig).name)
                    installed.append(sig)
                except (NotImplementedError, RuntimeError, ValueError):
                    pass
        self.log.write(
            "start",
            mode="live" if self.ex.live else "dry-run",
            fleet=self.fleet.model_dump(mode="json"),
            predictor=self.predictor_spec,
            cost=self.opt.cost,
            feed=self.feed.describe(),
            lead_s=self.fleet.period_s / 2,
            periods=self.opt.periods,
        )
        pump = asyncio.create_task(self._pump(), name="feed")
        watch = asyncio.create_task(self._watch(), name="safety-watch")
        try:
            await self._loop()
        except InputError as err:
            self.stop_reason = self.stop_reason or f"error: {err}"
            raise
        except asyncio.CancelledError:
            self.stop_reason = self.stop_reason or "cancelled"
            raise
        finally:
            watch.cancel()
            pump.cancel()
            for t in self._bg:
                t.cancel()
            await asyncio.gather(watch, pump, *self._bg, return_exceptions=True)
            try:
                self.summary.exit_results = await asyncio.wait_for(
                    self.ex.exit(self.fleet.exit_action), self.fleet.timeouts.command_s * 2 + 2
                )
            except TimeoutError:
                self.summary.exit_results = {"error": "exit action timed out"}
            self.log.write(
                "exit", action=self.fleet.exit_action, results=self.summary.exit_results, vehicles=self.ex.states()
            )
            self.log.write("fixes", period=self.summary.periods, final=True, **self.feed.counter.as_dict())
            self.log.write(
                "end",
                reason=self.stop_reason or "done",
                periods=self.summary.periods,
                tick_latency_s=self.summary.tick_latency_s,
                plan_time_s=self.summary.plan_time_s,
            )
            await self.ex.close()
            await self.feed.aclose()
            self.log.close()
            for sig in installed:
                loop.remove_signal_handler(sig)
        self.summary.reason = self.stop_reason or "done"
        return self.summary

    async def _loop(self) -> None:
        await self.ex.prepare()
        if self._stop.is_set():
            return
        # Initial slot: the UEs' current positions (no history yet).
        if not await self._wait_feed(lambda: self.collector.samples_taken >= 1 or self._held_t > -math.inf):
            self.stop_reason = self.stop_reason or "feed ended before the first fix"
            return
        if self.collector.samples_taken == 0:
            self.collector.advance(self.collector.clock)
        win = self.collector.window()
        t_now = float(win.t_s[-1])
        self._log_window(0, win, -math.inf)
        await self._period(0, win.last_latlon(), None, t_now)
        self.summary.periods = 0
        last_logged = t_now
        # Decision times are anchored on the feed's first fix, so a live run (which starts planning only
        # once airborne) and a dry-run (which starts at once) decide on the same windows from period 1 on.
        assert self.t_first is not None
        k = int(math.floor((t_now - self.t_first) / self.fleet.period_s + 1e-9))
        if self.t_first + (k + 1) * self.fleet.period_s - t_now < self.fleet.period_s / 2:
            k += 1  # the initial placement came late (takeoff): give it at least half a period
        done = 0
        while not self._stop.is_set():
            k += 1
            boundary = self.t_first + k * self.fleet.period_s
            self._boundary_t, self._boundary_wall = boundary, None
            self._release_until(boundary)
            ok = await self._wait_feed(
                lambda b=boundary: self.feed_clock() > b
            )  # a fix past it: every fix at the boundary is in
            if self._stop.is_set():
                return
            if not ok:
                self.stop_reason = self.stop_reason or "feed ended"
                return
            if self.opt.periods is not None and done >= self.opt.periods:
                # the last period has been served for its full length: log its UE positions and stop
                self.collector.advance(boundary)
                self._log_window(k, self.collector.window(), last_logged)
                self.stop_reason = self.stop_reason or f"{self.opt.periods} period(s) done"
                return
            if self._boundary_wall is None:
                self._boundary_wall = time.monotonic()
            self.collector.advance(boundary)
            win = self.collector.window()
            self._log_window(k, win, last_logged)
            self.log.write("fixes", period=k, feed_t=boundary, **self.feed.counter.as_dict())
            last_logged = float(win.t_s[-1]) if win.n_steps else last_logged
            pred = predict_window(self.model, win, self.fleet, self.frame)
            self.log.write(
                "prediction",
                period=k,
                feed_t=boundary,
                model=self.predictor_spec,
                ue_ids=list(pred.ue_ids),
                predicted=np.round(pred.predicted_latlon, 7),
                **pred.summary(),
            )
            await self._period(k, pred.predicted_latlon, pred.summary(), boundary)
            done += 1
            self.summary.periods = k

    def _log_window(self, period: int, win: Any, since: float) -> None:
        """The actual UE positions sampled since the last record: what the report measures coverage on."""
        w = win.since(since)
        if w.n_steps == 0:
            return
        self.log.write(
            "ues", period=period, t_s=w.t_s, ue_ids=list(w.ue_ids), lat=np.round(w.lat, 7), lon=np.round(w.lon, 7)
        )


def _cmd(r: CommandResult | None) -> dict[str, Any]:
    if r is None:
        return {"ok": False, "result": "NOT_SENT"}
    return {
        "ok": r.ok,
        "result": r.result,
        "mav_result": r.mav_result,
        "latency_ms": round(r.latency_s * 1e3, 2),
        "detail": r.detail,
    }


def default_executor_threads(n_vehicles: int) -> int:
    """Threads for the loop's default executor (used by pyproj/asyncio internals and anything not per-vehicle)."""
    return max(8, 2 * n_vehicles + 4)


def run(controller: Controller) -> RunSummary:
    """Run a controller in a fresh event loop with a default executor sized for the fleet."""
    from concurrent.futures import ThreadPoolExecutor

    async def main() -> RunSummary:
        asyncio.get_running_loop().set_default_executor(
            ThreadPoolExecutor(default_executor_threads(len(controller.fleet.vehicles)))
        )
        return await controller.run()

    return asyncio.run(main())
