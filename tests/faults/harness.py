"""Shared by the ops and fault tests: a loopback fleet file and the built-in SITL running in a background thread.

The SITL runs in its own thread and event loop so that the code under test can
own the main thread exactly as it does from the command line (``gcs ops ...``
calls ``asyncio.run``; ``gcs fly`` runs as a subprocess). Everything binds to
127.0.0.1 and uses ports the OS reports free right now.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from gcs.config import Fleet, parse_fleet
from gcs.fly.demo import demo_fleet_dict, free_udp_ports


def loopback_fleet_dict(n: int = 3, **kw: Any) -> dict[str, Any]:
    """The controller's demo fleet, but every ground-side socket on 127.0.0.1 and short timeouts."""
    d = demo_fleet_dict(free_udp_ports(n), **kw)
    d["timeouts"].update({"connect_s": 8.0, "command_s": 2.0})
    return d


def write_fleet(tmp_path: Path, d: dict[str, Any], name: str = "fleet.yaml") -> tuple[Path, Fleet]:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
    return path, parse_fleet(d, str(path))


class SimThread:
    """The built-in SITL for a fleet, in a daemon thread with its own event loop (``with SimThread(fleet) as sim``)."""

    def __init__(
        self, fleet: Fleet, sim_params: list[dict] | None = None, time_scale: float = 1.0, only: list[str] | None = None
    ) -> None:
        from sitl.runner import specs_from_fleet

        specs = specs_from_fleet(fleet)
        ids = [v.id for v in fleet.vehicles]
        for spec, extra in zip(specs, sim_params or []):
            spec.params.update(extra or {})
        if only is not None:  # simulate only these vehicles: the others never answer
            specs = [s for s, vid in zip(specs, ids) if vid in only]
        self.specs, self.time_scale = specs, time_scale
        self.sim: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._main, name="sitl", daemon=True)
        self.error: BaseException | None = None

    def _main(self) -> None:
        from sitl.runner import SimFleet

        async def run() -> None:
            self._loop = asyncio.get_running_loop()
            self._stop = asyncio.Event()
            async with SimFleet.start(vehicles=self.specs, time_scale=self.time_scale) as sim:
                self.sim = sim
                self._ready.set()
                await self._stop.wait()

        try:
            asyncio.run(run())
        except BaseException as err:  # surfaced by __enter__/__exit__
            self.error = err
            self._ready.set()

    def __enter__(self) -> SimThread:
        self._thread.start()
        if not self._ready.wait(10.0) or self.error is not None:
            raise RuntimeError(f"SITL did not start: {self.error!r}")
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10.0)

    def do(self, fn: Callable[[Any], Any]) -> Any:
        """Run ``fn(sim)`` on the simulator's own loop (thread-safe) and return its result."""
        assert self._loop is not None
        fut = asyncio.run_coroutine_threadsafe(_call(fn, self.sim), self._loop)
        return fut.result(10.0)

    def vehicle(self, system_id: int) -> Any:
        return self.sim.vehicle(system_id)


async def _call(fn: Callable[[Any], Any], sim: Any) -> Any:
    return fn(sim)
