"""N times in a row on real PX4 SIH: ``gcs ops fence``, ``gcs ops preflight``, ``gcs fly`` (1 period), then landed.

    python tests/px4/repeat.py 12 px4-sitl-12.yaml 5     # the 12-instance fleet, 5 rounds (about 7 min)
    python tests/px4/repeat.py 3 px4-sitl-3.yaml 5

Prints one line per round (vehicles that passed fence and preflight, with the failing checks; the flight's
repositions accepted and exit actions acknowledged; landed, or what PX4 showed) and a JSON summary at the
end. Needs ../shared/px4-sitl (or GCS_SHARED_DIR) and PX4's ports (UDP 14540-14550) free.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import QUICK, ROOT, fleet_file, fresh_px4, shared_px4  # noqa: E402
from px4_observer import Observer  # noqa: E402


def gcs(*args: str, timeout_s: float = 300.0) -> tuple[subprocess.CompletedProcess[str], float]:
    t0 = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout_s
    )
    return done, round(time.monotonic() - t0, 1)


def one_round(fleet: Path, log: Path, n: int) -> dict[str, Any]:
    out, fence_s = gcs("ops", "fence", "--fleet", str(fleet), "--yes", "--json")
    fence_ok = sum(v["ok"] for v in json.loads(out.stdout)["vehicles"])
    out, pre_s = gcs("ops", "preflight", "--fleet", str(fleet), "--json")
    rows = json.loads(out.stdout)["vehicles"]
    failing = {
        v["id"]: [(c["name"], c["detail"]) for c in v["checks"] if c["ok"] is False] for v in rows if not v["ok"]
    }
    out, fly_s = gcs("fly", "--fleet", str(fleet), "--periods", "1", "--speedup", "4", "--log", str(log))
    recs = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    cmds = [r for r in recs if r["type"] == "command" and r["cmd"] == "reposition"]
    exit_rec = next((r for r in recs if r["type"] == "exit"), {})
    return {
        "fence": f"{fence_ok}/{n} ({fence_s} s)",
        "preflight": f"{sum(v['ok'] for v in rows)}/{n} ({pre_s} s)",
        "preflight_failing": failing,
        "fly_rc": out.returncode,
        "repositions": f"{sum(r['result'] == 'ACCEPTED' for r in cmds)}/{len(cmds)} accepted",
        "exit": f"{sum(v.get('result') == 'ACCEPTED' for v in exit_rec.get('results', {}).values())}/{n} acknowledged",
        "fly_s": fly_s,
    }


def main(n: int, base: str, rounds: int) -> int:
    tarball = shared_px4()
    if tarball is None:
        print("error: PX4 SITL not found: ../shared/px4-sitl/px4-sitl-sih.tar.xz (or set GCS_SHARED_DIR)")
        return 2
    tmp = Path(tempfile.mkdtemp())
    build = tmp / "px4"
    build.mkdir()
    with tarfile.open(tarball) as tar:
        tar.extractall(build, filter="data")
    observer = Observer()
    ids = list(range(1, n + 1))
    sitl = fresh_px4(build, tmp / "run", n, observer, ready_s=120.0, params=QUICK)
    fleet = fleet_file(tmp, base, altitude_m=15.0, period_s=60.0, timeouts={"arrival_s": 60.0})
    results = []
    try:
        for i in range(rounds):
            res = one_round(fleet, tmp / f"fly{i}.jsonl", n)
            landed = observer.wait(lambda: not any(observer.get(s).armed for s in ids), 120)
            res["landed"] = True if landed else observer.snapshot(ids)
            results.append(res)
            print(i, json.dumps(res), flush=True)
    finally:
        sitl.stop()
        observer.close()
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]), sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 5))
