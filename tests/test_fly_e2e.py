"""`fly "a diamond"` end to end: bundled scorer, real MAVSDK, the fake fleet over UDP loopback, replay."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from fly_support import completed_flight, ever, last_value, min_separation_flown, only_record, run_cli, write_fleet

from clipswarm_gcs.mission.analysis import closest_flown, touchdowns, tracking_errors
from clipswarm_gcs.mission.record import RECORD_NAME, MissionRecord
from clipswarm_gcs.planning.types import Plan

SEARCH = ["--budget", "120"]
SHOW_SIZE = 10.0  # metres; the search keeps its points far enough apart (2 m + 2 x 1 m tracking) for this size

TOUCHDOWN_M = 1.2
"""Farthest a wandering fake may touch down from home: PX4 SITL's true touchdowns were 0.20-0.95 m off, and
the fake's wander drifted one 0.98 m in a loaded run of the suite."""
one_flight = pytest.mark.xdist_group("fly_e2e")
"""The tests of the one flight below stay on one test worker, so that it flies once."""


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """One flight of five fake vehicles that wander as PX4 SITL does, shared by the tests below."""
    tmp = tmp_path_factory.mktemp("e2e")
    fleet = write_fleet(tmp / "fleet.yaml", 5, size=SHOW_SIZE, faults={"all": {"wander": True}})
    missions = tmp / "missions"
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), *SEARCH, "--seed", "0", "--missions",
                     str(missions), "--no-live")
    return result, fleet, missions, tmp


@pytest.mark.flight
@one_flight
def test_flies_the_diamond_and_lands_everyone(flown):
    result, fleet, missions, _ = flown
    rec = completed_flight(result, missions)
    plan = Plan.from_dict(rec.plan)
    assert plan.formations[0]["prompt"] == "a diamond"
    assert rec.header["meta"]["prompt"] == "a diamond"
    assert int(plan.active.sum()) == 5
    errors = {e.sysid: e for e in tracking_errors(rec)}
    assert sorted(errors) == [1, 2, 3, 4, 5]
    for e in errors.values():  # in formation: within 0.5 m of its target at the end of the hold
        assert e.hold_end_m < 0.5, e
        assert e.max_m < 1.5, e
    for sid in range(1, 6):
        assert ever(rec, "armed", sid, True)
        assert last_value(rec, "armed", sid) is False
        assert last_value(rec, "landed", sid) == "ON_GROUND"
    assert rec.end["summary"]["landed"] == [1, 2, 3, 4, 5] and rec.end["summary"]["unaccounted"] == []
    assert min_separation_flown(rec) > 1.5  # the plan keeps 2 m; tracking errors eat a little of it
    # each one settles on a low hover over its home and is flown down from there; it touches down near home
    # (the fake's wander, like PX4 SITL's hover, carries one up to about 1 m off on the way down now and then)
    assert {e["sysid"] for e in rec.events_of("settled") if e["detail"]["settled"]} == {1, 2, 3, 4, 5}
    landed_at = touchdowns(rec)
    assert sorted(landed_at) == [1, 2, 3, 4, 5] and max(landed_at.values()) < TOUCHDOWN_M, landed_at
    assert sorted(landed_at.values())[2] < 0.5, landed_at  # most of them within half a metre
    assert "bundled:shape-clip" in result.stderr
    assert (rec.path.parent / "plan.json").is_file() and (rec.path.parent / "skybrush.zip").is_file()


@pytest.mark.flight
@one_flight
def test_record_is_complete(flown):
    _, fleet, missions, _ = flown
    rec = only_record(missions)
    assert rec.fleet["text"] == fleet.read_text()
    assert rec.fleet["config"]["vehicles"][0]["sysid"] == 1
    assert json.loads(json.dumps(rec.plan)) == rec.plan
    for sid in range(1, 6):
        sp = rec.setpoints[sid]
        assert len(sp) > 100
        # one setpoint stream at 20 Hz: the median gap is the period
        gaps = sp[1:, 0] - sp[:-1, 0]
        assert abs(sorted(gaps)[len(gaps) // 2] - 0.05) < 0.01
        assert len(rec.track(sid)) > len(sp)  # telemetry at 30 Hz
        assert rec.telemetry["battery"][sid] and rec.telemetry["mode"][sid]
    whats = [e["what"] for e in rec.events]
    for what in ("connected", "preflight", "phase", "command"):
        assert what in whats
    phases = [e["detail"]["phase"] for e in rec.events if e["what"] == "phase"]
    assert phases[:3] == ["arming", "takeoff", "offboard"] and "hold" in phases
    assert phases[-3:] == ["descend", "settling", "landing"]


@pytest.mark.flight
@one_flight
def test_replay_reports_the_tracking_errors_and_draws(flown):
    _, _, missions, tmp = flown
    rec = only_record(missions)
    gif = tmp / "formation.gif"
    # one frame a second: the animation is drawn and written, not watched (each frame costs a tenth of a second)
    result = run_cli("replay", str(rec.path.parent), "--animate", str(gif), "--fps", "1")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "tracking error" in result.stderr and "outcome completed" in result.stderr
    errors = tracking_errors(rec)
    assert sorted(e.sysid for e in errors) == [1, 2, 3, 4, 5]
    for e in errors:
        assert f"{e.mean_m:.3f}" in result.stderr and f"{e.max_m:.3f}" in result.stderr
    assert "touchdown m" in result.stderr
    flown = closest_flown(rec)
    assert f"flown {flown.distance_m:.2f} m" in result.stderr
    assert f"closest pair: planned {Plan.from_dict(rec.plan).safety.min_distance:.2f} m" in result.stderr
    assert (rec.path.parent / "replay" / "tracks.png").stat().st_size > 10_000
    assert (rec.path.parent / "replay" / "errors.png").stat().st_size > 10_000
    assert gif.read_bytes()[:6] == b"GIF89a"


@pytest.mark.flight
@one_flight
def test_record_cut_mid_file_replays_up_to_the_cut(flown):
    _, _, missions, tmp = flown
    full = only_record(missions)
    data = full.path.read_bytes()
    cut_dir = tmp / "cut"
    cut_dir.mkdir()
    (cut_dir / RECORD_NAME).write_bytes(data[: int(len(data) * 0.6)])  # mid-line, mid-flight
    cut = MissionRecord.load(cut_dir)
    assert cut.truncated and cut.end is None and cut.plan == full.plan
    assert 0 < sum(map(len, cut.setpoints.values())) < sum(map(len, full.setpoints.values()))
    result = run_cli("replay", str(cut_dir))
    assert result.returncode == 0, result.stderr[-3000:]
    assert "cut off" in result.stderr and "tracking error" in result.stderr
    errors = tracking_errors(cut)
    assert sorted(e.sysid for e in errors) == [1, 2, 3, 4, 5]
    for e in errors:
        assert math.isfinite(e.mean_m) and f"{e.max_m:.3f}" in result.stderr


@pytest.mark.flight
@one_flight
def test_replay_fly_flies_the_recorded_setpoints_again(flown):
    _, fleet, missions, tmp = flown
    rec = only_record(missions)
    again = tmp / "again"
    result = run_cli("replay", str(rec.path.parent), "--fly", "--fleet", str(fleet), "--missions", str(again),
                     "--no-live")
    assert result.returncode == 0, result.stderr[-3000:]
    second = only_record(again)
    assert second.end["outcome"] == "completed"
    assert second.header["meta"]["replay_of"] == str(rec.path)
    errors = tracking_errors(second)
    assert sorted(e.sysid for e in errors) == sorted(e.sysid for e in tracking_errors(rec)) == [1, 2, 3, 4, 5]
    for e in errors:
        assert e.max_m < 1.5, e
    # the same path: the re-flown setpoints span as long a stretch of plan time (how long each waited to settle over home
    # before coming down depends on its wander, not on the plan)
    for sid in (1, 2, 3, 4, 5):
        first, flown_again = rec.setpoints[sid][:, 1], second.setpoints[sid][:, 1]
        assert np.ptp(flown_again[np.isfinite(flown_again)]) == \
            pytest.approx(np.ptp(first[np.isfinite(first)]), abs=0.1), sid


def test_dry_run_plans_and_exports_without_connecting(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, sitl=False)  # nothing listens on its ports
    formation = tmp_path / "f.json"
    from fly_support import diamond_file

    diamond_file(formation)
    missions = tmp_path / "missions"
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation", str(formation), "--dry-run",
                     "--missions", str(missions))
    assert result.returncode == 0, result.stderr[-3000:]
    (run,) = missions.iterdir()
    assert {p.name for p in run.iterdir()} == {"formation.json", "plan.json", "skybrush.zip", "plan.png"}
    assert Plan.load(run / "plan.json").safety.ok
    assert "nothing connected" in result.stderr


@pytest.mark.flight
def test_vehicles_that_wander_as_px4_sitl_does_still_fly_the_show_apart_and_land_home(tmp_path):
    """Every fake vehicle hovers off its setpoints as PX4 SITL does (0.34 m mean): the show still
    completes, the tracking allowance keeps every pair apart, each lands near its home."""
    formation = Path(__file__).parent / "data" / "px4-sitl" / "diamond-5" / "formation.json"
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, size=20.0, faults={"all": {"wander": True}})
    missions = tmp_path / "missions"
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation", str(formation),
                     "--missions", str(missions), "--no-live")
    assert result.returncode == 0, result.stderr[-3000:]
    rec = only_record(missions)
    errors = tracking_errors(rec)
    assert max(e.hold_end_m for e in errors) > 0.05  # they really wander (the mean model holds to 0.01 m)
    assert max(e.max_m for e in errors) < 2.0
    assert min_separation_flown(rec) > 2.0  # MIN_SEPARATION: the planned 4 m leave room for the wander
    landed_at = touchdowns(rec)
    assert sorted(landed_at) == [1, 2, 3, 4, 5] and max(landed_at.values()) < TOUCHDOWN_M, landed_at  # down over home
