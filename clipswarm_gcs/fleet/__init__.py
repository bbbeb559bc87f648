"""Flying the fleet (manager, vehicle, policy); its file's schema (vehicles, show geometry, limits) is
`clipswarm_gcs.fleet_file`, below both planning and flying, and re-exported here."""

from clipswarm_gcs.fleet_file import FleetConfig, Limits, ShowGeometry, load_fleet

__all__ = ["FleetConfig", "Limits", "ShowGeometry", "load_fleet"]
