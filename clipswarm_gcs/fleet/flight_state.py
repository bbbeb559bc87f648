"""What the fleet manager, its watchdog and the policy's responses know of the flight as a whole.

One object, made by the manager and handed to the others, instead of sets and fields shared by
reference: who the show flies, who is out of reach, who dropped out of it (and why), and since
when the plan has been followed.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FlightState:
    flying: set[int] = field(default_factory=set)
    """The vehicles the plan flies (the others stay on the ground, unarmed)."""
    lost: set[int] = field(default_factory=set)
    """Out of reach: silent for the link timeout (the watchdog keeps it; the policy reads it)."""
    dropped: dict[int, str] = field(default_factory=dict)
    """Out of the show, with the reason: landed by the policy while the others go on."""
    following_since: float | None = None
    """Mission time the plan (or a re-formed one) started; None while the fleet is not following one."""

    def in_show(self) -> set[int]:
        """The vehicles still flying the show."""
        return self.flying - set(self.dropped)
