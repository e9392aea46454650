"""What ``pip install .`` gives a user holds the whole tool: the wheel has every module and data file
of the packages, the sdist every file of the source, and nothing is listed by hand that could drift.

Both are built, as a user's pip would build them, from a copy of the source tree (so a build never
writes into the checkout and a file that is not in the tree cannot sneak in).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("sideslip_cli", "filters", "formats", "reports", "plant")
# Top-level folders and files of the source that the sdist carries besides the packages.
SDIST_EXTRA = ("tests", "examples", "docs", "benchmarks", ".ci", "README.md", "pyproject.toml", "MANIFEST.in")


def source_files() -> list[str]:
    """The files of the source tree (relative posix paths): git's list in a checkout, else every file
    below the repository except caches and build output."""
    if (REPO / ".git").exists() and shutil.which("git"):
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                             cwd=REPO, capture_output=True, check=True).stdout
        names = [n for n in out.decode().split("\0") if n]
        return sorted(n for n in names if (REPO / n).is_file())
    skip = {"__pycache__", ".pytest_cache", "build", "dist", ".git"}
    return sorted(p.relative_to(REPO).as_posix() for p in REPO.rglob("*")
                  if p.is_file() and not skip & set(p.relative_to(REPO).parts)
                  and not p.name.endswith((".pyc", ".egg-info")) and ".egg-info" not in p.as_posix())


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[set[str], set[str], list[str], Path]:
    """(files in the wheel, files in the sdist without its top folder, the source files, the wheel)."""
    pytest.importorskip("build", reason="the packaging test needs the `build` package (pip install '.[test]')")
    files = source_files()
    src = tmp_path_factory.mktemp("src")
    for name in files:
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, src / name)
    out = tmp_path_factory.mktemp("dist")
    done = subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--sdist", "--wheel",
                           "--outdir", str(out), str(src)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.fail(f"building the sdist and wheel failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    wheel = next(out.glob("*.whl"))
    sdist = next(out.glob("*.tar.gz"))
    wheel_names = set(zipfile.ZipFile(wheel).namelist())
    with tarfile.open(sdist) as tar:
        sdist_names = {m.name.split("/", 1)[1] for m in tar.getmembers() if m.isfile() and "/" in m.name}
    return wheel_names, sdist_names, files, wheel


def test_the_wheel_holds_every_file_of_every_package(built):
    wheel, _, files, _ = built
    expected = [n for n in files if n.split("/", 1)[0] in PACKAGES]
    assert any(n.startswith("sideslip_cli/commands/") for n in expected)      # the tree is what we think
    missing = [n for n in expected if n not in wheel]
    assert not missing, f"the wheel lacks {missing}: add their suffix to [tool.setuptools.package-data]"


def test_the_wheel_holds_nothing_but_the_packages_and_its_metadata(built):
    wheel, _, _, _ = built
    stray = sorted(n for n in wheel if n.split("/", 1)[0] not in PACKAGES and ".dist-info/" not in n)
    assert not stray
    assert not [n for n in wheel if "__pycache__" in n or n.endswith(".pyc")]


def test_the_wheel_declares_the_command_line_entry_point(built):
    names, _, _, wheel = built
    entry = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry).decode()
    assert "[console_scripts]" in text
    assert "sideslip-cli = sideslip_cli.cli:main" in text


def test_the_sdist_holds_the_whole_source(built):
    _, sdist, files, _ = built
    expected = [n for n in files if n.split("/", 1)[0] in PACKAGES + SDIST_EXTRA]
    missing = [n for n in expected if n not in sdist]
    assert not missing, f"the sdist lacks {missing[:10]}: see MANIFEST.in"
    assert not [n for n in sdist if "__pycache__" in n or n.endswith(".pyc")]


def test_every_command_module_imports():
    """The click group lists every command and each one loads (a missing module is an error, never
    a command quietly left out)."""
    from click.testing import CliRunner

    from sideslip_cli.cli import COMMANDS, main

    for name in COMMANDS:
        result = CliRunner().invoke(main, [name, "--help"])
        assert result.exit_code == 0, (name, result.output)
    listing = CliRunner().invoke(main, ["--help"]).output
    assert all(name in listing for name in COMMANDS)
