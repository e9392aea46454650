"""The observer engine for tests that are not about the engine (imported by the test modules; the
root conftest clears the choice before every test, so a test that compares two runs compares one
engine's).

"auto" (the compiled kernels) where numba's cache already holds the kernels of all five observers
and the lanes kernel, else "numpy"; neither adds a note to the output. The kernels are built by the tests of the
compiled engine (tests/filters/test_compiled.py and the tests marked ``xdist_group("numba-...")``:
each group on one worker, scheduled first), or by an earlier session; they give the numpy
reference's results to rounding (those tests check it), run each step 20-40x faster, and load from
the cache in about a second. A test that does not test them never waits minutes for them.

The tests of the numpy reference itself (its covariances, its repairs, its equations) name
"numpy"; the tests of the kernels name "compiled" or "auto".
"""

from __future__ import annotations

import functools

from filters.layout import OBSERVERS


@functools.cache
def engine_for() -> str:
    """"auto" or "numpy" (above), chosen once per test for all its runs."""
    from filters.compiled import numba_version

    if numba_version() is None:
        return "numpy"
    from filters.compiled.engine import kernels_cached

    return "auto" if kernels_cached(OBSERVERS) and _lanes_cached() else "numpy"


def _lanes_cached() -> bool:
    """Whether numba's cache holds the lanes kernel too (a batch of 8 or more UKF variants runs on
    it, filters.compiled.engine.LANES_MIN_BATCH): "auto" must not compile it inside a test."""
    from filters.compiled import lanes

    try:
        return bool(lanes.lane_ukf_block._cache._cache_file._load_index())
    except Exception:   # noqa: BLE001 - numba's private cache API: when it moves, assume not cached
        return False
