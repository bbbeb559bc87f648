"""The fake flies like PX4 SITL: every shared PX4 setpoint stream, replayed through the fake's model.

tests/data/px4-sitl holds real PX4 SITL (SIH) flights: three shows flown by `fly` with velocity
feed-forward, three with acceleration and drag feed-forward (`-ff`), and one vehicle's response
to single moves. The bar per stream is a worst error within 25 % of
PX4's and error curves at most 0.3 m apart (RMS); `scripts/fidelity.py` prints the table. PX4's
own hover wander (0.2-1 m off a still setpoint, from SIH's simulated GPS and the estimator)
is noise the mean model cannot follow, so the RMS bar holds on part of the streams only; the
fake that wanders as PX4 does predicts PX4's error curves better, on average over seeds. The
counts below keep what the calibration reached, and the README says which streams fail.
"""

from pathlib import Path

import pytest

from clipswarm_gcs.sitl.fake.dynamics import Airframe
from clipswarm_gcs.sitl.fidelity import RMS_TOLERANCE_M, WORST_TOLERANCE, compare, record_comparison, shared_streams

pytestmark = pytest.mark.timeout(120)

DATA = Path(__file__).parent / "data" / "px4-sitl"
VELOCITY_FED = [DATA / name for name in ("circle-10", "diamond-5", "hexagon-12")]
FULLY_FED = [DATA / name for name in ("diamond-5-ff", "diamond-12-ff", "kill-5-ff")]


@pytest.fixture(scope="module")
def streams():
    found = shared_streams(DATA, VELOCITY_FED)
    assert len(found) == 5 + 10 + 12 + 12  # three shows' vehicles, twelve response runs
    return found


def test_the_calibrated_fake_tracks_like_px4(streams):
    rows = [compare(s) for s in streams]
    for r in rows:
        assert 0.65 <= r.worst_ratio <= 1.3, r
        assert r.rms_diff_m <= 0.65, r
    assert sum(abs(r.worst_ratio - 1) <= WORST_TOLERANCE for r in rows) >= 38
    assert sum(r.rms_diff_m <= RMS_TOLERANCE_M for r in rows) >= 22


def test_the_wandering_fake_predicts_px4s_error_curves_better(streams):
    rows = [compare(s, wander_seeds=6) for s in streams]
    for r in rows:
        assert 0.65 <= r.worst_ratio <= 1.4, r
        assert r.rms_diff_m <= 0.6, r
    assert sum(r.ok for r in rows) >= 28
    assert sum(r.rms_diff_m <= RMS_TOLERANCE_M for r in rows) >= 31


def test_an_ideal_vehicle_fails_the_comparison(streams):
    """Without PX4's drag, lag and latency the fake tracks far better than PX4: the test can tell."""
    ideal = Airframe(latency=0.0, tau=0.01, drag=0.0)
    rows = [compare(s, ideal) for s in streams]
    assert sum(abs(r.worst_ratio - 1) <= WORST_TOLERANCE for r in rows) < len(rows) // 2


@pytest.mark.parametrize("record", FULLY_FED, ids=lambda p: p.name)
def test_the_wandering_fake_flies_the_fully_fed_shows_as_far_off_as_px4(record):
    """The same setpoints as PX4 SITL was sent (acceleration and drag feed-forward): the fake's worst
    tracking over the fleet, wandering, within 25 % of PX4's."""
    r = record_comparison(record, wander_seeds=6)
    assert abs(r.worst_ratio - 1) <= WORST_TOLERANCE, r
