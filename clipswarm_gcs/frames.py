"""The coordinate frames of a show, the earth model, and the one place that converts between them.

- **show frame**: ENU at the show origin, metres: x east, y north, z up. Plans, homes,
  formation targets and the Skybrush export live here. `show.heading` only rotates the
  shape inside this frame; it never rotates the frame.
- **vehicle NED**: PX4's local frame of one vehicle: x north, y east, z down, metres, with its
  origin at the vehicle's boot position (its `home` in the fleet file). Offboard setpoints
  (SET_POSITION_TARGET_LOCAL_NED) are in this frame, so each vehicle gets its own numbers.
- **geodetic**: latitude/longitude (degrees) and altitude (m above mean sea level), mapped to
  the show frame by PX4's own local projection (MapProjection: azimuthal equidistant on a
  6371 km sphere) at the show origin. PX4 turns its local NED into the latitude/longitude it
  reports with that projection, so reading them back with it gives PX4's metres, not an
  ellipsoid's (WGS-84's radii differ from PX4's sphere by 0.29 % east-west at 47 deg). Up is
  the altitude difference. Both sides of the link use this module: the ground station, and
  the fake PX4 that reports positions as PX4 does. Each PX4 projects from its own home, so a
  vehicle far from the show origin has its north turned by the meridian convergence (1.7e-4 rad
  1 km east of it at 47 deg): as on PX4, its NED setpoints then land that much turned.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass

EARTH_RADIUS_M = 6371000.0
"""PX4's CONSTANTS_RADIUS_OF_EARTH: the sphere of its MapProjection."""


@dataclass(frozen=True, config=ConfigDict(extra="forbid"))
class GeoPoint:
    """A point on the earth: latitude and longitude in degrees, altitude in metres above mean sea level.

    One type for both sides of the link: a fake vehicle's boot point, and a fleet file's
    `show.origin` (validated there like the rest of the file, so it is a pydantic dataclass).
    """

    lat: Annotated[float, Field(ge=-90, le=90)]
    lon: Annotated[float, Field(ge=-180, le=180)]
    alt: float = 0.0

    def offset(self, north_m: float, east_m: float, up_m: float = 0.0) -> GeoPoint:
        """The point `north_m`, `east_m`, `up_m` away from this one (PX4's projection at this point)."""
        lat, lon = reproject(self.lat, self.lon, north_m, east_m)
        return GeoPoint(lat, lon, self.alt + up_m)


def reproject(ref_lat_deg: float, ref_lon_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    """Latitude, longitude (deg) of a point north/east of a reference point (PX4's map_projection_reproject)."""
    lat0 = math.radians(ref_lat_deg)
    lon0 = math.radians(ref_lon_deg)
    x = north_m / EARTH_RADIUS_M
    y = east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0:
        return ref_lat_deg, ref_lon_deg
    sin_c, cos_c = math.sin(c), math.cos(c)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    lat = math.asin(cos_c * sin_lat0 + x * sin_c * cos_lat0 / c)
    lon = lon0 + math.atan2(y * sin_c, c * cos_lat0 * cos_c - x * sin_lat0 * sin_c)
    return math.degrees(lat), math.degrees(lon)


def project(ref_lat_deg: float, ref_lon_deg: float, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """North, east (m) of a point from a reference point: the inverse of `reproject` (map_projection_project)."""
    lat0 = math.radians(ref_lat_deg)
    lon0 = math.radians(ref_lon_deg)
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    sin_lat, cos_lat = math.sin(lat), math.cos(lat)
    cos_d_lon = math.cos(lon - lon0)
    arg = max(-1.0, min(1.0, sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_d_lon))
    c = math.acos(arg)
    k = 1.0 if abs(c) < 1e-12 else c / math.sin(c)
    north = k * (cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_d_lon) * EARTH_RADIUS_M
    east = k * cos_lat * math.sin(lon - lon0) * EARTH_RADIUS_M
    return north, east


_project = np.vectorize(project, otypes=[float, float])
_reproject = np.vectorize(reproject, otypes=[float, float])


def geodetic_to_enu(lat: np.ndarray | float, lon: np.ndarray | float, alt: np.ndarray | float,
                    origin: tuple[float, float, float]) -> np.ndarray:
    """Geodetic points -> show frame (..., 3) relative to `origin` = (lat, lon, alt)."""
    lat0, lon0, alt0 = origin
    north, east = _project(lat0, lon0, lat, lon)
    return np.stack(np.broadcast_arrays(east, north, np.asarray(alt, float) - alt0), axis=-1)


def enu_to_geodetic(enu: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    """Show frame (..., 3) -> (..., 3) of (lat, lon, alt); the inverse of `geodetic_to_enu`."""
    lat0, lon0, alt0 = origin
    enu = np.asarray(enu, float)
    lat, lon = _reproject(lat0, lon0, enu[..., 1], enu[..., 0])
    return np.stack([lat, lon, alt0 + enu[..., 2]], axis=-1)


def enu_to_ned(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Show-frame points (..., 3) -> a vehicle's NED, whose origin (its home) is `origin` (show frame)."""
    d = np.asarray(points, float) - np.asarray(origin, float)
    return np.stack([d[..., 1], d[..., 0], -d[..., 2]], axis=-1)


def ned_to_enu(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """A vehicle's NED points (..., 3) -> show frame, given its NED origin in the show frame."""
    p = np.asarray(points, float)
    return np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1) + np.asarray(origin, float)


def enu_to_ned_vector(vectors: np.ndarray) -> np.ndarray:
    """Velocities or other free vectors (..., 3): ENU -> NED (no origin)."""
    v = np.asarray(vectors, float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def heading_axes(heading_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(right, forward) unit vectors in the show frame for a compass heading (deg, clockwise from north).

    `forward` points along the heading; `right` is 90 degrees clockwise from it, so a viewer
    looking along the heading has `right` on their right. Heading 0: forward north, right east.
    """
    h = math.radians(heading_deg)
    forward = np.array([math.sin(h), math.cos(h), 0.0])
    right = np.array([math.cos(h), -math.sin(h), 0.0])
    return right, forward
