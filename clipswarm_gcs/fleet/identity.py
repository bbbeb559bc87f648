"""One vehicle per sysid: two autopilots that answer as one, told apart by what they send.

Every PX4 ships with MAV_SYS_ID 1. Two autopilots with one sysid on one UDP port are one
System to MAVSDK: their telemetry interleaves, commands and setpoints reach both, and nothing
says so. Each GLOBAL_POSITION_INT gives them away: it carries the sender's own clock
(time_boot_ms, from its boot) and an absolute position. The samples of one autopilot continue
each other: its clock does not run backwards, and between two of its own timestamps it moves
no farther than a multicopter flies. Lost packets only widen the gaps, and so break neither.

So each sample continues the source it fits best (`continues`), or starts a new one. A single
autopilot may start a new source (a reboot, an outage longer than `CLOCK_GAP_S`, a jump of its
estimate) but never goes back to an older one: its later samples are later still. Two autopilots
take turns, and every turn is a sample that continues a source other than the newest one. A
few turns within a few samples are two autopilots (`TURNS`, `WINDOW`); one reordered datagram
makes at most one.

Two autopilots are told apart when their clocks are more than `CLOCK_GAP_S` apart (booted at
different times) or they stand farther apart than they could fly between two samples (about
3 m at 5 Hz); two booted together at one spot look like one.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from clipswarm_gcs.frames import project

CLOCK_GAP_S = 2.0
"""Two samples of one source are at most this far apart on its clock (longer gaps start a new source)."""
MAX_SPEED_M_S = 20.0
"""The fastest a source may move between two of its samples: PX4's highest MPC_XY_VEL_MAX."""
POSITION_SLACK_M = 2.0
"""What an estimate may jump between two samples besides moving (an estimator reset is more, and
only starts a new source)."""
TURNS = 3
"""Turns between sources, within `WINDOW` samples, that make two autopilots."""
WINDOW = 12
SETTLE_SAMPLES = 10
"""Samples to hear before a vehicle counts as one autopilot: two at 5 Hz each take turns several
times in these (2 s at 5 Hz, 5 s at the 2 Hz of a large fleet)."""
SOURCES_KEPT = 4


@dataclass
class Source:
    """One sender of a sysid's positions: its last sample."""

    boot_ms: int
    lat: float
    lon: float

    def continues(self, boot_ms: int, lat: float, lon: float) -> float | None:
        """How far (m) a sample is from this source's last one, if it can be its next; else None."""
        dt = (boot_ms - self.boot_ms) / 1000.0
        if not 0.0 <= dt <= CLOCK_GAP_S:
            return None
        north, east = project(self.lat, self.lon, lat, lon)
        distance = math.hypot(north, east)
        return distance if distance <= MAX_SPEED_M_S * dt + POSITION_SLACK_M else None

    def describe(self) -> str:
        return f"one up {self.boot_ms / 1000.0:.1f} s at {self.lat:.7f}, {self.lon:.7f}"


@dataclass(frozen=True)
class Duplicate:
    """Two sources that took turns: two autopilots answering as one sysid."""

    first: Source
    second: Source

    def describe(self, sysid: int) -> str:
        north, east = project(self.first.lat, self.first.lon, self.second.lat, self.second.lon)
        return (f"two autopilots answer as sysid {sysid}: {self.first.describe()}, {self.second.describe()} "
                f"({math.hypot(north, east):.1f} m apart); give each vehicle its own MAV_SYS_ID")


class Identity:
    """Sorts one sysid's positions into sources; `duplicate` once two of them take turns.

    Fed from MAVSDK's callback thread and read from the loop: each call leaves it whole."""

    def __init__(self) -> None:
        self._sources: list[Source] = []  # most recently continued last
        self._turns: deque[bool] = deque(maxlen=WINDOW)
        self.samples = 0
        self.duplicate: Duplicate | None = None

    @property
    def settled(self) -> bool:
        """Heard long enough to say whether a second autopilot shares the sysid."""
        return self.samples >= SETTLE_SAMPLES

    def sample(self, boot_ms: int, lat: float, lon: float) -> None:
        """One GLOBAL_POSITION_INT: the sender's time_boot_ms and its position (degrees)."""
        self.samples += 1
        newest = self._sources[-1] if self._sources else None
        fits = [(d, age, s) for age, s in enumerate(reversed(self._sources))
                if (d := s.continues(boot_ms, lat, lon)) is not None]
        if fits:
            source = min(fits, key=lambda f: f[:2])[2]  # the nearest; of equals, the newest
            self._sources.remove(source)
            source.boot_ms, source.lat, source.lon = boot_ms, lat, lon
        else:
            source = Source(boot_ms, lat, lon)
            del self._sources[:-SOURCES_KEPT + 1]
        self._sources.append(source)
        turned = bool(fits) and source is not newest  # continues an older source than the newest
        self._turns.append(turned)
        if turned and newest is not None and self.duplicate is None and sum(self._turns) >= TURNS:
            self.duplicate = Duplicate(source, newest)
