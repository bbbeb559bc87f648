"""One earth model for both sides of the link: the ground station reads a fake PX4's latitudes and
longitudes back into the metres the fake flew, to the millimetre across a 1 km show."""

from __future__ import annotations

import numpy as np
import pytest

from clipswarm_gcs import px4
from clipswarm_gcs.frames import GeoPoint
from clipswarm_gcs.fleet.preflight import start_of
from clipswarm_gcs.fleet.vehicle import VehicleState
from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.sitl.fake.autopilot import FakeAutopilot

ORIGIN = GeoPoint(*px4.SITL_HOME)
MM = 1e-3
KM_OUT = [(1000.0, 0.0), (0.0, 1000.0), (-600.0, 800.0), (707.1, -707.1)]
"""(north, east) of points 1 km from the show origin, every way round."""


def fleet(north: float, east: float) -> FleetConfig:
    return FleetConfig.from_dict({"show": {"origin": ORIGIN}, "vehicles": [
        {"url": "udpin://127.0.0.1:14540", "sysid": 1, "home": {"east": east, "north": north}}]})


def reported(autopilot: FakeAutopilot, ned: tuple[float, float, float]) -> VehicleState:
    """What the ground station knows of a fake vehicle at `ned`: its NED and where it says it is."""
    where = autopilot.geodetic(*ned)
    return VehicleState(autopilot.sysid, "drone-1", ned=ned, global_pos=(where.lat, where.lon, where.alt, -ned[2]))


@pytest.mark.parametrize("north, east", KM_OUT)
def test_a_point_1km_out_is_where_the_fake_flew(north, east):
    """A fake booted at the show origin flies 1 km out and 25 m up; the ground station turns its
    latitude and longitude into the show frame: the same point."""
    config = fleet(0.0, 0.0)
    _, here = start_of(reported(FakeAutopilot(1, ORIGIN, 0.0), (north, east, -25.0)), config)
    np.testing.assert_allclose(here, [east, north, 25.0], atol=MM)


@pytest.mark.parametrize("north, east", KM_OUT)
def test_a_vehicle_booted_1km_out_is_found_at_its_home(north, east):
    """The fake boots a vehicle at its fleet-file home as the fake fleet does (the origin's map
    projection); the ground station finds its NED origin from its position: that home, while the
    vehicle stands a little off it."""
    config = fleet(north, east)
    boot = ORIGIN.offset(north, east)
    origin, here = start_of(reported(FakeAutopilot(1, boot, 0.0), (0.3, -0.4, -0.05)), config)
    np.testing.assert_allclose(origin, config.homes()[0], atol=MM)
    np.testing.assert_allclose(here, config.homes()[0] + [-0.4, 0.3, 0.05], atol=MM)


def test_a_geodetic_home_is_where_px4_boots_from_it():
    """A home given as latitude/longitude (or sent to PX4 SITL as PX4_HOME_LAT/LON) is read into
    the show frame by the same projection that the fake boots by."""
    boot = ORIGIN.offset(-600.0, 800.0)
    config = FleetConfig.from_dict({"show": {"origin": ORIGIN}, "vehicles": [
        {"url": "udpin://127.0.0.1:14540", "sysid": 1, "home": {"lat": boot.lat, "lon": boot.lon}}]})
    np.testing.assert_allclose(config.homes()[0], [800.0, -600.0, 0.0], atol=MM)
    np.testing.assert_allclose(config.homes_geodetic()[0], [boot.lat, boot.lon, boot.alt], atol=1e-9)
