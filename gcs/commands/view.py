"""``gcs view``: the operator view of a flight log (finished, or cut short by a crash), with a timeline to scrub."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import sys
from pathlib import Path

EPILOG = """examples:
  gcs view flight.jsonl                      # then open http://127.0.0.1:8787/
  gcs view demo-flight.jsonl --ui 127.0.0.1:9000
  gcs view flight.jsonl --ui 0.0.0.0:8787 --ui-token auto --ui-cert gcs.crt --ui-key gcs.key
                                             # on the network: a token and TLS

Serves the same page `gcs fly --ui` shows live, from the records of LOG. A log
whose run was killed (no 'end' record, a torn last line) loads up to its last
complete record. Read-only; Ctrl-C stops the server.
"""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from gcs.ui.server import add_arguments

    p = sub.add_parser(
        "view",
        help="serve the operator view (map, fleet, coverage, events) of a flight log in the browser",
        description="Replay a flight log in the browser: the live operator view with a timeline to scrub.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", help="flight log (JSON lines) written by gcs fly / gcs demo")
    add_arguments(p, live=False)
    p.add_argument("--json", action="store_true", help="print one JSON line (url, records, complete) on stdout")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from gcs.errors import InputError
    from gcs.fly.log import read_log
    from gcs.ui.hub import Hub
    from gcs.ui.records import Frame
    from gcs.ui.server import options_of, serve

    opts = options_of(args)
    contents = read_log(args.log)
    start = contents.first("start")
    if start is None:
        raise InputError(f"{args.log}: no 'start' record: not a gcs flight log")
    try:
        Frame.of_start(start)
    except InputError as err:
        raise InputError(f"{args.log}: {err}") from None
    state = "complete" if contents.complete else "INCOMPLETE (no 'end' record: the run was killed?)"

    async def go() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
        hub = Hub(report_path=args.log)
        for rec in contents.records:
            hub.publish(rec)
        async with serve(hub, opts, mode="replay", title=Path(args.log).name, announce=not args.json) as url:
            if args.json:
                print(
                    json.dumps(
                        {
                            "url": url,
                            "records": len(contents.records),
                            "complete": contents.complete,
                            "bad_lines": contents.bad_lines,
                        }
                    ),
                    flush=True,
                )
            else:
                bad = f", {contents.bad_lines} unreadable line(s) skipped" if contents.bad_lines else ""
                print(
                    f"{args.log}: {len(contents.records)} records, {state}{bad}; Ctrl-C to stop",
                    file=sys.stderr,
                    flush=True,
                )
            await stop.wait()

    asyncio.run(go())
    return 0
