"""``gcs bench value``: what prediction buys, measured: schemes against the reactive baseline over many crowds.

Every scheme runs the controller's own dry-run path (the Controller with the DryFleet
executor, the same plan_period) on the same crowd, and the flight-log report (the one
gcs report prints) scores every lambda sample after the initial slot on the actual UE
positions, against the reactive baseline (the same planner on the current positions at
every decision, the same battery model).
Per scenario and period T it prints the mean difference in coverage points +/- its standard
error over crowds, the wins, and the fraction of the whole-period oracle's headroom captured.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

EPILOG = """examples:
  gcs bench value --quick
  gcs bench value                                   # every scenario, T = 30,60,120,300 s, 10 crowds
  gcs bench value --scenarios walkers,vehicles --period-s 60,300 --crowds 20 --json
  gcs bench value --geolife ../shared/data/geolife --plot value.png
  gcs bench value --schemes reactive,cv,oracle-whole --period-s 120

Delta: coverage of the actual UEs, scheme minus reactive, in points, mean +/- s.e. over crowds
(initial slot excluded: both arms plan it on current positions). wins: crowds where the scheme
beat reactive. headroom: delta / delta of the whole-period oracle (1 = as good as knowing the
future, 0 = no better than reactive; "-" where the oracle's own delta is not 2 s.e. above zero).
"""


# ---------------------------------------------------------------------------- what is compared
@dataclass(frozen=True)
class Scheme:
    """One arm: a name and how it differs from the bench fleet, for the controller's own dry-run path.

    ``predictor``: ``prediction.model`` (``None``: the reactive baseline itself, scored by the report
    from any run, nothing extra to run); ``fleet``: nested fleet-file overrides merged into the bench
    fleet (e.g. ``{"prediction": {"planner": "midpoint"}}``); ``oracle``: ``"mid"`` plans on every UE's
    true position at mid-period, ``"whole"`` on its true positions at ``oracle_points`` instants across
    the period through the planner's whole-period placement (each UAV-BS placed for the mean over the
    samples of the users it serves *at once*), ``"cv"`` on its true velocity at the decision extrapolated,
    ``"leg"`` like ``"whole"`` but each UE held where it is when its current leg ends (the generator's legs:
    a random-waypoint walk to the next waypoint and the pause there, a street to the next crossing), as if
    the next destination were unknown. Oracles are upper bounds, not deployable schemes.
    """

    name: str
    predictor: str | None = None
    fleet: Mapping[str, Any] = field(default_factory=dict)
    oracle: str | None = None
    oracle_points: int = 10
    help: str = ""


#: Every scheme the bench knows, in print order. New planners add themselves here (a name and the
#: fleet-file overrides that select them), and ``--schemes`` picks among them.
MIDPOINT: dict[str, Any] = {
    "prediction": {"planner": "midpoint", "guard": False, "clip_to_seen": False}
}  # the paper's design
GUARDED: dict[str, Any] = {"prediction": {"planner": "whole_period", "guard": True}}  # the fleet default

SCHEMES: list[Scheme] = [
    Scheme("reactive", help="re-plan on the current positions (the baseline every delta is against)"),
    Scheme("last", "last", MIDPOINT, help="predict: last position (plans on exactly the reactive inputs: delta 0)"),
    Scheme("cv", "cv", MIDPOINT, help="predict: constant velocity (last 10 steps), mid-period point"),
    Scheme("kalman", "kalman", MIDPOINT, help="predict: constant-velocity Kalman filter, mid-period point"),
    Scheme("esn", "esn", MIDPOINT, help="predict: the shipped synthetic-trained ESN, mid-period point"),
    Scheme(
        "cv-guarded",
        "cv",
        GUARDED,
        help="constant velocity, whole-period placement, guarded (the field template's planner)",
    ),
    Scheme("esn-guarded", "esn", GUARDED, help="the shipped ESN alone, whole-period placement, guarded"),
    Scheme(
        "esn+cv-guarded",
        "esn",
        {"prediction": {**GUARDED["prediction"], "blend": ["cv"]}},
        help="the fleet default: the shipped ESN and constant velocity, whole-period placement, blended per UE and lead by the guard",
    ),
    Scheme("oracle-mid", "last", oracle="mid", help="upper bound: the true position at mid-period"),
    Scheme("oracle-whole", "last", oracle="whole", help="upper bound: 10 true positions per UE across the period"),
    Scheme(
        "oracle-cv",
        "last",
        oracle="cv",
        help="bound of extrapolation: each UE's true velocity at the decision (next 9 s), straight on, whole period",
    ),
    Scheme("oracle-leg", "last", oracle="leg", help="causal bound: the truth to the end of the current leg, then held"),
]
DEFAULT_SCHEMES = (
    "reactive,last,cv,kalman,esn,cv-guarded,esn-guarded,esn+cv-guarded,oracle-mid,oracle-whole,oracle-cv,oracle-leg"
)
ORACLE_CV_S = 9.0  # oracle-cv: the true displacement over this long after the decision gives the velocity
HEADROOM_OF = "oracle-whole"
DEFAULT_PLANNER = "esn+cv-guarded"  # the fleet files' planner: drawn thicker in --plot


@dataclass(frozen=True)
class Scenario:
    """A kind of crowd: a synthetic mix (``gcs.data.synthetic`` kinds) or the GeoLife replay."""

    name: str
    help: str
    mix: tuple[tuple[str, float], ...] = ()
    geolife: bool = False


#: The bench collects tau (15 min) of feed before the initial slot; its egress therefore starts as the
#: warm-up ends (the venue empties in minutes 14-24), so the scored periods see the crowd leave.
BENCH_MIX: dict[str, tuple[str, tuple[tuple[str, float], ...]]] = {
    "egress": (
        "event egress: a crowd leaving a venue along the streets, from the end of the warm-up",
        (("egress_late", 1.0),),
    ),
}


def _scenarios() -> list[Scenario]:
    from gcs.data.synthetic import CROWDS

    crowds = {**CROWDS, **BENCH_MIX}
    return [Scenario(name, text, mix) for name, (text, mix) in crowds.items()] + [
        Scenario("geolife", "GeoLife trips (--geolife DIR), every trip started together, re-centred", geolife=True)
    ]


SCENARIOS: list[Scenario] = _scenarios()


@dataclass(frozen=True)
class Setup:
    """The bench fleet and run lengths (the sim-3 fleet's fence, altitude, radio and lambda/tau)."""

    n_ues: int = 80
    n_uavs: int = 3
    warmup_s: float = 900.0  # tau: the predictors get a full window before the initial slot
    scored_s: float = 900.0  # periods per T: round(scored_s / T), clipped to [min_periods, max_periods]
    min_periods: int = 4
    max_periods: int = 6
    battery_wh: float = 600.0  # enough that no UAV-BS runs out: the bench measures placement

    def periods(self, period_s: float) -> int:
        return int(min(self.max_periods, max(self.min_periods, round(self.scored_s / period_s))))

    def duration_s(self, period_s: float) -> float:
        """Feed length of one run: warm-up, the initial slot and the periods, and a little slack."""
        return self.warmup_s + (self.periods(period_s) + 2) * period_s + 10.0


def fleet_dict(setup: Setup, period_s: float) -> dict[str, Any]:
    """The bench fleet: sim-3's fence (2.0 x 2.2 km around Tsinghua), 30 m altitude, lambda 3 s, tau 15 min."""
    from gcs.fly.demo import demo_fleet_dict

    d = demo_fleet_dict(
        list(range(14540, 14540 + setup.n_uavs)),  # never connected: dry runs only
        period_s=period_s,
        sample_interval_s=3.0,
        sample_window_s=900.0,
        altitude_m=30.0,
        ues=setup.n_ues,
        half_side_deg=(0.0090, 0.0130),
    )
    d["name"] = "bench-value"
    d["airframes"]["default"]["battery_wh"] = setup.battery_wh
    return d


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


@lru_cache(maxsize=64)
def _parse(text: str) -> Any:
    from gcs.config import parse_fleet

    return parse_fleet(json.loads(text), "<bench value fleet>")


def scheme_fleet(setup: Setup, period_s: float, scheme: Scheme) -> tuple[Any, Any]:
    """(fleet the scheme plans with, fleet every arm is scored with)."""
    base = fleet_dict(setup, period_s)
    return _parse(json.dumps(_merge(base, scheme.fleet), sort_keys=True)), _parse(json.dumps(base, sort_keys=True))


# ---------------------------------------------------------------------------- crowds
@dataclass
class Crowd:
    """One crowd's fixes, and its true positions on the lambda grid for the oracles."""

    fixes: list[Any]  # gcs.feed.base.Fix, time-ordered
    ue_ids: list[str]
    grid_t0: float
    grid_dt: float
    lat: NDArray[np.float64]  # (N, S) latest fix at or before each grid time; NaN before the first
    lon: NDArray[np.float64]
    # (N, S) feed time at which the leg holding each grid time's fix ends (gcs.data.synthetic.leg_ends);
    # None: the crowd has no known legs (GeoLife), so oracle-leg knows the whole truth there
    leg_end: NDArray[np.float64] | None = None

    def _grid(self, ue_ids: Sequence[str], t_s: NDArray[np.float64]) -> tuple[Any, Any, NDArray[np.bool_]]:
        """Row and grid-column indices of these UEs at these feed times ((m,) shared, or (N, m) one row per UE:
        the latest grid time at or before), and where that is inside the data."""
        idx = {u: i for i, u in enumerate(self.ue_ids)}
        rows = np.array([idx[u] for u in ue_ids], dtype=int)
        k = np.floor((np.asarray(t_s, dtype=float) - self.grid_t0) / self.grid_dt + 1e-9).astype(int)
        k = np.broadcast_to(k, (rows.size, k.shape[-1]))
        ok = (k >= 0) & (k < self.lat.shape[1])
        return rows[:, None], np.clip(k, 0, self.lat.shape[1] - 1), ok

    def at(self, ue_ids: Sequence[str], t_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """(len(ue_ids), m, 2) true lat/lon of these UEs at these feed times, (m,) for all or (N, m) one row per UE
        (NaN outside the data)."""
        rows, kk, ok = self._grid(ue_ids, t_s)
        lat = np.where(ok, self.lat[rows, kk], np.nan)
        lon = np.where(ok, self.lon[rows, kk], np.nan)
        return np.stack([lat, lon], axis=-1)

    def leg_ends(self, ue_ids: Sequence[str], t_s: float) -> NDArray[np.float64]:
        """(len(ue_ids),) feed time at which each UE's leg at ``t_s`` (that of its latest fix) ends; inf if unknown."""
        if self.leg_end is None:
            return np.full(len(ue_ids), np.inf)
        rows, kk, ok = self._grid(ue_ids, np.array([t_s]))
        return np.where(ok, self.leg_end[rows, kk], np.inf)[:, 0]


def crowd_from(traj: Any, dt_s: float, leg_end: NDArray[np.float64] | None = None) -> Crowd:
    """Fixes (validated once, shared by every scheme's run) and the true-position grid of a trajectory set.

    ``leg_end``: (N, S) leg-end feed times on the same grid, rows in ``traj.ue_ids`` order (the second
    ``gcs.data.synthetic.leg_ends``), for ``oracle-leg``."""
    from gcs.feed.base import Fix

    ue = np.asarray(traj.ue_id).astype(str)
    t = np.asarray(traj.t_s, dtype=float)
    order = np.argsort(t, kind="stable")
    fixes = [Fix(str(ue[i]), float(t[i]), float(traj.lat_deg[i]), float(traj.lon_deg[i])) for i in order]
    ids = sorted(set(ue.tolist()))
    t0 = float(t.min())
    steps = int(math.ceil((float(t.max()) - t0) / dt_s - 1e-9)) + 1
    lat = np.full((len(ids), steps), np.nan)
    lon = np.full((len(ids), steps), np.nan)
    k = np.ceil((t - t0) / dt_s - 1e-9).astype(int)  # a fix counts from the first grid time at or after it
    row = np.searchsorted(np.array(ids), ue)
    sel = np.lexsort((t, row))  # later fixes in a cell overwrite earlier ones: the latest at or before
    lat[row[sel], k[sel]] = traj.lat_deg[sel]
    lon[row[sel], k[sel]] = traj.lon_deg[sel]
    for arr in (lat, lon):  # forward-fill between fixes (a UE is where it was last seen)
        ok = np.isfinite(arr)
        idx = np.where(ok, np.arange(steps)[None, :], 0)
        np.maximum.accumulate(idx, axis=1, out=idx)
        arr[:] = np.where(np.maximum.accumulate(ok, axis=1), np.take_along_axis(arr, idx, axis=1), np.nan)
    if leg_end is not None and leg_end.shape != lat.shape:
        raise ValueError(f"leg_end is {leg_end.shape}, the crowd's grid {lat.shape}")
    return Crowd(fixes, ids, t0, dt_s, lat, lon, leg_end)


_GEOLIFE: dict[str, Any] = {}


def make_crowd(scenario: Scenario, seed: int, setup: Setup, duration_s: float) -> Crowd:
    from gcs.data.synthetic import generate, leg_ends
    from gcs.feed.synthetic import crowd_area

    fleet = _parse(json.dumps(fleet_dict(setup, 60.0), sort_keys=True))
    lat, lon, side = crowd_area(fleet)
    if scenario.geolife:
        from gcs.feed.replay import trips_together

        return crowd_from(trips_together(_GEOLIFE["trips"], (lat, lon), side, seed=seed, n=setup.n_ues), 3.0)
    traj = generate(setup.n_ues, duration_s, 3.0, lat, lon, seed=seed, mix=scenario.mix, area_m=side)
    return crowd_from(traj, 3.0, leg_ends(setup.n_ues, duration_s, 3.0, seed=seed, mix=scenario.mix, area_m=side))


# ---------------------------------------------------------------------------- one run
def oracle_positions(crowd: Crowd, scheme: Scheme, period_s: float) -> Callable[[Any, float], Any]:
    """The controller's ``plan_on`` hook for an oracle: the true future of the UEs present at the decision."""
    from gcs.fly.predict import Prediction

    if scheme.oracle == "mid":
        offsets = np.array([period_s / 2.0])
    else:
        offsets = (np.arange(scheme.oracle_points) + 0.5) * period_s / scheme.oracle_points
    if scheme.oracle == "cv":
        return _oracle_velocity(crowd, offsets)

    def plan_on(win: Any, t_decide: float) -> Any:
        w = win.filled()
        cur = np.column_stack([w.lat[:, -1], w.lon[:, -1]]) if w.n_ues else np.zeros((0, 2))
        t_s = (t_decide + offsets)[None, :]
        if scheme.oracle == "leg":  # the truth until the current leg ends, then held where it ended
            t_s = np.minimum(t_s, crowd.leg_ends(w.ue_ids, t_decide)[:, None])
        fut = crowd.at(w.ue_ids, t_s)  # (N, m, 2)
        fut = np.where(np.isfinite(fut), fut, cur[:, None, :])  # a UE whose data ends stays where it was
        pts = fut[:, 0] if scheme.oracle == "mid" else fut  # (N, 2) one point, or (N, m, 2): the planner's samples
        return Prediction(w.ue_ids, cur, pts, float(offsets[len(offsets) // 2]), 0.0)

    return plan_on


def _oracle_velocity(crowd: Crowd, offsets: NDArray[np.float64]) -> Callable[[Any, float], Any]:
    """``plan_on`` for ``oracle-cv``: every UE continues straight on at its true velocity at the decision (its
    true displacement over the next ``ORACLE_CV_S``), sampled across the period (whole-period placement).
    What a perfect straight-line extrapolator gets: no predictor that does not see turns coming can beat it
    by more than luck."""
    from gcs.fly.predict import Prediction

    def plan_on(win: Any, t_decide: float) -> Any:
        w = win.filled()
        cur = np.column_stack([w.lat[:, -1], w.lon[:, -1]]) if w.n_ues else np.zeros((0, 2))
        ahead = crowd.at(w.ue_ids, np.array([t_decide + ORACLE_CV_S]))[:, 0]
        rate = np.where(np.isfinite(ahead), ahead - cur, 0.0) / ORACLE_CV_S  # degrees per second, locally linear
        pts = cur[:, None, :] + rate[:, None, :] * offsets[None, :, None]
        return Prediction(w.ue_ids, cur, pts, float(offsets.mean()), 0.0, planner="whole_period")

    return plan_on


def _memory_log() -> Any:
    """An in-memory flight log that keeps records as written: converting every logged numpy array to JSON-safe
    lists costs a tenth of a bench run, and the report reads arrays as well as lists."""
    from gcs.fly.log import FlightLog

    class MemoryLog(FlightLog):
        def write(self, type_: str, **fields: Any) -> dict[str, Any]:
            rec = {"type": type_, "wall_t": 0.0, **fields}
            self.records.append(rec)
            return rec

    return MemoryLog(None)


def run_scheme(
    crowd: Crowd, scheme: Scheme, setup: Setup, period_s: float, reactive_cache: dict[str, Any] | None = None
) -> dict[str, float]:
    """One dry run of the controller for one scheme on one crowd; the report's numbers."""
    from gcs.feed.replay import ReplayFeed
    from gcs.fly.controller import Controller, DryFleet, RunOptions, run
    from gcs.fly.log import LogContents
    from gcs.fly.report import build_report

    fleet, score_fleet = scheme_fleet(setup, period_s, scheme)
    t_end = crowd.grid_t0 + setup.duration_s(period_s)
    fixes = [f for f in crowd.fixes if f.t <= t_end]
    log = _memory_log()
    opts = RunOptions(
        periods=setup.periods(period_s),
        predictor=scheme.predictor,
        handle_signals=False,
        warmup_s=setup.warmup_s,
        plan_on=oracle_positions(crowd, scheme, period_s) if scheme.oracle else None,
    )
    run(Controller(fleet, ReplayFeed(fixes, math.inf, source="bench"), DryFleet(fleet, log), log, opts))
    rep = build_report(LogContents(log.records), fleet=score_fleet, reactive_cache=reactive_cache).to_dict()
    return {
        "coverage": float(rep["predictive"]["mean_coverage_planned"]),
        "reactive": float(rep["reactive"]["mean_coverage"]),
        "distance_m": float(rep["predictive"]["distance_m"]),
        "reactive_distance_m": float(rep["reactive"]["distance_m"]),
        "samples": float(rep["samples"] - rep["initial_slot"]["samples"]),
    }


def run_crowd(task: tuple[Scenario, int, tuple[float, ...], Setup, tuple[Scheme, ...]]) -> list[dict[str, Any]]:
    """Every scheme on one crowd at every T (one worker task; the crowd is made once, for the longest run)."""
    scenario, seed, periods, setup, schemes = task
    crowd = make_crowd(scenario, seed, setup, max(setup.duration_s(t) for t in periods))
    rows = []
    for period_s in periods:
        out: dict[str, dict[str, float]] = {}
        runs = [s for s in schemes if s.predictor is not None] or [Scheme("last", "last")]
        cache: dict[str, Any] = {}  # same crowd, same T: the reactive arm is planned once
        for s in runs:
            out[s.name] = run_scheme(crowd, s, setup, period_s, cache)
        ref = out[runs[0].name]
        if any(s.predictor is None for s in schemes):  # the reactive arm, as every report scores it
            out["reactive"] = {"coverage": ref["reactive"], "reactive": ref["reactive"]}
        rows.append({"scenario": scenario.name, "seed": seed, "period_s": period_s, "schemes": out})
    return rows


# ---------------------------------------------------------------------------- statistics
def summarise(rows: Iterable[dict[str, Any]], schemes: Sequence[Scheme]) -> dict[str, Any]:
    """Per scenario x T x scheme: delta vs reactive (points) +/- s.e. over crowds, wins, headroom fraction."""
    groups: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["period_s"]), []).append(r)
    out: dict[str, Any] = {}
    order = {s.name: i for i, s in enumerate(SCENARIOS)}
    for (scen, period_s), rs in sorted(groups.items(), key=lambda kv: (order.get(kv[0][0], len(order)), kv[0][1])):
        cell: dict[str, Any] = {}
        for s in schemes:
            cov = np.array([r["schemes"][s.name]["coverage"] for r in rs])
            react = np.array([r["schemes"][s.name]["reactive"] for r in rs])
            d = 100.0 * (cov - react)
            cell[s.name] = {
                "coverage": float(cov.mean()),
                "reactive": float(react.mean()),
                "delta_pt": float(d.mean()),
                "se_pt": float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else math.nan,
                "wins": int((d > 1e-9).sum()),
                "losses": int((d < -1e-9).sum()),
                "crowds": len(d),
            }
        ref = cell.get(HEADROOM_OF)
        # a fraction of the oracle's gain only where there is a gain to share: more than 2 s.e. above zero
        measurable = ref is not None and ref["delta_pt"] > max(2.0 * ref["se_pt"], 1e-9)
        for s in schemes:
            c = cell[s.name]
            c["headroom"] = c["delta_pt"] / ref["delta_pt"] if measurable and ref is not None else None
        out.setdefault(scen, {})[f"{period_s:g}"] = cell
    return out


# ---------------------------------------------------------------------------- command
def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "value",
        help="what prediction buys: schemes vs the reactive baseline over many crowds (dry-run)",
        description=__doc__.split("\n\n")[1],
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenarios", default=None, help=f"comma-separated, of {', '.join(s.name for s in SCENARIOS)}")
    p.add_argument("--schemes", default=None, help=f"comma-separated, of {', '.join(s.name for s in SCHEMES)}")
    p.add_argument("--period-s", default="30,60,120,300", help="comma-separated periods T in seconds")
    p.add_argument("--crowds", type=int, default=10, help="crowds (seeds) per scenario and T (default 10)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--ues", type=int, default=80, help="UEs per crowd (default 80)")
    p.add_argument("--geolife", metavar="DIR", default=None, help="GeoLife Data/ directory: adds the geolife scenario")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--quick", action="store_true", help="a smoke run: walkers, T = 120 s, 3 crowds, no ESN/Kalman")
    p.add_argument("--plot", metavar="PNG", default=None, help="write delta against T per scenario (matplotlib)")
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown (docs/value.md)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=main)


def _pick(names: str, known: Sequence[Any], what: str) -> list[Any]:
    from gcs.errors import InputError

    by = {k.name: k for k in known}
    out = []
    for n in (x.strip() for x in names.split(",")):
        if not n:
            continue
        if n not in by:
            raise InputError(f"--{what}: unknown {what[:-1]} {n!r}; known: {', '.join(by)}")
        out.append(by[n])
    if not out:
        raise InputError(f"--{what}: none given")
    return out


def parse_periods(text: str) -> list[float]:
    from gcs.errors import InputError

    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--period-s: expected comma-separated seconds, got {text!r}") from None
    if not vals or any(not (v > 0 and v % 3.0 == 0) for v in vals):
        raise InputError(f"--period-s: every T must be a positive multiple of lambda = 3 s, got {text!r}")
    return vals


def main(args: argparse.Namespace) -> int:
    from gcs.errors import InputError

    if args.quick:
        scen_names = args.scenarios or "walkers"
        scheme_names = args.schemes or "reactive,last,cv,oracle-mid,oracle-whole"
        periods_text, crowds = "120", min(args.crowds, 3)
        setup = Setup(n_ues=args.ues, scored_s=240.0, min_periods=4, warmup_s=300.0)
    else:
        scen_names = args.scenarios or ",".join(s.name for s in SCENARIOS)
        scheme_names = args.schemes or DEFAULT_SCHEMES
        periods_text, crowds = args.period_s, args.crowds
        setup = Setup(n_ues=args.ues)
    if crowds < 2:
        raise InputError(f"--crowds: need at least 2 crowds for a standard error, got {crowds}")
    if args.ues < 3:
        raise InputError(f"--ues: need at least 3 UEs, got {args.ues}")
    scenarios = _pick(scen_names, SCENARIOS, "scenarios")
    schemes = _pick(scheme_names, SCHEMES, "schemes")
    if HEADROOM_OF not in [s.name for s in schemes]:
        print(f"note: {HEADROOM_OF} not among the schemes: no headroom fractions", file=sys.stderr)
    periods = parse_periods(periods_text)
    skipped = []
    if any(s.geolife for s in scenarios):
        if args.geolife is None:
            skipped = [s.name for s in scenarios if s.geolife]
            scenarios = [s for s in scenarios if not s.geolife]
        else:
            from gcs.feed.replay import geolife_trips

            _GEOLIFE["trips"] = geolife_trips(args.geolife)
    tasks = [(sc, args.seed + i, tuple(periods), setup, tuple(schemes)) for sc in scenarios for i in range(crowds)]
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        bar = tqdm(pool.map(run_crowd, tasks), total=len(tasks), desc="bench value", unit="crowd", file=sys.stderr)
        for r in bar:
            rows.extend(r)
    res = summarise(rows, schemes)
    config = {
        "fleet": "sim-3 fence/altitude/radio, 3 UAV-BSs, lambda 3 s, tau 900 s, capacity 40",
        "ues": setup.n_ues,
        "crowds": crowds,
        "periods_per_T": {f"{T:g}": setup.periods(T) for T in periods},
        "warmup_s": setup.warmup_s,
        "scenarios": {s.name: s.help for s in scenarios},
        "schemes": {s.name: s.help for s in schemes},
        "skipped": skipped,
    }
    if args.plot:
        plot_value(res, schemes, args.plot)
    if args.json:
        print(json.dumps({"config": config, "results": res}, allow_nan=False, default=lambda x: None))
        return 0
    print(markdown_table(res, schemes) if args.markdown else format_table(res, schemes, config))
    for s in skipped:
        print(f"scenario {s}: skipped (no --geolife DIR)")
    if args.plot:
        print(f"plot: {args.plot}")
    return 0


def format_table(res: dict[str, Any], schemes: Sequence[Scheme], config: dict[str, Any]) -> str:
    lines = [
        f"gcs bench value: {config['ues']} UEs, {config['fleet']}; {config['crowds']} crowds per scenario and T;"
        f" periods per T {config['periods_per_T']}; delta in coverage points vs reactive, mean ± s.e.;"
        f" wins/crowds; headroom = delta / delta({HEADROOM_OF})"
    ]
    for scen, by_t in res.items():
        lines.append("")
        lines.append(f"{scen}: {config['scenarios'].get(scen, '')}")
        ts = list(by_t)
        lines.append(f"  {'scheme':<14}" + "".join(f"{'T = ' + t + ' s':>26}" for t in ts))
        react = "".join(f"{'reactive ' + format(by_t[t][schemes[0].name]['reactive'], '.1%'):>26}" for t in ts)
        lines.append(f"  {'(coverage)':<14}" + react)
        for s in schemes:
            cells = []
            for t in ts:
                c = by_t[t][s.name]
                h = "  -" if c["headroom"] is None else f"{c['headroom']:+.2f}"
                cells.append(f"{c['delta_pt']:+6.1f} ±{c['se_pt']:4.1f} {c['wins']:>2}/{c['crowds']:<2} {h:>5}")
            lines.append(f"  {s.name:<14}" + "".join(f"{x:>26}" for x in cells))
    return "\n".join(lines)


def markdown_table(res: dict[str, Any], schemes: Sequence[Scheme]) -> str:
    """The same figures as one Markdown table per scenario (for docs/value.md): Δ ± s.e. (wins/crowds) headroom."""
    out = []
    for scen, by_t in res.items():
        ts = list(by_t)
        out.append(
            f"**{scen}** (reactive coverage "
            + ", ".join(f"{by_t[t]['reactive']['reactive']:.1%} at {t} s" for t in ts)
            + ")"
        )
        out.append("")
        out.append("| scheme | " + " | ".join(f"T = {t} s" for t in ts) + " |")
        out.append("|---|" + "---:|" * len(ts))
        for s in schemes:
            if s.name == "reactive":
                continue
            cells = []
            for t in ts:
                c = by_t[t][s.name]
                h = "" if c["headroom"] is None else f" · {c['headroom']:.2f}"
                cells.append(f"{c['delta_pt']:+.1f} ± {c['se_pt']:.1f} · {c['wins']}/{c['crowds']}{h}")
            out.append(f"| {s.name} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def plot_value(res: dict[str, Any], schemes: Sequence[Scheme], out_png: str) -> None:
    """Delta vs reactive against T, one panel per scenario, one line per scheme (error bars: s.e.)."""
    from gcs.errors import InputError

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InputError("--plot needs matplotlib: pip install 'uavbs-gcs[plot]'") from None
    n = len(res)
    cols = min(3, n)
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.6 * rows), squeeze=False, sharex=True)
    shown = [s for s in schemes if s.name not in ("reactive", "last")]  # both are the zero line
    colours = plt.get_cmap("tab20")(np.linspace(0.0, 1.0, 20))[: len(shown)]  # one colour each, not a cycle of 10
    for ax, (scen, by_t) in zip(axes.ravel(), res.items()):
        ts = np.array([float(t) for t in by_t])
        for s, colour in zip(shown, colours):
            d = np.array([by_t[t][s.name]["delta_pt"] for t in by_t])
            e = np.array([by_t[t][s.name]["se_pt"] for t in by_t])
            style = "--" if s.name.startswith("oracle") else "-"
            width, colour = (2.4, "black") if s.name == DEFAULT_PLANNER else (1.2, colour)
            ax.errorbar(
                ts,
                d,
                yerr=e,
                label=s.name,
                color=colour,
                linestyle=style,
                linewidth=width,
                marker="o",
                markersize=3,
                capsize=2,
            )
        ax.axhline(0.0, color="grey", linewidth=0.7)
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(ts, [f"{t:g}" for t in ts])
        ax.tick_params(labelbottom=True)
        ax.set_title(scen)
        ax.set_xlabel("period T (s)")
        ax.set_ylabel("Δ coverage vs reactive (points)")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))  # room for the legend under the panels
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
