"""The run on screen: a live table per vehicle and a progress bar of the plan's phases.

A sink of the flight feed for the phase and the messages; reads the vehicles'
latest state when `update` is called (a few times a second); it never blocks the
setpoint stream (rich renders on its own refresh thread from what `update`
last built). Large fleets show the vehicles that need attention first, then
as many as fit, and a one-line count of the rest.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.vehicle import VehicleState

MAX_ROWS = 24


def _severity(s: VehicleState, now: float, warn_error_m: float) -> int:
    if s.status.bad or s.faults:
        return 0
    if s.link_age(now) > 1.0 or (s.error_m or 0.0) > warn_error_m:
        return 1
    return 2


def _link_text(age: float) -> Text:
    if math.isinf(age):
        return Text("-", style="dim")
    style = "green" if age < 0.5 else "yellow" if age < 1.5 else "bold red"
    return Text(f"{age * 1000:.0f} ms", style=style)


def vehicle_table(states: Sequence[VehicleState], now: float, warn_error_m: float = 1.0,
                  max_rows: int = MAX_ROWS) -> Table:
    """One row per vehicle (worst first when they do not all fit)."""
    table = Table(expand=False, pad_edge=False, box=None, header_style="bold")
    for col, justify in (("id", "right"), ("name", "left"), ("state", "left"), ("mode", "left"),
                         ("armed", "center"), ("alt m", "right"), ("err m", "right"),
                         ("battery", "right"), ("link", "right")):
        table.add_column(col, justify=justify)
    ordered = list(states)
    if len(ordered) > max_rows:
        ordered.sort(key=lambda s: (_severity(s, now, warn_error_m), s.sysid))
    for s in ordered[:max_rows]:
        sev = _severity(s, now, warn_error_m)
        state_style = "bold red" if sev == 0 else "yellow" if sev == 1 else "green"
        err = "-" if s.error_m is None else f"{s.error_m:.2f}"
        alt = "-" if s.ned is None else f"{max(-s.ned[2], 0.0):.1f}"
        bat = "-" if s.battery_pct is None else f"{s.battery_pct:.0f}%"
        table.add_row(str(s.sysid), s.name, Text(s.status.value, style=state_style), s.mode,
                      "yes" if s.armed else "no", alt,
                      Text(err, style="yellow" if (s.error_m or 0.0) > warn_error_m else ""),
                      bat, _link_text(s.link_age(now)))
    if len(ordered) > max_rows:
        table.caption = f"... and {len(ordered) - max_rows} more vehicles, all nominal"
    return table


class FleetDisplay(FlightSink):
    """A rich Live view of the fleet; `enabled=False` makes every call a no-op (tests, pipes)."""

    def __init__(self, states: Callable[[], Sequence[VehicleState]], clock: Callable[[], float], *,
                 console: Console | None = None, enabled: bool = True, warn_error_m: float = 1.0) -> None:
        self._states = states
        self._clock = clock
        self._warn = warn_error_m
        self.console = console or Console(stderr=True)
        self.enabled = enabled and self.console.is_terminal
        self._progress = Progress(TextColumn("[bold]{task.description:<12}"), BarColumn(),
                                  TextColumn("{task.percentage:>5.1f}%"), TimeElapsedColumn(),
                                  console=self.console)
        self._task = self._progress.add_task("connecting", total=1.0)
        self._message = Text("")
        self._live: Live | None = None

    def __enter__(self) -> "FleetDisplay":
        if self.enabled:
            self._live = Live(self._render(), console=self.console, refresh_per_second=4, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._live is not None:
            self._live.update(self._render())
            self._live.__exit__(*exc)
            self._live = None

    def phase(self, name: str, progress: float) -> None:
        """The current phase of the plan and how far through the whole plan we are (0..1)."""
        self._progress.update(self._task, description=name, completed=max(0.0, min(1.0, progress)))

    def message(self, text: str, style: str = "") -> None:
        """A line under the table (the last decision or warning); always printed when not live."""
        self._message = Text(text, style=style)
        if not self.enabled:
            self.console.print(text, style=style, highlight=False)

    def update(self) -> None:
        if self._live is not None:
            self._live.update(self._render())

    def _render(self) -> Group:
        return Group(vehicle_table(self._states(), self._clock(), self._warn), self._progress, self._message)
