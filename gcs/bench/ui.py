"""``gcs bench ui``: the operator view's page load and redraw time in headless Chromium, large run vs small.

For each size a dry-run flight log is made with the real controller (``DryFleet``, the synthetic crowd,
constant-velocity prediction), served by ``gcs view`` in its own process, and opened in Debian's
``chromium`` through Playwright, a fresh browser context per repeat. *First full render* is the page's
own ``performance.now()`` (milliseconds since navigation started) when every record of the backlog has
been applied and the map, panels and chart have been drawn once; the redraw time is the mean of 20
synchronous full redraws (what panning or a new record costs). The small size (the demo's 3 UAV-BSs,
60 UEs) is the baseline printed beside the large one.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

EPILOG = """examples:
  gcs bench ui                       # 60 UEs / 3 UAV-BSs against 10000 UEs / 50 UAV-BSs
  gcs bench ui --sizes 10000x50 --repeat 5 --json
"""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "ui",
        help="operator view: time to first full render and redraw time in headless chromium",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--sizes", default="60x3,10000x50", help="UESxUAVS,... (default 60x3,10000x50)")
    p.add_argument("--repeat", type=int, default=3, help="page loads per size (default 3)")
    p.add_argument("--periods", type=int, default=1, help="dry-run periods in each log (default 1)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(func=main)


def make_log(path: Path, ues: int, uavs: int, periods: int) -> int:
    """A dry-run flight log of ``uavs`` UAV-BSs over ``ues`` synthetic UEs; returns its record count."""
    from gcs.config import parse_fleet
    from gcs.fly.controller import Controller, DryFleet, RunOptions
    from gcs.fly.demo import demo_feed, demo_fleet_dict
    from gcs.fly.log import FlightLog

    data = demo_fleet_dict(list(range(20000, 20000 + uavs)), ues=ues, spacing_m=8.0)  # ports unused in a dry run
    data["prediction"]["model"] = "cv"
    fleet = parse_fleet(data, "<bench ui fleet>")
    log = FlightLog(path, fsync=False)
    ctl = Controller(
        fleet, demo_feed(fleet, periods, math.inf), DryFleet(fleet, log), log, RunOptions(periods, handle_signals=False)
    )
    asyncio.run(ctl.run())
    return len(log.records)


def measure(url: str, repeat: int, exe: str) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    first, wall, redraw = [], [], []
    snap: dict[str, Any] = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
        try:
            for _ in range(repeat):
                ctx = browser.new_context(viewport={"width": 1500, "height": 900}, bypass_csp=True)
                page = ctx.new_page()
                t0 = time.perf_counter()
                page.goto(url)
                page.wait_for_function(
                    "window.gcsui && gcsui.stats.firstFullRenderMs !== null", polling=20, timeout=60_000
                )
                wall.append(1e3 * (time.perf_counter() - t0))
                first.append(float(page.evaluate("gcsui.stats.firstFullRenderMs")))
                redraw.append(float(page.evaluate("gcsui.redrawMs(20)")))
                snap = page.evaluate("gcsui.snapshot()")
                ctx.close()
        finally:
            browser.close()
    return {
        "first_render_ms_median": statistics.median(first),
        "first_render_ms_max": max(first),
        "wall_ms_median": statistics.median(wall),
        "redraw_ms_median": statistics.median(redraw),
        "ues_drawn": snap["stats"]["uesDrawn"],
        "uavs_drawn": len(snap["uavs"]),
        "chart_points": snap["stats"]["chartPoints"],
        "records": snap["records"],
    }


def main(args: argparse.Namespace) -> int:
    from gcs.errors import InputError
    from gcs.ui.browser import chromium_path

    try:
        sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes.split(",") if s.strip()]
    except ValueError:
        raise InputError(f"--sizes: expected UESxUAVS,..., got {args.sizes!r}") from None
    if not sizes or any(len(s) != 2 or s[0] < 1 or not 1 <= s[1] <= 200 for s in sizes):
        raise InputError(f"--sizes: each size is UESxUAVS with UES >= 1 and 1 <= UAVS <= 200, got {args.sizes!r}")
    if args.repeat < 1 or args.periods < 1:
        raise InputError("--repeat and --periods must be >= 1")
    exe = chromium_path()
    rows = []
    with tempfile.TemporaryDirectory(prefix="gcs-bench-ui-") as tmp:
        for ues, uavs in sizes:
            path = Path(tmp) / f"ui-{ues}x{uavs}.jsonl"
            print(f"bench ui: dry-run log of {ues} UEs, {uavs} UAV-BSs ...", file=sys.stderr, flush=True)
            make_log(path, ues, uavs, args.periods)
            size_mb = path.stat().st_size / 1e6
            view = subprocess.Popen(
                [sys.executable, "-m", "gcs.cli", "view", str(path), "--ui", "127.0.0.1:0", "--json"],
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
            )
            try:
                assert view.stdout is not None
                url = json.loads(view.stdout.readline())["url"]
                print(f"bench ui: {args.repeat} page load(s) of {url} ...", file=sys.stderr, flush=True)
                rows.append({"ues": ues, "uavs": uavs, "log_mb": size_mb, **measure(url, args.repeat, exe)})
            finally:
                view.terminate()
                view.wait(10)
    if args.json:
        print(json.dumps({"results": rows}, separators=(",", ":")))
        return 0
    print(
        f"{'UEs':>6} {'UAV-BSs':>7} {'log MB':>7} {'records':>7} {'first full render ms (med/max)':>31} {'goto->rendered ms':>18} {'redraw ms':>9} {'drawn: UEs/UAVs/chart pts':>26}"
    )
    for r in rows:
        print(
            f"{r['ues']:>6} {r['uavs']:>7} {r['log_mb']:>7.1f} {r['records']:>7} "
            f"{r['first_render_ms_median']:>20.0f}/{r['first_render_ms_max']:<10.0f} {r['wall_ms_median']:>18.0f} {r['redraw_ms_median']:>9.1f} {str(r['ues_drawn']) + '/' + str(r['uavs_drawn']) + '/' + str(r['chart_points']):>26}"
        )
    print("first full render = page's performance.now() when the whole backlog is applied and drawn (goal < 1000 ms)")
    return 0
