"""Real PX4 in the loop: PX4 SITL (SIH physics) from ../shared/px4-sitl, started by the project's launcher.

The tarball is unpacked once per session into a temporary directory; each test module starts the instances it
needs with ``sitl/launch/px4_sih.sh`` and stops exactly those (the PIDs the launcher recorded) when it is done.
What a test asserts about a vehicle is read on PX4's own GCS link by :class:`px4_observer.Observer`.

Skipped, saying so, only where ``../shared/px4-sitl`` (or ``$GCS_SHARED_DIR/px4-sitl``) is absent; CI has it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tarfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, os.path.dirname(__file__))

from px4_observer import Observer  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
LAUNCHER = ROOT / "sitl" / "launch" / "px4_sih.sh"
HOME = "39.9845,116.3160,50"  # the fleet files' first home; the launcher spreads the others 5 m east


def shared_px4() -> Path | None:
    base = Path(os.environ.get("GCS_SHARED_DIR", ROOT.parent / "shared"))
    tarball = base / "px4-sitl" / "px4-sitl-sih.tar.xz"
    return tarball if tarball.is_file() else None


@pytest.fixture(scope="session")
def px4_build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tarball = shared_px4()
    if tarball is None:
        pytest.skip("PX4 SITL not found: ../shared/px4-sitl/px4-sitl-sih.tar.xz (or set GCS_SHARED_DIR)")
    root = tmp_path_factory.mktemp("px4")
    with tarfile.open(tarball) as tar:
        tar.extractall(root, filter="data")
    return root


class Px4Sitl:
    """PX4 instances started by the project's launcher in one run directory; every signal goes to their PIDs."""

    def __init__(self, build: Path, run_dir: Path) -> None:
        self.build, self.run_dir = build, run_dir
        self.env = {**os.environ, "GCS_SITL_RUN_DIR": str(run_dir), "GCS_PYTHON": sys.executable}

    def launch(self, count: int, first: int = 0) -> None:
        args = ["bash", str(LAUNCHER), "--px4", str(self.build), "--count", str(count), "--first", str(first)]
        done = subprocess.run([*args, "--home", HOME], env=self.env, capture_output=True, text=True)
        if done.returncode != 0:
            pytest.fail(f"the launcher failed ({done.returncode}): {done.stderr.strip()}")

    def pids(self) -> dict[int, int]:
        """Instance -> PID of its latest start, as the launcher recorded them."""
        path = self.run_dir / "pids"
        rows = [line.split() for line in path.read_text().splitlines()] if path.exists() else []
        return {int(i): int(p) for i, p in rows}

    def signal(self, instance: int, sig: signal.Signals) -> None:
        os.kill(self.pids()[instance], sig)

    def alive(self, instance: int) -> bool:
        try:
            os.kill(self.pids()[instance], 0)
        except (ProcessLookupError, KeyError):
            return False
        return True

    def stop(self) -> None:
        pids = self.pids()
        for pid in pids.values():  # a stopped (SIGSTOP) instance would not see the launcher's SIGTERM
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        subprocess.run(["bash", str(LAUNCHER), "--stop"], env=self.env, check=False, capture_output=True)
        deadline = time.monotonic() + 10.0
        for pid in pids.values():
            while time.monotonic() < deadline:
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    break
                time.sleep(0.1)
            else:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            try:
                os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                pass


#: PX4 parameters that shorten the tests' flights without changing what is tested (PX4 defaults in brackets):
#: cruise 12 m/s [5], climb 3 m/s [1.5], descend and land at 2.5 m/s [1.5, 0.7] with the slow-landing steps
#: near the ground [10 m, 5 m], and return at the test altitude [60 m, loiter at 30 m]
QUICK: dict[str, float] = {
    "MPC_XY_CRUISE": 12.0,
    "MPC_TKO_SPEED": 3.0,
    "MPC_Z_VEL_MAX_DN": 3.0,
    "MPC_LAND_SPEED": 2.5,
    "MPC_LAND_ALT1": 4.0,
    "MPC_LAND_ALT2": 2.0,
    "RTL_RETURN_ALT": 15.0,
    "RTL_DESCEND_ALT": 10.0,
}


def set_params(observer: Observer, ids: list[int], params: dict[str, float]) -> None:
    """Each parameter set on PX4 by the observer, and its echo checked."""
    for s in ids:
        for name, value in params.items():
            got = observer.set_param(s, name, value)
            assert got is not None and abs(got - value) < 1e-4, (s, name, value, got)


def fresh_px4(
    build: Path,
    tmp: Path,
    count: int,
    observer: Observer,
    ready_s: float = 60.0,
    params: dict[str, float] | None = None,
) -> Px4Sitl:
    """``count`` instances booted and holding a 3D GPS fix at home, each seen on the GCS link (``params`` set)."""
    sitl = Px4Sitl(build, tmp)
    ids = list(range(1, count + 1))
    observer.forget(ids)
    sitl.launch(count)

    def ready() -> bool:
        return all(observer.get(s).gps_fix >= 3 and observer.get(s).heartbeats >= 2 for s in ids)

    if not observer.wait(ready, ready_s):
        sitl.stop()
        logs = {i: (tmp / f"instance_{i}" / "out.log").read_text()[-400:] for i in range(count)}
        pytest.fail(f"PX4 instances not ready within {ready_s:g} s: {logs}")
    # "Ready for takeoff" follows the first fix by a few seconds (heading estimate, EKF checks)
    observer.wait(lambda: all(any("Ready for takeoff" in t for t in observer.get(s).texts) for s in ids), 20.0)
    if params:
        set_params(observer, ids, params)
    return sitl


def fleet_file(tmp: Path, base: str, name: str | None = None, **changes: object) -> Path:
    """A copy of ``fleet_configs/BASE`` (as ``tmp/NAME``) with top-level sections updated (dicts merged one level)."""
    import yaml

    spec = yaml.safe_load((ROOT / "fleet_configs" / base).read_text())
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(spec.get(key), dict):
            spec[key] = {**spec[key], **value}
        else:
            spec[key] = value
    path = tmp / (name or base)
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def gcs(*args: str, timeout_s: float = 120.0, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run the ``gcs`` command line of this environment, as a user would."""
    cmd = [sys.executable, "-m", "gcs.cli", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=ROOT)
    if check and done.returncode != 0:
        pytest.fail(f"gcs {' '.join(args)} exited {done.returncode}:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
    return done


@pytest.fixture(scope="session")
def observer() -> Iterator[Observer]:
    obs = Observer()
    try:
        yield obs
    finally:
        obs.close()
