"""The package layering of docs/architecture.md, checked on the source."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

ALLOWED = {
    "filters": {"numpy", "scipy", "filters"},
    "formats": {"numpy", "pandas", "can", "cantools", "mcap", "mcap_ros2", "mcap_protobuf",
                "asammdf", "pyarrow", "google", "lz4", "zstandard", "formats", "filters"},
    "reports": {"numpy", "pandas", "matplotlib", "reports", "filters"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _stdlib() -> set[str]:
    import sys

    return set(sys.stdlib_module_names)


# The one exception, measured in benchmarks/observers.py: the optional compiled kernels.
COMPILED = REPO / "filters" / "compiled"


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_what_its_layer_allows(package: str) -> None:
    stdlib = _stdlib()
    offending = {}
    for path in sorted((REPO / package).rglob("*.py")):
        allowed = ALLOWED[package] | ({"numba"} if COMPILED in path.parents else set())
        extra = _imports(path) - allowed - stdlib
        if extra:
            offending[str(path.relative_to(REPO))] = sorted(extra)
    assert not offending, f"imports outside the {package} layer: {offending}"


def test_plant_dynamics_never_import_the_observer_model() -> None:
    forbidden = {"filters.model", "filters.tyres", "filters.kalman", "filters.observers", "filters.driver",
                 "filters.sigma_points", "filters.reference"}
    found = {}
    for path in sorted((REPO / "plant").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            mods = []
            if isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            bad = [m for m in mods if m in forbidden]
            if bad:
                found[str(path.relative_to(REPO))] = bad
    assert not found, f"the plant must not share the observer model: {found}"


def test_importing_the_filters_does_not_import_numba() -> None:
    """numba is loaded only when a run uses the compiled engine (nothing happens at import)."""
    import subprocess
    import sys

    code = ("import sys, filters.driver, filters.observers, filters.compiled, filters.compiled.engine; "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
