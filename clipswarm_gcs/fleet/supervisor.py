"""The flight's background tasks (watchdog, lights, setpoint stream), none of which may die unseen.

An `asyncio.TaskGroup` cancels every sibling when one task fails: in the air that is the worst
answer, since the setpoint stream must go on while the policy brings the fleet down. So each
task gets a done-callback instead: a task that ends while it should still run (it raised, or
returned, or something else cancelled it) is reported as a fault for the fleet policy, with its
traceback in the record; `stop` cancels them all at the end and waits for each.
"""

from __future__ import annotations

import asyncio
import traceback
from collections.abc import Callable, Coroutine
from typing import Any

from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.policy import Fault, FaultEvent


class Supervisor:
    """Starts, watches and stops the tasks of one flight."""

    def __init__(self, feed: FlightSink, report: Callable[[FaultEvent], None]) -> None:
        self._feed = feed
        self._report = report
        self._tasks: dict[str, asyncio.Task[None]] = {}
        self._stopping = False

    def start(self, name: str, coro: Coroutine[Any, Any, None]) -> None:
        task = asyncio.create_task(coro, name=name)
        self._tasks[name] = task
        task.add_done_callback(self._ended)

    def alive(self, name: str) -> bool:
        task = self._tasks.get(name)
        return task is not None and not task.done()

    def _ended(self, task: asyncio.Task[None]) -> None:
        if self._stopping:
            return
        name = task.get_name()
        if task.cancelled():
            why = "was cancelled"
        elif (err := task.exception()) is not None:
            why = f"failed: {type(err).__name__}: {err}"
            self._feed.event("task_failed", task=name, error=why,
                             traceback="".join(traceback.format_exception(err)))
        else:
            why = "ended"
        self._report(FaultEvent(Fault.TASK_FAILED, None, f"the {name} task {why}"))

    async def stop(self) -> None:
        """Cancel every task and wait for them (their endings are no faults now)."""
        self._stopping = True
        for task in self._tasks.values():
            task.cancel()
        await asyncio.gather(*self._tasks.values(), return_exceptions=True)
        self._tasks = {}
        self._stopping = False
