"""Run many fake PX4 vehicles in one process, on UDP loopback, as PX4 SITL lays them out.

One asyncio loop drives the whole fleet: non-blocking UDP sockets read by
`loop.add_reader`, and one 50 Hz tick that flies every vehicle and sends what
it has due, a vehicle's messages of one tick packed into one datagram as PX4
does. No thread per vehicle, so a hundred and more fit in one process
(scripts/bench_sim.py measures how many).

Ports as PX4 SITL (`clipswarm_gcs.sitl.layout`): vehicle i (sysid i+1) sends
its API link to 14540+i, from instance 10 on to 14549; MAVSDK listens with
``udpin://`` there and answers to where the packets came from. Vehicles that
send to the same ground-station port share one socket (one radio, many sysids,
told apart by target_system), as on PX4's shared port past 10 instances.
"""

from __future__ import annotations

import asyncio
import fcntl
import itertools
import logging
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, field_validator
from pymavlink.dialects.v20 import common as mavlink

from clipswarm_gcs.frames import GeoPoint
from clipswarm_gcs.px4 import API_BIND_PORT_BASE, API_PORT_BASE, MAX_SYSTEM_ID, PARAMS, SITL_HOME
from clipswarm_gcs.sitl.fake.autopilot import FakeAutopilot
from clipswarm_gcs.sitl.fake.clock import Clock, MonotonicClock
from clipswarm_gcs.sitl.fake.faults import Faults
from clipswarm_gcs.sitl.layout import DEFAULT_GRID_SPACING, sitl_layout

log = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
DEFAULT_TICK_HZ = 50.0  # the fastest PX4 streams are 50 Hz; a late tick sends two (autopilot.poll)
SOCKET_BUFFER_BYTES = 1 << 21
MAX_DATAGRAM_BYTES = 1400  # PX4 packs the messages of one loop into one datagram up to about this
MAX_DATAGRAMS_PER_READ = 1000


class VehicleSpec(BaseModel):
    """One fake vehicle: who it is, where it talks, where it stands, what goes wrong."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    sysid: int = Field(ge=1, le=MAX_SYSTEM_ID)
    gcs_port: int = Field(ge=1, le=65535, description="UDP port it sends its API link to (MAVSDK udpin)")
    bind_port: int = Field(0, ge=0, le=65535, description="its own UDP port; 0 picks a free one")
    home_offset_m: tuple[float, float] = Field((0.0, 0.0), description="north, east of the fleet origin, m")
    faults: Faults = Faults()
    params: dict[str, float] = Field(default_factory=dict, description="PX4 parameters set at boot")

    @field_validator("params")
    @classmethod
    def _known_params(cls, params: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(params) - set(PARAMS))
        if unknown:
            raise ValueError(f"unknown PX4 parameter(s) {', '.join(unknown)}; known: {', '.join(PARAMS)}")
        return params


def sitl_specs(count: int, *, port_base: int = API_PORT_BASE, bind_base: int = API_BIND_PORT_BASE, single_port: bool = False,
               spacing_m: float = DEFAULT_GRID_SPACING, faults: Mapping[int, Faults] | None = None,
               params: Mapping[str, float] | None = None) -> list[VehicleSpec]:
    """`count` vehicles laid out as PX4 SITL instances 0..count-1 (`sitl_layout`, as generated fleet
    files are): sysid i+1, sending to `port_base`+i (from instance 10 on all to `port_base`+9, as
    PX4; all to `port_base` with `single_port`), binding `bind_base` plus the same offset (0: free
    ports), standing on a centred grid `spacing_m` apart around the fleet's origin.
    `faults` maps sysid to that vehicle's faults; `params` applies to all.
    """
    if not 1 <= count <= MAX_SYSTEM_ID:
        raise ValueError(f"count must be 1..{MAX_SYSTEM_ID}, not {count}")
    if spacing_m < 0:
        raise ValueError("spacing_m must not be negative")
    slots = sitl_layout(count, spacing_m, port_base=port_base, bind_base=bind_base, single_port=single_port)
    ports = {s.port for s in slots}
    binds = {s.bind_port for s in slots} - {0}
    if ports & binds or max(ports | binds) > 65535:
        raise ValueError(f"ports {port_base}+ and {bind_base}+ overlap or run past 65535 for {count} vehicles; "
                         "pick other bases (bind base 0 picks free ports)")
    return [VehicleSpec(sysid=s.sysid, gcs_port=s.port, bind_port=s.bind_port, home_offset_m=(s.north, s.east),
                        faults=(faults or {}).get(s.sysid, Faults()), params=dict(params or {})) for s in slots]


TEST_PORTS = range(20000, 32768)
"""Where `free_udp_ports` picks: below Linux's ephemeral range (32768-60999), where sockets bound to
port 0 land, and above PX4 SITL's ports (14540-14589, 18570)."""
TEST_PORT_BLOCK = 256
"""Ports one process picks from, in turn: a flight takes a few, so a port comes round again only
long after the test that used it is gone."""
_block: Iterator[int] | None = None


def free_udp_ports(count: int, host: str = LOOPBACK) -> list[int]:
    """`count` distinct UDP ports that are free now, for tests (keeps them off real SITL ports).

    A port is free between this pick and its user's bind, which may be seconds later in another
    process (MAVSDK's udpin). So that no one else takes it meanwhile, each process picks from its
    own block of `TEST_PORTS` (held by a lock file, so test workers and test runs side by side
    never share one), which the OS never hands to a socket bound to port 0."""
    global _block
    if _block is None:
        _block = _own_port_block()
    candidates = itertools.islice(_block, TEST_PORT_BLOCK)
    socks: list[socket.socket] = []
    try:
        while len(socks) < count:
            port = next(candidates, None)
            if port is None:
                raise OSError(f"fewer than {count} free UDP ports in this process's block of {TEST_PORT_BLOCK}")
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind((host, port))
            except OSError:
                sock.close()  # taken by something else: the next one
                continue
            socks.append(sock)
        return [sock.getsockname()[1] for sock in socks]
    finally:
        for sock in socks:
            sock.close()


def _own_port_block() -> Iterator[int]:
    """The ports of the first block of `TEST_PORTS` that no other live process holds, in turn, endlessly."""
    for k in range(len(TEST_PORTS) // TEST_PORT_BLOCK):
        lock = open(Path(tempfile.gettempdir()) / f"clipswarm-gcs-udp-ports-{k}.lock", "a")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        first = TEST_PORTS.start + k * TEST_PORT_BLOCK
        with lock:  # held as long as this process may pick (the lock goes with the process)
            yield from itertools.cycle(range(first, first + TEST_PORT_BLOCK))
    raise OSError(f"every block of UDP test ports {TEST_PORTS.start}-{TEST_PORTS.stop - 1} is held by another process")


@dataclass(frozen=True)
class Endpoint:
    """Where one vehicle talks: it listens on `bind`, sends to `gcs`."""

    sysid: int
    bind: tuple[str, int]
    gcs: tuple[str, int]
    home: GeoPoint


@dataclass
class FleetStats:
    ticks: int = 0
    late_ticks: int = 0
    worst_tick_s: float = 0.0
    errors: int = 0


class _Link:
    """One UDP socket and the vehicles whose packets go through it."""

    def __init__(self, gcs: tuple[str, int], bind: tuple[str, int], vehicles: list[FakeAutopilot]) -> None:
        self.gcs = gcs
        self.vehicles = vehicles
        self.by_sysid = {v.sysid: v for v in vehicles}
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SOCKET_BUFFER_BYTES)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SOCKET_BUFFER_BYTES)
            self.sock.setblocking(False)
            self.sock.bind(bind)
        except OSError as err:
            self.sock.close()
            raise OSError(err.errno, f"cannot bind UDP {bind[0]}:{bind[1]} for sysid "
                                     f"{', '.join(str(v.sysid) for v in vehicles)}: {err.strerror}") from err
        self.bind = self.sock.getsockname()

    def send(self, packets: list[bytes]) -> None:
        """One vehicle's packets of one tick, several MAVLink messages per datagram as PX4 sends them."""
        datagram = b""
        for packet in packets:
            if datagram and len(datagram) + len(packet) > MAX_DATAGRAM_BYTES:
                self._sendto(datagram)
                datagram = b""
            datagram += packet
        if datagram:
            self._sendto(datagram)

    def _sendto(self, datagram: bytes) -> None:
        try:
            self.sock.sendto(datagram, self.gcs)
        except (BlockingIOError, ConnectionRefusedError):
            pass  # UDP: nobody listening or buffer full, the datagram is lost, as on a radio

    def receive(self, now: float, stats: FleetStats) -> None:
        """Drain the socket (a bounded batch, so a flood cannot starve the tick) and dispatch by target."""
        for _ in range(MAX_DATAGRAMS_PER_READ):
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. an ICMP error from an earlier send
                continue
            try:
                messages = self.parser.parse_buffer(data) or ()
            except Exception:  # pymavlink on garbage: drop the datagram, keep flying
                stats.errors += 1
                continue
            for msg in messages:
                if msg.get_type() in ("BAD_DATA", "UNKNOWN"):
                    continue
                target = getattr(msg, "target_system", 0)
                vehicles: Iterable[FakeAutopilot] = self.vehicles if not target else (
                    (self.by_sysid[target],) if target in self.by_sysid else ())
                for vehicle in vehicles:
                    try:
                        vehicle.receive(msg, now)
                    except Exception:
                        stats.errors += 1
                        log.exception("sysid %d failed on %s", vehicle.sysid, msg.get_type())

    def close(self) -> None:
        self.sock.close()


class FakeFleet:
    """N fake PX4 vehicles on UDP loopback, run by one asyncio loop.

    In asyncio code: ``async with FakeFleet(specs) as fleet: ...``. From
    synchronous code or another event loop: ``with FakeFleet(specs) as fleet:``
    (or `start()`/`stop()`), which runs the loop in a background thread.
    `clock` is the fleet's time source (fault times count from when it opens).
    """

    def __init__(self, specs: Sequence[VehicleSpec], *, origin: GeoPoint = GeoPoint(*SITL_HOME), clock: Clock | None = None,
                 seed: int = 0, host: str = LOOPBACK, tick_hz: float = DEFAULT_TICK_HZ) -> None:
        sysids = [s.sysid for s in specs]
        if not specs:
            raise ValueError("a fleet needs at least one vehicle")
        if len(set(sysids)) != len(sysids):
            raise ValueError(f"sysids must be unique, got {sysids}")
        if tick_hz <= 0:
            raise ValueError("tick_hz must be positive")
        self.specs = list(specs)
        self.origin = origin
        self.clock = clock or MonotonicClock()
        self.seed = seed
        self.host = host
        self.tick_hz = tick_hz
        self.stats = FleetStats()
        self.vehicles: dict[int, FakeAutopilot] = {}
        self._links: list[_Link] = []
        self._t0 = 0.0
        self._tick_task: asyncio.Task[None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stop_requested: asyncio.Event | None = None
        self._groups = self._group_by_gcs_port()

    def _group_by_gcs_port(self) -> list[tuple[int, int, list[VehicleSpec]]]:
        groups: dict[int, list[VehicleSpec]] = {}
        for spec in self.specs:
            groups.setdefault(spec.gcs_port, []).append(spec)
        result = []
        for gcs_port, members in groups.items():
            binds = {s.bind_port for s in members} - {0}
            if len(binds) > 1:
                raise ValueError(f"vehicles sending to port {gcs_port} share one socket, "
                                 f"but ask for bind ports {sorted(binds)}")
            result.append((gcs_port, binds.pop() if binds else 0, members))
        return result

    # --- lifecycle (asyncio) ---

    def now(self) -> float:
        """Fleet time: seconds since it opened, by its clock."""
        return self.clock.now() - self._t0

    async def open(self) -> None:
        """Bind the sockets and start flying."""
        if self._links:
            raise RuntimeError("fleet is already open")
        loop = asyncio.get_running_loop()
        self._t0 = self.clock.now()
        self.vehicles = {}
        try:
            for gcs_port, bind_port, members in self._groups:
                vehicles = [FakeAutopilot(s.sysid, self.origin.offset(*s.home_offset_m), 0.0, faults=s.faults,
                                          params=s.params, seed=self.seed) for s in members]
                link = _Link((self.host, gcs_port), (self.host, bind_port), vehicles)
                self._links.append(link)
                self.vehicles.update((v.sysid, v) for v in vehicles)
                loop.add_reader(link.sock.fileno(), self._on_readable, link)
        except BaseException:
            self._close_links(loop)
            raise
        self._loop = loop
        self._tick_task = loop.create_task(self._tick_forever(), name="fake-fleet-tick")

    async def close(self) -> None:
        """Stop flying and release every socket."""
        task, self._tick_task = self._tick_task, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
        self._close_links(asyncio.get_running_loop())

    def _close_links(self, loop: asyncio.AbstractEventLoop) -> None:
        for link in self._links:
            loop.remove_reader(link.sock.fileno())
            link.close()
        self._links = []

    async def __aenter__(self) -> FakeFleet:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # --- lifecycle (background thread) ---

    def start(self) -> None:
        """Run the fleet on its own event loop in a background thread; returns once it is bound."""
        if self._thread is not None:
            raise RuntimeError("fleet is already running")
        ready = threading.Event()
        failure: list[BaseException] = []

        async def serve() -> None:
            self._stop_requested = asyncio.Event()
            try:
                await self.open()
            except BaseException as err:
                failure.append(err)
                ready.set()
                return
            ready.set()
            try:
                await self._stop_requested.wait()
            finally:
                await self.close()

        self._thread = threading.Thread(target=asyncio.run, args=(serve(),), name="fake-fleet", daemon=True)
        self._thread.start()
        ready.wait()
        if failure:
            self._thread.join()
            self._thread = None
            raise failure[0]

    def stop(self) -> None:
        """Stop the background thread and release every socket."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        loop, stop = self._loop, self._stop_requested
        if loop is not None and stop is not None and thread.is_alive():
            loop.call_soon_threadsafe(stop.set)
        thread.join()

    def __enter__(self) -> FakeFleet:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- what it is doing ---

    @property
    def endpoints(self) -> list[Endpoint]:
        """Where each vehicle talks (bound ports are known once the fleet is open)."""
        out = []
        for link in self._links:
            for v in link.vehicles:
                out.append(Endpoint(v.sysid, link.bind, link.gcs, v.boot_point))
        return sorted(out, key=lambda e: e.sysid)

    def vehicle(self, sysid: int) -> FakeAutopilot:
        return self.vehicles[sysid]

    # --- the loop ---

    def _on_readable(self, link: _Link) -> None:
        link.receive(self.now(), self.stats)

    async def _tick_forever(self) -> None:
        period = 1.0 / self.tick_hz
        next_tick = time.monotonic()
        stats = self.stats
        while True:
            started = time.monotonic()
            now = self.now()
            for link in self._links:
                for vehicle in link.vehicles:
                    try:
                        packets = vehicle.poll(now)
                    except Exception:
                        stats.errors += 1
                        log.exception("sysid %d failed to update", vehicle.sysid)
                        continue
                    if packets:
                        link.send(packets)
            finished = time.monotonic()
            stats.ticks += 1
            stats.worst_tick_s = max(stats.worst_tick_s, finished - started)
            next_tick += period
            if next_tick < finished:
                stats.late_ticks += 1
                next_tick = finished
            await asyncio.sleep(next_tick - finished)


def serve(fleet: FakeFleet, on_open: Callable[[FakeFleet], None] | None = None) -> None:
    """Fly `fleet` in this thread until Ctrl-C or SIGTERM, then release every socket."""

    async def main() -> None:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        async with fleet:
            if on_open is not None:
                on_open(fleet)
            await stop.wait()

    asyncio.run(main())
