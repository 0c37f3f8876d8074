"""``gcs ops``: field-trial commands -- preflight, status, takeoff, hold, rtl, land, fence.

Made for a tired crew: one table, PASS/FAIL in words, the reason on the next
line, non-zero exit when anything is wrong, and nothing that moves a vehicle
without a typed confirmation (or ``--yes``). Exit codes: 0 all good, 1 some
vehicle failed a check or did not acknowledge, 2 bad input (nothing sent).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
from typing import Any

from gcs.config import load_fleet
from gcs.errors import InputError

COMMON = """
common options: --fleet F (required), --only ID,ID (default: every vehicle),
--json (machine-readable), --yes (no confirmation prompt),
--connect-timeout S (default: the fleet file's timeouts.connect_s).
exit codes: 0 all vehicles ok, 1 some vehicle failed or did not acknowledge,
2 bad input (fleet file, --only, no confirmation): nothing was sent.
"""

HELP = {
    "preflight": (
        "check every vehicle: connection, system id, autopilot, health, GPS, home, battery, fence on board, armable",
        "  gcs ops preflight --fleet fleet_configs/sim-3.yaml\n"
        "  gcs ops preflight --fleet fleet_configs/px4-sitl-3.yaml --only uav2 --json\n"
        "Prints one row per vehicle (PASS/FAIL per check) and the reason of every FAIL;\n"
        "exits 1 if any vehicle fails. Read-only: nothing is sent except requests.",
    ),
    "status": (
        "one line per vehicle: mode, armed, position, altitude, battery, link age (refreshes until Ctrl-C)",
        "  gcs ops status --fleet fleet_configs/sim-3.yaml\n"
        "  gcs ops status --fleet fleet_configs/sim-3.yaml --json      # once, for scripts\n"
        "Refreshes every --interval seconds until Ctrl-C; with --json prints once and exits\n"
        "(1 if a vehicle could not be reached).",
    ),
    "takeoff": (
        "preflight, arm and take off the chosen vehicles to the fleet altitude (asks first)",
        "  gcs ops takeoff --fleet fleet_configs/sim-3.yaml\n"
        "  gcs ops takeoff --fleet fleet_configs/sim-3.yaml --only uav1 --yes\n"
        "A vehicle that fails preflight is not armed (its row says PREFLIGHT_FAIL and why).",
    ),
    "hold": (
        "hold position now (PX4 AUTO.LOITER, ArduCopter GUIDED at the current position); no prompt",
        "  gcs ops hold --fleet fleet_configs/sim-3.yaml\n"
        "  gcs ops hold --fleet fleet_configs/sim-3.yaml --only uav3\n"
        "Hold is the brake: it never starts a movement, so it does not ask for confirmation.",
    ),
    "rtl": (
        "return to launch (asks first)",
        "  gcs ops rtl --fleet fleet_configs/sim-3.yaml\n"
        "  gcs ops rtl --fleet fleet_configs/sim-3.yaml --only uav1,uav2 --yes",
    ),
    "land": (
        "land where the vehicle is (asks first)",
        "  gcs ops land --fleet fleet_configs/sim-3.yaml --only uav2\n"
        "  gcs ops land --fleet fleet_configs/sim-3.yaml --yes --json",
    ),
    "fence": (
        "upload the fleet file's geofence, read it back and compare (asks first)",
        "  gcs ops fence --fleet fleet_configs/sim-3.yaml --yes\n"
        "Each row says SUCCESS only if the polygons read back equal the fleet file's.",
    ),
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ops",
        help="field-trial commands: preflight, status, takeoff, hold, rtl, land, fence",
        description="Field-trial operations on a fleet, all vehicles at once, every call time-bounded.",
        epilog="examples:\n"
        + "\n".join(f"  gcs ops {k} --fleet fleet_configs/sim-3.yaml" for k in HELP)
        + "\n"
        + COMMON,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ops = p.add_subparsers(dest="op", metavar="OP", required=True)
    for name, (short, examples) in HELP.items():
        q = ops.add_parser(
            name,
            help=short,
            description=short[0].upper() + short[1:] + ".",
            epilog="examples:\n" + examples + "\n" + COMMON,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        q.add_argument("--fleet", required=True, help="fleet YAML file")
        q.add_argument("--only", default=None, metavar="ID,ID", help="act on these vehicle ids only (default: all)")
        q.add_argument("--yes", action="store_true", help="do not ask for confirmation")
        q.add_argument("--json", action="store_true", help="JSON on stdout instead of a table")
        q.add_argument("--connect-timeout", type=float, default=None, metavar="S", help="per-vehicle connect limit, s")
        q.add_argument(
            "--wait",
            type=float,
            default=8.0,
            metavar="S",
            help="how long to wait for telemetry before judging, s (default 8)",
        )
        if name == "status":
            q.add_argument("--interval", type=float, default=1.0, metavar="S", help="refresh period, s (default 1)")
        q.set_defaults(func=main, op=name)


# ---------------------------------------------------------------------------- output
def preflight_table(fleet_name: str, reports: list[Any]) -> str:
    from gcs.ops import CHECKS

    w = max(8, *(len(r.id) for r in reports))
    cols = [max(len(c), 4) for c in CHECKS]
    head = f"{'vehicle':<{w}}  " + "  ".join(f"{c:<{n}}" for c, n in zip(CHECKS, cols)) + "  RESULT"
    lines = [f"preflight  fleet {fleet_name}  ({len(reports)} vehicle{'s' if len(reports) != 1 else ''})", head]
    for r in reports:
        marks = {c.name: c.mark for c in r.checks}
        lines.append(
            f"{r.id:<{w}}  "
            + "  ".join(f"{marks.get(c, '-'):<{n}}" for c, n in zip(CHECKS, cols))
            + f"  {'PASS' if r.ok else 'FAIL'}"
        )
    fails = [(r.id, c) for r in reports for c in r.checks if c.ok is False]
    if fails:
        lines.append("why:")
        lines += [f"  {vid} {c.name}: {c.detail}" for vid, c in fails]
    n_ok = sum(r.ok for r in reports)
    lines.append(
        f"{n_ok}/{len(reports)} vehicle(s) ready" + ("" if n_ok == len(reports) else "  -- DO NOT FLY the failed ones")
    )
    return "\n".join(lines)


def action_table(action: str, rows: list[Any]) -> str:
    w = max(8, *(len(r.id) for r in rows))
    lines = [
        f"{action}: {len(rows)} vehicle(s)",
        f"{'vehicle':<{w}}  {'ack':<4}  {'result':<26} {'latency s':>9}  {'mode now':<16} detail",
    ]
    for r in rows:
        lines.append(
            f"{r.id:<{w}}  {'OK' if r.ok else 'FAIL':<4}  {r.result:<26} {r.latency_s:>9.2f}  {r.mode_after or '-':<16} {r.detail}"
        )
    n_ok = sum(r.ok for r in rows)
    lines.append(f"{n_ok}/{len(rows)} acknowledged")
    return "\n".join(lines)


def _f(x: Any, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


#: Above this many vehicles ``gcs ops status`` prints a summary line and only the vehicles that need a look.
MAX_STATUS_ROWS = 20


def needs_a_look(r: dict[str, Any]) -> bool:
    """Not connected, link lost, failsafe text, or battery unknown: what a crew must see at once."""
    return not r["connected"] or not r["link_ok"] or r["battery_pct"] is None or bool(r.get("last_text"))


def status_summary(rows: list[dict[str, Any]]) -> str:
    up = [r for r in rows if r["connected"]]
    modes: dict[str, int] = {}
    for r in up:
        modes[r["mode"]] = modes.get(r["mode"], 0) + 1
    bat = [r["battery_pct"] for r in up if r["battery_pct"] is not None]
    return (
        f"{len(rows)} vehicles: {len(up)} connected, {sum(r['link_ok'] for r in up)} link ok, "
        f"{sum(bool(r['armed']) for r in up)} armed, {sum(r['in_air'] for r in up)} in air; "
        + ", ".join(f"{m} {n}" for m, n in sorted(modes.items()))
        + (f"; battery min {min(bat):.0f}%" if bat else "")
    )


def status_lines(rows: list[dict[str, Any]]) -> list[str]:
    if len(rows) > MAX_STATUS_ROWS:
        odd = [r for r in rows if needs_a_look(r)]
        head = [status_summary(rows), f"{len(odd)} need a look (all vehicles: --json)"]
        return head + (_status_table(odd) if odd else [])
    return _status_table(rows)


def _status_table(rows: list[dict[str, Any]]) -> list[str]:
    w = max(8, *(len(r["id"]) for r in rows))
    out = [
        f"{'vehicle':<{w}}  {'mode':<14} {'armed':<5} {'air':<4} {'lat':>11} {'lon':>12} {'alt m':>6} {'batt %':>6} {'link s':>6}  note"
    ]
    for r in rows:
        if not r["connected"]:
            out.append(
                f"{r['id']:<{w}}  {'NO LINK':<14} {'':<5} {'':<4} {'':>11} {'':>12} {'':>6} {'':>6} {'':>6}  {r['error']}"
            )
            continue
        age = r["link_age_s"]
        note = "" if r["link_ok"] else "LINK LOST"
        if r.get("last_text"):
            note = (note + "  " if note else "") + r["last_text"]
        out.append(
            f"{r['id']:<{w}}  {r['mode']:<14} {_armed_text(r['armed']):<5} {'yes' if r['in_air'] else 'no':<4} "
            f"{_f(r['lat'], '.6f'):>11} {_f(r['lon'], '.6f'):>12} {_f(r['rel_alt_m'], '.1f'):>6} {_f(r['battery_pct'], '.0f'):>6} "
            f"{_f(age, '.1f'):>6}  {note}"
        )
    return out


def confirm(action: str, ids: list[str], fleet: Any, assume_yes: bool) -> None:
    """Ask on the terminal; without a terminal and without --yes, refuse (InputError, exit 2)."""
    if assume_yes:
        return
    what = {
        "takeoff": f"ARM and TAKE OFF to {fleet.altitude_m:g} m above home",
        "rtl": "RETURN TO LAUNCH",
        "land": "LAND where they are",
        "fence": "REPLACE the geofence on board with the fleet file's",
    }[action]
    if not (sys.stdin.isatty() and sys.stderr.isatty()):
        raise InputError(
            f"ops {action}: refusing to act without confirmation (no terminal to ask on); "
            f"add --yes to {action} {', '.join(ids)}"
        )
    print(f"{what}: {', '.join(ids)}  (fleet {fleet.name})", file=sys.stderr)
    try:
        answer = input(f"type 'yes' to {action} {len(ids)} vehicle(s): ")
    except EOFError:
        answer = ""
    if answer.strip().lower() not in ("yes", "y"):
        raise InputError(f"ops {action}: not confirmed; nothing sent")


# ---------------------------------------------------------------------------- main
def main(args: argparse.Namespace) -> int:
    from gcs.ops import CONFIRM, select

    fleet = load_fleet(args.fleet)
    vehicles = select(fleet, args.only)
    if args.connect_timeout is not None and not args.connect_timeout > 0:
        raise InputError(f"--connect-timeout: must be positive, got {args.connect_timeout}")
    if not args.wait >= 0:
        raise InputError(f"--wait: must be >= 0, got {args.wait}")
    if args.op == "status" and not args.interval > 0:
        raise InputError(f"--interval: must be positive, got {args.interval}")
    if args.op in CONFIRM:
        confirm(args.op, [v.id for v in vehicles], fleet, args.yes)
    from gcs.fly.vehicle import quiet_mavsdk

    quiet_mavsdk()
    return asyncio.run(_run(args, fleet, vehicles))


async def _run(args: argparse.Namespace, fleet: Any, vehicles: list[Any]) -> int:
    from gcs import ops

    session = await ops.open_session(fleet, vehicles, args.connect_timeout)
    try:
        if args.op == "preflight":
            reports = await ops.preflight(session, args.wait)
            ok = all(r.ok for r in reports)
            if args.json:
                print(json.dumps({"fleet": fleet.name, "ok": ok, "vehicles": [r.to_dict() for r in reports]}))
            else:
                print(preflight_table(fleet.name, reports))
            return 0 if ok else 1
        if args.op == "status":
            return await _status(session, args)
        rows = await ops.act(session, args.op, args.wait)
        ok = all(r.ok for r in rows)
        if args.json:
            print(
                json.dumps({"fleet": fleet.name, "action": args.op, "ok": ok, "vehicles": [r.to_dict() for r in rows]})
            )
        else:
            print(action_table(args.op, rows))
        return 0 if ok else 1
    finally:
        await session.close()


def _armed_text(armed: bool | None) -> str:
    return "?" if armed is None else "yes" if armed else "no"


async def _status(session: Any, args: argparse.Namespace) -> int:
    from gcs import ops

    links = session.connected()
    await asyncio.gather(
        *(
            l.wait_for(
                lambda t: t.position_at > 0 and t.battery_at > 0 and t.flight_mode != "UNKNOWN" and t.armed_known(),
                min(args.wait, 5.0),
            )
            for l in links
        )
    )
    if args.json:
        rows = ops.status_rows(session)
        print(json.dumps({"fleet": session.fleet.name, "vehicles": rows}))
        return 0 if all(r["connected"] for r in rows) else 1
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError, ValueError):
            pass
    tty = sys.stdout.isatty()
    printed = 0
    try:
        while not stop.is_set():
            lines = status_lines(ops.status_rows(session))
            if tty and printed:
                sys.stdout.write(f"\x1b[{printed}F\x1b[J")  # back to the first line of the last block
            print("\n".join(lines), flush=True)
            if not tty:
                print(flush=True)
            printed = len(lines)
            try:
                await asyncio.wait_for(stop.wait(), args.interval)
            except TimeoutError:
                pass
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.remove_signal_handler(sig)
            except (NotImplementedError, RuntimeError, ValueError):
                pass
    return 0
