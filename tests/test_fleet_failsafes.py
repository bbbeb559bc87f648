"""Known failsafes set before the flight and put back after it, on stand-in vehicles (no flying)."""

import asyncio
from typing import Any

from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.failsafes import SHOW_FAILSAFES, Failsafes
from clipswarm_gcs.fleet.vehicle import CommandFailed, VehicleState
from clipswarm_gcs.px4 import PARAMS, DataLinkLossAction, OffboardLossAction


class Told(FlightSink):
    def __init__(self) -> None:
        self.events: list[tuple[str, int | None, dict[str, Any]]] = []
        self.messages: list[str] = []

    def event(self, what: str, sysid: int | None = None, **detail: Any) -> None:
        self.events.append((what, sysid, detail))

    def message(self, text: str, style: str = "") -> None:
        self.messages.append(text)

    def of(self, what: str) -> dict[int | None, dict[str, Any]]:
        return {sysid: detail for w, sysid, detail in self.events if w == what}


class StandIn:
    """What `Failsafes` uses of a vehicle: its state and its INT32 parameters, some of which it refuses."""

    def __init__(self, sysid: int, refuses: tuple[str, ...] = (), **own: int) -> None:
        self.sysid = sysid
        self.state = VehicleState(sysid, f"drone-{sysid}", landed="ON_GROUND")
        self.params = {name: int(PARAMS[name].default) for name in SHOW_FAILSAFES} | own
        self.refuses = refuses
        self.reachable = True

    async def get_param_int(self, name: str) -> int:
        return self.params[name]

    async def set_param_int(self, name: str, value: int) -> None:
        if name in self.refuses:
            raise CommandFailed(self.sysid, f"set {name}={value}", "TIMEOUT", unanswered=True)
        self.params[name] = value


def test_px4s_defaults_do_not_land_and_the_show_lands_on_both_losses():
    assert {n: PARAMS[n].default for n in SHOW_FAILSAFES} == {"NAV_DLL_ACT": DataLinkLossAction.DISABLED,
                                                              "COM_OBL_RC_ACT": OffboardLossAction.POSITION}
    assert SHOW_FAILSAFES == {"NAV_DLL_ACT": DataLinkLossAction.LAND, "COM_OBL_RC_ACT": OffboardLossAction.LAND}


def test_set_before_the_flight_old_to_new_in_the_record_a_refusal_is_a_preflight_problem():
    told = Told()
    fleet = [StandIn(1, NAV_DLL_ACT=2), StandIn(2, COM_OBL_RC_ACT=4), StandIn(3, refuses=("COM_OBL_RC_ACT",))]
    failsafes = Failsafes(told, lambda v: v.reachable)
    problems = asyncio.run(failsafes.apply(fleet))
    assert problems == {3: ["failsafes not set (set COM_OBL_RC_ACT=4: TIMEOUT)"]}
    assert fleet[0].params == fleet[1].params == dict(SHOW_FAILSAFES)
    assert told.of("failsafes") == {1: {"old": {"NAV_DLL_ACT": 2, "COM_OBL_RC_ACT": 0}, "new": dict(SHOW_FAILSAFES)},
                                    2: {"old": {"NAV_DLL_ACT": 0, "COM_OBL_RC_ACT": 4}, "new": dict(SHOW_FAILSAFES)}}


def test_put_back_where_down_disarmed_and_heard_kept_and_said_where_not():
    told = Told()
    fleet = [StandIn(sysid) for sysid in range(1, 6)]
    fleet[4].params["COM_OBL_RC_ACT"] = 4
    failsafes = Failsafes(told, lambda v: v.reachable)
    asyncio.run(failsafes.apply(fleet))
    fleet[1].state.landed, fleet[1].state.armed = "IN_AIR", True
    fleet[2].reachable = False
    fleet[3].refuses = ("COM_OBL_RC_ACT",)
    asyncio.run(failsafes.restore(fleet))
    assert fleet[0].params == {"NAV_DLL_ACT": 0, "COM_OBL_RC_ACT": 0}
    assert fleet[4].params == {"NAV_DLL_ACT": 0, "COM_OBL_RC_ACT": 4}
    assert all(v.params == dict(SHOW_FAILSAFES) for v in fleet[1:3])
    assert fleet[3].params == {"NAV_DLL_ACT": 0, "COM_OBL_RC_ACT": 4}
    assert told.of("failsafes_restored") == {1: {"values": {"NAV_DLL_ACT": 0, "COM_OBL_RC_ACT": 0}},
                                             4: {"values": {"NAV_DLL_ACT": 0}}, 5: {"values": {"NAV_DLL_ACT": 0}}}
    kept = {sysid: (detail["values"], detail["reason"]) for sysid, detail in told.of("failsafes_kept").items()}
    assert kept == {2: (dict(SHOW_FAILSAFES), "still armed"), 3: (dict(SHOW_FAILSAFES), "out of reach"),
                    4: ({"COM_OBL_RC_ACT": 4}, "set COM_OBL_RC_ACT=0: TIMEOUT")}
    assert "drone-3 keeps the show's failsafes NAV_DLL_ACT=3, COM_OBL_RC_ACT=4 (out of reach); its own were " \
           "NAV_DLL_ACT=0, COM_OBL_RC_ACT=0" in told.messages
    told.events.clear()
    asyncio.run(failsafes.restore(fleet))  # once only
    assert told.events == []
