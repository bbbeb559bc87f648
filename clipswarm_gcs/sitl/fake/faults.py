"""Faults one fake vehicle can be told to have: the failures a GCS must survive.

A `Faults` record is plain data so that a fleet file can embed one per vehicle;
times are seconds after the fleet started. `Faults.parse` reads the command
line's compact form, e.g. ``link_lost_at=5,link_back_at=9,packet_loss_pct=10``.
Who has which faults is one grammar for the command line and the fleet file:
a sysid, a vehicle's name (fleet file), or `all` for every vehicle (`assign_faults`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator


class Faults(BaseModel):
    """What goes wrong with one vehicle, and when."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    link_lost_at: float | None = Field(None, ge=0, description="link goes silent (both ways) at this time")
    link_back_at: float | None = Field(None, ge=0, description="link comes back at this time")
    packet_loss_pct: float = Field(0.0, ge=0, le=100, description="each packet, either way, is lost with this chance")
    refuse_arming: bool = Field(False, description="a pre-arm check fails: arming is denied")
    refuse_offboard: bool = Field(False, description="switching to offboard is always rejected")
    ack_delay_s: float = Field(0.0, ge=0, le=60, description="COMMAND_ACKs leave this late")
    gps_lost_at: float | None = Field(None, ge=0, description="GPS fix lost at this time (health bits drop)")
    gps_back_at: float | None = Field(None, ge=0, description="GPS fix back at this time")
    ignore_takeoffs: int = Field(0, ge=0, le=10, description="the first this many take-off commands are "
                                 "acknowledged and left undone, as by a PX4 that stays on the ground")
    battery_pct: float = Field(100.0, gt=0, le=100, description="charge at boot, in percent (low battery: below 15)")
    wander: bool = Field(False, description="hovers off a still setpoint as PX4 SITL does (0.34 m mean; "
                                            "SIH's sensor noise through the estimator), from boot")
    setpoint_offset_m: tuple[float, float, float] | None = Field(
        None, description="offboard position setpoints are flown this far off (local NED, m), as by a vehicle "
                          "pushed aside that reports where it really is (fleet files only: a list of three)")

    @model_validator(mode="after")
    def _windows_in_order(self) -> Faults:
        for lost, back, what in ((self.link_lost_at, self.link_back_at, "link"),
                                 (self.gps_lost_at, self.gps_back_at, "gps")):
            if back is not None and (lost is None or back <= lost):
                raise ValueError(f"{what}_back_at needs an earlier {what}_lost_at")
        return self

    def link_up(self, t: float) -> bool:
        return not _in_window(t, self.link_lost_at, self.link_back_at)

    def gps_ok(self, t: float) -> bool:
        return not _in_window(t, self.gps_lost_at, self.gps_back_at)

    @classmethod
    def parse(cls, text: str) -> Faults:
        """Faults from ``key=value,key=value`` (keys are the field names; booleans true/false)."""
        fields: dict[str, str] = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            key, sep, value = item.partition("=")
            if not sep:
                raise ValueError(f"fault {item!r} is not key=value; keys: {', '.join(cls.model_fields)}")
            fields[key.strip()] = value.strip()
        return _validated(fields)


ALL = "all"
"""Who stands for every vehicle, in a fleet file's `sitl.faults` and in `--fault all:...` alike."""


def assign_faults(entries: Iterable[tuple[int | str, Mapping[str, object]]], sysids: Sequence[int],
                  names: Mapping[str, int] | None = None) -> dict[int, Faults]:
    """Faults per sysid from (who, fields) in order, each adding to those before: who is `ALL`, a
    sysid, or a name in `names` (name -> sysid). Vehicles that no entry names are left out."""
    names = names or {}
    fields: dict[int, dict[str, object]] = {}
    for who, given in entries:
        if who == ALL:
            targets = list(sysids)
        else:
            sysid = int(who) if isinstance(who, int) or who.strip().isdigit() else names.get(who)
            if sysid not in sysids:
                named = f"; names {', '.join(names)}" if names else ""
                raise ValueError(f"names {who!r}, which is no vehicle of the fleet (sysids {min(sysids)}..{max(sysids)}"
                                 f"{named}; {ALL}: every vehicle)")
            targets = [sysid]
        for sysid in targets:
            fields.setdefault(sysid, {}).update(given)
    return {sysid: _validated(f) for sysid, f in fields.items()}


def fault_assignments(texts: list[str], sysids: list[int]) -> dict[int, Faults]:
    """Faults per sysid from ``SYSID:key=value,...`` or ``all:key=value,...`` (later ones add to earlier)."""
    entries = []
    for text in texts:
        who, sep, rest = text.partition(":")
        if not sep:
            raise ValueError(f"fault {text!r} needs SYSID: or {ALL}: in front")
        entries.append((who.strip(), Faults.parse(rest).model_dump(exclude_unset=True)))
    try:
        return assign_faults(entries, sysids)
    except ValueError as err:
        raise ValueError(f"--fault {err}") from None


def _validated(fields: dict[str, object]) -> Faults:
    """Faults from loose fields; a ValueError that names the field, in one line."""
    try:
        return Faults.model_validate(fields)
    except ValidationError as err:
        raise ValueError("; ".join(f"{'.'.join(map(str, e['loc'])) or 'faults'}: {e['msg']}"
                                   for e in err.errors())) from None


def _in_window(t: float, start: float | None, end: float | None) -> bool:
    return start is not None and t >= start and (end is None or t < end)
