"""The fleet file's `sitl:` section: which simulated vehicles `fly` starts, and the vehicles laid out for them.

The section belongs to this wing: the product's schema (`clipswarm_gcs.fleet_file`) keeps it as the
mapping it was given. `sitl_fleet_config(data, path)` checks the section, lays out the vehicles of a
file that lists none (`grid_vehicles`: numbered like PX4 SITL instances, on a ground grid), checks
a listed fleet against the section, and validates the rest as the product's `FleetConfig`, whose
`sitl` then holds the checked section; `sitl_section(config)` reads it back. Mistakes are one
`UserError` naming the file and the field.

    sitl: {kind: fake, count: 8, port_base: 14540, single_port: false, seed: 0, spacing: 7.5,
           faults: {all: {packet_loss_pct: 5}, 3: {link_lost_at: 12}}, params: {MPC_TKO_SPEED: 3}}
    sitl: {kind: px4, build: PX4-Autopilot/build/px4_sitl_default, params: {}}
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (BaseModel, ConfigDict, Discriminator, Field, PositiveFloat, Tag, TypeAdapter,
                      ValidationError)

from clipswarm_gcs import px4
from clipswarm_gcs.frames import GeoPoint
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import TRACKED_LIMITS, FleetConfig, Home, Vehicle, describe_error
from clipswarm_gcs.sitl.fake.faults import ALL, Faults, assign_faults
from clipswarm_gcs.sitl.layout import DEFAULT_GRID_SPACING, sitl_layout

DEMO_FLEET_SIZE = 8
LOCAL_HOSTS = ("127.0.0.1", "localhost")
"""Hosts of URLs that simulated vehicles on this machine send to."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class FakeSitl(_Model):
    """A fake fleet (`clipswarm_gcs.sitl.fake`) to start before flying. `faults`: per vehicle (sysid or
    name, `all` for every one) the fake autopilot's `Faults` (e.g. `{3: {link_lost_at: 12}, drone-2:
    {refuse_arming: true}}`); `params`: PX4 parameters every fake vehicle boots with (e.g.
    `{MPC_TKO_SPEED: 3}`). More than `px4.MAX_SYSTEM_ID` vehicles can be planned, not flown."""

    kind: Literal["fake"] = "fake"
    count: int = Field(ge=1)
    port_base: int = Field(default=px4.API_PORT_BASE, ge=1024, le=60000)
    single_port: bool = False
    seed: int = 0
    spacing: PositiveFloat = DEFAULT_GRID_SPACING
    faults: dict[int | str, Faults] = Field(default_factory=dict)
    params: dict[str, float] = Field(default_factory=dict)

    def vehicle_faults(self, vehicles: list[Vehicle]) -> dict[int, Faults]:
        """Each vehicle's faults by sysid: `all` first, then each vehicle's own added to them."""
        entries = sorted(((key, f.model_dump(exclude_unset=True)) for key, f in self.faults.items()),
                         key=lambda entry: entry[0] != ALL)
        try:
            return assign_faults(entries, [v.sysid for v in vehicles], {v.name: v.sysid for v in vehicles})
        except ValueError as err:
            raise UserError(f"sitl.faults {err}") from None


class Px4Sitl(_Model):
    """PX4 SITL SIH instances to start before flying, one per listed vehicle: vehicle i is instance i,
    so it needs PX4's sysid and port for i. `build`: PX4's build folder (`make px4_sitl_default` in
    PX4-Autopilot makes build/px4_sitl_default, which runs SIH), relative to the fleet file; if left
    out, the environment variable CLIPSWARM_PX4_BUILD names it. `params`: PX4 parameters every
    instance boots with."""

    kind: Literal["px4"]
    build: Path | None = None
    params: dict[str, float] = Field(default_factory=dict)


def _sitl_kind(value: Any) -> str:
    """The `sitl:` section's kind; `fake` when the file leaves it out."""
    return value.get("kind", "fake") if isinstance(value, dict) else getattr(value, "kind", None)


SitlSection = FakeSitl | Px4Sitl
_SECTION: TypeAdapter[SitlSection] = TypeAdapter(
    Annotated[Annotated[FakeSitl, Tag("fake")] | Annotated[Px4Sitl, Tag("px4")], Discriminator(_sitl_kind)])


def _describe(error: Any) -> str:
    loc = ["sitl", *error["loc"][1:]] if error["loc"][:1] in (("fake",), ("px4",)) else ["sitl", *error["loc"]]
    if error["type"] == "union_tag_invalid":
        return f"sitl.kind: {error['ctx']['tag']!r} is none of {error['ctx']['expected_tags']}"
    if error["type"] == "union_tag_not_found":
        return "sitl: must be a mapping such as {kind: fake, count: 8} or {kind: px4, build: PATH}"
    return describe_error(error, loc)


def parse_section(raw: Any, source: str = "fleet file") -> SitlSection:
    """The `sitl:` mapping, checked; errors become one `UserError` naming `source` and the fields."""
    try:
        return _SECTION.validate_python(raw)
    except ValidationError as err:
        raise UserError(f"{source}: " + "; ".join(_describe(e) for e in err.errors())) from None


def sitl_section(config: FleetConfig) -> SitlSection:
    """The `sitl:` section of a fleet file that has one (as `sitl_fleet_config` checked it)."""
    if config.sitl is None:
        raise UserError("this fleet file has no `sitl:` section, so there are no simulated vehicles to start")
    return parse_section(config.sitl)


def sitl_fleet_config(data: dict[str, Any], path: str | Path | None = None,
                      source: str | None = None) -> FleetConfig:
    """A fleet file's mapping with a `sitl:` section as the product's `FleetConfig`: the section
    checked (a PX4 build folder taken relative to the file at `path`), the vehicles laid out if the
    file lists none, and a listed fleet checked against the section."""
    source = source or str(path or "fleet file")
    section = parse_section(data["sitl"], source)
    if isinstance(section, Px4Sitl) and section.build is not None and path is not None:
        section.build = Path(path).parent / section.build.expanduser()
    vehicles = data.get("vehicles")
    if not vehicles:
        if isinstance(section, Px4Sitl):
            raise UserError(f"{source}: no vehicles: list them under `vehicles` (for `sitl: {{kind: px4}}`: "
                            "vehicle i is PX4 SITL instance i)")
        vehicles = grid_vehicles(section.count, spacing=section.spacing, port_base=section.port_base,
                                 single_port=section.single_port)
    elif isinstance(section, FakeSitl) and isinstance(vehicles, list) and section.count != len(vehicles):
        raise UserError(f"{source}: sitl.count is {section.count} but {len(vehicles)} vehicles are listed")
    return FleetConfig.from_dict({**data, "vehicles": vehicles, "sitl": section.model_dump()}, source)


def grid_vehicles(count: int, *, spacing: float = DEFAULT_GRID_SPACING, port_base: int = px4.API_PORT_BASE,
                  single_port: bool = False, host: str = "127.0.0.1") -> list[Vehicle]:
    """`count` vehicles laid out as `sitl fake` lays out its own (`sitl_layout`): numbered like PX4
    SITL instances 0..count-1, sysid i+1 on PX4's API port for instance i (shifted to `port_base`),
    or all on `port_base` when `single_port` (told apart by sysid), homes on a centred grid.
    Beyond `px4.MAX_SYSTEM_ID` vehicles (large fleets for planning only) vehicle i gets
    port_base + i and sysid i % MAX_SYSTEM_ID + 1."""
    if single_port and count > px4.MAX_SYSTEM_ID:
        raise UserError(f"one port tells at most {px4.MAX_SYSTEM_ID} vehicles apart (by sysid); "
                        f"{count} need single_port: false")
    out = []
    for s in sitl_layout(count, spacing, port_base=port_base, single_port=single_port):
        port, sysid = s.port, s.sysid
        if s.instance >= px4.MAX_SYSTEM_ID:
            port, sysid = port_base + s.instance, s.instance % px4.MAX_SYSTEM_ID + 1
        out.append(Vehicle(name=f"drone-{s.instance + 1}", url=f"udpin://{host}:{port}", sysid=sysid,
                           home=Home(east=round(s.east, 3), north=round(s.north, 3))))
    return out


def grid_fleet(count: int, **sections: Any) -> FleetConfig:
    """A fake SITL fleet of `count` vehicles on a ground grid (PX4 SITL ports and sysids), with the
    fleet file's other `sections` (show, limits, ...)."""
    return sitl_fleet_config({"sitl": {"kind": "fake", "count": count}, **sections}, source="generated fleet")


def demo_fleet() -> FleetConfig:
    """The built-in fleet for demos and `plan` without --fleet: what sitl/fleet-fake.yaml holds
    (8 fake vehicles on a 7.5 m grid, the show frame anchored at PX4 SITL's default home)."""
    return grid_fleet(DEMO_FLEET_SIZE, show={"origin": GeoPoint(*px4.SITL_HOME)}, limits=dict(TRACKED_LIMITS))
