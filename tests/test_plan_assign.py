"""Assignment: exact against brute force; the bottleneck option never flies farther than the default."""

from itertools import permutations

import numpy as np
import pytest

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.planning.assign import assign


def brute_force(starts, goals):
    """(least total squared distance, least longest flight, least total among least-longest ones)."""
    d = np.linalg.norm(starts[:, None] - goals[None], axis=-1)
    best_sum, best_max, best_sum_at_max = np.inf, np.inf, np.inf
    for rows in permutations(range(len(starts)), len(goals)):
        dist = d[list(rows), range(len(goals))]
        total, longest = float((dist**2).sum()), float(dist.max())
        best_sum = min(best_sum, total)
        if longest < best_max - 1e-12:
            best_max, best_sum_at_max = longest, total
        elif abs(longest - best_max) <= 1e-12:
            best_sum_at_max = min(best_sum_at_max, total)
    return best_sum, best_max, best_sum_at_max


def flights(starts, goals, target):
    used = target >= 0
    return np.linalg.norm(starts[used] - goals[target[used]], axis=1)


@pytest.mark.parametrize("seed", range(25))
def test_assignment_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 7))
    m = int(rng.integers(1, n + 1))
    starts, goals = rng.uniform(-20, 20, (n, 3)), rng.uniform(-20, 20, (m, 3))
    best_sum, best_max, best_sum_at_max = brute_force(starts, goals)

    target = assign(starts, goals, "sum")
    assert sorted(target[target >= 0]) == list(range(m)), "every goal gets exactly one vehicle"
    assert (target < 0).sum() == n - m, "the extra vehicles stay out"
    assert (flights(starts, goals, target) ** 2).sum() == pytest.approx(best_sum)

    target = assign(starts, goals, "bottleneck")
    assert sorted(target[target >= 0]) == list(range(m))
    dist = flights(starts, goals, target)
    assert dist.max() == pytest.approx(best_max)
    assert (dist**2).sum() == pytest.approx(best_sum_at_max)


@pytest.mark.parametrize("seed", range(10))
def test_bottleneck_never_flies_farther_than_sum(seed):
    rng = np.random.default_rng(100 + seed)
    starts, goals = rng.uniform(-50, 50, (40, 3)), rng.uniform(-50, 50, (30, 3))
    longest_sum = flights(starts, goals, assign(starts, goals, "sum")).max()
    longest_bottleneck = flights(starts, goals, assign(starts, goals, "bottleneck")).max()
    assert longest_bottleneck <= longest_sum + 1e-9


def test_fleet_smaller_than_formation_is_a_user_error():
    with pytest.raises(UserError, match="fleet has 3 vehicles but the formation needs 4"):
        assign(np.zeros((3, 3)), np.ones((4, 3)))


def test_unknown_method_is_a_user_error():
    with pytest.raises(UserError, match="unknown assignment"):
        assign(np.zeros((3, 3)), np.ones((2, 3)), "nearest")
