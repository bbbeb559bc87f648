"""PX4 SITL SIH instances at a fleet file's homes: `sitl px4`, and `fly` with `sitl: {kind: px4}`.

Vehicle i of the fleet file is PX4 instance i, so its sysid and URL must be the ones PX4 gives
instance i (`px4.sitl_system_id`, `px4.sitl_api_port`); that is checked before anything starts.
Each instance runs `<build>/bin/px4 -i <i> -d <build>/etc` in its own working directory
`instance_<i>` (PX4 keeps its parameters and logs there; its stdout and stderr go to out.log and
err.log), booting at its home through PX4_HOME_LAT/LON/ALT. The instances run in process groups of
their own, so a Ctrl-C meant for the ground station does not kill vehicles in flight; they are
stopped by their PIDs only (SIGINT, then SIGKILL for any that outlive the grace time), never by
name: other PX4 processes on the machine are left alone.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from clipswarm_gcs import px4
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import FleetConfig, url_port
from clipswarm_gcs.sitl.section import LOCAL_HOSTS, Px4Sitl, sitl_section

BUILD_ENV = "CLIPSWARM_PX4_BUILD"
"""Environment variable naming PX4's build folder when neither --build nor `sitl.build` does."""
SIH_AUTOSTART = 10040
"""PX4_SYS_AUTOSTART of the SIH quadrotor airframe."""
SIH_MODEL = "sihsim_quadx"
"""PX4_SIM_MODEL that makes a px4_sitl_default build run SIH (there is no separate SIH build)."""
STOP_GRACE_S = 10.0
"""How long stopped instances get to exit on SIGINT before they are killed."""
HOW_TO_BUILD = ("build it with `make px4_sitl_default` in PX4-Autopilot (SIH is part of it) and give its "
                "build/px4_sitl_default")


@dataclass(frozen=True)
class Px4Instance:
    """One PX4 SITL instance: its number, the vehicle it is, and where it boots (lat, lon deg; alt m AMSL)."""

    index: int
    name: str
    sysid: int
    port: int
    home: tuple[float, float, float]

    @property
    def url(self) -> str:
        """The MAVSDK URL that hears this instance's API link."""
        return f"udpin://127.0.0.1:{self.port}"


def find_build(build: Path | None, given_as: str) -> Path:
    """PX4's build folder from `build` (else $CLIPSWARM_PX4_BUILD), checked to hold bin/px4."""
    if build is None:
        if not os.environ.get(BUILD_ENV):
            raise UserError(f"no PX4 build folder: give {given_as} or set {BUILD_ENV} ({HOW_TO_BUILD})")
        build = Path(os.environ[BUILD_ENV])
    build = build.expanduser().resolve()
    if not build.is_dir():
        raise UserError(f"PX4 build folder {build} does not exist; {HOW_TO_BUILD}")
    exe = build / "bin" / "px4"
    if not (exe.is_file() and os.access(exe, os.X_OK)):
        raise UserError(f"{build} has no executable bin/px4, so it is no PX4 SITL build; {HOW_TO_BUILD}")
    return build


def px4_instances(config: FleetConfig) -> list[Px4Instance]:
    """The instances for the fleet file's vehicles in order; a vehicle whose sysid or URL is not
    the one PX4 gives its instance is a `UserError` saying what to write instead."""
    out = []
    for i, (v, home) in enumerate(zip(config.vehicles, config.homes_geodetic())):
        inst = Px4Instance(i, v.name, px4.sitl_system_id(i), px4.sitl_api_port(i), tuple(float(x) for x in home))
        parts = urlsplit(v.url)
        changes = [] if v.sysid == inst.sysid else [f"sysid: {inst.sysid}"]
        if parts.scheme != "udpin" or parts.hostname not in LOCAL_HOSTS or url_port(v.url) != inst.port:
            changes.append(f"url: {inst.url}")
        if changes:
            raise UserError(f"{v.name} (vehicle {i + 1} of the fleet file) is PX4 SITL instance {i}, which has sysid "
                            f"{inst.sysid} and sends to UDP {inst.port}: set its {' and '.join(changes)}")
        out.append(inst)
    return out


def instance_folder(workdir: Path, instance: Px4Instance) -> Path:
    """The working directory of one instance: its parameters, PX4's logs, out.log and err.log."""
    return workdir / f"instance_{instance.index}"


class Px4Fleet:
    """PX4 SITL instances for a fleet file, started into a working folder and stopped by PID."""

    def __init__(self, build: Path, instances: list[Px4Instance], params: dict[str, float] | None = None) -> None:
        self.build = build
        self.instances = instances
        self.params = params or {}
        self._running: list[tuple[Px4Instance, subprocess.Popen[bytes]]] = []

    def command(self, instance: Px4Instance) -> list[str]:
        return [str(self.build / "bin" / "px4"), "-i", str(instance.index), "-d", str(self.build / "etc")]

    def environment(self, instance: Px4Instance) -> dict[str, str]:
        """This process's environment plus the SIH airframe, the home and PX4_PARAM_<NAME> for `params`."""
        lat, lon, alt = instance.home
        return {**os.environ, "PX4_SYS_AUTOSTART": str(SIH_AUTOSTART), "PX4_SIM_MODEL": SIH_MODEL,
                "PX4_HOME_LAT": f"{lat:.7f}", "PX4_HOME_LON": f"{lon:.7f}", "PX4_HOME_ALT": f"{alt:.2f}",
                **{f"PX4_PARAM_{name}": f"{value:g}" for name, value in self.params.items()}}

    def start(self, workdir: Path) -> None:
        """Start every instance in `workdir/instance_<i>`; if one cannot start, stop the others."""
        try:
            for inst in self.instances:
                folder = instance_folder(workdir, inst)
                folder.mkdir(parents=True, exist_ok=True)
                with open(folder / "out.log", "wb") as out, open(folder / "err.log", "wb") as err:
                    process = subprocess.Popen(self.command(inst), cwd=folder, env=self.environment(inst),
                                               stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                               start_new_session=True)
                self._running.append((inst, process))
        except OSError as err:
            self.stop()
            raise UserError(f"cannot start PX4 SITL from {self.build}: {err}") from None

    def stop(self, grace_s: float = STOP_GRACE_S) -> None:
        """SIGINT to each instance still running, SIGKILL to any still there after `grace_s` (or when
        the wait is interrupted); returns once every one of them has ended."""
        processes = [p for _, p in self._running]
        self._running = []
        for p in processes:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace_s
        try:
            for p in processes:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(timeout=max(0.0, deadline - time.monotonic()))
        finally:
            for p in processes:
                if p.poll() is None:
                    p.kill()
                p.wait()

    @contextlib.contextmanager
    def running(self, workdir: Path) -> Iterator[Px4Fleet]:
        self.start(workdir)
        try:
            yield self
        finally:
            self.stop()

    @property
    def pids(self) -> list[int]:
        """PIDs of the started instances, in instance order."""
        return [p.pid for _, p in self._running]

    def exited(self) -> list[tuple[Px4Instance, int]]:
        """Started instances that have ended on their own, with their exit codes."""
        return [(inst, code) for inst, p in self._running if (code := p.poll()) is not None]


def px4_fleet(config: FleetConfig, build: Path | None = None, given_as: str = "sitl.build in the fleet file"
              ) -> Px4Fleet:
    """The PX4 SITL instances for `config`, checked, not started. The build folder: `build`, else the
    file's `sitl: {kind: px4, build}`, else $CLIPSWARM_PX4_BUILD; `given_as` says how to give it."""
    section = sitl_section(config) if config.sitl is not None else None
    section = section if isinstance(section, Px4Sitl) else None
    if build is None and section is not None:
        build = section.build
    return Px4Fleet(find_build(build, given_as), px4_instances(config), section.params if section else None)


def serve(fleet: Px4Fleet, workdir: Path, on_start: Callable[[Px4Fleet], None],
          on_exit: Callable[[Px4Instance, int], None]) -> None:
    """Run the instances in the foreground until Ctrl-C or SIGTERM, then stop them; `on_exit` hears
    of each instance that ends on its own. Every instance ending is a `UserError` (see their err.log)."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with fleet.running(workdir):
            on_start(fleet)
            ended: set[int] = set()
            while not stop.wait(0.5):
                for inst, code in fleet.exited():
                    if inst.index not in ended:
                        ended.add(inst.index)
                        on_exit(inst, code)
                if len(ended) == len(fleet.instances):
                    raise UserError(f"every PX4 instance ended on its own; see err.log in {workdir}/instance_*")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
