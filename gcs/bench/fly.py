"""``gcs bench fly``: tick latency (the fix that closes a period -> every reposition acknowledged) vs planning alone.

For each fleet size the built-in SITL runs in a separate process (so the
simulator's CPU is not counted in the controller's event loop), the controller
connects the vehicles (one MAVSDK instance per vehicle with ``--links own``, one
for all on one port with ``--links shared``), preflights, takes off and flies a few
periods over a synthetic crowd. Each period's tick latency is measured from the
moment the fix that completes the period arrives to the moment the last
COMMAND_ACK is in; the baseline beside it is the time ``plan_period`` alone
takes for the same period (so the difference is prediction + safety gates +
the MAVLink round trips of all vehicles, concurrently).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import yaml

if TYPE_CHECKING:
    from gcs.config import Fleet
    from gcs.fly.controller import RunSummary
    from gcs.fly.log import FlightLog

EPILOG = """examples:
  gcs bench fly
  gcs bench fly --sizes 3,10 --periods 2 --json
  gcs bench fly --sizes 10,50,100,250 --links shared    # every vehicle on one UDP port (one MAVSDK link)
  gcs bench fly --sizes 10,50 --links own               # one port, one MAVSDK instance per vehicle
  gcs bench fly --sizes 3,10 --ui     # each size twice: operator view off, then on with a headless chromium
  gcs bench fly --px4 px4-sitl-sih.tar.xz --sizes 3,12   # each size on the built-in SITL, then on real PX4 SIH

--px4 DIR|TARBALL: a PX4 SITL build (build/px4_sitl_default/bin/px4) or its prebuilt tarball. Each size is flown
twice in real time (--time-scale 1, PX4 runs on the wall clock): on the built-in simulator, then on as many PX4 SIH
instances started by sitl/launch/px4_sih.sh (instances 9 and up share UDP 14549; at most 12).
"""

SITL_MAIN = (
    "import asyncio, sys\n"
    "from gcs.config import load_fleet\n"
    "from sitl.runner import run_fleet, specs_from_fleet\n"
    "asyncio.run(run_fleet(specs_from_fleet(load_fleet(sys.argv[1])), time_scale=float(sys.argv[2]),"
    " tick_hz=float(sys.argv[3])))\n"
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fly",
        help="controller tick latency for 3/10/50 vehicles against the built-in SITL",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--sizes", default="3,10,50", help="comma-separated fleet sizes (default 3,10,50)")
    p.add_argument("--periods", type=int, default=3, help="periods per size (default 3)")
    p.add_argument("--time-scale", type=float, default=5.0, help="simulated seconds per wall second (default 5)")
    p.add_argument(
        "--links",
        choices=("own", "shared"),
        default="own",
        help="own: a UDP port (and MAVSDK link) per vehicle; shared: all vehicles on one port (default own)",
    )
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument(
        "--px4",
        metavar="DIR|TARBALL",
        help="also fly each size on real PX4 SIH instances from this build (real time; sizes up to 12)",
    )
    p.add_argument(
        "--ui",
        action="store_true",
        help="fly each size again with the operator view served and a headless chromium connected (needs chromium)",
    )
    p.set_defaults(func=main)


def sim_tick_hz(n: int) -> float:
    """The simulator's physics/stream tick: 50 Hz (its default) up to 100 vehicles, 20 Hz above, where one
    simulator process ticking 250 vehicles at 50 Hz would saturate its core and slow every answer."""
    return 50.0 if n <= 100 else 20.0


def grid_homes(data: dict, spacing_m: float, per_row: int = 25) -> None:
    """Homes on a square-ish grid around the fence centre (a 250-vehicle row would leave the fence)."""
    from gcs.fly.demo import CENTER
    from gcs.geo import LocalFrame

    frame = LocalFrame(*CENTER)
    n = len(data["vehicles"])
    rows = (n + per_row - 1) // per_row
    for i, v in enumerate(data["vehicles"]):
        x = (i % per_row - (min(n, per_row) - 1) / 2) * spacing_m
        y = (i // per_row - (rows - 1) / 2) * spacing_m
        lat, lon = frame.to_latlon(x, y)
        v["home"]["lat"], v["home"]["lon"] = float(lat), float(lon)


def _one(n: int, periods: int, scale: float, workdir: Path, links: str = "own", ui: bool = False) -> dict:
    from gcs.bench.sim import process_cpu_s
    from gcs.fly.log import FlightLog

    fleet, path = _bench_fleet(n, scale, workdir, links)
    sim = subprocess.Popen(
        [sys.executable, "-c", SITL_MAIN, str(path), str(scale), str(sim_tick_hz(n))],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        log = FlightLog(workdir / f"flight-{n}{'-ui' if ui else ''}.jsonl")
        sim_cpu0 = process_cpu_s(sim.pid)
        run = _measured_flight(fleet, log, n, periods, scale, ui)
        sim_cpu_pct = 100.0 * (process_cpu_s(sim.pid) - sim_cpu0) / run.wall_s if run.wall_s > 0 else None
    finally:
        sim.terminate()
        try:
            sim.wait(10)
        except subprocess.TimeoutExpired:
            sim.kill()
    recs = log.records
    pre = next(r for r in recs if r["type"] == "preflight")["vehicles"]
    if run.summary is None:
        return {
            "vehicles": n,
            "autopilot": "built-in SITL",
            "links": links,
            "ready": 0,
            "error": run.failure[:300],
            "not_ready": {k: v.get("note") for k, v in pre.items()},
            "wall_s": run.wall_s,
        }
    return {**_row(n, links, ui, recs, pre, run), "sim_cpu_pct": sim_cpu_pct, "autopilot": "built-in SITL"}


LAUNCHER = Path(__file__).resolve().parents[2] / "sitl" / "launch" / "px4_sih.sh"
#: PX4 SITL: "Ready for takeoff" about 10 s after start, ~20 s for 12 instances on 2 cores.
PX4_READY_S = 90.0


def _one_px4(n: int, periods: int, px4: str, workdir: Path) -> dict:
    """The same flight as :func:`_one` at ``--time-scale 1`` on ``n`` PX4 SIH instances started by the launcher."""
    from gcs.bench.sim import process_cpu_s
    from gcs.fly.log import FlightLog

    fleet, _ = _px4_fleet(n, workdir)
    run_dir = workdir / f"px4-{n}"
    env = {**os.environ, "GCS_SITL_RUN_DIR": str(run_dir), "GCS_PYTHON": sys.executable}
    home = f"{fleet.vehicles[0].home.lat},{fleet.vehicles[0].home.lon},{fleet.vehicles[0].home.alt_amsl_m}"
    cmd = ["bash", str(LAUNCHER), "--px4", px4, "--count", str(n), "--home", home]
    started = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if started.returncode != 0:
        return {"vehicles": n, "autopilot": "PX4 SIH", "links": "px4", "ready": 0, "error": started.stderr.strip()}
    pids = [int(line.split()[1]) for line in (run_dir / "pids").read_text().splitlines()]
    try:
        logs = [run_dir / f"instance_{i}" / "out.log" for i in range(n)]
        deadline = time.monotonic() + PX4_READY_S
        while time.monotonic() < deadline and not all(
            p.exists() and "Ready for takeoff" in p.read_text(errors="replace") for p in logs
        ):
            time.sleep(0.5)
        log = FlightLog(workdir / f"flight-px4-{n}.jsonl")
        cpu0 = sum(process_cpu_s(pid) for pid in pids)
        run = _measured_flight(fleet, log, n, periods, 1.0, False)
        px4_cpu_pct = 100.0 * (sum(process_cpu_s(pid) for pid in pids) - cpu0) / run.wall_s if run.wall_s else None
    finally:
        subprocess.run(["bash", str(LAUNCHER), "--stop"], env=env, capture_output=True)
    recs = log.records
    pre = next(r for r in recs if r["type"] == "preflight")["vehicles"]
    if run.summary is None:
        return {"vehicles": n, "autopilot": "PX4 SIH", "links": "px4", "ready": 0, "error": run.failure[:300]}
    row = _row(n, "px4", False, recs, pre, run)
    return {**row, "sim_cpu_pct": px4_cpu_pct, "autopilot": "PX4 SIH"}


def _px4_fleet(n: int, workdir: Path) -> tuple[Fleet, Path]:
    """The bench's demo fleet laid out as PX4 SITL instances 0..n-1 are: system id i+1, API link 14540+i (14549
    from instance 9 up), homes 5 m apart eastward (the launcher's rule)."""
    from gcs.config import parse_fleet
    from gcs.fly.demo import CENTER, demo_fleet_dict
    from gcs.geo import GEOD

    if not 1 <= n <= 12:
        from gcs.errors import InputError

        raise InputError(f"--px4: sizes 1..12 (PX4 SITL instances the launcher starts at once), got {n}")
    data = demo_fleet_dict([14540 + min(i, 9) for i in range(n)], ues=max(60, 10 * n))
    for i, v in enumerate(data["vehicles"]):
        lon = GEOD.fwd(CENTER[1], CENTER[0], 90.0, 5.0 * i)[0]
        v["connection"] = f"udpin://127.0.0.1:{14540 + min(i, 9)}"
        v["home"] = {"lat": CENTER[0], "lon": float(lon), "alt_amsl_m": 50.0}
        v["autopilot"] = "px4"
    data["timeouts"]["connect_s"] = 30.0 + n
    path = workdir / f"fleet-px4-{n}.yaml"
    path.write_text(yaml.safe_dump(data))
    return parse_fleet(data), path


def ground_ports(n: int) -> list[int]:
    """``n`` free UDP ports below Linux's ephemeral range (32768-60999). The simulator's vehicle sockets bind
    port 0 and get ephemeral ports; ground ports picked from that range were sometimes taken by them before
    the service bound them (measured: "Address already in use" for one of 20 own links)."""
    import random
    import socket

    rng = random.Random()
    ports: list[int] = []
    while len(ports) < n:
        port = rng.randrange(20000, 32768)
        if port in ports:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        ports.append(port)
    return ports


def _bench_fleet(n: int, scale: float, workdir: Path, links: str) -> tuple[Fleet, Path]:
    """The demo fleet of ``n`` vehicles on a tight grid, written to ``workdir`` for the SITL process."""
    from gcs.config import parse_fleet
    from gcs.fly.demo import demo_fleet_dict

    ports = ground_ports(n) if links == "own" else ground_ports(1) * n
    data = demo_fleet_dict(ports, ues=max(60, 10 * n), spacing_m=8.0)
    grid_homes(data, spacing_m=8.0)
    data["timeouts"]["connect_s"] = 30.0 + n
    path = workdir / f"fleet-{n}.yaml"
    path.write_text(yaml.safe_dump(data))
    return parse_fleet(data), path


@dataclass
class _Flight:
    """One measured flight: the controller's summary (None: nobody passed preflight) and what it cost."""

    summary: RunSummary | None
    failure: str
    browsers: int
    wall_s: float
    cpu_s: float
    channel_errors: int
    dropped_callbacks: int
    socket_drops: int  # datagrams the kernel dropped at the ground sockets (receive buffer full)
    received: int  # datagrams the ground sockets received


def _measured_flight(fleet: Fleet, log: FlightLog, n: int, periods: int, scale: float, ui: bool) -> _Flight:
    """Fly ``periods`` periods against the running SITL, timing wall clock, CPU and MAVSDK errors."""
    from gcs.errors import InfeasibleError
    from gcs.fly.controller import Controller, LiveFleet, RunOptions, default_executor_threads
    from gcs.fly.demo import demo_feed
    from gcs.fly.router import TOTALS
    from gcs.fly.vehicle import MAVSDK_EVENTS

    browsers = 0

    async def go() -> RunSummary:
        from concurrent.futures import ThreadPoolExecutor

        asyncio.get_running_loop().set_default_executor(ThreadPoolExecutor(default_executor_threads(n)))
        ctl = Controller(
            fleet,
            demo_feed(fleet, periods, scale),
            LiveFleet(fleet, log),
            log,
            RunOptions(periods=periods, handle_signals=False),
        )
        if not ui:
            return await ctl.run()
        from gcs.ui.live import watched_by_browser

        nonlocal browsers
        async with watched_by_browser(log) as hub:
            summary = await ctl.run()
            browsers = hub.subscribers
        return summary

    t0, cpu0, channel0 = time.monotonic(), time.process_time(), MAVSDK_EVENTS["channel"]
    dropped0 = MAVSDK_EVENTS["dropped_callbacks"]
    socket0, received0 = TOTALS["kernel_drops"], TOTALS["received"]
    failure = ""
    s: RunSummary | None
    try:
        s = asyncio.run(go())
    except InfeasibleError as err:  # nobody passed preflight: a result of this size, not the end of the bench
        failure = str(err)
        s = None
    wall, cpu = time.monotonic() - t0, time.process_time() - cpu0
    return _Flight(
        s,
        failure,
        browsers,
        wall,
        cpu,
        MAVSDK_EVENTS["channel"] - channel0,
        MAVSDK_EVENTS["dropped_callbacks"] - dropped0,
        TOTALS["kernel_drops"] - socket0,
        TOTALS["received"] - received0,
    )


def _row(n: int, links: str, ui: bool, recs: list[dict], pre: dict, run: _Flight) -> dict:
    """The bench's row for one fleet size, from the flight log's records and the measured flight."""
    s = run.summary
    assert s is not None
    cmds = [r for r in recs if r["type"] == "command" and r["cmd"] == "reposition"]
    ack = [r["latency_ms"] for r in cmds if r.get("latency_ms") is not None]
    lat = s.tick_latency_s
    plan = s.plan_time_s[1:] if len(s.plan_time_s) > 1 else s.plan_time_s  # periods with a boundary fix
    wall = run.wall_s
    return {
        "vehicles": n,
        "ui": f"on, {run.browsers} browser(s)" if ui else "off",
        "ready": sum(1 for v in pre.values() if v.get("ok")),
        "periods": sum(1 for r in recs if r["type"] == "plan") - 1,
        "not_ready": {k: v.get("note") for k, v in pre.items() if not v.get("ok")},
        "tick_latency_ms_median": 1e3 * statistics.median(lat) if lat else None,
        "tick_latency_ms_max": 1e3 * max(lat) if lat else None,
        "plan_ms_median": 1e3 * statistics.median(plan) if plan else None,
        "commands": len(cmds),
        "accepted": sum(1 for r in cmds if r["ok"]),
        "ack_ms_median": statistics.median(ack) if ack else None,
        "ack_ms_max": max(ack) if ack else None,
        "wall_s": wall,
        "links": links,
        "service_cpu_pct": 100.0 * run.cpu_s / wall if wall > 0 else None,
        "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "channel_errors": run.channel_errors,
        "dropped_callbacks": run.dropped_callbacks,
        "socket_drops": run.socket_drops,
        "datagrams_per_s": run.received / wall if wall > 0 else None,
    }


def main(args: argparse.Namespace) -> int:
    from gcs.errors import InputError
    from gcs.fly.vehicle import quiet_mavsdk

    try:
        sizes = [int(x) for x in args.sizes.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--sizes: expected comma-separated integers, got {args.sizes!r}") from None
    if not sizes or any(not 1 <= n <= 250 for n in sizes):
        raise InputError("--sizes: each size must be 1..250 (MAVLink system ids 1..254)")
    if args.px4 is not None:
        if not Path(args.px4).exists():
            raise InputError(f"--px4 {args.px4}: no such file or directory (a PX4 SITL build or its tarball)")
        if any(n > 12 for n in sizes):
            raise InputError("--sizes: with --px4 each size must be 1..12 (PX4 SITL instances started at once)")
    quiet_mavsdk()
    rows = []
    scale = 1.0 if args.px4 else args.time_scale  # PX4 runs on the wall clock: both flown in real time
    with tempfile.TemporaryDirectory(prefix="gcs-bench-fly-") as tmp:
        for n in sizes:
            print(f"bench fly: {n} vehicles ...", file=sys.stderr, flush=True)
            rows.append(_one(n, args.periods, scale, Path(tmp), args.links))
            if args.ui:
                rows.append(_one(n, args.periods, scale, Path(tmp), args.links, ui=True))
            if args.px4:
                print(f"bench fly: {n} PX4 SIH instances ...", file=sys.stderr, flush=True)
                rows.append(_one_px4(n, args.periods, str(Path(args.px4).resolve()), Path(tmp)))
    if args.json:
        print(json.dumps({"results": rows}, separators=(",", ":")))
        _exit_past_libmavsdk()

    def f(x: float | None) -> str:
        return "-" if x is None else f"{x:.1f}"

    print(
        f"{'autopilot':>13} {'vehicles':>8} {'links':>6} {'operator view':>17} {'ready':>5} {'periods':>7} {'tick ms (med/max)':>18} {'plan alone ms':>14} "
        f"{'ACK ms (med/max)':>17} {'accepted':>9} {'CPU %':>6} {'RSS MB':>7} {'no channel':>10} {'dropped cb':>10} "
        f"{'datagrams/s':>11} {'socket drops':>12} {'sim CPU %':>9}"
    )
    for r in rows:
        if "error" in r:
            print(f"{r['autopilot']:>13} {r['vehicles']:>8} {r['links']:>6} {0:>5}  {r['error'][:150]}")
            continue
        print(
            f"{r['autopilot']:>13} {r['vehicles']:>8} {r['links']:>6} {r['ui']:>17} {r['ready']:>5} {r['periods']:>7} "
            f"{f(r['tick_latency_ms_median']) + '/' + f(r['tick_latency_ms_max']):>18} {f(r['plan_ms_median']):>14} "
            f"{f(r['ack_ms_median']) + '/' + f(r['ack_ms_max']):>17} {str(r['accepted']) + '/' + str(r['commands']):>9} "
            f"{f(r['service_cpu_pct']):>6} {f(r['rss_mb']):>7} {r['channel_errors']:>10} {r['dropped_callbacks']:>10} "
            f"{f(r['datagrams_per_s']):>11} {r['socket_drops']:>12} {f(r['sim_cpu_pct']):>9}"
        )
    print(
        "tick = the fix that closes a period arrives -> last COMMAND_ACK of the period in (prediction, planning, gates, "
        "all vehicles' round trips); CPU % = service process CPU time / wall (100 = one core; the simulator runs in "
        "its own process); RSS = peak so far; no channel = MAVSDK 'Could not get a MAVLink channel' messages; "
        "dropped cb = telemetry callbacks libmavsdk dropped because Python did not keep up; datagrams/s = received at "
        "the ground sockets over the whole run; socket drops = datagrams the kernel dropped there (buffer full); "
        "sim CPU % = the simulator process (one asyncio thread: 100 = saturated), or all PX4 processes together"
    )
    _exit_past_libmavsdk()
    return 0


def _exit_past_libmavsdk() -> NoReturn:
    """Leave without libmavsdk's static destructors: with tens of MAVSDK instances in one process (``--links
    own``) 4.1.0 aborts in them at exit ("munmap_chunk(): invalid pointer"), after every result is printed.
    Every Mavsdk, plugin and System was destroyed in order before this (as in ``gcs bench sim``)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
