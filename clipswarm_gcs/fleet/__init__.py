"""The fleet: its file (`config`: vehicles, show geometry, limits), and flying it (manager, vehicle, policy)."""

from clipswarm_gcs.fleet.config import FleetConfig, Limits, ShowGeometry, load_fleet

__all__ = ["FleetConfig", "Limits", "ShowGeometry", "load_fleet"]
