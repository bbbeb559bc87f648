"""The live view's frames, without a browser: what the flight's feed and the vehicles' state become."""

from __future__ import annotations

import numpy as np
import pytest

from clipswarm_gcs.colour import NEUTRAL, Colour
from clipswarm_gcs.fleet.events import FlightFeed
from clipswarm_gcs.fleet.vehicle import VehicleState
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.pipeline import load_fleet
from clipswarm_gcs.planning.planner import plan_show
from clipswarm_gcs.view.live import LiveView
from clipswarm_gcs.view.scene import MESSAGES_KEPT, fleet_scene
from fly_support import diamond_file, write_fleet


class Fleet:
    """What LiveView reads of the fleet manager: the states and the mission clock."""

    def __init__(self, states: list[VehicleState]) -> None:
        self._states, self.t = states, 10.0

    def states(self) -> list[VehicleState]:
        return self._states

    def clock(self) -> float:
        return self.t


@pytest.fixture()
def setup(tmp_path):
    config = load_fleet(write_fleet(tmp_path / "fleet.yaml", 3))
    formation = Formation.load(diamond_file(tmp_path / "f.json", 3))
    formation.colour = Colour("red", (255, 0, 0))
    plan = plan_show(config, [formation])
    states = [VehicleState(sysid=s, name=n, armed=True) for s, n in zip(config.sysids, config.names)]
    view = LiveView(fleet_scene(config, "test"))
    fleet = Fleet(states)
    view.watch(fleet)  # type: ignore[arg-type]
    return config, plan, states, view, fleet


def test_positions_are_shown_in_the_show_frame_from_each_vehicles_origin(setup):
    config, plan, states, view, _ = setup
    states[0].ned, states[0].setpoint = (1.0, 2.0, -3.0), (1.5, 2.0, -3.0)
    frame = view.frame()
    home = config.homes()[0]
    assert frame["vehicles"][0]["p"] == pytest.approx(list(home + [2.0, 1.0, 3.0]), abs=0.01)  # NED -> ENU
    assert frame["vehicles"][0]["sp"] == pytest.approx(list(home + [2.0, 1.5, 3.0]), abs=0.01)
    assert frame["vehicles"][1]["p"] is None  # no telemetry yet
    assert frame["t"] == 10.0 and frame["phase"] == "connecting"


def test_the_feed_reaches_the_frame_phase_messages_plan_and_light(setup):
    config, plan, states, view, fleet = setup
    feed = FlightFeed(fleet.clock, [view])
    feed.phase("hold", 0.5)
    for i in range(MESSAGES_KEPT + 3):
        feed.message(f"fault: {i}", "bold red")
    assert view.frame()["light"] == NEUTRAL.hex  # nothing followed yet
    version = view.scene()[0]
    feed.plan(plan.to_dict())
    assert view.scene()[0] == version + 1 and len(view.scene()[1]["formations"][0]["targets"]) == 3
    hold = next(p for p in plan.phases if p.name == "hold")
    feed.setpoints([10.0] * 3, plan.sysids, [(hold.t_start + hold.t_end) / 2, np.nan, np.nan],
                   [[0, 0, 0]] * 3, [[0, 0, 0]] * 3, [[0, 0, 0]] * 3)
    frame = view.frame()
    assert frame["phase"] == "hold" and frame["progress"] == 0.5
    assert frame["light"] == "#ff0000"  # the formation's colour in its hold
    assert [m[1] for m in frame["messages"]] == [f"fault: {i}" for i in range(3, MESSAGES_KEPT + 3)]
    feed.setpoints([11.0] * 3, plan.sysids, [np.nan] * 3, [[0, 0, 0]] * 3, [[0, 0, 0]] * 3, [[0, 0, 0]] * 3)
    assert view.frame()["light"] == NEUTRAL.hex  # off the plan (landing): neutral


def test_a_re_formed_show_is_drawn_and_the_vehicle_that_dropped_out_stays_in_view(setup):
    config, plan, states, view, fleet = setup
    feed = FlightFeed(fleet.clock, [view])
    feed.plan(plan.to_dict())
    for s in states:
        s.ned = (0.0, 0.0, -5.0)
    smaller = plan_show(config.model_copy(update={"vehicles": config.vehicles[:2]}),
                        [Formation(positions=np.array([(10.0, 50.0), (90.0, 50.0)]), prompt="a line", score=1.0)])
    version = view.scene()[0]
    feed.replan(smaller.to_dict())
    scene = view.scene()
    assert scene[0] == version + 1 and len(scene[1]["formations"][0]["targets"]) == 2
    assert [v["sysid"] for v in view.frame()["vehicles"]] == config.sysids  # the dropped one too
