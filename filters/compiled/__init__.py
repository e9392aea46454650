"""Optional compiled step kernels (numba) for the observers; the numpy code stays the reference.

``engine`` of :func:`filters.driver.run_observer`: ``"auto"`` uses the kernels when numba imports
and the observer is one they implement, ``"numpy"`` never does, ``"compiled"`` insists (an error if
numba is missing). Why a compiled path at all: a filter step is ~100-200 numpy calls on arrays of
a few dozen numbers, so the interpreter, not the arithmetic, sets the speed (measured in
``benchmarks/observers.py``; figures in the README).

This is the only part of ``filters`` that imports anything beyond numpy and scipy, and it does so
only when a run asks for it.
"""

from __future__ import annotations

ENGINES = ("auto", "numpy", "compiled")


def numba_version() -> str | None:
    """numba's version if it can be imported, else None."""
    try:
        import numba
    except Exception:   # ImportError, or a numba build that does not match numpy
        return None
    return str(numba.__version__)
