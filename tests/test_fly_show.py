"""A show of three formations end to end: `fly --formation` x 3 on the fake fleet, with the real CLI.

Each formation is hand-made with its own colour: the show must fly all three in order, hold
each, export the three colours in its Skybrush CSV, light every vehicle in each formation's
colour for its hold (the fake's light, acknowledged and recorded), and replay as one mission.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from fly_support import completed_flight, formation_file, only_record, run_cli, write_fleet

from clipswarm_gcs.colour import NEUTRAL, Colour
from clipswarm_gcs.mission.analysis import light_then, lights_shown, tracking_errors
from clipswarm_gcs.planning.export import read_skybrush_zip
from clipswarm_gcs.planning.types import Plan

SHOW = [  # 4 robots each; at a 10 m show the closest points stay 5.9 m apart (4 m needed)
    ("a diamond", [(50, 90), (10, 50), (50, 10), (90, 50)], Colour("red", (255, 0, 0))),
    ("a square", [(20, 20), (80, 20), (80, 80), (20, 80)], Colour("green", (0, 255, 0))),
    ("a triangle", [(50, 90), (10, 15), (90, 15), (50, 40)], Colour("blue", (0, 0, 255))),
]
PROMPTS = [prompt for prompt, _, _ in SHOW]
LIGHT_LATENCY_S = 0.5
"""A light follows its formation by a stream tick and the command's round trip (about 60 ms here)."""


def formation_args(folder) -> list[str]:
    args = []
    for k, (prompt, points, colour) in enumerate(SHOW):
        args += ["--formation", str(formation_file(folder / f"f{k}.json", points, prompt, colour))]
    return args


def hold_windows(plan: Plan) -> list[tuple[int, float, float]]:
    return [(p.formation, p.t_start, p.t_end) for p in plan.phases if p.name == "hold"]

one_flight = pytest.mark.xdist_group("fly_show")
"""The tests of the one flight below stay on one test worker, so that it flies once."""


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("show")
    fleet = write_fleet(tmp / "fleet.yaml", 4, size=10.0, hold=1.5)
    missions = tmp / "missions"
    result = run_cli("fly", *PROMPTS, *formation_args(tmp), "--fleet", str(fleet), "--missions", str(missions),
                     "--no-live")
    return result, fleet, missions, tmp


@pytest.mark.flight
@one_flight
def test_three_formations_fly_in_order_and_land(flown):
    result, _, missions, _ = flown
    rec = completed_flight(result, missions)
    assert rec.end["summary"]["landed"] == [1, 2, 3, 4]
    plan = Plan.from_dict(rec.plan)
    assert [f["prompt"] for f in plan.formations] == PROMPTS
    assert [k for k, _, _ in hold_windows(plan)] == [0, 1, 2]
    assert all(round(t1 - t0, 6) == 1.5 for _, t0, t1 in hold_windows(plan))  # show.hold, for each
    assert rec.header["meta"]["prompts"] == PROMPTS
    folder = rec.path.parent
    assert rec.header["meta"]["formations"] == [str(folder / f"formation-{k}.json") for k in (1, 2, 3)]
    saved = [json.loads((folder / f"formation-{k}.json").read_text()) for k in (1, 2, 3)]
    assert [s["colour"]["name"] for s in saved] == ["red", "green", "blue"]
    assert not (folder / "formation.json").exists()
    errors = tracking_errors(rec)
    assert sorted(e.sysid for e in errors) == [1, 2, 3, 4] and max(e.hold_end_m for e in errors) < 0.5


@pytest.mark.flight
@one_flight
def test_skybrush_csv_carries_the_three_colours_in_their_holds(flown):
    _, _, missions, _ = flown
    folder = only_record(missions).path.parent
    plan = Plan.load(folder / "plan.json")
    drones = read_skybrush_zip(folder / "skybrush.zip")
    assert sorted(drones) == sorted(plan.names)
    for times, _, colours in drones.values():
        for k, t0, t1 in hold_windows(plan):
            inside = (times > t0) & (times < t1)
            assert inside.any() and (colours[inside] == SHOW[k][2].rgb).all()


@pytest.mark.flight
@one_flight
def test_every_vehicle_showed_each_formations_colour_during_its_hold(flown):
    _, _, missions, _ = flown
    rec = only_record(missions)
    plan = Plan.from_dict(rec.plan)
    shown = lights_shown(rec)
    assert sorted(shown) == [1, 2, 3, 4]
    for sid, changes in shown.items():
        sp = rec.setpoints[sid]  # rows: mission time, plan time, ...
        for k, t0, t1 in hold_windows(plan):
            during = sp[(sp[:, 1] >= t0 + LIGHT_LATENCY_S) & (sp[:, 1] <= t1), 0]
            assert len(during) > 10
            assert {light_then(changes, t) for t in during.tolist()} == {SHOW[k][2]}, (sid, k)
        assert changes[-1][1] == NEUTRAL  # dim again on the way home
        names = [c.name for _, c in changes]
        assert [n for n in names if n != NEUTRAL.name] == ["red", "green", "blue"]  # one change each, in order


@pytest.mark.flight
@one_flight
def test_replay_and_replay_fly_take_the_show_as_one_mission(flown):
    _, fleet, missions, tmp = flown
    rec = only_record(missions)
    result = run_cli("replay", str(rec.path.parent), "--no-plots")
    assert result.returncode == 0, result.stderr[-3000:]
    said = " ".join(result.stderr.split())  # as the console wrapped it
    assert "fly 'a diamond > a square > a triangle', outcome completed" in said
    assert "acknowledged by 4 vehicles (dim white, red, green, blue)" in said
    again = tmp / "again"
    result = run_cli("replay", str(rec.path.parent), "--fly", "--fleet", str(fleet), "--missions", str(again),
                     "--no-live")
    second = completed_flight(result, again)
    assert [k for k, _, _ in hold_windows(Plan.from_dict(second.plan))] == [0, 1, 2]
    shown = lights_shown(second)
    assert sorted(shown) == [1, 2, 3, 4]
    for changes in shown.values():
        assert [c.name for _, c in changes if c != NEUTRAL] == ["red", "green", "blue"]


def test_dry_run_exports_the_three_formation_plan(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 4, size=10.0, hold=1.5, sitl=False)  # nothing listens
    missions = tmp_path / "missions"
    result = run_cli("fly", *formation_args(tmp_path), "--fleet", str(fleet), "--dry-run", "--missions",
                     str(missions))
    assert result.returncode == 0, result.stderr[-3000:]
    (run,) = missions.iterdir()
    assert run.name.endswith("a-diamond-a-square-a-triangle")
    assert {p.name for p in run.iterdir()} == {"formation-1.json", "formation-2.json", "formation-3.json",
                                               "plan.json", "skybrush.zip", "plan.png"}
    plan = Plan.load(run / "plan.json")
    assert plan.safety.ok and [f["colour"]["name"] for f in plan.formations] == ["red", "green", "blue"]
    assert np.unique([p.formation for p in plan.phases if p.formation is not None]).tolist() == [0, 1, 2]


def test_prompts_must_match_the_formation_files_one_each(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 4, size=10.0, sitl=False)
    result = run_cli("fly", "a circle", *formation_args(tmp_path), "--fleet", str(fleet), "--dry-run",
                     "--missions", str(tmp_path / "m"))
    assert result.returncode == 2
    assert "error: 1 prompts for 3 --formation files" in result.stderr and "Traceback" not in result.stderr
