"""Known failsafes: once preflight has passed, before anything arms, every vehicle is told to land
where it is when it loses the ground station or its setpoints; after the flight it gets its own
settings back.

A vehicle the ground station has lost must leave the show without crossing it. PX4's defaults
do not see to that: on an offboard loss (COM_OBL_RC_ACT 0) it hovers in position mode until its
battery fails, on a lost link (NAV_DLL_ACT 0) it does nothing, and a return, which many set,
climbs and flies straight home through the formation. Landing where it is comes straight down,
after PX4's COM_FAIL_ACT_T in hold (5 s): by then the fleet policy has the others holding and
begins to land them, lowest first. In a stacked formation its way down still passes where those
below it were; nothing the ground station sends can steer it any more.

Why the old values are put back: PX4 keeps parameters across reboots, and how a vehicle behaves
when flown otherwise (by radio, from QGroundControl) is its owner's choice. So once the fleet is
done, each vehicle that is on the ground, disarmed and still heard gets its own values back; one
that is not (in the air, out of reach, or refusing) keeps the show's, and the feed says so in
words. The record holds every change: old -> new when set (`failsafes`), and `failsafes_restored`
or `failsafes_kept` at the end. A vehicle that refuses a setting is a preflight problem.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterable, Mapping

from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.vehicle import CommandFailed, Vehicle
from clipswarm_gcs.px4 import DataLinkLossAction, OffboardLossAction

SHOW_FAILSAFES: Mapping[str, int] = {"NAV_DLL_ACT": DataLinkLossAction.LAND, "COM_OBL_RC_ACT": OffboardLossAction.LAND}
"""What every vehicle does while the show flies: land where it is, on a lost ground station link (after PX4's
COM_DL_LOSS_T) and on lost offboard setpoints (after COM_OF_LOSS_T). The loss times stay the vehicle's own."""


def _text(values: Mapping[str, int]) -> str:
    return ", ".join(f"{name}={value}" for name, value in values.items())


class Failsafes:
    """Sets the show's failsafes on a fleet (`apply`) and puts each vehicle's own back (`restore`)."""

    def __init__(self, feed: FlightSink, reachable: Callable[[Vehicle], bool]) -> None:
        self._feed = feed
        self._reachable = reachable
        self._old: dict[int, dict[str, int]] = {}  # sysid -> the values it had, of those changed

    async def apply(self, vehicles: Iterable[Vehicle]) -> dict[int, list[str]]:
        """Set SHOW_FAILSAFES on every vehicle at once; the preflight problems of those that refused, by sysid."""
        vs = list(vehicles)
        results = await asyncio.gather(*(self._apply(v) for v in vs), return_exceptions=True)
        problems = {}
        for v, result in zip(vs, results):
            if isinstance(result, CommandFailed):
                problems[v.sysid] = [f"failsafes not set ({result.command}: {result.result})"]
            elif isinstance(result, BaseException):
                raise result
        return problems

    async def _apply(self, v: Vehicle) -> None:
        old = {name: await v.get_param_int(name) for name in SHOW_FAILSAFES}
        changed = {name: value for name, value in old.items() if value != SHOW_FAILSAFES[name]}
        self._old[v.sysid] = {}
        for name in changed:
            await v.set_param_int(name, SHOW_FAILSAFES[name])
            self._old[v.sysid][name] = old[name]
        self._feed.event("failsafes", sysid=v.sysid, old=old, new=dict(SHOW_FAILSAFES))

    async def restore(self, vehicles: Iterable[Vehicle]) -> None:
        """Put back each vehicle's own values where it is down, disarmed and heard; say where not."""
        vs = [v for v in vehicles if self._old.get(v.sysid)]
        await asyncio.gather(*(self._restore(v) for v in vs))

    async def _restore(self, v: Vehicle) -> None:
        old, s = self._old.pop(v.sysid), v.state
        reason = ("out of reach" if not self._reachable(v) else "still armed" if s.armed
                  else "not known to be on the ground" if not s.on_ground else "")
        restored: dict[str, int] = {}
        kept: dict[str, int] = {}
        for name, value in old.items():
            if not reason:
                try:
                    await v.set_param_int(name, value)
                    restored[name] = value
                    continue
                except CommandFailed as err:
                    reason = f"{err.command}: {err.result}"
            kept[name] = SHOW_FAILSAFES[name]
        if restored:
            self._feed.event("failsafes_restored", sysid=v.sysid, values=restored)
        if kept:
            self._feed.event("failsafes_kept", sysid=v.sysid, values=kept, reason=reason)
            self._feed.message(f"{s.name} keeps the show's failsafes {_text(kept)} ({reason}); its own were "
                               f"{_text({n: old[n] for n in kept})}", "yellow")
