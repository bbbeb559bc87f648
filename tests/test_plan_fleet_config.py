"""The fleet/show file: sample files load, defaults hold, mistakes name the file and the field."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import TRACKED_LIMITS, FleetConfig
from clipswarm_gcs.pipeline import load_fleet
from clipswarm_gcs.sitl.layout import DEFAULT_GRID_SPACING
from clipswarm_gcs.sitl.section import demo_fleet, grid_vehicles, sitl_fleet_config, sitl_section

SITL = Path(__file__).resolve().parents[1] / "sitl"


def test_fake_fleet_file_is_the_builtin_demo_fleet():
    config = load_fleet(SITL / "fleet-fake.yaml")
    assert config == demo_fleet()
    assert sitl_section(config).kind == "fake" and sitl_section(config).count == len(config.vehicles) == 8
    assert [v.url for v in config.vehicles] == [f"udpin://127.0.0.1:{14540 + i}" for i in range(8)]
    assert config.sysids == list(range(1, 9))
    assert config.limits.min_separation == 3.0 and config.limits.max_altitude == 150.0


def test_px4_fleet_file_has_instances_and_geodetic_homes():
    config = load_fleet(SITL / "fleet-px4.yaml")
    assert config.sitl is None and config.sysids == [1, 2, 3, 4, 5]
    geo = config.homes_geodetic()
    assert geo[2].tolist() == pytest.approx([47.397742, 8.545594, 488.0])  # instance 2 at the show origin
    back = FleetConfig.from_dict({"show": {"origin": {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}},
                                  "vehicles": [{"url": v.url, "sysid": v.sysid,
                                                "home": {"lat": float(g[0]), "lon": float(g[1]), "alt": float(g[2])}}
                                               for v, g in zip(config.vehicles, geo)]})
    np.testing.assert_allclose(back.homes(), config.homes(), atol=1e-6)


def test_twelve_vehicle_px4_fleet_file_follows_px4s_ports_and_tracked_limits():
    config = load_fleet(SITL / "fleet-px4-12.yaml")
    assert config.sitl is None and config.sysids == list(range(1, 13))
    ports = [int(v.url.rsplit(":", 1)[1]) for v in config.vehicles]
    assert ports == list(range(14540, 14550)) + [14549, 14549]  # instance i: 14540 + i, 14549 from instance 9 on
    homes = config.homes()
    d = np.linalg.norm(homes[:, None] - homes[None], axis=-1) + np.eye(12) * 1e9
    assert d.min() >= config.limits.min_separation + 2 * config.limits.tracking_allowance
    for key, value in TRACKED_LIMITS.items():
        assert getattr(config.limits, key) == value
    assert load_fleet(SITL / "fleet-px4.yaml").limits == config.limits


def test_sitl_count_generates_a_ground_grid():
    config = sitl_fleet_config({"sitl": {"kind": "fake", "count": 12}})
    homes = config.homes()
    assert len(homes) == 12 and np.allclose(homes[:, 2], 0.0)
    d = np.linalg.norm(homes[:, None] - homes[None], axis=-1) + np.eye(12) * 1e9
    assert d.min() == pytest.approx(DEFAULT_GRID_SPACING)
    ports = [int(v.url.rsplit(":", 1)[1]) for v in config.vehicles]
    assert ports[:10] == list(range(14540, 14550)) and ports[10:] == [14549, 14549]  # PX4: >= 10 share 14549
    single = grid_vehicles(4, single_port=True, port_base=15000)
    assert {v.url for v in single} == {"udpin://127.0.0.1:15000"} and [v.sysid for v in single] == [1, 2, 3, 4]
    big = grid_vehicles(300)
    assert len({(v.url, v.sysid) for v in big}) == 300 and max(v.sysid for v in big) == 254


@pytest.mark.parametrize("data, message", [
    ({}, "no vehicles"),
    ({"sitl": {"kind": "fake", "count": 2}, "limits": {"min_separation": 0}},
     "limits.min_separation: Input should be greater than 0"),
    ({"sitl": {"kind": "fake", "count": 2}, "limits": {"max_jerk": -2}}, "limits.max_jerk"),
    ({"sitl": {"kind": "fake", "count": 2}, "limits": {"min_altitude": 50, "max_altitude": 40}},
     "min_altitude 50.0 must be below"),
    ({"sitl": {"kind": "fake", "count": 2}, "show": {"plane": "diagonal"}}, "show.plane"),
    ({"sitl": {"kind": "fake", "count": 2}, "show": {"layer_spacing": 2}}, "layer_spacing"),
    ({"sitl": {"kind": "fake", "count": 2}, "shows": {}}, "shows: unknown field"),
    ({"sitl": {"kind": "fake", "count": 2}, "show": {"origin": {"lat": 47, "lon": 8, "altitude": 488}}},
     "show.origin.altitude: unknown field"),
    ({"sitl": {"kind": "real", "count": 2}}, "sitl.kind: 'real' is none of 'fake', 'px4'"),
    ({"sitl": "px4"}, "sitl: must be a mapping such as {kind: fake"),
    ({"sitl": {"kind": "px4", "count": 2}}, "sitl.count: unknown field"),
    ({"sitl": {"kind": "px4"}, "show": {"origin": {"lat": 47.0, "lon": 8.0}}}, "vehicle i is PX4 SITL instance i"),
    ({"vehicles": [{"url": "http://x", "sysid": 1, "home": {"east": 0, "north": 0}}]}, "not a MAVSDK connection URL"),
    ({"vehicles": [{"url": "udpin://127.0.0.1:1", "sysid": 1, "home": {"east": 0}}]}, "vehicles.0.home"),
    ({"vehicles": [{"url": "udpin://127.0.0.1:1", "sysid": 1, "home": {"lat": 47.0, "lon": 8.0}}]}, "need show.origin"),
    ({"vehicles": [{"url": "udpin://127.0.0.1:1", "sysid": 1, "home": {"east": 0, "north": 0}},
                   {"url": "udpin://127.0.0.1:1", "sysid": 1, "home": {"east": 9, "north": 0}}]}, "same url and sysid"),
    ({"vehicles": [{"url": "udpin://127.0.0.1:1", "sysid": 1, "home": {"east": 0, "north": 0}},
                   {"url": "udpin://127.0.0.1:2", "sysid": 2, "home": {"east": 2, "north": 0}}]}, "2.00 m apart"),
    ({"vehicles": [{"url": "udpin://127.0.0.1:1", "sysid": 1, "home": {"east": 0, "north": 0}},
                   {"url": "udpin://127.0.0.1:2", "sysid": 2, "home": {"east": 4, "north": 0}}]},
     "4.00 m apart, closer than 5 m (limits.min_separation 3 m + 2 x limits.tracking_allowance 1 m)"),
])
def test_mistakes_name_the_file_and_field(tmp_path, data, message):
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(UserError) as err:
        load_fleet(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_faults_are_per_vehicle_and_checked_by_the_fake_autopilot_model():
    faults = {2: {"link_lost_at": 12.5}, "drone-3": {"refuse_arming": True}}
    config = sitl_fleet_config({"sitl": {"kind": "fake", "count": 3, "faults": faults}})
    assert sitl_section(config).faults[2].link_lost_at == 12.5 and sitl_section(config).faults["drone-3"].refuse_arming
    with pytest.raises(UserError, match="sitl.faults.2.link_lost_after: unknown field"):
        sitl_fleet_config({"sitl": {"kind": "fake", "count": 3, "faults": {2: {"link_lost_after": 1}}}})


def test_the_schema_is_a_leaf_below_planning_and_flying():
    """Planning and flying both import the fleet file's schema; it must import neither back, nor
    the simulator, not even while it checks homes against a geofence."""
    code = ("import sys; from clipswarm_gcs.fleet_file import FleetConfig; "
            "FleetConfig.from_dict({'vehicles': [{'url': 'udpin://127.0.0.1:1', 'sysid': s, "
            "'home': {'east': 9 * s, 'north': 0}} for s in (1, 2)], "
            "'limits': {'geofence': [[-50, -50], [50, -50], [50, 50], [-50, 50]]}}); "
            "print(sorted(m for m in sys.modules if m.split('.')[:2] in (['clipswarm_gcs', 'fleet'], "
            "['clipswarm_gcs', 'planning'], ['clipswarm_gcs', 'sitl'])))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=SITL.parent).stdout
    assert out.strip() == "[]"
