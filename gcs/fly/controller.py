"""The period loop (the paper's Algorithm 1) and the two ways of carrying a plan out: live and dry-run.

Loop, as :meth:`Controller.run` does it:

1. start the feed pump (fixes -> :class:`~gcs.feed.base.Collector`, sampled every lambda);
2. *prepare* the fleet -- live: connect every vehicle concurrently (one MAVSDK
   instance per connection, shared by the vehicles on it), check its system id, preflight (health, home, battery above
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

Dry-run and live differ only in the executor that carries the plan out
(:class:`~gcs.fly.executor.DryFleet` or :class:`~gcs.fly.live.LiveFleet`, both
:class:`~gcs.fly.executor.Executor`); the planning path is the same code. The
feed's period-boundary state lives in :class:`~gcs.fly.gate.FeedGate`.
"""

from __future__ import annotations

import asyncio
import math
import signal
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from ..config import Fleet
from ..energy import flight_energy_j
from ..errors import InputError
from ..feed.base import Collector, FixFeed, Window
from ..geo import distance_m
from ..plan import Plan, UavState, plan_period
from ..plan.period import fence_of
from .executor import DryFleet, Executor, Move, View
from .gate import FeedGate
from .live import LiveFleet, alt_ok_m
from .log import FlightLog
from .predict import Forecaster, Prediction, step_ratio
from .safety import MAX_REFUSALS, Role, battery_gate, fence_gate
from .vehicle import CommandResult

__all__ = [
    "Controller",
    "DryFleet",
    "Executor",
    "LiveFleet",
    "Move",
    "RunOptions",
    "RunSummary",
    "View",
    "alt_ok_m",
    "default_executor_threads",
    "run",
]

T = TypeVar("T")


@dataclass
class RunOptions:
    periods: int | None = None  # stop after this many periods (None: until the feed ends or a signal)
    cost: str = "distance"
    predictor: str | None = None  # override fleet.prediction.model
    on_period: Callable[[dict[str, Any]], None] | None = None  # printer for tables / JSON lines
    handle_signals: bool = True
    # Dry-run only: collect this much feed time before the initial slot, so the predictors have a full
    # history from period 1 on (what a live run gets during takeoff). Benches use it.
    warmup_s: float = 0.0
    # Bench hook: what to plan on instead of the predictor's output, from the window and the decision
    # time (``gcs bench value``'s oracles plan on the true future positions). None: the predictor.
    plan_on: Callable[[Window, float], Prediction] | None = None


@dataclass
class RunSummary:
    periods: int = 0
    reason: str = ""
    exit_results: dict[str, Any] = field(default_factory=dict)
    tick_latency_s: list[float] = field(default_factory=list)  # fixes in -> all commands acknowledged
    plan_time_s: list[float] = field(default_factory=list)


def _rows(moves: list[Move], results: dict[str, CommandResult]) -> list[dict[str, Any]]:
    """The printed table of one period: who flies where, and what the vehicle answered."""
    return [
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


class Controller:
    def __init__(
        self,
        fleet: Fleet,
        feed: FixFeed,
        executor: Executor,
        log: FlightLog,
        options: RunOptions | None = None,
    ) -> None:
        from ..predict.model_io import load_predictor  # the prediction engineer's factory

        self.fleet, self.feed, self.ex, self.log = fleet, feed, executor, log
        self.opt = options or RunOptions()
        step_ratio(fleet)  # fail early on an impossible lambda/step combination
        self.predictor_spec = self.opt.predictor or fleet.prediction.model
        specs = [("--predictor" if self.opt.predictor else "prediction.model", self.predictor_spec)]
        specs += [(f"prediction.blend[{i}]", spec) for i, spec in enumerate(fleet.prediction.blend)]
        models = []
        for where, spec in specs:  # each bad spec named by its field, in one line
            try:
                models.append(load_predictor(spec))
            except InputError as err:
                raise InputError(f"{where}: {err}") from None
        self.forecaster = Forecaster(models[0], fleet, fence_of(fleet.geofence), models[1:])
        self.collector = Collector(fleet.sample_interval_s, fleet.sample_window_s, max_ues=fleet.feed.max_ues)
        self.fence = fence_of(fleet.geofence)  # the planner's own (cached) fence: built once per fleet
        self.frame = self.fence.local
        # A live feed (time = wall clock) is bounded by the wall clock and moves on with it when silent.
        self.gate = FeedGate(
            not executor.live,
            warmup_s=self.opt.warmup_s,
            wall_skew_s=feed.max_clock_skew_s,
            grace_s=fleet.sample_interval_s,
        )
        self._feed_done = asyncio.Event()
        self._progress = asyncio.Event()
        self._stop = asyncio.Event()
        self.stop_reason = ""
        self.summary = RunSummary()
        # arrival watches still running; a finished one leaves the set, so a service that runs for days holds
        # only the few of the last periods, not one task per period since it started
        self._bg: set[asyncio.Task[None]] = set()
        self._feed_error: Exception | None = None  # why the feed stopped, if it failed
        self._refusals: dict[str, int] = {}  # consecutive rejected repositions per vehicle

    @property
    def t_first(self) -> float | None:
        """Feed time of the first fix (decision times are anchored on it)."""
        return self.gate.t_first

    # -- feed ------------------------------------------------------------------
    async def _pump(self) -> None:
        """Feed -> collector, through the gate (which holds a fix past the next decision time)."""
        try:
            async for fix in self.feed:
                if not self.gate.offer(fix.t, time.monotonic()):
                    self._progress.set()
                    await self.gate.wait_release(fix.t)
                    self.gate.passed()
                if not self.collector.add(fix):
                    self.feed.counter.refuse("too_many_ues")
                self._progress.set()
        except Exception as err:  # the feed itself failed (a bad address, a refused login): the run says why
            self._feed_error = err
        finally:
            self._feed_done.set()
            self._progress.set()

    def feed_clock(self) -> float:
        """Latest feed time seen, including a fix held back at a period boundary (bounded by the wall clock, live)."""
        return self.gate.clock(self.collector.clock, time.time())

    async def _wait_feed(self, cond: Callable[[], bool], feed_t: float | None = None) -> bool:
        """Wait until ``cond()`` (on the feed clock) holds; False if the feed ended or a stop came first.

        ``feed_t``: the feed time waited for; a live feed's wall clock passes it even if no fix comes.
        """
        while not cond():
            if self._stop.is_set() or self._feed_done.is_set():
                return cond()
            self._progress.clear()
            wake = None if feed_t is None else self.gate.wall_wait_s(feed_t, time.time())
            stop = asyncio.ensure_future(self._stop.wait())
            prog = asyncio.ensure_future(self._progress.wait())
            await asyncio.wait(
                {stop, prog}, timeout=None if wake is None else wake + 0.01, return_when=asyncio.FIRST_COMPLETED
            )
            for f in (stop, prog):
                f.cancel()
        return True

    async def _unless_stopped(self, aw: Awaitable[T]) -> tuple[bool, T | None]:
        """Await ``aw`` unless a stop request comes first (then cancel it): (finished, result)."""
        task = asyncio.ensure_future(aw)
        stop = asyncio.ensure_future(self._stop.wait())
        try:
            await asyncio.wait({task, stop}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stop.cancel()
        if task.done():
            return True, task.result()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        return False, None

    def request_stop(self, reason: str) -> None:
        """SIGINT / SIGTERM: stop after the current step; the feed stops taking input at once.

        A flood of datagrams would otherwise share the loop (and the GIL) with the exit action and the
        shutdown: SIGINT to exit took 0.8-1.4 s under one, against 0.5 s quiet.
        """
        if not self._stop.is_set():
            self.stop_reason = reason
            self._stop.set()
            self.feed.stop_reading()

    # -- one period ------------------------------------------------------------
    def _available(self) -> list[View]:
        return [v for v in self.ex.views() if v.role is Role.ACTIVE and math.isfinite(v.lat) and math.isfinite(v.lon)]

    def _gate_pair(self, period: int, plan: Plan, uav: str, target: int, v: View) -> Move | str | None:
        """Fence then live-battery check of one pair: the Move, the vehicle id to send home, or None (dropped)."""
        tgt = plan.targets[target]
        fd = fence_gate(self.fence, tgt.lat, tgt.lon)
        if fd.note:
            kind = "fence_moved" if fd.ok else "fence_dropped"
            self.log.write("safety", period=period, uav=uav, kind=kind, detail=fd.note)
        if not fd.ok:
            return None
        a = self.fleet.airframe_of(self.fleet.vehicle(uav))
        bd = battery_gate(self.fleet, a, v.battery_pct, (v.lat, v.lon), (fd.lat, fd.lon), (v.home_lat, v.home_lon))
        if not bd.ok:
            self.log.write(
                "safety",
                period=period,
                uav=uav,
                kind="battery_infeasible",
                detail=bd.note,
                need_wh=bd.need_wh,
                have_wh=bd.have_wh,
            )
            return uav
        d = float(distance_m(v.lat, v.lon, fd.lat, fd.lon))
        return Move(uav, target, fd.lat, fd.lon, v.lat, v.lon, d, float(flight_energy_j(d, a)), tgt.ues_covered)

    def _views_now(self, period: int, planned: list[str]) -> dict[str, View]:
        """The planned vehicles still available now, with their telemetry now.

        Planning runs off the event loop while the safety watch keeps running, so a vehicle can have been sent
        home, lost its link or lost GPS since the plan started: it gets no target (logged), and the gates check
        the others' battery and position as they are now, not as they were when planning began."""
        now = {v.id: v for v in self._available()}
        for vid in planned:
            if vid not in now:
                self.log.write(
                    "safety",
                    period=period,
                    uav=vid,
                    kind="left_during_planning",
                    detail="no longer available when its target was ready: the target is not sent",
                )
        return {vid: now[vid] for vid in planned if vid in now}

    def _still_active(self, period: int, moves: list[Move]) -> list[Move]:
        """The moves whose vehicle is still in the plan (an RTL sent just before may have taken one out)."""
        now = self._views_now(period, [m.uav for m in moves])
        return [m for m in moves if m.uav in now]

    def _gate(self, period: int, plan: Plan, views: dict[str, View]) -> tuple[list[Move], list[str]]:
        """Fence and live-battery checks of every pair whose vehicle is still available, right before sending."""
        moves: list[Move] = []
        sent_home: list[str] = []
        for p in plan.pairs:
            if p.uav not in views:
                continue  # left the plan while it was computed (logged by _views_now)
            out = self._gate_pair(period, plan, p.uav, p.target, views[p.uav])
            if isinstance(out, Move):
                moves.append(out)
            elif out is not None:
                sent_home.append(out)
        return moves, sent_home

    def _skip_period(self, period: int, t_decide: float) -> None:
        self.log.write(
            "plan", period=period, feed_t=t_decide, available=[], skipped="no available UAV-BS", targets=[], pairs=[]
        )
        self._emit(
            {"period": period, "feed_t": t_decide, "rows": [], "coverage_ratio": 0.0, "note": "no available UAV-BS"}
        )

    async def _send_home(self, period: int, vid: str, reason: str) -> None:
        """RTL one vehicle and log the command (an executor with no vehicle to command returns None: no record)."""
        r = await self.ex.rtl(vid)
        if r is not None:
            self.log.write("command", period=period, uav=vid, cmd="rtl", reason=reason, **_cmd(r))

    def _log_commands(self, period: int, moves: list[Move], results: dict[str, CommandResult]) -> None:
        for m in moves:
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
                alt_amsl_m=self.ex.target_amsl_m(m.uav),
                **_cmd(results.get(m.uav)),
            )

    def _count_refusals(
        self, period: int, moves: list[Move], acked: list[Move], results: dict[str, CommandResult]
    ) -> None:
        """A vehicle that rejected MAX_REFUSALS repositions in a row leaves the plan (``refusing``)."""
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

    async def _period(
        self,
        period: int,
        ue_latlon: np.ndarray,
        predicted: dict[str, Any] | None,
        t_decide: float,
        weights: np.ndarray | None = None,
    ) -> None:
        t_plan0 = time.perf_counter()
        avail = self._available()
        if not avail:
            self._skip_period(period, t_decide)
            return
        states = [
            UavState(v.id, v.lat, v.lon, v.home_lat, v.home_lon, v.battery_pct if math.isfinite(v.battery_pct) else 0.0)
            for v in avail
        ]
        # Off the event loop (numpy/scipy release the GIL in the heavy parts): at 10 000 UEs planning takes
        # seconds, and the safety watch, telemetry and signal handlers must keep running meanwhile. The inputs
        # are the forecaster's own arrays (windows are built fresh from the collector), so nothing writes them.
        plan = await asyncio.to_thread(plan_period, ue_latlon, states, self.fleet, cost=self.opt.cost, weights=weights)
        plan_s = time.perf_counter() - t_plan0
        self.summary.plan_time_s.append(plan_s)
        self.log.write(
            "plan",
            period=period,
            feed_t=t_decide,
            available=[v.id for v in avail],
            plan_ms=round(plan_s * 1e3, 2),
            uav_positions={s.id: [s.lat, s.lon] for s in states},  # what was planned from
            uav_battery_pct={v.id: s.battery_pct for v, s in zip(avail, states)},
            **plan.to_dict(),
        )
        moves, sent_home = self._gate(period, plan, self._views_now(period, [v.id for v in avail]))
        for vid in sent_home:  # cannot afford its target and the way home: RTL, out of the plan
            self._set_role(vid, Role.RETURNING)
            await self._send_home(period, vid, "battery_infeasible")
        moves = self._still_active(period, moves)  # no await between this check and the send
        results = await self.ex.send(moves)
        if self.gate.boundary_wall is not None:
            self.summary.tick_latency_s.append(time.monotonic() - self.gate.boundary_wall)
        self._log_commands(period, moves, results)
        acked = [m for m in moves if results.get(m.uav) is not None and results[m.uav].ok]
        self._count_refusals(period, moves, acked, results)
        watch = asyncio.create_task(self.ex.watch_arrival(period, acked, lambda: self.collector.clock))
        self._bg.add(watch)
        watch.add_done_callback(self._arrival_watch_done)
        self._emit(
            {
                "period": period,
                "feed_t": t_decide,
                "rows": _rows(moves, results),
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
                if rtl:
                    await self._send_home(self.summary.periods, ev["uav"], ev["kind"])
            now = time.monotonic()
            if self.ex.live and now >= next_state:
                self.log.write(
                    "state", period=self.summary.periods, feed_t=self.collector.clock, vehicles=self.ex.states()
                )
                next_state = now + min(1.0, self.fleet.sample_interval_s)
            await asyncio.sleep(0.2)

    # -- run -------------------------------------------------------------------
    def _install_signals(self) -> list[int]:
        loop = asyncio.get_running_loop()
        installed: list[int] = []
        if self.opt.handle_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.add_signal_handler(sig, self.request_stop, signal.Signals(sig).name)
                    installed.append(sig)
                except (NotImplementedError, RuntimeError, ValueError):
                    pass
        return installed

    async def run(self) -> RunSummary:
        installed = self._install_signals()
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
            if self._feed_error is not None:  # the loop ended because the feed did: its error is the reason
                self.stop_reason = ""
                raise self._feed_error
        except InputError as err:
            self.stop_reason = self.stop_reason or f"error: {err}"
            raise
        except asyncio.CancelledError:
            self.stop_reason = self.stop_reason or "cancelled"
            raise
        except Exception as err:  # a crash must not end the log as "done"
            self.stop_reason = f"crashed: {type(err).__name__}: {err}"
            raise
        finally:
            await self._finish([watch, pump, *self._bg], installed)
        self.summary.reason = self.stop_reason or "done"
        return self.summary

    def _arrival_watch_done(self, task: asyncio.Task[None]) -> None:
        """A finished arrival watch leaves the set; one that failed says so in the log instead of vanishing."""
        self._bg.discard(task)
        if not task.cancelled() and (err := task.exception()) is not None:
            self.log.write("safety", kind="arrival_watch_failed", detail=f"{type(err).__name__}: {err}"[:200])

    async def _finish(self, tasks: list[asyncio.Task[None]], signals: list[int]) -> None:
        """Stop the background tasks, send the exit action (bounded), write ``exit`` and ``end``, close everything."""
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        self._log_window(self.summary.periods)  # samples of a period cut short (stop, feed end) still count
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
        loop = asyncio.get_running_loop()
        for sig in signals:
            loop.remove_signal_handler(sig)

    async def _initial_slot(self) -> int | None:
        """Plan the initial placement on the current fixes; the index of the last period it serves (None: stop)."""
        # A dry-run warm-up (``warmup_s``) is collected in full first: the gate lets it through and holds the
        # first fix after it, so the initial slot waits for that (or the end of the feed), not for one sample.
        warm = self.opt.warmup_s > 0 and not self.ex.live

        def ready() -> bool:
            started = self.collector.samples_taken >= 1
            return self.gate.holding or (started and (not warm or self._feed_done.is_set()))

        if not await self._wait_feed(ready):
            self.stop_reason = self.stop_reason or "feed ended before the first fix"
            return None
        if self.collector.samples_taken == 0:
            self.collector.advance(self.collector.clock)
        win = self.collector.window()
        t_now = float(win.t_s[-1])
        self.forecaster.observe(self._log_window(0), anchor_s=self.t_first)  # the warm-up scores the predictor
        await self._period(0, win.last_latlon(), None, t_now)
        self.summary.periods = 0
        # Decision times are anchored on the feed's first fix, so a live run (which starts planning only
        # once airborne) and a dry-run (which starts at once) decide on the same windows from period 1 on.
        t_first = self.t_first
        assert t_first is not None
        k = int(math.floor((t_now - t_first) / self.fleet.period_s + 1e-9))
        if t_first + (k + 1) * self.fleet.period_s - t_now < self.fleet.period_s / 2:
            k += 1  # the initial placement came late (takeoff): give it at least half a period
        return k

    async def _loop(self) -> None:
        prepared, _ = await self._unless_stopped(self.ex.prepare())  # a stop during preflight ends it at once
        if not prepared or self._stop.is_set():
            return
        k = await self._initial_slot()
        if k is None:
            return
        done = 0
        while not self._stop.is_set():
            await asyncio.sleep(0)  # whatever the feed does, the safety watch and the signal handlers get their turn
            planned = await self._one_period(k + 1, done)
            if planned is None:
                return
            k = planned
            done += 1
            self.summary.periods = k

    def _catch_up(self, k: int, boundary: float) -> tuple[int, float]:
        """Skip to the latest decision time the feed clock has passed (logged once): no run of stale periods."""
        assert self.t_first is not None
        clock = self.feed_clock()
        latest = math.ceil((clock - self.t_first) / self.fleet.period_s - 1e-9) - 1
        if latest <= k:
            return k, boundary
        new_boundary = self.t_first + latest * self.fleet.period_s
        self.log.write(
            "skip",
            period=latest,
            feed_t=new_boundary,
            from_period=k,
            periods_skipped=latest - k,
            feed_clock=clock,
            detail=f"the feed clock is already past decision time {latest}: periods {k}..{latest - 1} are not planned",
        )
        self.gate.move_boundary(new_boundary)
        return latest, new_boundary

    async def _one_period(self, k: int, done: int) -> int | None:
        """Wait for decision time ``k`` (or a later one, if the clock is past it) and plan it; None: stop instead."""
        assert self.t_first is not None
        boundary = self.t_first + k * self.fleet.period_s
        self.gate.open_period(boundary)
        ok = await self._wait_feed(lambda: self.feed_clock() > boundary, boundary)  # every fix at it is in
        if self._stop.is_set():
            return None
        if not ok:
            self.stop_reason = self.stop_reason or "feed ended"
            return None
        k, boundary = self._catch_up(k, boundary)
        if self.opt.periods is not None and done >= self.opt.periods:
            # the last period has been served for its full length: log its UE positions and stop
            self.collector.advance(boundary)
            self._log_window(k)
            self.stop_reason = self.stop_reason or f"{self.opt.periods} period(s) done"
            return None
        self.gate.mark_boundary(time.monotonic())
        self.collector.advance(boundary)
        win = self.collector.window()
        fresh = self._log_window(k)
        self.log.write("fixes", period=k, feed_t=boundary, **self.feed.counter.as_dict())
        if self.opt.plan_on is not None:
            pred = self.opt.plan_on(win, boundary)
        else:  # the streaming forecaster takes every sample once: those since the last decision
            pred = await asyncio.to_thread(self.forecaster.decide, fresh, boundary)  # an ESN pass: off the loop too
        self.log.write(
            "prediction",
            period=k,
            feed_t=boundary,
            model=self.predictor_spec,
            ue_ids=list(pred.ue_ids),
            predicted=np.round(pred.predicted_latlon, 7),
            **pred.summary(),
        )
        await self._period(k, pred.predicted_latlon, pred.summary(), boundary, pred.weights)
        return k

    def _log_window(self, period: int) -> Window:
        """Every actual UE position sampled since the last record (all of them, however long the period is
        against the window): what the report measures coverage on. Full precision: the report re-plans the
        reactive baseline on these, and a plan on positions rounded to 1 cm can differ from the run's own
        (UEs on a disk's edge), so `last` would no longer equal reactive."""
        w = self.collector.drain().observed()  # a UE with no position in these samples is not listed
        if w.n_steps:
            self.log.write("ues", period=period, t_s=w.t_s, ue_ids=list(w.ue_ids), lat=w.lat, lon=w.lon)
        return w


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
