"""The fake fleet a fleet file's `sitl: {kind: fake}` section asks for, laid out exactly as the file says.

Each listed vehicle becomes one fake PX4 (`clipswarm_gcs.sim`) that boots at its home,
has the file's sysid and sends to the port of its URL, so the ground station connects
to it exactly as it would to PX4 SITL. Faults are keyed by sysid or name; `"*"` gives
every vehicle the same ones (e.g. packet loss). `sitl: {kind: px4}` starts real PX4 instead:
`clipswarm_gcs.fleet.px4_sitl`.
"""

from __future__ import annotations

from urllib.parse import urlsplit

from clipswarm_gcs import px4
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import FakeSitl, FleetConfig
from clipswarm_gcs.sim.faults import Faults
from clipswarm_gcs.sim.fleet import FakeFleet, VehicleSpec
from clipswarm_gcs.sim.geo import GeoPoint

ALL = "*"
LOCAL_HOSTS = ("127.0.0.1", "localhost")
"""Hosts of URLs that simulated vehicles on this machine send to."""


def url_port(url: str) -> int:
    """The UDP/TCP port of a MAVSDK connection URL."""
    try:
        port = urlsplit(url).port
    except ValueError:
        port = None
    if port is None:
        raise UserError(f"connection URL {url!r} has no port; write it like udpin://127.0.0.1:14540")
    return port


def fake_faults(config: FleetConfig) -> dict[int, Faults]:
    """Each vehicle's faults from `sitl.faults` (keys: sysid, name or "*")."""
    assert isinstance(config.sitl, FakeSitl)
    by_name = {v.name: v.sysid for v in config.vehicles}
    sysids = set(config.sysids)
    out: dict[int, Faults] = {}
    base = config.sitl.faults.get(ALL)
    for key, faults in config.sitl.faults.items():
        if key == ALL:
            continue
        sid = by_name.get(key) if isinstance(key, str) and not key.isdigit() else int(key)
        if sid not in sysids:
            raise UserError(f"sitl.faults names {key!r}, which is no vehicle of the fleet file "
                            f"(sysids {sorted(sysids)}; names {', '.join(by_name)})")
        merged = base.model_dump(exclude_defaults=True) if base else {}
        merged.update(faults.model_dump(exclude_defaults=True))
        out[sid] = Faults.model_validate(merged)
    for sid in sysids:
        out.setdefault(sid, base or Faults())
    return out


def fake_fleet(config: FleetConfig) -> FakeFleet:
    """A FakeFleet (not started) for a fleet file with `sitl: {kind: fake}`."""
    if not isinstance(config.sitl, FakeSitl):
        raise UserError("this fleet file has no `sitl: {kind: fake}` section, so there is no fake fleet to start")
    faults = fake_faults(config)
    origin = config.show.origin
    geo = GeoPoint(origin.lat, origin.lon, origin.alt) if origin is not None else \
        GeoPoint(px4.SITL_HOME_LAT_DEG, px4.SITL_HOME_LON_DEG, px4.SITL_HOME_ALT_M)
    specs = []
    for v, home in zip(config.vehicles, config.homes()):
        host = urlsplit(v.url).hostname
        if host not in LOCAL_HOSTS:
            raise UserError(f"{v.name}: the fake fleet runs on this machine only; its url {v.url} must use "
                            "127.0.0.1")
        try:
            specs.append(VehicleSpec(sysid=v.sysid, gcs_port=url_port(v.url), bind_port=0,
                                     home_offset_m=(float(home[1]), float(home[0])), faults=faults[v.sysid],
                                     params=config.sitl.params))
        except ValueError as err:
            raise UserError(f"sitl section: {err}".replace("\n", " ")) from None
    return FakeFleet(specs, origin=geo, seed=config.sitl.seed)
