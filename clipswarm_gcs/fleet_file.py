"""The fleet/show file: which vehicles, where each one stands, where the show is, how hard they may fly.

Planning and flying both read it, so it lives below both and imports neither.

One YAML file (schema below, validated by pydantic) describes a whole show:

    version: 1
    vehicles:                       # or leave out and give `sitl.count`: a ground grid is made
      - {name: drone-1, url: "udpin://127.0.0.1:14540", sysid: 1, home: {east: 0, north: 0}}
      - {url: "udpin://127.0.0.1:14541", sysid: 2, home: {lat: 47.39776, lon: 8.54566}}
    sitl: {kind: fake, count: 8, ...} # simulated vehicles to start: the SITL wing's own section
    show: {origin: {lat: 47.397742, lon: 8.545594, alt: 488}, heading: 0, plane: vertical,
           center: [0, 0], altitude: 25, size: 30, hold: 10}
    limits: {min_separation: 3, max_speed_xy: 10, max_speed_up: 2, ...}

Frames (see `clipswarm_gcs.frames`): homes and the show centre are in the show frame,
ENU metres at the show origin; a geodetic home needs `show.origin`. A vehicle's home is where
it boots: the origin of its PX4 local NED frame. Mistakes raise `UserError` naming the file
and the field.

The `sitl:` section (simulated vehicles that `fly` starts, and the vehicles laid out for them
when the file lists none) belongs to the SITL wing (the package `sitl`): this schema keeps it as
the mapping it was given and never reads it, so that planning and flying real vehicles load
nothing of the simulator. The pipeline hands files with that section to the wing.
"""

from __future__ import annotations

from pathlib import Path
from collections.abc import Mapping, Sequence
from typing import Any, Literal
from urllib.parse import urlsplit

import numpy as np
from pydantic import (BaseModel, ConfigDict, Field, NonNegativeFloat, PositiveFloat, PositiveInt, ValidationError,
                      model_validator)

from clipswarm_gcs import px4
from clipswarm_gcs.documents import load_document
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.frames import GeoPoint, enu_to_geodetic, geodetic_to_enu
from clipswarm_gcs.polygon import points_in_polygon

FORMAT_VERSION = 1
URL_SCHEMES = ("udpin://", "udpout://", "tcpin://", "tcpout://", "serial://")
TRACKING_ALLOWANCE_M = 1.0
"""Default of `limits.tracking_allowance`: how far (m) a vehicle may be off its setpoint."""


LEAD_S = 0.1
"""Default of `airframe.lead_s` (s): how late PX4 SITL followed its reference with the drag term (`Airframe`)."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Home(_Model):
    """Where a vehicle boots and lands: `east`/`north` (/`up`) in the show frame, or `lat`/`lon` (/`alt`)."""

    east: float | None = None
    north: float | None = None
    up: float | None = None
    lat: float | None = Field(default=None, ge=-90, le=90)
    lon: float | None = Field(default=None, ge=-180, le=180)
    alt: float | None = None

    @model_validator(mode="after")
    def _one_form(self) -> "Home":
        local = [v is not None for v in (self.east, self.north, self.up)]
        geo = [v is not None for v in (self.lat, self.lon, self.alt)]
        if any(local) and any(geo):
            raise ValueError("give a home either as east/north/up or as lat/lon/alt, not both")
        if any(geo) and not (geo[0] and geo[1]):
            raise ValueError("a geodetic home needs both lat and lon")
        if not any(geo) and not (local[0] and local[1]):
            raise ValueError("a home needs east and north (metres in the show frame) or lat and lon")
        return self

    @property
    def geodetic(self) -> bool:
        return self.lat is not None


class Vehicle(_Model):
    """One vehicle: how to reach it (MAVSDK connection URL, MAVLink system id) and its home."""

    name: str = ""  # empty: "drone-<sysid>"
    url: str
    sysid: int = Field(ge=1, le=px4.MAX_SYSTEM_ID)
    home: Home

    @model_validator(mode="after")
    def _check(self) -> "Vehicle":
        if not self.url.startswith(URL_SCHEMES):
            raise ValueError(f"url {self.url!r} is not a MAVSDK connection URL ({', '.join(URL_SCHEMES)})")
        if not self.name:
            self.name = f"drone-{self.sysid}"
        return self


class ShowGeometry(_Model):
    """Where and how big the formation appears.

    - `center`: (east, north) of the shape's centre in the show frame; `altitude`: its height (m).
    - `plane`: `horizontal` (the canvas lies flat at `altitude`, canvas up = `heading`) or
      `vertical` (the canvas stands upright, seen un-mirrored by someone looking along `heading`).
    - `heading`: compass degrees, clockwise from north.
    - `size`: the span of the shape's larger side (m); the formation is scaled to it, and refused
      if its closest points would then be nearer than the checked separation (see `Limits`).
    - `layer_spacing`: distance between the altitude (or depth) layers used to keep crossing
      vehicles apart; at least `limits.min_separation`.
    - `hold`: seconds in each formation; `sample_hz`: rate of the stored trajectories;
      `csv_fps`: rate of the Skybrush CSV export.
    - `min_vehicles`: the fewest vehicles the show goes on with when some drop out (before
      take-off or in flight): the formations are re-drawn for those left, and with fewer the
      fleet lands.
    """

    origin: GeoPoint | None = None
    heading: float = 0.0
    plane: Literal["horizontal", "vertical"] = "vertical"
    center: tuple[float, float] = (0.0, 0.0)
    altitude: PositiveFloat = 25.0
    size: PositiveFloat = 30.0
    layer_spacing: PositiveFloat = 4.0
    hold: NonNegativeFloat = 10.0
    sample_hz: float = Field(default=10.0, ge=10.0, le=100.0)
    csv_fps: PositiveFloat = 4.0
    min_vehicles: PositiveInt = 3


TRACKED_LIMITS = {"max_speed_xy": 3.0, "max_acceleration": 2.0, "max_jerk": 3.0, "max_speed_down": 1.5}
"""Where the PX4-calibrated fake, wander included, tracks a show of 5 or 12 vehicles within 1 m
(scripts/tune_tracking.py): PX4's lag grows with speed (12 vehicles, mean model: 0.64 m at 5 m/s,
0.41 m at 3, for a show 3 % longer) and with acceleration (4 % more show time than Skybrush's 4 m/s^2
and 5 m/s^3); descending no faster than PX4 can (MPC_Z_VEL_MAX_DN, 1.5 m/s by default). The sitl fleet
files use them."""


class Limits(_Model):
    """Flight envelope: the planner flies inside it, the safety check enforces it.

    Defaults are Skybrush Studio's safety-check defaults (min distance 3 m, altitude 150 m,
    XY 10 m/s, Z 2 m/s, 4 m/s^2, no sideways motion below 2.5 m). Altitudes are show-frame z
    (metres above the show origin). `geofence`: optional polygon of (east, north) vertices.

    `min_separation` is what the vehicles must keep; `tracking_allowance` is how far each may be
    off its setpoint, so the plan is checked to keep its setpoints `checked_separation` =
    min_separation + 2 * tracking_allowance apart (homes too: vehicles take off and land there).
    The allowance is about where the vehicles really are: 1 m suits RTK-grade positions; with plain
    GPS, PX4's estimate alone is 0.4-0.9 m off (PX4 SITL's true worst tracking: 1.4 m with 5 vehicles,
    2.1 m with 12), so such a fleet needs about 2 m (docs/px4.md).
    """

    min_separation: PositiveFloat = 3.0
    tracking_allowance: NonNegativeFloat = TRACKING_ALLOWANCE_M
    max_speed_xy: PositiveFloat = 10.0
    max_speed_up: PositiveFloat = 2.0
    max_speed_down: PositiveFloat = 2.0
    max_acceleration: PositiveFloat = 4.0
    max_jerk: PositiveFloat = 5.0
    min_altitude: NonNegativeFloat = 2.5
    max_altitude: PositiveFloat = 150.0
    geofence: list[tuple[float, float]] | None = None

    @model_validator(mode="after")
    def _check(self) -> "Limits":
        if self.min_altitude >= self.max_altitude:
            raise ValueError(f"min_altitude {self.min_altitude} must be below max_altitude {self.max_altitude}")
        if self.geofence is not None:
            poly = np.asarray(self.geofence, float)
            if len(poly) < 3:
                raise ValueError("geofence needs at least 3 (east, north) vertices")
            x, y = poly[:, 0], poly[:, 1]
            if abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2 < 1.0:
                raise ValueError("geofence polygon has (almost) no area")
        return self

    @property
    def checked_separation(self) -> float:
        """The distance the plan keeps between setpoints: each vehicle may be off its own."""
        return self.min_separation + 2 * self.tracking_allowance

    def describe_separation(self) -> str:
        """The checked separation and what it is made of, for messages."""
        return (f"{self.checked_separation:g} m (limits.min_separation {self.min_separation:g} m + 2 x "
                f"limits.tracking_allowance {self.tracking_allowance:g} m)")


class Airframe(_Model):
    """What the ground station knows of the vehicles' airframe, to fly them close to the plan.

    `drag`: linear drag per unit mass (1/s). PX4's position controller feeds forward the
    acceleration it is sent but knows no drag, so a vehicle moving at v lags until its velocity
    integral carries `drag * v`: metres at show speeds. The stream adds `drag * v` to the
    acceleration it sends. PX4's SIH airframes have SIH_KDV / SIH_MASS = 1.0; 0 sends the plan's
    acceleration alone.

    `lead_s`: how far ahead of the reference (s) the stream takes the setpoint it sends, since PX4
    follows its setpoint late. With the acceleration feed-forward alone the lag is a few tenths of a
    second (PX4 SITL flew a 15 m move in 5 s 2.7 m off sent on time, 1.3 m off sent 0.3 s ahead,
    0.8 m off sent 0.5 s ahead); the drag term takes most of it away, and PX4 SITL's whole shows
    flown with it followed the reference best 0.1 s late (the default). More than that overshoots:
    on the calibrated fake, 0.3 s is as far off as none (scripts/tune_tracking.py). Tracking is
    still measured from the reference; 0 sends the plan's state at the plan's time.
    """

    drag: NonNegativeFloat = 1.0
    lead_s: float = Field(default=LEAD_S, ge=0.0, le=1.0)


class FleetConfig(_Model):
    """A validated fleet/show file. `vehicles` is always filled (the SITL wing lays them out for a
    `sitl:` section that has none listed); `sitl` is that section, unread here."""

    version: Literal[1] = FORMAT_VERSION
    vehicles: list[Vehicle] = Field(default_factory=list)
    sitl: dict[str, Any] | None = None
    show: ShowGeometry = ShowGeometry()
    limits: Limits = Limits()
    airframe: Airframe = Airframe()

    @model_validator(mode="after")
    def _check(self) -> "FleetConfig":
        if not self.vehicles:
            raise ValueError("no vehicles: list them under `vehicles`, or give `sitl: {count: N}` for a fake fleet")
        for what, values in (("url and sysid", [(v.url, v.sysid) for v in self.vehicles]),
                             ("name", [v.name for v in self.vehicles])):
            seen: set = set()
            for value in values:
                if value in seen:
                    raise ValueError(f"two vehicles have the same {what} {value!r}; each needs its own")
                seen.add(value)
        if self.show.layer_spacing < self.limits.min_separation:
            raise ValueError(f"show.layer_spacing {self.show.layer_spacing} m is below limits.min_separation "
                             f"{self.limits.min_separation} m; layers would not keep vehicles apart")
        if self.show.origin is None and any(v.home.geodetic for v in self.vehicles):
            raise ValueError("geodetic homes (lat/lon) need show.origin {lat, lon, alt}")
        homes = self.homes()
        _check_home_spacing(self.vehicles, homes, self.limits)
        if self.limits.geofence is not None:
            outside = ~points_in_polygon(homes[:, :2], np.asarray(self.limits.geofence, float))
            if outside.any():
                i = int(np.argmax(outside))
                raise ValueError(f"the home of {self.vehicles[i].name} (east {homes[i, 0]:.1f}, north "
                                 f"{homes[i, 1]:.1f}) is outside limits.geofence; widen the fence or move it")
        return self

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.vehicles]

    @property
    def sysids(self) -> list[int]:
        return [v.sysid for v in self.vehicles]

    def homes(self) -> np.ndarray:
        """(N, 3) homes in the show frame (ENU m): each vehicle's NED origin and landing point."""
        out = np.zeros((len(self.vehicles), 3))
        for i, v in enumerate(self.vehicles):
            h = v.home
            if h.geodetic:
                o = self.show.origin
                alt = o.alt if h.alt is None else h.alt
                out[i] = geodetic_to_enu(h.lat, h.lon, alt, (o.lat, o.lon, o.alt))
            else:
                out[i] = (h.east, h.north, h.up or 0.0)
        return out

    def at_homes(self, homes: Mapping[int, np.ndarray], sysids: Sequence[int] | None = None) -> "FleetConfig":
        """The fleet file with each vehicle's home at `homes[sysid]` (show frame: where it really booted), of
        `sysids` alone (in that order) if given."""
        by_sysid = {v.sysid: v for v in self.vehicles}
        vehicles = [by_sysid[s].model_copy(update={"home": Home(east=float(homes[s][0]), north=float(homes[s][1]),
                                                                up=float(homes[s][2]))})
                    for s in (self.sysids if sysids is None else sysids)]
        return self.model_copy(update={"vehicles": vehicles})

    def homes_geodetic(self) -> np.ndarray:
        """(N, 3) homes as (lat, lon, alt AMSL), e.g. for PX4_HOME_LAT/LON/ALT of SITL instances."""
        if self.show.origin is None:
            raise UserError("geodetic homes need show.origin {lat, lon, alt} in the fleet file")
        o = self.show.origin
        return enu_to_geodetic(self.homes(), (o.lat, o.lon, o.alt))

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "fleet file") -> "FleetConfig":
        """Validate a parsed fleet file; errors become one `UserError` naming `source` and the fields."""
        try:
            return cls.model_validate(data)
        except ValidationError as err:
            raise UserError(f"{source}: " + "; ".join(describe_error(e) for e in err.errors())) from None


def describe_error(error: Mapping[str, Any], loc: Sequence[str | int] | None = None) -> str:
    """One pydantic error as `field.path: what is wrong`; `loc` replaces the error's own path."""
    where = ".".join(str(p) for p in (error["loc"] if loc is None else loc)) or "(top level)"
    msg = error["msg"].removeprefix("Value error, ")
    if error["type"] in ("extra_forbidden", "unexpected_keyword_argument"):  # the latter: GeoPoint, a dataclass
        msg = "unknown field (check its spelling)"
    return f"{where}: {msg}"


def _check_home_spacing(vehicles: list[Vehicle], homes: np.ndarray, limits: Limits) -> None:
    """Homes must be the checked separation apart: vehicles take off and land vertically over them."""
    if len(homes) < 2:
        return
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(homes).query(homes, k=2)
    i = int(np.argmin(dist[:, 1]))
    if dist[i, 1] < limits.checked_separation:
        j = int(idx[i, 1])
        raise ValueError(f"homes of {vehicles[i].name} and {vehicles[j].name} are {dist[i, 1]:.2f} m apart, "
                         f"closer than {limits.describe_separation()}; spread them out")


def url_port(url: str) -> int:
    """The UDP/TCP port of a MAVSDK connection URL."""
    try:
        port = urlsplit(url).port
    except ValueError:
        port = None
    if port is None:
        raise UserError(f"connection URL {url!r} has no port; write it like udpin://127.0.0.1:14540")
    return port


def fleet_document(path: str | Path) -> dict[str, Any]:
    """A fleet/show YAML file's mapping, not yet validated (`FleetConfig.from_dict` does that)."""

    def mapping(data: Any) -> dict[str, Any]:
        if not isinstance(data, dict):
            raise UserError(f"fleet file {path} must be a YAML mapping with `vehicles`, `show`, `limits`")
        return data

    return load_document(path, "fleet file", "see sitl/fleet-fake.yaml for an example", mapping, syntax="YAML")
