"""Shared pieces of the fly/replay tests: a small fast fake fleet file and the real CLI as a process."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from clipswarm_gcs.colour import SHOW_WHITE, Colour
from clipswarm_gcs.frames import GeoPoint
from clipswarm_gcs.mission.analysis import closest_flown
from clipswarm_gcs.mission.record import MissionRecord
from clipswarm_gcs.sitl.fake.fleet import VehicleSpec, free_udp_ports

ORIGIN = {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}
FAST_PX4 = {"MPC_TKO_SPEED": 3.0, "MPC_Z_VEL_MAX_DN": 3.0, "MPC_LAND_SPEED": 2.0, "MPC_LAND_ALT2": 2.0,
            "COM_DISARM_LAND": 1.0}
"""Quick take-offs and landings, so that a whole flight takes seconds, not minutes."""
ORIGIN_POINT = GeoPoint(ORIGIN["lat"], ORIGIN["lon"], ORIGIN["alt"])
MIN_SEPARATION = 2.0


def write_fleet(path: Path, count: int = 5, *, faults: dict[Any, dict[str, Any]] | None = None,
                sitl: bool = True, hold: float = 2.0, size: float = 9.0, extra: dict[str, Any] | None = None) -> Path:
    """A small fleet on free ports: homes 5 m apart, a vertical show `size` m tall in front of them.

    Setpoints are kept 4 m apart (MIN_SEPARATION and the default tracking allowance, 1 m, on each
    side): the homes leave room for where the vehicles really boot, a few cm off."""
    ports = free_udp_ports(count)
    cols = 3
    vehicles = [{"name": f"drone-{i + 1}", "url": f"udpin://127.0.0.1:{port}", "sysid": i + 1,
                 "home": {"east": 5.0 * (i % cols) - 5.0, "north": 5.0 * (i // cols) - 2.5}}
                for i, port in enumerate(ports)]
    data: dict[str, Any] = {
        "version": 1,
        "vehicles": vehicles,
        "show": {"origin": ORIGIN, "plane": "vertical", "heading": 0, "center": [0, 8], "altitude": 3 + size / 2,
                 "size": size, "hold": hold, "layer_spacing": 2.5},
        "limits": {"min_separation": MIN_SEPARATION, "max_speed_xy": 4, "max_speed_up": 3, "max_speed_down": 3,
                   "max_acceleration": 3, "max_jerk": 6, "min_altitude": 2.5, "max_altitude": 40},
    }
    if sitl:
        data["sitl"] = {"kind": "fake", "count": count, "seed": 1, "faults": faults or {}, "params": FAST_PX4}
    data.update(extra or {})
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def formation_file(path: Path, positions: list[tuple[float, float]], prompt: str,
                   colour: Colour = SHOW_WHITE) -> Path:
    """A hand-made formation file (canvas positions, 0-100, y up), to fly without a search."""
    data = {"format": "clipswarm-gcs/formation", "version": 1, "positions": positions, "prompt": prompt,
            "score": 1.0, "contour": "hull", "scorer": "hand", "seed": 0, "params": {}, "history": [],
            "canvas": 100.0, "colour": colour.to_dict()}
    path.write_text(json.dumps(data))
    return path


def diamond_file(path: Path, robots: int = 5) -> Path:
    """A hand-made diamond formation (corners and centre)."""
    corners = [(50, 90), (10, 50), (50, 10), (90, 50), (50, 50), (30, 70), (70, 70), (30, 30), (70, 30)]
    return formation_file(path, corners[:robots], "a diamond")


def cli(*args: str) -> list[str]:
    return [sys.executable, "-c", "from clipswarm_gcs.cli import app; app()", *args]


HANG_S = 300.0
"""How long a CLI run in a test may take before it is taken for hung: a guard, not a bar (a flight takes
under a minute, and a loaded machine with the suite on four workers flies it slower)."""


def run_cli(*args: str, timeout: float = HANG_S) -> subprocess.CompletedProcess[str]:
    """The real command line in its own process (exit codes and all); never left running."""
    return subprocess.run(cli(*args), capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "COLUMNS": "160"})


def run_cli_at_phase(args: list[str], missions: Path, when: str, act: Callable[[subprocess.Popen[str]], None],
                     timeout: float = HANG_S) -> subprocess.CompletedProcess[str]:
    """Start the CLI, `act` on it once its record reports phase `when` (a flight's event, not a time),
    and wait for it to end; it is never left running."""
    return run_cli_at_phases(args, missions, [(when, act)], timeout)


def run_cli_at_phases(args: list[str], missions: Path,
                      acts: list[tuple[str, Callable[[subprocess.Popen[str]], None]]],
                      timeout: float = HANG_S) -> subprocess.CompletedProcess[str]:
    """Start the CLI and run each (phase, act) in turn: an act once the record reports its phase after the
    previous act's (a flight's events, not times); wait for it to end; it is never left running."""
    proc = subprocess.Popen(cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "COLUMNS": "160"})
    try:
        deadline = time.monotonic() + timeout
        seen, todo = 0, list(acts)
        while todo and time.monotonic() < deadline and proc.poll() is None:
            records = list(missions.glob("*/record.jsonl"))
            text = records[0].read_text() if records else ""
            at = text.find(f'"phase":"{todo[0][0]}"', seen)
            if at >= 0:
                todo.pop(0)[1](proc)
                seen = at + 1
            time.sleep(0.1)
        out, err = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def only_record(missions: Path) -> MissionRecord:
    records = sorted(missions.glob("*/record.jsonl"))
    assert len(records) == 1, records
    return MissionRecord.load(records[0])


def completed_flight(result: subprocess.CompletedProcess[str], missions: Path) -> MissionRecord:
    """The one record of a flight that must have completed (failing with the CLI's last words if not)."""
    assert result.returncode == 0, result.stderr[-3000:]
    rec = only_record(missions)
    assert rec.complete and rec.end["outcome"] == "completed"
    return rec


def min_separation_flown(rec: MissionRecord) -> float:
    """Closest approach of two vehicles, one of them in the air, from telemetry (as replay measures it)."""
    closest = closest_flown(rec)
    return math.inf if closest is None else closest.distance_m


def last_value(rec: MissionRecord, field: str, sysid: int) -> Any:
    rows = rec.telemetry.get(field, {}).get(sysid, [])
    return rows[-1][1] if rows else None


def ever(rec: MissionRecord, field: str, sysid: int, value: Any) -> bool:
    return any(r[1] == value for r in rec.telemetry.get(field, {}).get(sysid, []))


def fake_vehicles(fleet: Path, params: dict[int, dict[str, float]] | None = None) -> list[VehicleSpec]:
    """The fake vehicles of a fleet file written without a `sitl` section: each on its port and home,
    with the quick take-off and landing and its own `params`."""
    return [VehicleSpec(sysid=v["sysid"], gcs_port=int(v["url"].rsplit(":", 1)[1]),
                        home_offset_m=(v["home"]["north"], v["home"]["east"]),
                        params={**FAST_PX4, **(params or {}).get(v["sysid"], {})})
            for v in yaml.safe_load(fleet.read_text())["vehicles"]]
