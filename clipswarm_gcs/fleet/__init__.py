"""Flying the fleet (manager, vehicle, policy). Its file's schema (vehicles, show geometry, limits) is
`clipswarm_gcs.fleet_file`, below both planning and flying; it is not imported here, so that reading the
flight's options (`fleet.options`) loads nothing else."""
