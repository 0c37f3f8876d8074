"""Report maths from a flight log (pure: records in, numbers out; the plot is separate and optional).

* **Distance and energy**: the legs actually commanded (after the safety gates),
  summed, with the planner's energy model; for live runs also the distance
  *flown* (from telemetry).
* **Coverage over time**, measured on the **actual** UE positions the log
  recorded every lambda: at each sample, the fraction of present UEs served
  by some UAV-BS within the coverage radius, each UAV-BS serving at most its
  capacity (the same max-flow count the planner uses,
  :func:`gcs.plan.placement.serve_ues`). "Planned" puts every UAV-BS at the
  target it was last sent to (as if it arrived at once); "flown" (live runs)
  uses the positions telemetry reported.
* **Reactive baseline** (reposition after the UEs moved, no prediction, as in
  the paper's ref. [7417609]): at every decision time the same planner runs on
  the UEs' *actual current* positions with the same available UAV-BSs, starting
  from the baseline's own previous targets; its coverage is measured the same
  way on the same actual positions. The difference is the value of prediction.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import Fleet, parse_fleet
from ..energy import period_drain_pct
from ..errors import InputError
from ..geo import distance_m
from ..plan import UavState, plan_period
from ..plan.period import fence_of
from ..plan.placement import RADIUS_RTOL, serve_ues
from ..plan.radio import coverage_radius_m
from ..textio import save_figure
from .log import LogContents


@dataclass
class UeSeries:
    """Actual UE positions: ``lat[i, k]`` of ``ue_ids[i]`` at feed time ``t_s[k]`` (NaN when absent)."""

    ue_ids: list[str]
    t_s: np.ndarray
    lat: np.ndarray
    lon: np.ndarray

    def at(self, k: int) -> np.ndarray:
        ok = np.isfinite(self.lat[:, k]) & np.isfinite(self.lon[:, k])
        return np.column_stack([self.lat[ok, k], self.lon[ok, k]])

    def index_at_or_before(self, t: float) -> int:
        return int(np.searchsorted(self.t_s, t + 1e-9, side="right") - 1)


def ue_series(contents: LogContents) -> UeSeries:
    """Stitch the ``ues`` records (each adds the samples since the previous one) into one array."""
    recs = contents.of("ues")
    if not recs:
        raise InputError(f"{contents.source}: no 'ues' records (actual UE positions): nothing to measure coverage on")
    ids: list[str] = []
    index: dict[str, int] = {}
    for r in recs:
        for u in r["ue_ids"]:
            if u not in index:
                index[u] = len(ids)
                ids.append(u)
    t = np.concatenate([np.asarray(r["t_s"], dtype=float) for r in recs])
    lat = np.full((len(ids), t.size), np.nan)
    lon = np.full((len(ids), t.size), np.nan)
    col = 0
    for r in recs:
        rows = np.array([index[u] for u in r["ue_ids"]], dtype=int)
        la = np.asarray(r["lat"], dtype=float).reshape(len(rows), -1)
        lo = np.asarray(r["lon"], dtype=float).reshape(len(rows), -1)
        n = la.shape[1]
        lat[rows, col : col + n] = la
        lon[rows, col : col + n] = lo
        col += n
    order = np.argsort(t, kind="stable")
    return UeSeries(ids, t[order], lat[:, order], lon[:, order])


def coverage_of(ue_latlon: np.ndarray, uav_latlon: np.ndarray, fleet: Fleet, radius_m: float) -> float:
    """Fraction of UEs served (within ``radius_m``, capacity-capped) by UAV-BSs at ``uav_latlon``."""
    if len(ue_latlon) == 0:
        return math.nan
    if len(uav_latlon) == 0:
        return 0.0
    frame = fence_of(fleet.geofence).local  # cached: building a pyproj frame per sample cost 30 ms
    xy = frame.points_xy(ue_latlon[:, 0], ue_latlon[:, 1])
    cxy = frame.points_xy(uav_latlon[:, 0], uav_latlon[:, 1])
    serving = serve_ues(xy, cxy, radius_m, fleet.placement.capacity_users)
    return float(np.count_nonzero(serving >= 0) / len(ue_latlon))


def _ue_xy(ues: UeSeries, fleet: Fleet) -> np.ndarray:
    """(N, S, 2) local metres of every logged UE sample (NaN when absent)."""
    frame = fence_of(fleet.geofence).local
    out = np.full(ues.lat.shape + (2,), np.nan)
    ok = np.isfinite(ues.lat) & np.isfinite(ues.lon)
    if ok.any():
        out[ok] = frame.points_xy(ues.lat[ok], ues.lon[ok])
    return out


SUBSET_MAX_UAVS = 10


def served_count(within: np.ndarray, capacity: int) -> np.ndarray:
    """Most UEs servable at once, per sample: ``within`` is (N, S, K), UE i in range of UAV-BS k at sample s.

    Max-flow min-cut for this b-matching (source -> UAV-BS [capacity] -> UE in range -> sink [1]): a cut
    takes a set A of UAV-BSs (cost ``capacity`` each) and every UE in range of one outside A (cost 1), so

        served = min over A of  capacity * |A|  +  #{UEs in range of some UAV-BS not in A}.

    Exact, vectorised over samples, and the same count as :func:`gcs.plan.placement.serve_ues`' max-flow;
    it enumerates the 2^K subsets, so it is for few UAV-BSs (K <= :data:`SUBSET_MAX_UAVS`).
    """
    n, s_count, k = within.shape
    if k > SUBSET_MAX_UAVS:
        raise ValueError(f"served_count enumerates 2^K subsets: K = {k} > {SUBSET_MAX_UAVS}")
    if k == 0 or n == 0:
        return np.zeros(s_count, dtype=int)
    mask = (within * (1 << np.arange(k))).sum(axis=2)  # (N, S) bitmask of the UAV-BSs in range
    best = np.full(s_count, np.iinfo(np.int64).max)
    for a in range(1 << k):
        outside = (mask & ~a) != 0  # in range of some UAV-BS not in A
        best = np.minimum(best, capacity * bin(a).count("1") + outside.sum(axis=0))
    return best


def served_fraction(ue_xy: np.ndarray, centers_xy: np.ndarray, radius_m: float, capacity: int) -> np.ndarray:
    """Fraction of present UEs served at each sample: ``ue_xy`` is (N, S, 2) (NaN = absent), the UAV-BSs at
    ``centers_xy`` (K, 2) for all S samples; within the radius, at most ``capacity`` UEs per UAV-BS,
    maximised fleet-wide (:func:`served_count`). NaN where no UE is present.
    """
    n, s_count = ue_xy.shape[:2]
    n_present = np.isfinite(ue_xy[..., 0]).sum(axis=0)
    served = np.zeros(s_count)
    ctr = np.asarray(centers_xy, dtype=float).reshape(-1, 2)
    if len(ctr) and n:
        for a in range(0, s_count, 256):  # bounded memory: N x 256 x K at a time
            sl = slice(a, min(a + 256, s_count))
            if len(ctr) > SUBSET_MAX_UAVS:  # many UAV-BSs: the planner's max-flow, sample by sample
                for k in range(sl.start, sl.stop):
                    pts = ue_xy[np.isfinite(ue_xy[:, k, 0]), k]
                    served[k] = np.count_nonzero(serve_ues(pts, ctr, radius_m, capacity) >= 0)
                continue
            d = np.hypot(ue_xy[:, sl, None, 0] - ctr[:, 0], ue_xy[:, sl, None, 1] - ctr[:, 1])  # (N, s, K)
            served[sl] = served_count(d <= radius_m * (1.0 + RADIUS_RTOL), capacity)  # NaN (absent) is False
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n_present > 0, served / np.maximum(n_present, 1), np.nan)


@dataclass
class Arm:
    """Where one arm's UAV-BSs serve: from decision time ``t_s[j]`` on, at ``targets[j]`` ((K, 2) lat/lon)."""

    t_s: list[float] = field(default_factory=list)
    targets: list[np.ndarray] = field(default_factory=list)
    distance_m: float = 0.0
    energy_j: float = 0.0

    def coverage(self, ues: UeSeries, ue_xy: np.ndarray, fleet: Fleet, radius_m: float) -> np.ndarray:
        """Coverage at every logged sample (NaN before the first decision): each sample is served by the
        targets of the last decision at or before it."""
        out = np.full(ues.t_s.size, np.nan)
        frame = fence_of(fleet.geofence).local
        for j, t in enumerate(self.t_s):
            t_end = self.t_s[j + 1] if j + 1 < len(self.t_s) else math.inf
            sel = np.flatnonzero((ues.t_s >= t - 1e-9) & (ues.t_s < t_end - 1e-9))
            if sel.size == 0:
                continue
            tg = self.targets[j]
            cxy = frame.points_xy(tg[:, 0], tg[:, 1]) if len(tg) else np.zeros((0, 2))
            out[sel] = served_fraction(ue_xy[:, sel], cxy, radius_m, fleet.placement.capacity_users)
        return out


def reactive_arm(plans: list[dict[str, Any]], ues: UeSeries, fleet: Fleet) -> tuple[Arm, list[float]]:
    """The reactive baseline: at every decision the same planner on the UEs' *actual current* positions, with
    the same available UAV-BSs, starting from the baseline's own previous targets, its battery drained by the
    same model as the dry-run executor's (:func:`gcs.energy.period_drain_pct`) from the charge the plan record
    gives (100 % if the log has none). Returns the arm and each decision's planned distance."""
    arm = Arm()
    pos: dict[str, tuple[float, float]] = {}
    battery: dict[str, float] = {}
    dist_per_plan: list[float] = []
    for p in plans:
        t = float(p["feed_t"])
        k = ues.index_at_or_before(t)
        if k < 0:
            dist_per_plan.append(math.nan)
            continue
        avail = p.get("available") or []
        start_pos = p.get("uav_positions") or {}
        start_pct = p.get("uav_battery_pct") or {}
        states = []
        for vid in avail:
            v = fleet.vehicle(vid)
            lat, lon = pos.get(vid, tuple(start_pos.get(vid, (v.home.lat, v.home.lon))))
            pct = battery.setdefault(vid, float(start_pct.get(vid, 100.0)))
            states.append(UavState(vid, float(lat), float(lon), v.home.lat, v.home.lon, pct))
        if not states:
            arm.t_s.append(t)
            arm.targets.append(np.zeros((0, 2)))
            dist_per_plan.append(0.0)
            continue
        plan = plan_period(ues.at(k), states, fleet)
        for pr in plan.pairs:
            tg = plan.targets[pr.target]
            pos[pr.uav] = (tg.lat, tg.lon)
            a = fleet.airframe_of(fleet.vehicle(pr.uav))
            battery[pr.uav] = max(0.0, battery[pr.uav] - period_drain_pct(pr.distance_m, a, fleet.period_s))
        arm.distance_m += plan.total_distance_m
        arm.energy_j += plan.total_energy_j
        arm.t_s.append(t)
        arm.targets.append(np.array([pos[v] for v in avail if v in pos]).reshape(-1, 2))
        dist_per_plan.append(plan.total_distance_m)
    return arm, dist_per_plan


@dataclass
class Report:
    mode: str
    periods: int
    n_ues: int
    radius_m: float
    commanded_distance_m: float
    commanded_energy_j: float
    flown_distance_m: float | None
    baseline_distance_m: float
    baseline_energy_j: float
    t_s: list[float] = field(default_factory=list)
    coverage_planned: list[float] = field(default_factory=list)
    coverage_flown: list[float | None] = field(default_factory=list)
    coverage_reactive: list[float] = field(default_factory=list)
    sample_period: list[int] = field(default_factory=list)  # the period (0: initial slot) each sample is in
    per_period: list[dict[str, Any]] = field(default_factory=list)
    fixes: dict[str, Any] = field(default_factory=dict)
    safety: dict[str, int] = field(default_factory=dict)
    commands: dict[str, int] = field(default_factory=dict)
    complete: bool = False
    bad_lines: int = 0
    end_reason: str = ""

    @staticmethod
    def _mean(v: list[Any]) -> float | None:
        a = np.array([x for x in v if x is not None and np.isfinite(x)], dtype=float)
        return float(a.mean()) if a.size else None

    def mean_over(self, series: list[Any], initial: bool = False) -> float | None:
        """Mean of a per-sample series over the periods after the initial slot (``initial``: over the slot).

        The initial slot is planned on the current positions in both arms (there is no history to predict
        from yet), so it is reported apart: averaging it in would dilute every difference.
        """
        return self._mean([x for x, p in zip(series, self.sample_period) if (p == 0) == initial])

    def to_dict(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "periods": self.periods,
            "n_ues": self.n_ues,
            "coverage_radius_m": self.radius_m,
            "complete": self.complete,
            "bad_lines": self.bad_lines,
            "end_reason": self.end_reason,
            "predictive": {
                "distance_m": self.commanded_distance_m,
                "energy_j": self.commanded_energy_j,
                "flown_distance_m": self.flown_distance_m,
                "mean_coverage_planned": self.mean_over(self.coverage_planned),
                "mean_coverage_flown": self.mean_over(self.coverage_flown),
            },
            "reactive": {
                "distance_m": self.baseline_distance_m,
                "energy_j": self.baseline_energy_j,
                "mean_coverage": self.mean_over(self.coverage_reactive),
            },
            "initial_slot": {
                "samples": self.sample_period.count(0),
                "coverage_planned": self.mean_over(self.coverage_planned, initial=True),
                "coverage_flown": self.mean_over(self.coverage_flown, initial=True),
                "coverage_reactive": self.mean_over(self.coverage_reactive, initial=True),
            },
            "samples": len(self.t_s),
            "per_period": self.per_period,
            "coverage_over_time": {
                "t_s": self.t_s,
                "planned": self.coverage_planned,
                "flown": self.coverage_flown,
                "reactive": self.coverage_reactive,
            },
            "fixes": self.fixes,
            "safety_events": self.safety,
            "commands": self.commands,
        }


def _fleet_of(contents: LogContents) -> Fleet:
    start = contents.first("start")
    if start is None:
        raise InputError(f"{contents.source}: no 'start' record with the fleet: not a gcs flight log")
    return parse_fleet(start["fleet"], f"{contents.where(start)}: start.fleet")


def _check_vehicles(contents: LogContents, fleet: Fleet) -> None:
    """Every UAV a plan or command names is one of the fleet's (a hand-edited log is caught here, in one line)."""
    known = {v.id for v in fleet.vehicles}
    for r in contents.records:
        if r["type"] == "plan":
            names, what = list(r["available"]) + list(r.get("uav_positions") or {}), "plan.available"
        elif r["type"] == "command":
            names, what = [r["uav"]], "command.uav"
        else:
            continue
        unknown = [n for n in names if n not in known]
        if unknown:
            raise InputError(f"{contents.where(r)}: {what}: unknown UAV {unknown[0]!r} (fleet: {', '.join(known)})")


def _plans(contents: LogContents) -> list[dict[str, Any]]:
    """The plan records in period order (the schema guarantees period, feed_t, available and targets)."""
    plans = sorted(contents.of("plan"), key=lambda r: (r["period"], r.get("wall_t") or 0))
    if not plans:
        raise InputError(f"{contents.source}: no 'plan' records: the run never planned a period")
    return plans


def _flown(contents: LogContents) -> tuple[dict[str, list[tuple[float, float, float]]], float]:
    """Per vehicle (feed_t, lat, lon) of airborne telemetry, and the distance flown in total."""
    tracks: dict[str, list[tuple[float, float, float]]] = {}
    for r in contents.of("state"):
        ft = r.get("feed_t")
        if ft is None:
            continue
        for vid, s in (r.get("vehicles") or {}).items():
            if s.get("lat") is None or s.get("lon") is None or not s.get("in_air"):
                continue
            tracks.setdefault(vid, []).append((float(ft), float(s["lat"]), float(s["lon"])))
    total = 0.0
    for tr in tracks.values():
        if len(tr) > 1:
            a = np.array(tr)
            total += float(np.sum(distance_m(a[:-1, 1], a[:-1, 2], a[1:, 1], a[1:, 2])))
    return tracks, total


def predictive_arm(plans: list[dict[str, Any]], contents: LogContents) -> tuple[Arm, dict[int, list[dict[str, Any]]]]:
    """The run's own arm: the legs commanded (after the gates) and the target each UAV-BS holds from each
    decision on (a vehicle sent home or lost stops serving at its target). Also the commands by period."""
    arm = Arm()
    held: dict[str, tuple[float, float]] = {}
    by_period: dict[int, list[dict[str, Any]]] = {}
    for c in contents.of("command"):
        if c["cmd"] == "reposition" and c.get("period") is not None:
            by_period.setdefault(int(c["period"]), []).append(c)
    for p in plans:
        for c in by_period.get(int(p["period"]), []):
            if c["ok"] and c.get("lat") is not None and c.get("lon") is not None:
                held[c["uav"]] = (float(c["lat"]), float(c["lon"]))
                arm.distance_m += float(c.get("distance_m") or 0.0)
                arm.energy_j += float(c.get("energy_j") or 0.0)
        for vid in list(held):
            if vid not in (p.get("available") or []):
                held.pop(vid)
        arm.t_s.append(float(p["feed_t"]))
        arm.targets.append(np.array(list(held.values())).reshape(-1, 2))
    return arm, by_period


def _reactive_key(plans: list[dict[str, Any]]) -> str:
    """What the reactive arm depends on besides the UE samples: decision times, who is available, and where
    and how charged each vehicle was when first seen (later positions are the baseline's own)."""
    seen: dict[str, Any] = {}
    for p in plans:
        for vid in p.get("available") or []:
            if vid not in seen:
                seen[vid] = [(p.get("uav_positions") or {}).get(vid), (p.get("uav_battery_pct") or {}).get(vid)]
    return json.dumps([[p["feed_t"], p.get("available")] for p in plans] + [seen], sort_keys=True)


def _flown_coverage(
    t_s: list[float], tracks: dict[str, list[tuple[float, float, float]]], ues: UeSeries, fleet: Fleet, radius_m: float
) -> list[float | None]:
    """Coverage at each sample by the UAV-BSs where telemetry last put them (airborne only)."""
    arrays = {vid: np.array(tr) for vid, tr in tracks.items() if tr}
    out: list[float | None] = []
    for t in t_s:
        pos = []
        for a in arrays.values():
            i = int(np.searchsorted(a[:, 0], t + 1e-9, side="right")) - 1
            if i >= 0:
                pos.append(a[i, 1:])
        out.append(coverage_of(ues.at(ues.index_at_or_before(t)), np.array(pos).reshape(-1, 2), fleet, radius_m))
    return out


def build_report(
    contents: LogContents, fleet: Fleet | None = None, reactive_cache: dict[str, Any] | None = None
) -> Report:
    """Every number of ``gcs report`` from the records of one flight log.

    ``fleet`` scores with another fleet than the one the log started with (a bench whose scheme planned
    with other settings is still scored with the bench's). ``reactive_cache``: a dict shared by reports of
    runs on the *same UE samples* (one crowd, one T), so the reactive arm is planned once, not per scheme.
    """
    fleet = fleet or _fleet_of(contents)
    _check_vehicles(contents, fleet)
    start = contents.first("start") or {}
    radius = coverage_radius_m(fleet.altitude_m, fleet.placement)
    ues = ue_series(contents)
    plans = _plans(contents)

    pred, by_period = predictive_arm(plans, contents)
    key = _reactive_key(plans)
    if reactive_cache is not None and key in reactive_cache:
        base, base_dist = reactive_cache[key]
    else:
        base, base_dist = reactive_arm(plans, ues, fleet)
        if reactive_cache is not None:
            reactive_cache[key] = (base, base_dist)
    tracks, flown = _flown(contents)
    live = start.get("mode") == "live"
    out = Report(
        mode=start.get("mode", "?"),
        periods=len(plans) - 1,
        n_ues=len(ues.ue_ids),
        radius_m=radius,
        commanded_distance_m=pred.distance_m,
        commanded_energy_j=pred.energy_j,
        flown_distance_m=flown if live else None,
        baseline_distance_m=base.distance_m,
        baseline_energy_j=base.energy_j,
    )
    # Every logged sample from the first decision on, on the actual positions.
    ue_xy = _ue_xy(ues, fleet)
    scored = ues.t_s >= pred.t_s[0] - 1e-9
    cov_p = pred.coverage(ues, ue_xy, fleet, radius)
    cov_r = base.coverage(ues, ue_xy, fleet, radius)
    out.t_s = [float(t) for t in ues.t_s[scored]]
    out.coverage_planned = [float(x) for x in cov_p[scored]]
    out.coverage_reactive = [float(x) for x in cov_r[scored]]
    decision_t = np.array(pred.t_s)
    out.sample_period = [
        int(plans[int(np.searchsorted(decision_t, t + 1e-9, side="right") - 1)]["period"]) for t in out.t_s
    ]
    if live:
        out.coverage_flown = _flown_coverage(out.t_s, tracks, ues, fleet, radius)
    _per_period(out, plans, ues, by_period, base_dist, live)
    _tallies(out, contents)
    return out


def _per_period(
    out: Report,
    plans: list[dict[str, Any]],
    ues: UeSeries,
    by_period: dict[int, list[dict[str, Any]]],
    base_dist: list[float],
    live: bool,
) -> None:
    """Per-period mean coverage, predictive vs reactive (and flown, live), with each arm's distance."""
    tt = np.array(out.t_s)
    for i, p in enumerate(plans):
        t = float(p["feed_t"])
        if ues.index_at_or_before(t) < 0:
            continue
        t_end = float(plans[i + 1]["feed_t"]) if i + 1 < len(plans) else math.inf
        sel = np.flatnonzero((tt >= t - 1e-9) & (tt < t_end - 1e-9))
        pp: dict[str, Any] = {
            "period": int(p["period"]),
            "feed_t": t,
            "samples": int(sel.size),
            "predicted_coverage_of_plan": p.get("coverage_ratio"),
            "predictive_distance_m": sum(
                float(c.get("distance_m") or 0) for c in by_period.get(int(p["period"]), []) if c.get("ok")
            ),
            "reactive_distance_m": base_dist[i],
            "coverage_planned": Report._mean([out.coverage_planned[j] for j in sel]),
            "coverage_reactive": Report._mean([out.coverage_reactive[j] for j in sel]),
        }
        if live:
            pp["coverage_flown"] = Report._mean([out.coverage_flown[j] for j in sel])
        out.per_period.append(pp)


def _tallies(out: Report, contents: LogContents) -> None:
    """Fix counts, safety events, command results and how the log ended."""
    final = [r for r in contents.of("fixes") if r.get("final")] or contents.of("fixes")
    if final:
        out.fixes = {k: final[-1].get(k) for k in ("received", "accepted", "dropped")}
    for ev in contents.of("safety"):
        out.safety[ev["kind"]] = out.safety.get(ev["kind"], 0) + 1
    for c in contents.of("command"):
        key = f"{c['cmd']}:{c['result']}"
        out.commands[key] = out.commands.get(key, 0) + 1
    end = contents.first("end")
    out.complete = end is not None
    out.end_reason = end["reason"] if end is not None else "log ends without an 'end' record (killed?)"
    out.bad_lines = contents.bad_lines


def format_report(r: Report) -> str:
    d = r.to_dict()
    pc, rc = d["predictive"], d["reactive"]

    def pct(x: float | None) -> str:
        return "n/a" if x is None else f"{100 * x:.1f}%"

    lines = [
        f"flight report ({r.mode}, {r.periods} period(s) after the initial placement, {r.n_ues} UEs, coverage radius {r.radius_m:.0f} m)",
        f"  {'':<28} {'predictive':>12} {'reactive':>12}",
        f"  {'mean coverage (planned)':<28} {pct(pc['mean_coverage_planned']):>12} {pct(rc['mean_coverage']):>12}",
    ]
    if r.mode == "live":
        lines.append(f"  {'mean coverage (flown)':<28} {pct(pc['mean_coverage_flown']):>12}")
    ini = d["initial_slot"]
    lines.append(
        f"  {'initial slot (shared)':<28} {pct(ini['coverage_planned']):>12} {pct(ini['coverage_reactive']):>12}"
        f"   ({ini['samples']} of {d['samples']} samples, not in the means above)"
    )
    lines += [
        f"  {'reposition distance':<28} {pc['distance_m']:>10.0f} m {rc['distance_m']:>10.0f} m",
        f"  {'reposition energy':<28} {pc['energy_j'] / 1e3:>9.1f} kJ {rc['energy_j'] / 1e3:>9.1f} kJ",
    ]
    if r.flown_distance_m is not None:
        lines.append(f"  {'distance flown (telemetry)':<28} {r.flown_distance_m:>10.0f} m")
    lines.append(
        "  per period: "
        + "  ".join(
            f"#{p['period']} {pct(p.get('coverage_planned'))}/{pct(p.get('coverage_reactive'))}" for p in r.per_period
        )
        + "  (predictive/reactive)"
    )
    if r.fixes:
        dropped = r.fixes.get("dropped") or {}
        lines.append(
            f"  fixes: {r.fixes.get('accepted')} accepted, {sum(dropped.values())} dropped"
            + (f" ({', '.join(f'{k} {v}' for k, v in dropped.items())})" if dropped else "")
        )
    if r.safety:
        lines.append("  safety events: " + ", ".join(f"{k} {v}" for k, v in sorted(r.safety.items())))
    lines.append("  commands: " + ", ".join(f"{k} {v}" for k, v in sorted(r.commands.items())))
    lines.append(
        f"  log: {'complete' if r.complete else 'INCOMPLETE'} ({r.end_reason})"
        + (f", {r.bad_lines} unreadable line(s)" if r.bad_lines else "")
    )
    return "\n".join(lines)


def plot_report(r: Report, out_png: str) -> None:
    """Coverage over time, predictive vs reactive (matplotlib, the optional ``plot`` extra)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InputError("--plot needs matplotlib: pip install 'uavbs-gcs[plot]'") from None
    t = np.array(r.t_s) - (r.t_s[0] if r.t_s else 0.0)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, 100 * np.array(r.coverage_planned, dtype=float), label="predictive (planned)")
    if r.mode == "live":
        ax.plot(
            t,
            100 * np.array([np.nan if x is None else x for x in r.coverage_flown], dtype=float),
            label="predictive (flown)",
            alpha=0.8,
        )
    ax.plot(t, 100 * np.array(r.coverage_reactive, dtype=float), label="reactive baseline", linestyle="--")
    for p in r.per_period:
        ax.axvline(p["feed_t"] - (r.t_s[0] if r.t_s else 0.0), color="grey", linewidth=0.5)
    ax.set_xlabel("feed time since first decision (s)")
    ax.set_ylabel("UEs covered (%)")
    ax.set_ylim(0, 100)
    ax.legend(loc="lower left")
    ax.set_title("Coverage on actual UE positions")
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)
