"""Flying the fleet (manager, vehicle, policy); its file's schema (vehicles, show geometry, limits) is
`clipswarm_gcs.fleet_file`, below both planning and flying."""
