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
    from filters.compiled.engine import LANES_MIN_BATCH, kernels_cached

    # a batch as large as the lanes kernel's counts that kernel too: "auto" never compiles in a test
    return "auto" if kernels_cached(OBSERVERS, variants=LANES_MIN_BATCH) else "numpy"
