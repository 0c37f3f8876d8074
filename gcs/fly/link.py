"""One MAVLink connection, shared by every vehicle on it: one ``Mavsdk``, one connection, one thread pool.

Why per connection URL and not per vehicle (MAVSDK 4.1.0):

* A field fleet talks through one radio, mesh or mavlink-router endpoint, and PX4
  SITL instances 10 and up all send to UDP 14549: many system ids on one port.
  Only one socket can listen there, so the vehicles on it *must* share one
  ``Mavsdk`` and one connection, and each picks its own ``System`` by system id.
* libmavsdk has a fixed table of MAVLink channels (``MAX_CHANNELS = 32``), one
  per connection; one ``Mavsdk`` per vehicle ran out at about 50 vehicles.
* Isolation is per link: each link has its own ``Mavsdk`` (own receive and
  callback threads) and its own thread pool, so a wedged or silent link takes
  out exactly the vehicles on it.

A listening UDP URL (``udpin://``) does not use MAVSDK's own UDP connection:
:class:`~gcs.fly.router.UdpRouter` holds the socket and routes by target system
(MAVSDK 4.1.0 sends every message to every vehicle on the port, and its
per-system broadcast pings grow with the square of the fleet).

Discovery never takes "the first autopilot": :meth:`MavLink.system` waits for
the autopilot with *the* system id the fleet file names, and says which ids it
heard instead when it is not there. Nor does it take the first message: real PX4
streams telemetry from its autopilot component before and between heartbeats, so
MAVSDK's ``has_autopilot()`` turns true before it has read a HEARTBEAT, while
``autopilot_type()`` still says GENERIC. A system counts as found once its
autopilot type is known (or, when the fleet file names no autopilot, has stayed generic for
:data:`HEARTBEAT_GRACE_S`).
"""

from __future__ import annotations

import asyncio
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from ..config import parse_connection
from .router import UdpRouter

#: How often a vehicle waiting for its system id looks again (only while connecting).
DISCOVERY_POLL_S = 0.1
#: An autopilot sends a HEARTBEAT at least once a second (MAVLink's microservice rule); one whose type MAVSDK
#: still reads as GENERIC this long after its first message really is a generic autopilot.
HEARTBEAT_GRACE_S = 3.0
#: MAVSDK runs every callback of a link (command ACKs, heartbeats, status texts) on one thread, and each
#: needs the GIL. With Python's default 5 ms switch interval a busy event loop lets through ~200 callbacks/s
#: and libmavsdk drops the rest ("a subscriber is not keeping up"); the interval is lowered to this.
GIL_SWITCH_INTERVAL_S = 0.0005
#: MAVSDK's own timeout for one request/answer of its transfers (mission items, parameters): 0.5 s by default,
#: retried a few times. Real PX4 on a loaded 2-core machine (12 instances) answers later than that often enough
#: that whole fence transfers failed; the C++ core's ``Mavsdk::set_timeout_s`` is set to this instead.
MAVSDK_TIMEOUT_S = 1.0
#: Mission-protocol transfers (fence upload / download) in flight at once on one link. Each is a
#: request/answer chain; 250 at once on one radio or port time out together, a few at a time finish.
TRANSFERS_PER_LINK = 8


class WedgedError(RuntimeError):
    """No free worker thread: earlier MAVSDK calls on this link never returned."""


class LinkError(Exception):
    """The connection could not be opened, or a system id was not heard on it."""


class MavLink:
    """One connection URL: its ``Mavsdk``, the systems heard on it, and its worker threads.

    Vehicles :meth:`attach` at construction and :meth:`release` when they close;
    the last one out destroys the instance (systems before their ``Mavsdk``, the
    only order libmavsdk survives).
    """

    def __init__(self, url: str, threads: int = 3) -> None:
        self.url = url
        self.threads = threads
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix=f"mavsdk-{_short(url)}")
        self._busy = 0
        self._stale = 0  # callback-style calls that outlived their timeout and never called back
        self._lock = threading.Lock()
        self._open_lock = asyncio.Lock()
        self._mavsdk: Any = None
        self.router: UdpRouter | None = None  # udpin:// links: the service's own socket (gcs.fly.router)
        self._systems: dict[int, Any] = {}
        self._first_heard: dict[int, float] = {}  # system id -> when MAVSDK first had its autopilot component
        self._users = 0
        self._closed = False
        self.transfers = asyncio.Semaphore(TRANSFERS_PER_LINK)  # bounds fence transfers on this link

    # ------------------------------------------------------------------ lifetime
    def attach(self) -> None:
        self._users += 1

    @property
    def shared(self) -> bool:
        """More than one vehicle uses this link (a radio, a router endpoint, one UDP port for many)."""
        return self._users > 1

    async def open(self, timeout_s: float) -> None:
        """Create the ``Mavsdk`` and add the connection, once for every vehicle on this link."""
        async with self._open_lock:
            if self._mavsdk is not None:
                return
            if self._closed:
                raise LinkError(f"{self.url}: link closed")
            from mavsdk import Configuration, Mavsdk
            from mavsdk.component_type import ComponentType

            if sys.getswitchinterval() > GIL_SWITCH_INTERVAL_S:
                sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)

            scheme, host, port = parse_connection(self.url)
            routed = scheme == "udpin"
            mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            set_mavsdk_timeout(mav, MAVSDK_TIMEOUT_S)
            try:
                if routed:  # the port first: a port in use fails here, before MAVSDK has a connection
                    self.router = UdpRouter(mav, str(host), int(port))
                await self.blocking(
                    mav.add_any_connection_with_handle, "raw://" if routed else self.url, timeout_s=timeout_s
                )
                if self.router is not None:
                    self.router.start()
            except TimeoutError:
                self._drop_router()
                raise LinkError(f"opening {self.url} timed out") from None  # MAVSDK is left alone: it is stuck
            except (ConnectionError, OSError) as err:
                self._drop_router()
                mav.destroy()
                raise LinkError(f"cannot open {self.url}: {err}") from None
            self._mavsdk = mav

    def _drop_router(self) -> None:
        if self.router is not None:
            self.router.close()
            self.router = None

    def sources(self, system_id: int) -> list[str] | None:
        """Addresses ``system_id`` was heard from on this link, in order (None: MAVSDK holds the socket)."""
        return None if self.router is None else self.router.sources.get(system_id, [])

    def heard(self) -> list[int]:
        """System ids of the autopilots heard on this link so far."""
        self._discover()
        return sorted(sid for sid, s in self._systems.items() if s.has_autopilot())

    def _discover(self) -> None:
        mav = self._mavsdk
        if mav is None or mav.system_count() == len(self._systems):
            return
        for system in mav.get_systems():  # a fresh wrapper per call: keep one per system id
            sid = int(system.get_system_id())
            if sid in self._systems:
                system.destroy()
            else:
                self._systems[sid] = system

    async def system(self, system_id: int, timeout_s: float, autopilot: str | None = None) -> Any:
        """The MAVSDK ``System`` of the autopilot with ``system_id`` on this link (waits up to ``timeout_s``).

        ``autopilot`` (MAVSDK's name, e.g. ``"px4"``): the one the fleet file expects; until the deadline a
        system still typed generic is not taken for it (on a loaded machine or a lossy port the first
        HEARTBEAT can take longer than the grace). None: any autopilot, generic after the grace.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            self._discover()
            system = self._systems.get(system_id)
            if system is not None and self._identified(system_id, system, autopilot):
                return system
            if time.monotonic() >= deadline:
                if system is not None and system.has_autopilot():
                    return system  # heard, type still generic: the caller names the mismatch
                others = [s for s in self.heard() if s != system_id]
                if not others:
                    raise LinkError(f"no autopilot heard on {self.url} within {timeout_s:g} s")
                if len(others) == 1:
                    raise LinkError(f"autopilot on {self.url} has system id {others[0]}, fleet file says {system_id}")
                raise LinkError(
                    f"no autopilot with system id {system_id} on {self.url} within {timeout_s:g} s "
                    f"(heard system ids {', '.join(map(str, others))})"
                )
            await asyncio.sleep(DISCOVERY_POLL_S)

    def _identified(self, system_id: int, system: Any, autopilot: str | None = None) -> bool:
        """MAVSDK has read this system's autopilot HEARTBEAT: its type is known, not only that it exists."""
        if not system.has_autopilot():
            return False
        if system.autopilot_type().name != "GENERIC":
            return True
        if autopilot is not None and autopilot != "generic":
            return False  # a generic HEARTBEAT is not the PX4/ArduPilot the fleet file names: wait for it
        first = self._first_heard.setdefault(system_id, time.monotonic())
        return time.monotonic() - first >= HEARTBEAT_GRACE_S

    async def release(self, timeout_s: float = 5.0) -> None:
        """One vehicle is done with the link; the last one destroys the ``Mavsdk`` (not while wedged)."""
        self._users -= 1
        if self._users > 0 or self._closed:
            return
        self._closed = True
        mav, systems, router = self._mavsdk, list(self._systems.values()), self.router
        self._mavsdk, self._systems = None, {}

        def destroy() -> None:
            if router is not None and not router.close():
                return  # the reader is stuck inside libmavsdk: destroying under it would crash
            for system in systems:
                system.destroy()
            if mav is not None:
                mav.destroy()

        if self._busy == 0 and self._stale == 0:
            loop = asyncio.get_running_loop()
            try:
                await asyncio.wait_for(loop.run_in_executor(self._pool, destroy), timeout_s)
            except (TimeoutError, RuntimeError):
                pass
        elif router is not None:
            router.close(join_s=0.0)  # wedged: leave MAVSDK alone, but free the port
        self._pool.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ calls
    @property
    def wedged(self) -> bool:
        """Every worker thread is stuck, or as many callback calls never called back: the link is unusable."""
        return self._busy >= self.threads or self._stale >= self.threads

    @property
    def busy_threads(self) -> int:
        return self._busy + self._stale

    def _release_thread(self, _fut: Any) -> None:
        with self._lock:
            self._busy -= 1

    async def blocking(self, fn: Callable[..., Any], *args: Any, timeout_s: float) -> Any:
        """Run one blocking MAVSDK call on this link's threads, bounded by ``timeout_s``.

        Raises ``TimeoutError`` on timeout (the thread stays busy until MAVSDK
        returns) and :class:`WedgedError` when no thread is free.
        """
        with self._lock:
            if self._busy >= self.threads:
                raise WedgedError(f"{self.url}: all {self.threads} MAVSDK threads are stuck in earlier calls")
            self._busy += 1
        try:
            cf = self._pool.submit(fn, *args)
        except RuntimeError:  # pool shut down
            self._release_thread(None)
            raise WedgedError(f"{self.url}: link closed") from None
        cf.add_done_callback(self._release_thread)
        return await asyncio.wait_for(asyncio.wrap_future(cf), timeout_s)

    async def callback_call(self, start: Callable[[Callable[..., None]], None], timeout_s: float) -> tuple[Any, ...]:
        """Run a MAVSDK ``*_async`` call (``start(callback)``) without a thread; the callback's arguments.

        The callback arrives on MAVSDK's callback thread and is handed to the
        event loop; only the first one counts (MAVSDK may call back twice on
        retransmissions). A call that outlives ``timeout_s`` raises
        ``TimeoutError`` and counts as stale until MAVSDK does call back.
        """
        if self.wedged:
            raise WedgedError(f"{self.url}: {self.busy_threads} MAVSDK calls on this link never returned")
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[tuple[Any, ...]] = loop.create_future()
        state = {"stale": False}

        def settle(args: tuple[Any, ...]) -> None:
            if state["stale"]:
                state["stale"] = False
                with self._lock:
                    self._stale -= 1
            if not fut.done():
                fut.set_result(args)

        def callback(*args: Any) -> None:  # MAVSDK callback thread
            if not loop.is_closed():
                loop.call_soon_threadsafe(settle, args)

        start(callback)
        try:
            return await asyncio.wait_for(asyncio.shield(fut), timeout_s)
        except TimeoutError:
            if not fut.done():
                state["stale"] = True
                with self._lock:
                    self._stale += 1
            raise


def set_mavsdk_timeout(mav: Any, timeout_s: float) -> bool:
    """``Mavsdk::set_timeout_s`` on a native-binding ``Mavsdk``: libcmavsdk exports it, the 4.x Python binding
    does not wrap it. False (the default 0.5 s stays) where the library or the binding's handle lacks it."""
    import ctypes

    lib, handle = getattr(mav, "_lib", None), getattr(mav, "_handle", None)
    setter = getattr(lib, "mavsdk_set_timeout_s", None)
    if setter is None or not handle:
        return False
    setter.argtypes = [ctypes.c_void_p, ctypes.c_double]
    setter.restype = None
    setter(handle, float(timeout_s))
    return True


def _short(url: str) -> str:
    return url.split("://", 1)[-1].replace(":", "-")[:24]
