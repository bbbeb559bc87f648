"""Two autopilots answering as one sysid, told apart by their clocks and positions (no flying)."""

import random
from collections.abc import Callable

from clipswarm_gcs.fleet.identity import SETTLE_SAMPLES, Identity
from clipswarm_gcs.frames import reproject

HOME = (47.397742, 8.545594)


def at(north: float, east: float = 0.0) -> tuple[float, float]:
    return reproject(*HOME, north, east)


def stream(boot_s: float, seconds: float, north: Callable[[float], float] = lambda t: 0.0, hz: float = 5.0, east: float = 0.0,
           loss: float = 0.0, rng: random.Random | None = None) -> list[tuple[float, int, float, float]]:
    """(arrival time, time_boot_ms, lat, lon) of one autopilot booted `boot_s` before the first sample."""
    rng = rng or random.Random(0)
    out = []
    for k in range(round(seconds * hz)):
        t = k / hz + rng.uniform(0.0, 0.02)
        if rng.random() >= loss:
            out.append((t, round((boot_s + t) * 1000), *at(north(t), east)))
    return out


def heard(*streams: list[tuple[float, int, float, float]]) -> Identity:
    identity = Identity()
    for _, boot_ms, lat, lon in sorted(s for one in streams for s in one):
        identity.sample(boot_ms, lat, lon)
    return identity


def test_one_autopilot_on_a_lossy_link_is_one_standing_or_flying():
    for seed in range(20):
        rng = random.Random(seed)
        assert heard(stream(30.0, 60.0, loss=0.3, rng=rng)).duplicate is None
        assert heard(stream(30.0, 60.0, north=lambda t: 12.0 * t, loss=0.3, rng=rng)).duplicate is None
    assert heard(stream(30.0, 60.0)).settled


def test_a_reboot_an_outage_an_estimator_jump_and_a_reordered_datagram_are_still_one():
    before = stream(400.0, 10.0)
    rebooted = [(t + 15.0, ms, lat, lon) for t, ms, lat, lon in stream(3.0, 10.0)]
    assert heard(before, rebooted).duplicate is None
    outage = [s for s in stream(50.0, 30.0) if not 10.0 <= s[0] < 14.0]
    assert heard(outage).duplicate is None
    jumped = stream(50.0, 30.0, north=lambda t: 0.0 if t < 10.0 else 6.0)
    assert heard(jumped).duplicate is None
    samples = stream(50.0, 30.0, north=lambda t: 5.0 * t)
    samples[40], samples[41] = samples[41], samples[40]
    identity = Identity()
    for _, boot_ms, lat, lon in samples:
        identity.sample(boot_ms, lat, lon)
    assert identity.duplicate is None


def test_two_booted_together_ten_metres_apart_are_two_and_both_are_named():
    identity = heard(stream(20.0, 3.0), stream(20.0, 3.0, east=10.0, rng=random.Random(1)))
    assert identity.duplicate is not None
    text = identity.duplicate.describe(1)
    assert text.startswith("two autopilots answer as sysid 1:") and "10.0 m apart" in text
    assert f"{HOME[0]:.7f}, {HOME[1]:.7f}" in text and f"{at(0.0, 10.0)[1]:.7f}" in text


def test_two_at_one_spot_booted_minutes_apart_are_two_by_their_clocks():
    identity = heard(stream(20.0, 3.0), stream(500.0, 3.0, rng=random.Random(1)))
    assert identity.duplicate is not None
    text = identity.duplicate.describe(1)
    assert "0.0 m apart" in text and "up 2" in text and "up 50" in text


def test_two_are_found_within_the_settling_samples_on_a_lossy_link_at_two_hz():
    for seed in range(10):
        identity = Identity()
        both = sorted(stream(20.0, 10.0, hz=2.0, loss=0.2, rng=random.Random(seed))
                      + stream(20.0, 10.0, hz=2.0, east=10.0, loss=0.2, rng=random.Random(seed + 100)))
        for _, boot_ms, lat, lon in both[:SETTLE_SAMPLES]:
            identity.sample(boot_ms, lat, lon)
        assert identity.duplicate is not None, seed


def test_two_booted_together_at_one_spot_cannot_be_told_apart():
    assert heard(stream(20.0, 5.0), stream(20.0, 5.0, rng=random.Random(1))).duplicate is None
