"""clipswarm-gcs: text -> drone-swarm formation -> PX4 flight."""
__version__ = "0.1.0"
