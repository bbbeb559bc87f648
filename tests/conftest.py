"""Settings for the whole suite."""

import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    # Test workers share the cores: with one torch (OpenMP) thread each they take turns, with one per
    # core each their threads spin waiting for one another (on 2 cores and 4 workers, the scorer's
    # tests took half as long again). Set before any test module loads torch; CLI runs inherit it.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
