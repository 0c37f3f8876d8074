"""A service that runs for days: what one period leaves behind must not pile up.

Counted from outside the controller: the asyncio Task objects still alive (``gc``), not its own bookkeeping.
"""

from __future__ import annotations

import asyncio
import gc
import math
from pathlib import Path

from gcs.config import load_fleet
from gcs.feed import open_feed
from gcs.fly.controller import Controller, RunOptions, run
from gcs.fly.executor import DryFleet
from gcs.fly.log import FlightLog, read_log

FLEET = Path(__file__).resolve().parents[2] / "fleet_configs" / "sim-3.yaml"
PERIODS = 25


def live_tasks() -> int:
    gc.collect()
    return sum(isinstance(o, asyncio.Task) for o in gc.get_objects())


class Counting(DryFleet):
    """The dry-run fleet, counting live tasks at every arrival watch; the watch of period 3 fails."""

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self.counts: list[int] = []

    async def watch_arrival(self, period, moves, feed_t):  # type: ignore[no-untyped-def]
        await super().watch_arrival(period, moves, feed_t)
        self.counts.append(live_tasks())
        if period == 3:
            raise RuntimeError("the watch broke")


def test_many_periods_leave_a_flat_task_count_and_a_failed_watch_is_logged(tmp_path: Path) -> None:
    fleet = load_fleet(FLEET).model_copy(update={"period_s": 30.0})
    log_path = tmp_path / "long.jsonl"
    log = FlightLog(log_path)
    feed = open_feed(fleet, (PERIODS + 2) * fleet.period_s, speedup=math.inf)
    ex = Counting(fleet, log)
    ctl = Controller(fleet, feed, ex, log, RunOptions(periods=PERIODS, predictor="last", handle_signals=False))
    run(ctl)
    assert len(ex.counts) >= PERIODS
    early, late = ex.counts[2:10], ex.counts[-8:]
    assert max(late) <= max(early), ex.counts  # one finished watch per period would add 15 tasks by the end
    safety = [
        r for r in read_log(log_path).records if r["type"] == "safety" and r.get("kind") == "arrival_watch_failed"
    ]
    assert len(safety) == 1 and "the watch broke" in safety[0]["detail"]
