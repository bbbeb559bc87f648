"""Replay on a record made from a real plan, with known tracking errors put into its telemetry."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from rich.console import Console

from clipswarm_gcs.colour import NAMED, NEUTRAL
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.stream import PlanPath
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.mission.record import RECORD_NAME, MissionRecord, MissionWriter
from clipswarm_gcs.frames import enu_to_ned
from clipswarm_gcs.mission.analysis import (closest_flown, lights_flown, plan_times, tracking_allowance,
                                            tracking_errors)
from clipswarm_gcs.mission.refly import recorded_plan, rehomed
from clipswarm_gcs.mission.report import allowance_line, animate_record, errors_table, plot_record
from clipswarm_gcs.planning.planner import plan_show
from clipswarm_gcs.sitl.section import sitl_fleet_config

OFFSET = 0.25  # metres vehicle 1 flies north of its setpoint


class StepClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def plan():
    fleet = sitl_fleet_config({
        "sitl": {"count": 4, "spacing": 4.0},
        "show": {"origin": {"lat": 47.4, "lon": 8.5, "alt": 400}, "plane": "vertical", "center": [0, 8],
                 "altitude": 7, "size": 8, "hold": 2},
        "limits": {"min_separation": 2, "max_speed_xy": 4, "max_speed_up": 3, "max_acceleration": 3}})
    f = Formation(positions=np.array([(50, 90), (10, 50), (50, 10), (90, 50)], float), prompt="a diamond", score=1,
                  colour=NAMED["cyan"])
    return plan_show(fleet, [f])


def write_record(path, plan, *, complete=True, fleet=None, lead_s=0.0):
    """What the manager writes: setpoints at 20 Hz from the plan (sent `lead_s` ahead), telemetry at 30 Hz
    (vehicle 1 off by OFFSET)."""
    clock = StepClock()
    w = MissionWriter(path, meta={"command": "fly", "prompt": "a diamond"}, clock=clock, flush_interval=3600)
    w.fleet(None, "sitl: {count: 4}\n", plan.fleet if fleet is None else fleet)
    w.plan(plan.to_dict())
    p = PlanPath(plan)
    t_sp = np.union1d(np.arange(p.start, p.end, 0.05), [p.end])  # the stream ends on the plan's end
    t_tm = np.arange(p.start, p.end, 1 / 30)
    k = 0
    for t in np.union1d(t_sp, t_tm):
        clock.t = 10.0 + t  # mission time: the plan started 10 s into the record
        ned, vel, acc = p.ned_state(t)
        if np.isclose(t_sp, t).any():
            sent = p.ned_state(min(t + lead_s, p.end))
            w.setpoints([clock.t] * len(p.sysids), p.sysids, [t] * len(p.sysids), *sent)
        for i, sid in enumerate(p.sysids):
            if np.isclose(t_tm, t).any():
                off = OFFSET if sid == 1 else 0.0
                w.sample("ned", sid, ned[i, 0] + off, ned[i, 1], ned[i, 2], *vel[i])
        k += 1
        if k % 50 == 0:
            w.flush()
    if complete:
        w.close("completed")
    else:
        w.flush()
    return path


@pytest.fixture(scope="module")
def record(plan, tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / RECORD_NAME
    return MissionRecord.load(write_record(path, plan))


def test_tracking_errors_are_what_was_put_in(record):
    errors = {e.sysid: e for e in tracking_errors(record)}
    assert sorted(errors) == [1, 2, 3, 4]
    assert errors[1].mean_m == pytest.approx(OFFSET, abs=0.01) and errors[1].max_m == pytest.approx(OFFSET, abs=0.02)
    assert errors[1].hold_end_m == pytest.approx(OFFSET, abs=1e-3)
    assert errors[1].p99_m == pytest.approx(OFFSET, abs=0.02) and errors[2].p99_m <= errors[2].max_m
    for sid in (2, 3, 4):  # only the linear interpolation between 20 Hz setpoints
        assert errors[sid].max_m < 0.02 and errors[sid].hold_end_m < 1e-3
    assert errors[2].samples > 200


def test_replay_marks_the_vehicles_past_the_plans_tracking_allowance(record):
    allowance = tracking_allowance(record)
    assert allowance == record.plan["limits"]["tracking_allowance"] and allowance > OFFSET
    errors = tracking_errors(record)
    assert allowance_line(errors, {1: "drone-1"}, allowance) is None  # 0.25 m off is within the allowance
    line = allowance_line(errors, {1: "drone-1"}, OFFSET / 2)
    assert line.startswith(f"past the tracking allowance of {OFFSET / 2:g} m: drone-1 0.25 m (p99 0.25)")
    assert "2 " not in line.split(":")[1].split(";")[0]  # vehicles 2-4 track to 0.02 m: not named
    console = Console(record=True, width=160)
    console.print(errors_table(errors, {}, None, OFFSET / 2))
    rows = {line.split()[1]: line for line in console.export_text().splitlines() if line.strip()[:1] in "│┃"}
    assert "past" in rows["1"] and "past" not in rows["2"]


def test_plots_and_gif(record, tmp_path):
    files = plot_record(record, tmp_path / "plots")
    assert [f.name for f in files] == ["tracks.png", "errors.png"]
    assert all(f.read_bytes()[:4] == b"\x89PNG" for f in files)
    gif = animate_record(record, tmp_path / "show.gif", fps=2.0, speed=4.0)
    assert gif.read_bytes()[:6] == b"GIF89a"
    with pytest.raises(UserError, match=r"\.gif or \.mp4"):
        animate_record(record, tmp_path / "show.avi")


def test_the_animation_lights_the_vehicles_as_the_plan_did_then(record, plan):
    hold = next(p for p in plan.phases if p.name == "hold")
    transit = next(p for p in plan.phases if p.name == "transit")
    plan_t = np.array([(hold.t_start + hold.t_end) / 2, (transit.t_start + transit.t_end) / 2])
    followed = plan_times(record, np.array([0.0, *(10.0 + plan_t)]))  # the plan started 10 s into the record
    assert np.isnan(followed[0])  # before the stream: no plan followed
    np.testing.assert_allclose(followed[1:], plan_t, atol=1e-3)
    assert lights_flown(plan, followed) == [NEUTRAL, NAMED["cyan"], NEUTRAL]


@pytest.mark.skipif(shutil.which("ffmpeg") is not None, reason="ffmpeg is installed here")
def test_mp4_without_ffmpeg_says_what_to_do(record, tmp_path):
    with pytest.raises(UserError, match="needs ffmpeg"):
        animate_record(record, tmp_path / "show.mp4")


def test_recorded_plan_is_the_flown_part_of_the_plan(record, plan):
    again = recorded_plan(record)
    p = PlanPath(plan)
    rows = [plan.sysids.index(s) for s in again.sysids]
    assert again.sysids == p.sysids and again.active.all()
    assert again.duration == pytest.approx(p.end - p.start, abs=0.1)
    t = np.array([0.0, again.duration / 2, again.duration])
    np.testing.assert_allclose(again.sample(t)[0], plan.sample(t + p.start)[0][:, rows], atol=0.01)
    assert [ph.name for ph in again.phases] == [ph.name for ph in plan.phases if ph.name not in ("takeoff", "land")]
    assert PlanPath(again).start == 0.0


@pytest.mark.parametrize("lead_s", [0.0, 0.5])
def test_a_record_flies_again_as_the_reference_its_setpoints_were_sent_for(plan, tmp_path, lead_s):
    """Setpoints sent on time (as records from before `airframe.lead_s`) are the plan flown; sent
    ahead, they are read as the plan at their plan times, not as where they pointed."""
    fleet = {**plan.fleet, "airframe": {"drag": 1.0, **({"lead_s": lead_s} if lead_s else {})}}
    sent = MissionRecord.load(write_record(tmp_path / RECORD_NAME, plan, fleet=fleet, lead_s=lead_s))
    again, p = recorded_plan(sent), PlanPath(plan)
    rows = [plan.sysids.index(s) for s in again.sysids]
    t = np.linspace(0.0, again.duration, 400)
    np.testing.assert_allclose(again.sample(t)[0], plan.sample(t + p.start)[0][:, rows], atol=0.01)
    errors = {e.sysid: e for e in tracking_errors(sent)}  # the telemetry is on the plan (vehicle 1: OFFSET off)
    assert max(e.max_m for sid, e in errors.items() if sid != 1) < 0.01


def test_a_record_flies_again_from_where_the_vehicles_stand_as_a_new_plan(record):
    """The re-fly plan is moved to the vehicles' real origins and checked again, as a new plan: the
    recorded one keeps its homes and has no safety report; a vehicle too far from its home is refused."""
    recorded = recorded_plan(record)
    homes = [list(v["home"]) for v in recorded.vehicles]
    origins = {v["sysid"]: np.asarray(v["home"], float) + [0.5, -0.5, 0.25] for v in recorded.vehicles}
    again = rehomed(recorded, origins, tolerance_m=2.0)
    assert [v["home"] for v in recorded.vehicles] == homes and recorded.safety is None
    assert [v["home"] for v in again.vehicles] == [origins[s].tolist() for s in again.sysids]
    assert again.safety is not None and again.safety.ok
    np.testing.assert_array_equal(again.positions, recorded.positions)
    far = {**origins, recorded.sysids[0]: np.asarray(homes[0], float) + [3.0, 0.0, 0.0]}
    with pytest.raises(UserError, match=r"stands 3\.0 m from where it flew from in the record; re-flying needs it "
                                        r"within 2 m"):
        rehomed(recorded, far, tolerance_m=2.0)


def test_only_a_completed_record_flies_again(plan, tmp_path):
    rec = MissionRecord.load(write_record(tmp_path / RECORD_NAME, plan, complete=False))
    with pytest.raises(UserError, match="did not complete"):
        recorded_plan(rec)
    # and a record without its plan line cannot be drawn
    head = (tmp_path / RECORD_NAME).read_text().splitlines()[:2]
    (tmp_path / "short.jsonl").write_text("\n".join(head) + "\n")
    with pytest.raises(UserError, match="no plan line"):
        plot_record(MissionRecord.load(tmp_path / "short.jsonl"), tmp_path)


def test_closest_pair_flown_counts_the_air_and_only_known_positions(plan, tmp_path):
    """All hover 5 m up, but drone-2 flies to 1.5 m of drone-1 at t = 4 s; drone-3 and drone-4 stand
    0.5 m apart on the ground; while drone-1 is silent (6-8 s) drone-2 passes where it was last heard."""
    homes = {sid: plan.homes[i] for i, sid in enumerate(plan.sysids)}
    clock = StepClock()
    w = MissionWriter(tmp_path / RECORD_NAME, clock=clock, flush_interval=3600)
    w.plan(plan.to_dict())
    for t in np.arange(0.0, 10.0, 1 / 30):
        clock.t = t
        west = np.clip((t - 2.0) / 2.0, 0.0, 1.0) * 2.5  # drone-2 from 4 m east of drone-1 to 1.5 m
        if 6.5 < t < 7.5:
            west = 3.5
        where = {1: homes[1] + [0, 0, 5], 2: homes[2] + [-west, 0, 5], 3: homes[3], 4: homes[3] + [0.5, 0, 0]}
        for sid, enu in where.items():
            if sid == 1 and 6.0 < t < 8.0:
                continue
            w.sample("ned", sid, *enu_to_ned(enu, homes[sid]), 0.0, 0.0, 0.0)
    w.close("completed")
    closest = closest_flown(MissionRecord.load(tmp_path / RECORD_NAME))
    assert closest.sysids == (1, 2)
    assert closest.distance_m == pytest.approx(1.5, abs=1e-3)
    assert closest.t == pytest.approx(4.0, abs=0.11)
