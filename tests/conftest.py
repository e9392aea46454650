"""Shared fixtures: where ../shared/ is, and the shipped example vehicle."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    """The read-only ``shared/`` folder beside the repository (override with SIDESLIP_SHARED)."""
    override = os.environ.get("SIDESLIP_SHARED")
    return Path(override) if override else REPO.parent / "shared"


@pytest.fixture(scope="session")
def shared() -> Path:
    path = shared_dir()
    if not path.is_dir():
        pytest.skip(f"real third-party logs not found at {path} (set SIDESLIP_SHARED to a folder with realdata/)")
    return path


@pytest.fixture(autouse=True)
def _one_engine_per_test():
    """suite_engine.engine_for chooses once per test: a test that compares two runs compares one
    engine's."""
    from suite_engine import engine_for

    engine_for.cache_clear()
    yield


@pytest.fixture(scope="session")
def realdata(shared: Path) -> Path:
    return shared / "realdata"


@pytest.fixture(scope="session")
def example_vehicle():
    from filters.vehicle import load_vehicle

    return load_vehicle(REPO / "examples" / "vehicle.toml")


def pytest_collection_modifyitems(items):
    """Order and group the tests for ``--dist loadgroup`` (pytest-xdist, pyproject's addopts).

    The tests marked ``xdist_group`` come first, in their collection order: each such group binds
    numba kernels that the first test to use them compiles (minutes of CPU,
    tests/filters/test_compiled.py), so each starts on a worker of its own at once and the rest of
    the suite fills in around them (pytest-xdist 3.9 already hands out the largest groups first;
    this keeps it so on any version, and under ``-n 0`` the compiling comes first).

    Every other test is grouped by its module: a module's tests run on one worker, so its
    module-scoped fixtures (simulated records, observer runs) are computed once, not once on each
    worker.
    """
    items.sort(key=lambda item: item.get_closest_marker("xdist_group") is None)
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(f"module {item.path.relative_to(REPO).as_posix()}"))
