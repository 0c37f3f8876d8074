"""``gcs bench value``: what prediction buys, predictive vs reactive coverage over many crowds.

One demo run is one random crowd, and the gap between planning on predicted and on
current positions changes sign from crowd to crowd. This benchmark dry-runs the
demo's fleet (the same planner, the same flight-log report) over ``--seeds``
synthetic crowds per predictor and prints, side by side with the reactive
baseline (re-plan on the current positions after the UEs moved, no prediction),
the mean coverage of the *actual* UEs, the mean difference with its standard
error, and in how many crowds prediction won. No vehicles are involved: UAV-BSs
are assumed to reach their targets, for both schemes alike.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

import numpy as np
from tqdm import tqdm

EPILOG = """examples:
  gcs bench value
  gcs bench value --predictors cv,last,kalman --seeds 20 --period-s 30 --json
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "value",
        help="predictive vs reactive coverage over many synthetic crowds (dry-run)",
        description=__doc__.split("\n\n")[1],
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--predictors", default="cv,last,kalman", help="comma-separated predictor specs (default cv,last,kalman)"
    )
    p.add_argument("--seeds", type=int, default=20, help="crowds per predictor (default 20)")
    p.add_argument("--periods", type=int, default=6, help="periods per run (default 6)")
    p.add_argument("--period-s", type=float, default=30.0, help="T of the demo fleet (default 30)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=main)


def one_run(predictor: str, seed: int, periods: int, period_s: float) -> tuple[float, float]:
    """(predictive, reactive) mean planned coverage of one dry run of the demo fleet."""
    from gcs.fly.controller import Controller, DryFleet, RunOptions, run
    from gcs.fly.demo import demo_feed, demo_fleet
    from gcs.fly.log import FlightLog, read_log
    from gcs.fly.report import build_report

    fleet = demo_fleet([14540, 14541, 14542], seed=seed, period_s=period_s)  # ports unused: nothing connects
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "flight.jsonl")
        log = FlightLog(path)
        run(
            Controller(
                fleet,
                demo_feed(fleet, periods, float("inf")),
                DryFleet(fleet, log),
                log,
                RunOptions(periods=periods, predictor=predictor, handle_signals=False),
            )
        )
        rep = build_report(read_log(path)).to_dict()
    return float(rep["predictive"]["mean_coverage_planned"]), float(rep["reactive"]["mean_coverage"])


def main(args: argparse.Namespace) -> int:
    from gcs.errors import InputError

    if args.seeds < 2:
        raise InputError(f"--seeds: need at least 2 crowds for a standard error, got {args.seeds}")
    preds = [p.strip() for p in args.predictors.split(",") if p.strip()]
    out = {}
    for pred in preds:
        rows = np.array(
            [
                one_run(pred, s, args.periods, args.period_s)
                for s in tqdm(range(args.seeds), desc=f"{pred}", unit="crowd", disable=args.json)
            ]
        )
        diff = rows[:, 0] - rows[:, 1]
        out[pred] = {
            "predictive": float(rows[:, 0].mean()),
            "reactive": float(rows[:, 1].mean()),
            "diff": float(diff.mean()),
            "diff_se": float(diff.std(ddof=1) / np.sqrt(len(diff))),
            "wins": int((diff > 1e-9).sum()),
            "losses": int((diff < -1e-9).sum()),
            "crowds": len(diff),
        }
    if args.json:
        print(json.dumps({"period_s": args.period_s, "periods": args.periods, "predictors": out}))
        return 0
    print(f"demo fleet (3 UAV-BSs, 60 UEs), T = {args.period_s:g} s, {args.periods} periods, {args.seeds} crowds each")
    print(f"{'predictor':<12}{'predictive':>11}{'reactive':>10}{'difference':>18}{'wins/losses':>13}")
    for pred, r in out.items():
        print(
            f"{pred:<12}{r['predictive']:>10.1%}{r['reactive']:>10.1%}{r['diff'] * 100:>+11.2f} ± {r['diff_se'] * 100:.2f} pt"
            f"{r['wins']:>7}/{r['losses']}"
        )
    return 0
