"""Re-forms of recorded flights of the fake fleet, a vehicle's link lost at a phase: the planner's inputs as the
fleet manager gave them (the plan flown, its clock, the held setpoints, where the lost vehicle was).

Each folder under data/reform-cases holds the fleet file, the formations, the plan (gzipped) and case.json:
the plan time of the drop-out, the vehicles left, those dropped and every vehicle's held setpoint (show frame).
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from clipswarm_gcs.fleet_file import FleetConfig, fleet_document
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.planning.reform import Reform, reform
from clipswarm_gcs.planning.safety import check, column_ends, in_keep_out
from clipswarm_gcs.planning.types import Plan

CASES = Path(__file__).parent / "data" / "reform-cases"


def re_formed(name: str) -> tuple[Reform, Plan, dict, np.ndarray, FleetConfig]:
    """The recorded case re-formed: the result, the plan flown, the case, the lost vehicles' positions, the fleet."""
    folder = CASES / name
    case = json.loads((folder / "case.json").read_text())
    plan = Plan.from_dict(json.loads(gzip.decompress((folder / "plan.json.gz").read_bytes())))
    fleet = FleetConfig.from_dict(fleet_document(folder / "fleet.yaml"))
    formations = [Formation.load(f) for f in sorted(folder.glob("formation-*.json"))]
    held = {int(s): np.array(p) for s, p in case["held"].items()}
    lost = {s: held[s] for s in case["dropped"]}
    positions = np.array([held[s] for s in case["flying"]])
    result = reform(plan, formations, case["plan_t"], case["flying"], positions, np.zeros_like(positions), lost,
                    fleet)
    return result, plan, case, np.array(list(lost.values())), fleet


@pytest.mark.parametrize("name", ["lost-over-the-launch-area", "lost-in-the-transit", "lost-in-the-hold",
                                  "lost-between-shapes", "lost-on-the-way-home"])
def test_a_recorded_drop_out_re_forms_into_a_plan_that_passes_its_check(name):
    result, plan, case, lost, fleet = re_formed(name)
    assert result.ok, result.reason
    new = result.plan
    assert new.sysids == case["flying"]
    assert np.allclose(new.positions[0], [case["held"][str(s)] for s in case["flying"]], atol=2e-4)
    assert check(new.positions, new.velocities, new.sample_hz, fleet.limits, keep_out=lost).ok
    assert (new.positions[-1, :, 2] <= new.homes[:, 2] + 2e-4).all()  # all on the ground at the end


def test_lost_above_the_launch_area_the_fleet_waits_for_it_to_come_down():
    """Vehicle 5 is lost 23 m up, early in the transit, over drone-2's way: no layer takes drone-2 round its
    column and no climb over it fits under the ceiling, so the fleet holds until it must be down; the two
    held just inside its column, below it, first move out."""
    result, plan, case, lost, fleet = re_formed("lost-over-the-launch-area")
    new = result.plan
    down = float(column_ends(lost).max())
    out, held = new.phases[:2]
    assert out.name == held.name == "wait" and held.t_end == pytest.approx(down, abs=1.5 / new.sample_hz)
    k_out, k_down = round(out.t_end * new.sample_hz), round(down * new.sample_hz)
    moved = np.linalg.norm(new.positions[k_out] - new.positions[0], axis=1)
    inside = np.flatnonzero(in_keep_out(new.positions[0], lost, fleet.limits)[0].any(axis=1))
    assert [new.names[i] for i in inside] == ["drone-2", "drone-8"]  # 3.75 and 3.85 m beside it, below
    assert np.array_equal(np.flatnonzero(moved > 1e-3), inside) and moved.max() < 0.3
    assert np.abs(np.diff(new.positions[k_out:k_down], axis=0)).max() < 1e-9  # then nobody moves till it is down
    assert not in_keep_out(new.positions[k_out:k_down], lost, fleet.limits)[0].any()
    assert np.allclose(new.positions[-1], new.homes, atol=2e-4)  # no lost vehicle stands on a home


def test_lost_between_two_upright_shapes_the_fleet_leaves_along_their_plane_s_normal():
    """Lost in a transition between two shapes in one upright plane: leaving up, vehicles on different layers
    rose past each other 1.9 m apart; leaving along the plane's normal keeps every pair as far apart as it is."""
    result, plan, case, lost, fleet = re_formed("lost-between-shapes")
    new = result.plan
    assert new.phases[0].name == "leave"
    start, end = new.positions[0], new.positions[round(new.phases[0].t_end * new.sample_hz)]
    assert np.allclose(end[:, [0, 2]], start[:, [0, 2]], atol=1e-3)  # moved in depth only
    gaps = [np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(len(p), 1)].min()
            for p in new.positions[: round(new.phases[0].t_end * new.sample_hz)]]
    assert min(gaps) >= fleet.limits.checked_separation
