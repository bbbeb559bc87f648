"""The mission record: written as it happens, read back whole or up to a cut."""

from __future__ import annotations

import gzip
import json
import time

import numpy as np
import pytest

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.events import FlightFeed, FlightSink
from clipswarm_gcs.mission.record import RECORD_NAME, MissionRecord, MissionWriter, new_mission_dir


class StepClock:
    """A clock the test moves by hand."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _write_small_record(path, clock: StepClock, close: bool = True) -> MissionWriter:
    w = MissionWriter(path, meta={"prompt": "a diamond"}, clock=clock, flush_interval=3600)
    w.fleet("fleet.yaml", "vehicles: []\n", {"vehicles": []})
    w.plan({"format": "test-plan", "duration": 2.0})
    for k in range(10):
        clock.t = 100.0 + 0.05 * k
        for sysid in (1, 2):
            w.setpoints([w.now()], [sysid], [0.05 * k], [(1.0 * k, 2.0, -5.0)], [(0.5, 0.0, 0.0)],
                         [(0.1, 0.0, 0.0)])
            w.sample("ned", sysid, 1.0 * k + 0.1, 2.0, -5.0, 0.5, 0.0, 0.0)
        if k == 4:
            w.event("off_track", sysid=2, error_m=3.2)
        w.flush()
    if close:
        w.close("completed", vehicles=2)
    return w


def test_record_round_trip(tmp_path):
    path = tmp_path / RECORD_NAME
    _write_small_record(path, StepClock())
    rec = MissionRecord.load(tmp_path)  # the folder names the record too
    assert rec.complete and not rec.truncated
    assert rec.header["meta"]["prompt"] == "a diamond"
    assert rec.plan == {"format": "test-plan", "duration": 2.0}
    assert rec.fleet["text"] == "vehicles: []\n"
    assert rec.sysids == [1, 2]
    sp = rec.setpoints[2]
    assert sp.shape == (10, 11)
    np.testing.assert_allclose(sp[:, 0], 0.05 * np.arange(10), atol=1e-4)
    np.testing.assert_allclose(sp[:, 2], np.arange(10.0))
    np.testing.assert_allclose(sp[:, 8], 0.1)  # the acceleration feed-forward is recorded
    track = rec.track(1)
    assert track.shape == (10, 4)
    assert track[3, 1] == pytest.approx(3.1)
    assert rec.events_of("off_track")[0]["sysid"] == 2
    assert rec.end["outcome"] == "completed"


def test_record_as_a_feed_sink_keeps_the_flights_phases_once_each(tmp_path):
    """Through the feed, the record gets what any sink gets; of the phases it keeps one event per
    change, from arming on (the ground stages have lines of their own), and no progress."""
    clock = StepClock()
    w = MissionWriter(tmp_path / RECORD_NAME, clock=clock, flush_interval=3600)

    class Lines(FlightSink):
        def __init__(self) -> None:
            self.seen: list[tuple[str, float]] = []

        def phase(self, name: str, progress: float) -> None:
            self.seen.append((name, progress))

    other = Lines()
    feed = FlightFeed(w.now, [w, other])
    for name, progress in [("connecting", 0.0), ("preflight", 0.0), ("planning", 0.0), ("arming", 0.0),
                           ("takeoff", 0.0), ("hold", 0.2), ("hold", 0.4), ("descend", 0.9), ("settling", 1.0)]:
        feed.phase(name, progress)
    feed.event("touchdown", sysid=1, distance_m=0.2)
    feed.message("a line for people")
    w.close("completed")
    rec = MissionRecord.load(tmp_path)
    assert [e["detail"] for e in rec.events_of("phase")] == [{"phase": p} for p in
                                                             ("arming", "takeoff", "hold", "descend", "settling")]
    assert [e["what"] for e in rec.events] == ["phase"] * 5 + ["touchdown"]
    assert other.seen[5:7] == [("hold", 0.2), ("hold", 0.4)]


def test_record_keeps_each_value_to_its_own_precision(tmp_path):
    """GPS to 1e-7 degrees (PX4's own, about 1 cm), metres to the millimetre, times to 0.1 ms."""
    clock = StepClock()
    w = MissionWriter(tmp_path / RECORD_NAME, clock=clock, flush_interval=3600)
    clock.t += 1.23456789
    lat, lon = 47.39774216666, 8.54559444444
    w.sample("gps", 1, lat, lon, 488.12345, 10.00049)
    w.sample("ned", 1, 1.23456, -2.34567, -5.00049, 0.12345, 0.0, -0.5)
    w.setpoints([w.now()], [1], [0.98765432], [(1.23456, 2.0, -5.00049)], [(0.12345, 0.0, 0.0)],
                [(0.45678, 0.0, 0.0)])
    w.close("completed")
    rec = MissionRecord.load(tmp_path)
    (gps,) = rec.telemetry["gps"][1]
    assert gps[1] == pytest.approx(lat, abs=0.5e-7) and gps[2] == pytest.approx(lon, abs=0.5e-7)
    assert gps[1:] == [47.3977422, 8.5455944, 488.123, 10.0]
    (ned,) = rec.telemetry["ned"][1]
    assert ned == [1.2346, 1.235, -2.346, -5.0, 0.123, 0.0, -0.5]
    assert rec.setpoints[1].tolist() == [[1.2346, 0.9877, 1.235, 2.0, -5.0, 0.123, 0.0, 0.0, 0.457, 0.0, 0.0]]


def test_record_cut_mid_line_reads_up_to_the_cut(tmp_path):
    path = tmp_path / RECORD_NAME
    _write_small_record(path, StepClock())
    data = path.read_bytes()
    lines = data.split(b"\n")
    # Cut in the middle of the 6th setpoint chunk (header, fleet, plan, then chunks).
    keep = b"\n".join(lines[:8]) + b"\n" + lines[8][: len(lines[8]) // 2]
    path.write_bytes(keep)
    rec = MissionRecord.load(path)
    assert rec.truncated and not rec.complete and rec.end is None
    assert rec.notes and "cut off" in rec.notes[0]
    # Each flush wrote a setpoint line then a telemetry line; the cut fell in the 3rd telemetry line.
    assert len(rec.setpoints[1]) == 3
    assert len(rec.track(1)) == 2


def test_gzipped_record_cut_mid_file_reads_up_to_the_cut(tmp_path):
    """An archive cut short (copied while being written) reads as a cut plain record does."""
    path = tmp_path / RECORD_NAME
    _write_small_record(path, StepClock())
    data = gzip.compress(path.read_bytes())
    path.unlink()
    (tmp_path / f"{RECORD_NAME}.gz").write_bytes(data[: int(len(data) * 0.6)])
    rec = MissionRecord.load(tmp_path)
    assert rec.truncated and rec.end is None and rec.plan == {"format": "test-plan", "duration": 2.0}
    assert rec.notes and "cut off" in rec.notes[0]
    assert 0 < len(rec.setpoints[1]) < 10


def test_record_damaged_in_the_middle_is_an_error(tmp_path):
    path = tmp_path / RECORD_NAME
    _write_small_record(path, StepClock())
    lines = path.read_text().split("\n")
    lines[5] = lines[5][:10]
    path.write_text("\n".join(lines))
    with pytest.raises(UserError, match="damaged at line 6"):
        MissionRecord.load(path)


def test_record_without_close_was_flushed_by_the_background_thread(tmp_path):
    path = tmp_path / RECORD_NAME
    w = MissionWriter(path, flush_interval=0.05)
    w.setpoints([w.now()], [7], [0.0], [(0.0, 0.0, -1.0)], [(0.0, 0.0, 0.0)], [(0.0, 0.0, 0.0)])
    deadline = time.monotonic() + 5
    while b'"k":"sp"' not in path.read_bytes() and time.monotonic() < deadline:
        time.sleep(0.02)
    # Read while the writer is still open, as after a crash.
    rec = MissionRecord.load(path)
    assert rec.setpoints[7].shape == (1, 11) and rec.end is None
    w.close("completed")
    assert json.loads(path.read_text().splitlines()[-1])["k"] == "end"


def test_not_a_record(tmp_path):
    bad = tmp_path / "x.jsonl"
    bad.write_text('{"k": "something else"}\n')
    with pytest.raises(UserError, match="not a clipswarm-gcs mission record"):
        MissionRecord.load(bad)
    with pytest.raises(UserError, match="no mission record"):
        MissionRecord.load(tmp_path / "missing")


def test_new_mission_dir_is_fresh(tmp_path):
    a = new_mission_dir(tmp_path, "A diamond!", wall_clock=lambda: 0.0)
    b = new_mission_dir(tmp_path, "A diamond!", wall_clock=lambda: 0.0)
    assert a != b and a.name == "19700101-000000-a-diamond" and b.is_dir()
