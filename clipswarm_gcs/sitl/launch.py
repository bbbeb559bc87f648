"""What a fleet file's `sitl:` section starts: a fake fleet, or PX4 SITL instances (`px4_fleet`).

Each listed vehicle of a `sitl: {kind: fake}` file becomes one fake PX4 (`clipswarm_gcs.sitl.fake`)
that boots at its home, has the file's sysid and sends to the port of its URL, so the ground
station connects to it exactly as it would to PX4 SITL. Faults are keyed by sysid or name; `all`
gives every vehicle the same ones (e.g. packet loss).
"""

from __future__ import annotations

from urllib.parse import urlsplit

from clipswarm_gcs import px4
from clipswarm_gcs.frames import GeoPoint
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import FleetConfig, url_port
from clipswarm_gcs.sitl.fake.faults import Faults
from clipswarm_gcs.sitl.fake.fleet import FakeFleet, VehicleSpec
from clipswarm_gcs.sitl.px4_fleet import Px4Fleet, px4_fleet
from clipswarm_gcs.sitl.section import LOCAL_HOSTS, FakeSitl, Px4Sitl, sitl_section


def sitl_fleet(config: FleetConfig) -> FakeFleet | Px4Fleet:
    """The fleet the file's `sitl:` section asks for, checked (faults, build, sysids, ports), not started."""
    return px4_fleet(config) if isinstance(sitl_section(config), Px4Sitl) else fake_fleet(config)


def fake_fleet(config: FleetConfig) -> FakeFleet:
    """A FakeFleet (not started) for a fleet file with `sitl: {kind: fake}`."""
    section = sitl_section(config)
    if not isinstance(section, FakeSitl):
        raise UserError("this fleet file has no `sitl: {kind: fake}` section, so there is no fake fleet to start")
    faults = section.vehicle_faults(config.vehicles)
    specs = []
    for v, home in zip(config.vehicles, config.homes()):
        host = urlsplit(v.url).hostname
        if host not in LOCAL_HOSTS:
            raise UserError(f"{v.name}: the fake fleet runs on this machine only; its url {v.url} must use "
                            "127.0.0.1")
        try:
            specs.append(VehicleSpec(sysid=v.sysid, gcs_port=url_port(v.url), bind_port=0,
                                     home_offset_m=(float(home[1]), float(home[0])),
                                     faults=faults.get(v.sysid, Faults()), params=section.params))
        except ValueError as err:
            raise UserError(f"sitl section: {err}".replace("\n", " ")) from None
    return FakeFleet(specs, origin=config.show.origin or GeoPoint(*px4.SITL_HOME), seed=section.seed)
