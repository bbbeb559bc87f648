"""The feed's fan-out and the flight's task supervisor, without flying: what fails is dropped or reported,
never silent, and never stops the others."""

from __future__ import annotations

import asyncio

from clipswarm_gcs.fleet.events import FlightFeed, FlightSink
from clipswarm_gcs.fleet.policy import Fault
from clipswarm_gcs.fleet.supervisor import Supervisor
from clipswarm_gcs.mission.record import MissionRecord, MissionWriter


class Heard(FlightSink):
    def __init__(self) -> None:
        self.events: list[tuple[str, dict]] = []
        self.messages: list[str] = []

    def event(self, what, sysid=None, **detail) -> None:
        self.events.append((what, detail))

    def message(self, text, style="") -> None:
        self.messages.append(text)


class Raises(FlightSink):
    def __init__(self, critical: bool) -> None:
        self.critical = critical
        self.calls = 0

    def sample(self, name, sysid, *values, t) -> None:
        self.calls += 1
        raise OSError("disk full")


def test_a_failing_sink_is_dropped_once_the_others_hear_which_and_a_critical_one_is_reported():
    heard, best_effort, critical = Heard(), Raises(False), Raises(True)
    told = []
    feed = FlightFeed(lambda: 0.0, [best_effort, critical, heard], on_critical=lambda s, e: told.append((s, e)))
    for _ in range(3):
        feed.sample("ned", 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, t=0.0)
    assert best_effort.calls == 1 and critical.calls == 1
    assert feed.sinks == (heard,) and feed.failed == ["Raises", "Raises"]
    assert [d["critical"] for w, d in heard.events if w == "sink_failed"] == [False, True]
    assert len(told) == 1 and told[0][0] is critical and "disk full" in str(told[0][1])
    assert "the flight goes on" in heard.messages[0] and "cannot go on" in heard.messages[1]


def test_a_record_whose_background_flush_fails_raises_at_the_next_call(tmp_path):
    writer = MissionWriter(tmp_path / "record.jsonl", flush_interval=0.05)
    writer._file.close()  # the disk goes away under the flusher thread
    writer.sample("ned", 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, t=0.0)
    writer._flusher.join(timeout=5)
    assert not writer._flusher.is_alive()
    feed_told = []
    feed = FlightFeed(writer.now, [writer], on_critical=lambda s, e: feed_told.append(str(e)))
    feed.event("connected", 1)
    assert feed_told and "cannot be written" in feed_told[0]
    writer.close("aborted")  # ends where it broke, no traceback
    assert MissionRecord.load(tmp_path / "record.jsonl").end is None


def test_a_task_that_dies_is_a_fault_and_stopping_them_is_none():
    reports = []

    async def main() -> None:
        heard = Heard()
        tasks = Supervisor(heard, reports.append)

        async def dies() -> None:
            await asyncio.sleep(0.01)
            raise KeyError("a bug")

        async def runs() -> None:
            await asyncio.sleep(3600)

        tasks.start("watchdog", dies())
        tasks.start("setpoints", runs())
        await asyncio.sleep(0.1)
        assert not tasks.alive("watchdog") and tasks.alive("setpoints")
        assert [w for w, _ in heard.events] == ["task_failed"]
        await tasks.stop()

    asyncio.run(main())
    assert len(reports) == 1
    assert reports[0].fault is Fault.TASK_FAILED and "the watchdog task failed: KeyError" in reports[0].detail
