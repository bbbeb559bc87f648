"""A simulator's ground truth beside a record (`mission.truth`), on real PX4 SITL SIH flights whose truth was
read with px4-listener: the figures of tests/data/px4-sitl/README.md, computed apart from this code."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import pytest
from fly_support import run_cli

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.mission.analysis import closest_flown, touchdowns, tracking_errors
from clipswarm_gcs.mission.record import MissionRecord
from clipswarm_gcs.mission.truth import (TRUTH_NAME, estimate_errors, load_truth, true_touchdowns, truth_beside,
                                         with_truth)

DATA = Path(__file__).parent / "data" / "px4-sitl"


@pytest.fixture(scope="module")
def twelve():
    rec = MissionRecord.load(DATA / "diamond-12-ff")
    return rec, load_truth(truth_beside(rec), rec)


def test_truth_is_read_per_vehicle_on_the_records_clock(twelve):
    rec, truth = twelve
    assert sorted(truth) == list(range(1, 13))  # instance i is sysid i + 1
    for sid, track in truth.items():
        est = rec.track(sid)
        assert track[0, 0] < est[0, 0] + 5 and track[-1, 0] > est[-1, 0] - 5  # the same stretch of time
        assert track[0, 3] - track[:, 3].min() > 5 and abs(track[-1, 3] - track[0, 3]) < 0.3  # up and down (NED)


def test_the_closest_pair_and_touchdowns_are_the_true_ones_the_data_names(twelve):
    """The README's 3.98 m closest pair comes out only with the truth moved from the homes the instances
    started at to the homes the vehicles reported (GPS, up to 1.3 m off in SIH): in the reported frames it
    would be 2.75 m."""
    rec, truth = twelve
    true = with_truth(rec, truth)
    assert closest_flown(true).distance_m == pytest.approx(3.98, abs=0.02)
    assert closest_flown(rec).distance_m == pytest.approx(4.29, abs=0.02)  # what the estimate said
    landed = true_touchdowns(rec, truth)
    assert sorted(landed) == list(range(1, 13))
    assert min(landed.values()) == pytest.approx(0.20, abs=0.01) and max(landed.values()) == pytest.approx(0.95, abs=0.01)
    assert landed != pytest.approx(touchdowns(rec), abs=0.05)  # not the estimate's touchdowns again


def test_true_tracking_holds_the_estimates_error_as_well(twelve):
    rec, truth = twelve
    est = {e.sysid: e.max_m for e in tracking_errors(rec)}
    true = {e.sysid: e.max_m for e in tracking_errors(with_truth(rec, truth))}
    assert max(est.values()) == pytest.approx(1.13, abs=0.01)
    assert 2.0 < max(true.values()) < 2.3  # README: 2.06 m, in the frames the instances started in
    assert sum(true[s] > est[s] for s in est) >= 10
    off = estimate_errors(rec, truth)
    assert all(0.3 < mean < 1.3 and mean < worst < 2.5 for mean, worst in off.values())


def test_replay_reads_the_truth_beside_the_record(tmp_path):
    result = run_cli("replay", str(DATA / "diamond-5-ff"), "--no-plots")
    assert result.returncode == 0, result.stderr
    assert "ground truth of truth.txt.gz" in result.stderr
    assert "closest pair, true: 4.87 m" in result.stderr
    assert "estimate off the truth in the air" in result.stderr
    folder = tmp_path / "mission"
    shutil.copytree(DATA / "diamond-5-ff", folder)
    (folder / TRUTH_NAME).unlink()
    result = run_cli("replay", str(folder), "--no-plots")
    assert result.returncode == 0 and "ground truth" not in result.stderr
    result = run_cli("replay", str(folder), "--no-plots", "--truth", str(DATA / "diamond-5-ff" / TRUTH_NAME))
    assert "closest pair, true: 4.87 m" in result.stderr


@pytest.mark.parametrize("text", ["1797583524.183 0 -0.000 0.000\n", "when 0 1 2 3\n"])
def test_truth_that_cannot_be_read_is_one_line_and_exit_2(tmp_path, text):
    bad = tmp_path / TRUTH_NAME
    bad.write_bytes(gzip.compress(text.encode()))
    with pytest.raises(UserError):
        rec = MissionRecord.load(DATA / "diamond-5-ff")
        load_truth(bad, rec)
    result = run_cli("replay", str(DATA / "diamond-5-ff"), "--no-plots", "--truth", str(bad))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert str(bad) in result.stderr and "unix_time instance n e d" in result.stderr
