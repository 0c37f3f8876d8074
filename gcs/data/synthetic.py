"""Synthetic UE mobility around a point: random-waypoint walkers, Gauss-Markov movers, vehicles on a street grid,
coherent groups of walkers or vehicles, and a crowd leaving a venue.

The project ships no real traces (GeoLife may not be copied into it), so the
demo, the tests, the benchmarks and the controller's synthetic feed all use
this generator. It is deterministic for a seed and vectorised over UEs (one
Python loop over time steps only).

:func:`leg_ends` gives, per UE and fix, when the UE's current *leg* ends (the
random-waypoint walker's arrival at its waypoint, the street-grid vehicle's next crossing, ...):
what ``gcs bench value``'s ``oracle-leg`` bound knows and no observer of the fixes can.

>>> tr = generate(6, 600.0, step_s=3.0, center_lat=39.98, center_lon=116.31, seed=1)
>>> len(tr.ue_ids), len(tr)
(6, 1206)
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np
from numpy.typing import NDArray

from gcs.data.trajectory import Trajectories
from gcs.geo import LocalFrame

#: Default population: (kind, fraction). Kinds: ``walker`` (random waypoint, 0.8-1.8 m/s, pauses),
#: ``gauss_markov`` (cyclist-like, 2-6 m/s, smooth random heading), ``vehicle`` (street grid, 6-14 m/s, stops).
#: Also available for ``mix``: ``group_walker`` and ``group_vehicle`` (coherent groups of 10-30 UEs at 1-3 and
#: 5-10 m/s) and ``egress`` (a crowd leaving a venue at the centre along the streets).
DEFAULT_MIX: tuple[tuple[str, float], ...] = (("walker", 0.45), ("gauss_markov", 0.25), ("vehicle", 0.30))
#: Named crowds (``gcs bench value`` scenarios, ``gcs demo --crowd``): name -> (description, mix).
CROWDS: dict[str, tuple[str, tuple[tuple[str, float], ...]]] = {
    "synthetic": (
        "the project's synthetic crowd (random-waypoint walkers, Gauss-Markov movers, street-grid vehicles)",
        DEFAULT_MIX,
    ),
    "walkers": ("coherent groups of walkers (10-30 UEs each, 1-3 m/s)", (("group_walker", 1.0),)),
    "vehicles": ("coherent groups of vehicles (10-30 UEs each, 5-10 m/s)", (("group_vehicle", 1.0),)),
    "mix": (
        "a mix: 40 % walker groups, 20 % vehicle groups, 20 % lone walkers, 20 % street-grid vehicles",
        (("group_walker", 0.4), ("group_vehicle", 0.2), ("walker", 0.2), ("vehicle", 0.2)),
    ),
    "egress": ("event egress: a crowd leaving a venue along the streets over 10 min", (("egress", 1.0),)),
}
#: A broad mix of every motion kind, for training a model that meets all of them (``--data
#: synthetic:N:HOURS:SEED:broad``; the shipped ESN): coherent groups, lone walkers and vehicles, movers, an egress.
BROAD_MIX: tuple[tuple[str, float], ...] = (
    ("group_walker", 0.25),
    ("group_vehicle", 0.25),
    ("walker", 0.15),
    ("vehicle", 0.15),
    ("gauss_markov", 0.1),
    ("egress", 0.1),
)
#: Every named mix ``--data synthetic:...:NAME`` accepts: the crowds, and ``broad``.
MIXES: dict[str, tuple[tuple[str, float], ...]] = {**{k: m for k, (_, m) in CROWDS.items()}, "broad": BROAD_MIX}
T0_S = 1_700_000_000.0  # a fixed epoch so generated files are reproducible


def _counts(n: int, mix: tuple[tuple[str, float], ...]) -> list[tuple[str, int]]:
    total = sum(f for _, f in mix)
    if total <= 0:
        raise ValueError("mix fractions must sum to > 0")
    raw = np.array([f / total * n for _, f in mix])
    base = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - base))[: n - base.sum()]:
        base[i] += 1
    return [(k, int(c)) for (k, _), c in zip(mix, base)]


def _walkers(
    n: int,
    steps: int,
    dt: float,
    half: float,
    rng: np.random.Generator,
    speed_m_s: tuple[float, float] = (0.8, 1.8),
    pause_s: float = 120.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Random waypoint: straight legs to uniform goals at a uniform speed, a pause of up to ``pause_s`` half the time.

    A leg is the walk to a waypoint and the pause there: it ends at the last fix at the waypoint
    (the walker lands on it exactly), before it sets off for the next one, drawn only then.
    """
    lo, hi = speed_m_s
    pos = rng.uniform(-half, half, (n, 2))
    goal = rng.uniform(-half, half, (n, 2))
    speed = rng.uniform(lo, hi, n)
    pause = np.zeros(n)
    out = np.empty((steps, n, 2))
    at_goal = np.zeros(n, dtype=bool)  # standing on the waypoint just reached (its pause, if any)
    ends = np.zeros((steps, n), dtype=bool)  # fix k is the last of its leg
    for k in range(steps):
        out[k] = pos
        vec = goal - pos
        dist = np.hypot(vec[:, 0], vec[:, 1])
        moving = pause <= 0
        ends[k] = moving & at_goal
        at_goal &= ~moving
        stepd = np.minimum(speed * dt, dist)
        arrive = moving & (dist <= speed * dt)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = np.where(dist[:, None] > 0, vec / np.maximum(dist, 1e-12)[:, None], 0.0)
        pos = pos + np.where(moving[:, None], unit * stepd[:, None], 0.0)
        pause = np.where(moving, pause, pause - dt)
        if arrive.any():
            m = int(arrive.sum())
            goal[arrive] = rng.uniform(-half, half, (m, 2))
            speed[arrive] = rng.uniform(lo, hi, m)
            pause[arrive] = rng.uniform(0.0, pause_s, m) * (rng.random(m) < 0.5)
            at_goal |= arrive
    return out, _leg_ends_s(ends, dt)


def _leg_ends_s(ends: NDArray[np.bool_], dt: float) -> NDArray[np.float64]:
    """(steps, n) seconds from the start at which the leg holding each fix ends, from (steps, n) "fix k is the
    last of its leg" (inf: the leg has not ended by the last fix)."""
    t = np.where(ends, dt * np.arange(ends.shape[0])[:, None], np.inf)
    out: NDArray[np.float64] = np.minimum.accumulate(t[::-1], axis=0)[::-1]
    return out


def _no_legs(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Leg ends for a kind with no legs (smooth motion): the leg never ends (an oracle of the leg knows it all)."""
    return np.full(xy.shape[:2], np.inf)


def _gauss_markov(
    n: int, steps: int, dt: float, half: float, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss-Markov: a smoothly wandering heading and speed. No legs (no leg ever ends)."""
    alpha = 0.97
    pos = rng.uniform(-half, half, (n, 2))
    mean_speed = rng.uniform(2.0, 6.0, n)
    speed = mean_speed.copy()
    heading = rng.uniform(-np.pi, np.pi, n)
    mean_heading = heading.copy()
    out = np.empty((steps, n, 2))
    s = np.sqrt(1 - alpha**2)
    for k in range(steps):
        out[k] = pos
        outside = np.abs(pos).max(axis=1) > 0.9 * half
        mean_heading = np.where(outside, np.arctan2(-pos[:, 1], -pos[:, 0]), mean_heading)
        speed = np.clip(alpha * speed + (1 - alpha) * mean_speed + s * 0.5 * rng.standard_normal(n), 0.0, None)
        dtheta = np.angle(np.exp(1j * (mean_heading - heading)))
        heading = heading + (1 - alpha) * dtheta * 3.0 + s * 0.15 * rng.standard_normal(n)
        pos = pos + dt * speed[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
    return out, _no_legs(out)


def _vehicles(
    n: int, steps: int, dt: float, half: float, rng: np.random.Generator, block_m: float = 200.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vehicles on a ``block_m`` street grid at 6-14 m/s: at each crossing straight on (60 %), left or right, a
    stop of 10-40 s 30 % of the time. A leg is one street segment and the stop at its far crossing: it ends
    at the first fix at or past the crossing (up to one step past it when the vehicle drives on), or the
    last fix of the stop there."""
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    lim = np.floor(half / block_m)
    node = rng.integers(-lim, lim + 1, (n, 2)).astype(float)
    d = rng.integers(0, 4, n)
    cruise = rng.uniform(6.0, 14.0, n)
    along = np.zeros(n)  # metres travelled from `node` towards node + dirs[d]
    wait = np.zeros(n)
    out = np.empty((steps, n, 2))
    crossed = np.zeros(n, dtype=bool)  # reached the segment's far crossing (and maybe stopped there)
    ends = np.zeros((steps, n), dtype=bool)
    for k in range(steps):
        out[k] = (node + dirs[d] * (along / block_m)[:, None]) * block_m
        go = wait <= 0
        ends[k] = go & crossed
        crossed &= ~go
        wait = np.where(go, wait, wait - dt)
        along = along + np.where(go, cruise * dt, 0.0)
        at = along >= block_m
        if at.any():
            node[at] = node[at] + dirs[d[at]]
            along[at] = along[at] - block_m
            m = int(at.sum())
            turn = rng.choice([0, 1, 3], size=m, p=[0.6, 0.2, 0.2])
            nd = (d[at] + turn) % 4
            nxt = node[at] + dirs[nd]
            blocked = np.abs(nxt).max(axis=1) > lim
            nd = np.where(blocked, (nd + 2) % 4, nd)  # turn back at the edge of the grid
            d[at] = nd
            stop = rng.random(m) < 0.3
            wait[at] = np.where(stop, rng.uniform(10.0, 40.0, m), 0.0)
            along[at] = np.where(stop, 0.0, along[at])
            crossed |= at
    return out, _leg_ends_s(ends, dt)


def _group_sizes(n: int, size: tuple[int, int], rng: np.random.Generator) -> list[int]:
    """Group sizes drawn uniformly in ``size`` until they hold ``n`` UEs (the last group takes what is left)."""
    sizes: list[int] = []
    while sum(sizes) < n:
        sizes.append(int(rng.integers(size[0], size[1] + 1)))
    sizes[-1] -= sum(sizes) - n
    return sizes


def _groups(
    n: int,
    steps: int,
    dt: float,
    half: float,
    rng: np.random.Generator,
    *,
    size: tuple[int, int],
    speed_m_s: tuple[float, float],
    pause_s: float,
    spread_m: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Coherent groups: 10-30 UEs (a tour, a class, a convoy) that move together.

    Each group's centre follows a random-waypoint path at a speed drawn in ``speed_m_s``;
    each member keeps its own place in the group (uniform in a disk of radius ``spread_m``)
    and wobbles about it (AR(1), about 3 m). This is the motion the paper's thesis needs:
    a cluster centre that drifts, so placing for where the group *will be* can pay.
    Sizes, centres and members draw from three child streams, each consumed in time
    order, so a longer run is the shorter one continued. A member's leg is its group centre's.
    """
    rng_size, rng_centre, rng_member = rng.spawn(3)
    sizes = _group_sizes(n, size, rng_size)
    group = np.repeat(np.arange(len(sizes)), sizes)
    centre, centre_ends = _walkers(len(sizes), steps, dt, half, rng_centre, speed_m_s, pause_s)  # (steps, groups, 2)
    r = spread_m * np.sqrt(rng_member.random(n))
    a = rng_member.uniform(-np.pi, np.pi, n)
    place = np.column_stack([r * np.cos(a), r * np.sin(a)])
    rho, wobble_m = 0.95, 3.0
    wob = np.zeros((n, 2))
    out = np.empty((steps, n, 2))
    for k in range(steps):
        out[k] = centre[k, group] + place + wob
        wob = rho * wob + wobble_m * np.sqrt(1 - rho**2) * rng_member.standard_normal((n, 2))
    return out, centre_ends[:, group]


def _egress(
    n: int,
    steps: int,
    dt: float,
    half: float,
    rng: np.random.Generator,
    block_m: float = 200.0,
    depart_s: tuple[float, float] = (0.0, 600.0),
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A crowd leaving a venue along the streets: everyone starts at the venue (the centre crossing of a
    ``block_m`` street grid), leaves at a time uniform in ``depart_s`` (the first 10 minutes), and walks (1.0-1.6 m/s)
    to a random crossing of the area along the streets (first along x then y, or the other way round),
    where it stays. Streams of walkers share the main streets out, then spread. Every draw is made
    before the first step, so the crowd does not depend on the duration.

    Legs: the wait in the venue (ends at its last fix there), the first street (ends at the first fix at or
    past the corner), then the second street and the stay at the destination (never ends)."""
    lim = np.floor(half / block_m)
    dest = rng.integers(-lim, lim + 1, (n, 2)).astype(float) * block_m
    x_first = rng.random(n) < 0.5
    speed = rng.uniform(1.0, 1.6, n)
    depart = rng.uniform(depart_s[0], depart_s[1], n)
    lateral = rng.normal(0.0, 4.0, (n, 2))  # which side of the street, and where in the crowd
    start = rng.normal(0.0, 25.0, (n, 2))  # inside the venue
    t = dt * np.arange(steps)[:, None]  # (steps, 1)
    walked = np.clip(speed * (t - depart), 0.0, None)  # (steps, n)
    first = np.where(x_first, np.abs(dest[:, 0]), np.abs(dest[:, 1]))
    second = np.where(x_first, np.abs(dest[:, 1]), np.abs(dest[:, 0]))
    s1 = np.minimum(walked, first)
    s2 = np.clip(walked - first, 0.0, second)
    sx, sy = np.sign(dest[:, 0]), np.sign(dest[:, 1])
    x = np.where(x_first, sx * s1, sx * s2)
    y = np.where(x_first, sy * s2, sy * s1)
    left = (walked > 0)[..., None]  # still in the venue until it leaves
    pos = np.stack([x, y], axis=-1) + lateral
    k = np.arange(steps)[:, None]
    last_in_venue = np.floor(depart / dt)  # step indices
    at_corner = np.maximum(np.ceil((depart + first / speed) / dt), last_in_venue)
    leg_end = np.where(k <= last_in_venue, last_in_venue * dt, np.where(k <= at_corner, at_corner * dt, np.inf))
    return np.where(left, pos, start), leg_end


_KINDS: dict[str, Callable[..., tuple[NDArray[np.float64], NDArray[np.float64]]]] = {
    "walker": _walkers,
    "gauss_markov": _gauss_markov,
    "vehicle": _vehicles,
    # coherent groups of 10-30 UEs: walkers (1-3 m/s) and vehicles (5-10 m/s)
    "group_walker": partial(_groups, size=(10, 30), speed_m_s=(1.0, 3.0), pause_s=60.0, spread_m=30.0),
    "group_vehicle": partial(_groups, size=(10, 30), speed_m_s=(5.0, 10.0), pause_s=30.0, spread_m=50.0),
    "egress": _egress,
    # the same event ending after the first 14 minutes (the venue empties in minutes 14-24): what a controller
    # running through the event, with a full history, sees (gcs bench value's egress scenario)
    "egress_late": partial(_egress, depart_s=(840.0, 1440.0)),
}


def _tracks(
    n_ues: int, duration_s: float, step_s: float, seed: int, mix: tuple[tuple[str, float], ...], area_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], list[str], np.random.Generator]:
    """Noise-free (steps, n, 2) local metres, (steps, n) leg ends in seconds from the start, the kinds, the noise stream."""
    if n_ues < 1 or duration_s <= 0 or step_s <= 0:
        raise ValueError(f"need n_ues >= 1, duration_s > 0, step_s > 0; got {n_ues}, {duration_s}, {step_s}")
    unknown = [k for k, _ in mix if k not in _KINDS]
    if unknown:
        raise ValueError(f"unknown mobility kind(s) {unknown}; known: {sorted(_KINDS)}")
    # One independent stream per mobility kind and one for the GPS noise, each consumed step by
    # step: a longer run is then the shorter run continued, so the same seed gives the same crowd
    # whatever the duration (a dry run of 2 periods starts exactly like one of 10).
    counts = _counts(n_ues, mix)
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(counts) + 1)]
    steps = int(np.floor(duration_s / step_s)) + 1
    half = area_m / 2.0
    tracks, legs, kinds = [], [], []
    for (kind, count), rng in zip(counts, streams):
        if count:
            xy_kind, legs_kind = _KINDS[kind](count, steps, step_s, half, rng)
            tracks.append(xy_kind)
            legs.append(legs_kind)
            kinds += [kind] * count
    return np.concatenate(tracks, axis=1), np.concatenate(legs, axis=1), kinds, streams[-1]


def generate(
    n_ues: int,
    duration_s: float,
    step_s: float = 3.0,
    center_lat: float = 39.9845,
    center_lon: float = 116.3160,
    seed: int = 0,
    mix: tuple[tuple[str, float], ...] = DEFAULT_MIX,
    area_m: float = 3000.0,
    noise_m: float = 2.0,
    t0_s: float = T0_S,
) -> Trajectories:
    """Fixes of ``n_ues`` synthetic UEs every ``step_s`` seconds for ``duration_s`` around (center_lat, center_lon).

    ``area_m`` is the side of the square they roam; ``noise_m`` the standard deviation of
    Gaussian GPS noise added to each fix. UE ids are ``syn-0000``...; ``mode`` holds the kind.
    """
    xy, _, kinds, noise = _tracks(n_ues, duration_s, step_s, seed, mix, area_m)
    steps = xy.shape[0]
    xy = xy + noise_m * noise.standard_normal(xy.shape)
    frame = LocalFrame(center_lat, center_lon)
    lat, lon = frame.to_latlon(xy[..., 0], xy[..., 1])
    ue = np.array([f"syn-{i:04d}" for i in range(n_ues)])
    t = t0_s + step_s * np.arange(steps)
    return Trajectories.from_arrays(
        np.broadcast_to(ue, (steps, n_ues)).ravel(),
        np.repeat(t, n_ues),
        lat.ravel(),
        lon.ravel(),
        np.broadcast_to(np.array(kinds), (steps, n_ues)).ravel(),
    )


def leg_ends(
    n_ues: int,
    duration_s: float,
    step_s: float = 3.0,
    seed: int = 0,
    mix: tuple[tuple[str, float], ...] = DEFAULT_MIX,
    area_m: float = 3000.0,
    t0_s: float = T0_S,
) -> NDArray[np.float64]:
    """When the current leg of each UE of :func:`generate`'s crowd (the same arguments) ends.

    ``(n_ues, steps)``, rows in ``Trajectories.ue_ids`` order (``syn-0000``...), column k the fix at
    ``t0_s + k * step_s``: the feed time at which the leg holding that fix ends (inf: not within the
    run, or a kind with no legs, ``gauss_markov``). A leg is a straight stretch and any pause at its
    end; what follows it (the next waypoint, the turn at a crossing) is drawn only when it ends. Each
    kind says what its legs are. Only ``gcs bench value``'s ``oracle-leg`` bound reads this.
    """
    _, legs, _, _ = _tracks(n_ues, duration_s, step_s, seed, mix, area_m)
    ue = np.array([f"syn-{i:04d}" for i in range(n_ues)])
    out: NDArray[np.float64] = (t0_s + legs.T)[np.argsort(ue, kind="stable")]
    return out
