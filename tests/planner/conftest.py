"""Compile (or load from numba's cache) the fast kernels once per session, so tests stay fast."""

import pytest


@pytest.fixture(scope="session")
def fast_kernels():
    from eed.planner import fast
    fast.warm_up()
    return fast
