"""How the fleet manager flies: the numbers every room of the flight reads (a leaf module)."""

from __future__ import annotations

from dataclasses import dataclass

from clipswarm_gcs.fleet.policy import Policy


@dataclass
class FlightOptions:
    """How the manager flies; every number here is a command-line option of `fly`."""

    rate_hz: float = 20.0
    policy: Policy = Policy.REFORM
    connect_timeout_s: float = 15.0
    preflight_timeout_s: float = 15.0
    min_battery_pct: float = 30.0
    home_tolerance_m: float = 2.0  # a vehicle may boot this far from its home in the fleet file
    link_timeout_s: float = 1.5
    max_deviation_m: float = 3.0  # off its setpoint by more than this (for off_track_grace_s): a fault
    off_track_grace_s: float = 0.5
    pre_stream_s: float = 1.0  # setpoints stream this long before offboard is started
    takeoff_tolerance_m: float = 0.5
    takeoff_timeout_s: float = 40.0
    land_timeout_s: float = 90.0
    policy_hold_s: float = 3.0  # the others hold at least this long before they land
    arm_tries: int = 3
    telemetry_hz: float | None = None  # local position rate; None: 30 Hz up to 20 vehicles, 10 Hz above

    def rates(self, vehicles: int) -> tuple[float, float, float, float]:
        """(local position, global position, attitude, landed state) rates to ask each vehicle for."""
        small = vehicles <= 20
        return (self.telemetry_hz or (30.0 if small else 10.0), 5.0 if small else 2.0, 5.0 if small else 1.0,
                5.0 if small else 2.0)
