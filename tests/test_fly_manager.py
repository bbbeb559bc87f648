"""The fleet manager's lifecycle: what it borrows from the event loop and MAVSDK it gives back."""

from __future__ import annotations

import asyncio
import time
from concurrent.futures import ThreadPoolExecutor

import mavsdk.logging
import pytest

from clipswarm_gcs.fleet.events import FlightFeed
from clipswarm_gcs.fleet.manager import FleetManager
from clipswarm_gcs.sitl.section import demo_fleet


@pytest.mark.parametrize("loop_had_one", [False, True])
def test_the_loop_gets_its_default_executor_back_and_mavsdk_its_logging(loop_had_one):
    """MAVSDK's asyncio calls run on the loop's default executor, which the manager sizes for the
    fleet while it runs; afterwards the loop's own (or none yet) is back, and still usable."""

    async def main() -> None:
        loop = asyncio.get_running_loop()
        own = ThreadPoolExecutor(max_workers=1) if loop_had_one else None
        if own is not None:
            loop.set_default_executor(own)
        async with FleetManager(demo_fleet(), FlightFeed(time.monotonic)):
            assert loop._default_executor not in (None, own)
            assert mavsdk.logging._log_callback_ref is not None
        assert loop._default_executor is own
        assert mavsdk.logging._log_callback_ref is None
        assert await loop.run_in_executor(None, lambda: 42) == 42

    asyncio.run(main())
