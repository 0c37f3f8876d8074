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

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import Fleet, parse_fleet
from ..errors import InputError
from ..geo import distance_m
from ..plan import UavState, plan_period
from ..plan.placement import serve_ues
from ..plan.radio import coverage_radius_m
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
        raise InputError("flight log has no 'ues' records (actual UE positions): nothing to measure coverage on")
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
    frame = fleet.geofence.fence().local
    xy = frame.points_xy(ue_latlon[:, 0], ue_latlon[:, 1])
    cxy = frame.points_xy(uav_latlon[:, 0], uav_latlon[:, 1])
    serving = serve_ues(xy, cxy, radius_m, fleet.placement.capacity_users)
    return float(np.count_nonzero(serving >= 0) / len(ue_latlon))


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
    per_period: list[dict[str, Any]] = field(default_factory=list)
    fixes: dict[str, Any] = field(default_factory=dict)
    safety: dict[str, int] = field(default_factory=dict)
    commands: dict[str, int] = field(default_factory=dict)
    complete: bool = False
    bad_lines: int = 0
    end_reason: str = ""

    @staticmethod
    def _mean(v: list) -> float | None:
        a = np.array([x for x in v if x is not None and np.isfinite(x)], dtype=float)
        return float(a.mean()) if a.size else None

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
                "mean_coverage_planned": self._mean(self.coverage_planned),
                "mean_coverage_flown": self._mean(self.coverage_flown),
            },
            "reactive": {
                "distance_m": self.baseline_distance_m,
                "energy_j": self.baseline_energy_j,
                "mean_coverage": self._mean(self.coverage_reactive),
            },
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
    if start is None or "fleet" not in start:
        raise InputError("flight log has no 'start' record with the fleet: not a gcs flight log")
    return parse_fleet(start["fleet"], "flight log start.fleet")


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


def build_report(contents: LogContents) -> Report:
    """Every number of ``gcs report`` from the records of one flight log."""
    fleet = _fleet_of(contents)
    start = contents.first("start") or {}
    radius = coverage_radius_m(fleet.altitude_m, fleet.placement)
    ues = ue_series(contents)
    plans = sorted(contents.of("plan"), key=lambda r: (r["period"], r.get("wall_t", 0)))
    plans = [p for p in plans if p.get("targets") is not None]
    if not plans:
        raise InputError("flight log has no 'plan' records: the run never planned a period")
    cmds = [c for c in contents.of("command") if c.get("cmd") == "reposition"]

    # Predictive: legs commanded (after the gates) and the target each UAV-BS holds from each decision on.
    decisions: list[tuple[float, dict[str, tuple[float, float]]]] = []
    held: dict[str, tuple[float, float]] = {}
    dist = energy = 0.0
    by_period: dict[int, list[dict]] = {}
    for c in cmds:
        by_period.setdefault(int(c["period"]), []).append(c)
    for p in plans:
        for c in by_period.get(int(p["period"]), []):
            if c.get("ok"):
                held[c["uav"]] = (float(c["lat"]), float(c["lon"]))
                dist += float(c.get("distance_m") or 0.0)
                energy += float(c.get("energy_j") or 0.0)
        for vid in list(held):  # a vehicle sent home or lost stops serving at its target
            if vid not in (p.get("available") or []):
                held.pop(vid)
        decisions.append((float(p["feed_t"]), dict(held)))

    # Reactive baseline: the same planner on the actual positions at each decision time.
    base_targets: list[tuple[float, np.ndarray]] = []
    base_pos: dict[str, tuple[float, float]] = {}
    b_dist = b_energy = 0.0
    per_period = []
    for p in plans:
        t = float(p["feed_t"])
        k = ues.index_at_or_before(t)
        if k < 0:
            continue
        now = ues.at(k)
        avail = p.get("available") or []
        start_pos = p.get("uav_positions") or {}
        states = []
        for vid in avail:
            v = fleet.vehicle(vid)
            lat, lon = base_pos.get(vid, tuple(start_pos.get(vid, (v.home.lat, v.home.lon))))
            states.append(UavState(vid, float(lat), float(lon), v.home.lat, v.home.lon, 100.0))
        if not states:
            base_targets.append((t, np.zeros((0, 2))))
            continue
        plan = plan_period(now, states, fleet)
        for pr in plan.pairs:
            tg = plan.targets[pr.target]
            base_pos[pr.uav] = (tg.lat, tg.lon)
        b_dist += plan.total_distance_m
        b_energy += plan.total_energy_j
        base_targets.append((t, np.array([base_pos[v] for v in avail if v in base_pos]).reshape(-1, 2)))
        per_period.append(
            {
                "period": int(p["period"]),
                "feed_t": t,
                "predicted_coverage_of_plan": p.get("coverage_ratio"),
                "predictive_distance_m": sum(
                    float(c.get("distance_m") or 0) for c in by_period.get(int(p["period"]), []) if c.get("ok")
                ),
                "reactive_distance_m": plan.total_distance_m,
            }
        )

    tracks, flown = _flown(contents)
    live = start.get("mode") == "live"
    out = Report(
        mode=start.get("mode", "?"),
        periods=len(plans) - 1,
        n_ues=len(ues.ue_ids),
        radius_m=radius,
        commanded_distance_m=dist,
        commanded_energy_j=energy,
        flown_distance_m=flown if live else None,
        baseline_distance_m=b_dist,
        baseline_energy_j=b_energy,
        per_period=per_period,
    )
    t_first = decisions[0][0]
    for k in range(ues.t_s.size):
        t = float(ues.t_s[k])
        if t < t_first:
            continue
        ue_now = ues.at(k)
        j = max(i for i, d in enumerate(decisions) if d[0] <= t + 1e-9)
        tgt = np.array(list(decisions[j][1].values())).reshape(-1, 2)
        out.t_s.append(t)
        out.coverage_planned.append(coverage_of(ue_now, tgt, fleet, radius))
        jb = (
            max(i for i, d in enumerate(base_targets) if d[0] <= t + 1e-9)
            if base_targets and base_targets[0][0] <= t + 1e-9
            else None
        )
        out.coverage_reactive.append(
            coverage_of(ue_now, base_targets[jb][1], fleet, radius) if jb is not None else math.nan
        )
        if live:
            pos = []
            for tr in tracks.values():
                before = [x for x in tr if x[0] <= t + 1e-9]
                if before:
                    pos.append(before[-1][1:])
            out.coverage_flown.append(coverage_of(ue_now, np.array(pos).reshape(-1, 2), fleet, radius))
    # Per-period mean coverage, predictive vs reactive.
    tt = np.array(out.t_s)
    for i, pp in enumerate(out.per_period):
        t_end = out.per_period[i + 1]["feed_t"] if i + 1 < len(out.per_period) else math.inf
        sel = (tt >= pp["feed_t"] - 1e-9) & (tt < t_end - 1e-9)
        pp["coverage_planned"] = Report._mean([out.coverage_planned[j] for j in np.flatnonzero(sel)])
        pp["coverage_reactive"] = Report._mean([out.coverage_reactive[j] for j in np.flatnonzero(sel)])
        if live:
            pp["coverage_flown"] = Report._mean([out.coverage_flown[j] for j in np.flatnonzero(sel)])
    final = [r for r in contents.of("fixes") if r.get("final")] or contents.of("fixes")
    if final:
        out.fixes = {k: final[-1].get(k) for k in ("received", "accepted", "dropped")}
    for ev in contents.of("safety"):
        out.safety[ev.get("kind", "?")] = out.safety.get(ev.get("kind", "?"), 0) + 1
    for c in contents.of("command"):
        key = f"{c.get('cmd')}:{c.get('result')}"
        out.commands[key] = out.commands.get(key, 0) + 1
    end = contents.first("end")
    out.complete = end is not None
    out.end_reason = (end or {}).get("reason", "log ends without an 'end' record (killed?)")
    out.bad_lines = contents.bad_lines
    return out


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
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
