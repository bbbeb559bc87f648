"""One show's re-planner: the planner's `reform` wired to the fleet manager's `Reformer`.

The fleet (`fleet/reform.py`) asks for the rest of a show for the vehicles left; the planner
(`planning/reform.py`) re-draws the formations and plans from where they are. This keeps the
state between the two: the plan flown now, and which of the show's formations it still flies,
so that a second drop-out re-forms the re-formed show. A re-flown record has no formations to
re-draw, so it has no `ShowReform` and flies under the `stop` policy.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.reform import Reformer, ReformRequest, ReformResult
from clipswarm_gcs.fleet.stream import PlanPath
from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.planning.types import Plan


class ShowReform:
    """The formations and fleet file of one show, for re-forming it before take-off and in flight."""

    def __init__(self, config: FleetConfig, formations: Sequence[Formation]) -> None:
        self.config = config
        self.formations = list(formations)

    def before_take_off(self, plan: Plan, ready: Sequence[int]) -> Plan:
        """`plan` for the vehicles `ready` only (the others failed preflight); a `UserError` if it cannot be."""
        from clipswarm_gcs.planning.reform import reform_on_ground

        done = reform_on_ground(plan, self.formations, list(ready), self.config)
        if not done.ok:
            raise UserError(f"the show cannot go on with the {len(ready)} vehicles that passed preflight: "
                            f"{done.reason}")
        assert done.plan is not None
        return done.plan

    def reformer(self, plan: Plan) -> Reformer:
        """The manager's re-planner for a flight of `plan`."""
        return _Flown(self, plan).reform


class _Flown:
    """The plan flown now and the show's formations it still flies: each re-plan starts from the last."""

    def __init__(self, show: ShowReform, plan: Plan) -> None:
        self.show = show
        self.plan = plan
        self.kept = list(range(len(show.formations)))

    def reform(self, request: ReformRequest) -> ReformResult:
        from clipswarm_gcs.planning.reform import reform

        done = reform(self.plan, [self.show.formations[k] for k in self.kept], request.plan_t, request.flying,
                      request.positions, np.zeros_like(request.positions), request.dropped, self.show.config)
        if not done.ok or done.plan is None:
            return ReformResult(None, done.reason)
        self.plan, self.kept = done.plan, [self.kept[k] for k in done.formations]
        return ReformResult(PlanPath(done.plan), plan=done.plan.to_dict(),
                            detail={"formations": self.kept, "assignment": done.assignment,
                                    "timings_s": {k: round(v, 4) for k, v in done.timings.items()}})
