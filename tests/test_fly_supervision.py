"""Nothing in a flight fails silently: a sink that raises is dropped and named, a flight task that dies
is a fault the policy answers, and a record that cannot be written is one too."""

from __future__ import annotations

import pytest
from fly_support import ORIGIN_POINT, diamond_file, fake_vehicles, write_fleet
from rich.console import Console

from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.options import FlightOptions
from clipswarm_gcs.fleet.watchdog import Watchdog
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.mission.record import MissionRecord
from clipswarm_gcs.pipeline import load_fleet, plan_for, run_flight
from clipswarm_gcs.sitl.fake.fleet import FakeFleet

pytestmark = pytest.mark.flight


class BrokenView(FlightSink):
    """A best-effort sink with a bug that shows once the plan is followed."""

    def __init__(self) -> None:
        self.calls = 0

    def setpoints(self, *args) -> None:
        self.calls += 1
        if self.calls == 40:
            raise ZeroDivisionError("a view's bug")


def fly_in_process(tmp_path, sinks=(), count=3):
    fleet = write_fleet(tmp_path / "fleet.yaml", count, sitl=False)
    config = load_fleet(fleet)
    formations = [Formation.load(diamond_file(tmp_path / "diamond.json", count))]
    mission_dir = tmp_path / "mission"
    with FakeFleet(fake_vehicles(fleet), origin=ORIGIN_POINT):
        result = run_flight(config, fleet, fleet.read_text(), lambda start: plan_for(config, formations, start),
                            mission_dir, FlightOptions(), {}, Console(quiet=True), live=False, sinks=sinks)
    return result, MissionRecord.load(mission_dir)


def test_a_sink_that_raises_is_dropped_and_named_and_the_show_completes(tmp_path):
    view = BrokenView()
    result, rec = fly_in_process(tmp_path, [view])
    assert view.calls == 40  # never called again once it raised
    (failed,) = rec.events_of("sink_failed")
    assert failed["detail"]["sink"] == "BrokenView" and not failed["detail"]["critical"]
    assert "ZeroDivisionError" in failed["detail"]["error"]
    assert result.outcome == "completed" and not rec.events_of("fault")
    assert result.report.failed_sinks == ["BrokenView"]
    assert sorted(rec.end["summary"]["landed"]) == [1, 2, 3]


def test_a_watchdog_that_raises_is_a_fault_and_the_policy_lands_the_fleet(tmp_path, monkeypatch):
    checks = {"n": 0}
    real = Watchdog.check

    def check(self, now):
        checks["n"] += 1
        if checks["n"] == 150:  # ~15 s in: in the air
            raise RuntimeError("a watchdog bug")
        real(self, now)

    monkeypatch.setattr(Watchdog, "check", check)
    result, rec = fly_in_process(tmp_path)
    (fault,) = rec.events_of("fault")
    assert fault["detail"]["fault"] == "task_failed" and "watchdog" in fault["detail"]["detail"]
    (told,) = rec.events_of("task_failed")
    assert "RuntimeError: a watchdog bug" in told["detail"]["traceback"]
    (policy,) = rec.events_of("policy")
    assert set(policy["detail"]["then"].values()) == {"land"}
    assert result.outcome == "aborted"
    assert sorted(rec.end["summary"]["landed"]) == [1, 2, 3] and rec.end["summary"]["unaccounted"] == []
