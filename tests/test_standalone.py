"""The repository stands on its own: a user's clone is all there is.

Three checks on the tracked files (``git ls-files``):

* no file points into the development machine's read-only folder beside the repository (its
  spec, design notes and the paper's text); what the code relies on is written in ``docs/``
  (docs/interfaces.md, docs/model.md, docs/fancher.md). The one exception is tests/conftest.py,
  which locates the real third-party logs for the ``realdata`` fixture;
* every relative link of a markdown file names a file that exists, and a ``#section`` of a
  markdown file that it has (GitHub's heading anchors);
* every test file and test function a file cites exists: ``tests/....py`` and
  ``tests/....py::test_x`` anywhere, a bare ``test_x`` (a test module or function) outside tests/.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Written so that this file does not match itself.
OUTSIDE = re.compile(rb"\.\./shared|shared/(?:design|spec|seed)")
LOCATES_REAL_LOGS = {"tests/conftest.py"}
CHECKER = "tests/test_standalone.py"

LINK = re.compile(r"!?\[[^\]\n]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE_LINK = re.compile(r"^\s{0,3}\[[^\]\n]+\]:\s*<?(\S+?)>?(?:\s|$)", re.MULTILINE)
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
CODE_SPAN = re.compile(r"`[^`\n]*`")
HEADING = re.compile(r"^#{1,6}[ \t]+(.+?)[ \t#]*$", re.MULTILINE)

CITED_PATH = re.compile(rb"\btests/(?:[\w*-]+/)*[\w*-]+\.py(?:::(\w+))?")
CITED_NAME = re.compile(rb"\btest_\w+\*?")


def tracked_files() -> list[str]:
    """Repository-relative paths of the tracked files that exist in the working tree."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout (git ls-files failed): nothing to check")
    return [p for p in out.decode("utf-8").split("\0") if p and (REPO / p).is_file()]


def outside_references(files: list[str]) -> list[str]:
    """``path:line: text`` of every line pointing outside the repository."""
    found = []
    for rel in files:
        if rel in LOCATES_REAL_LOGS:
            continue
        data = (REPO / rel).read_bytes()
        for match in OUTSIDE.finditer(data):
            line_no = data.count(b"\n", 0, match.start()) + 1
            start = data.rfind(b"\n", 0, match.start()) + 1
            end = data.find(b"\n", match.end())
            line = data[start:end if end >= 0 else None].decode("utf-8", "replace").strip()
            found.append(f"{rel}:{line_no}: {line[:120]}")
    return found


def link_targets(markdown: str) -> list[str]:
    """Link and image targets of a markdown text, outside code blocks and code spans."""
    text = CODE_SPAN.sub("", FENCE.sub("", markdown))
    return LINK.findall(text) + REFERENCE_LINK.findall(text)


def heading_anchors(markdown: str) -> set[str]:
    """The anchors GitHub gives the headings of a markdown text (lower case, punctuation dropped,
    spaces to hyphens, a repeated heading numbered -1, -2, ...)."""
    anchors: set[str] = set()
    seen: dict[str, int] = {}
    for match in HEADING.finditer(FENCE.sub("", markdown)):
        slug = re.sub(r"[^\w\- ]", "", match.group(1).strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


def dead_links(files: list[str]) -> list[str]:
    """``file: target`` of every relative link whose file, or section of a markdown file, does not exist."""
    dead = []
    for rel in files:
        if not rel.endswith(".md"):
            continue
        md = REPO / rel
        for target in link_targets(md.read_text(encoding="utf-8")):
            if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target):
                continue  # a URL (https:, mailto:)
            path, _, anchor = target.partition("#")
            path = path.split("?", 1)[0]
            linked = md.parent / path if path else md
            if not linked.exists():
                dead.append(f"{rel}: {target}")
            elif anchor and linked.suffix == ".md" and anchor not in heading_anchors(linked.read_text(encoding="utf-8")):
                dead.append(f"{rel}: {target}")
    return dead


def defined_tests() -> tuple[set[str], set[str]]:
    """Names of the test modules (stems) and of every function defined in a test file."""
    modules, functions = set(), set()
    for path in (REPO / "tests").rglob("*.py"):
        modules.add(path.stem)
        functions.update(re.findall(r"^\s*def (\w+)\(", path.read_text(encoding="utf-8"), re.MULTILINE))
    return modules, functions


def missing_citations(files: list[str]) -> list[str]:
    """``file: citation`` of every cited test path or name that does not exist."""
    modules, functions = defined_tests()
    missing = []
    for rel in files:
        if rel == CHECKER:
            continue  # its own self-test plants citations that do not exist
        data = (REPO / rel).read_bytes()
        for match in CITED_PATH.finditer(data):
            cited = match.group(0).decode()
            path_part, _, name = cited.partition("::")
            targets = sorted(REPO.glob(path_part)) if "*" in path_part else [REPO / path_part]
            if not any(t.is_file() for t in targets):
                missing.append(f"{rel}: {cited}")
            elif name and not any(re.search(rf"^\s*def {name}\(", t.read_text(encoding="utf-8"), re.MULTILINE)
                                  for t in targets if t.is_file()):
                missing.append(f"{rel}: {cited}")
        if rel.startswith("tests/"):
            continue  # in tests, a bare test_... is as often a data file's name (the real logs)
        for match in CITED_NAME.finditer(CITED_PATH.sub(b" ", data)):
            cited = match.group(0).decode()
            if cited.endswith("*"):
                prefix = cited[:-1]
                if not any(m.startswith(prefix) for m in modules | functions):
                    missing.append(f"{rel}: {cited}")
            elif cited not in modules and cited not in functions:
                missing.append(f"{rel}: {cited}")
    return missing


def test_no_file_points_outside_the_repository():
    found = outside_references(tracked_files())
    assert not found, ("these lines point outside the repository; point them at docs/ instead:\n"
                       + "\n".join(found))


def test_every_relative_markdown_link_names_an_existing_file():
    dead = dead_links(tracked_files())
    assert not dead, "dead relative links:\n" + "\n".join(dead)


def test_every_cited_test_file_and_function_exists():
    missing = missing_citations(tracked_files())
    assert not missing, "cited tests that do not exist:\n" + "\n".join(missing)


def test_the_checks_find_what_they_look_for(tmp_path, monkeypatch):
    """Each check flags a planted fault (so a pass above means something)."""
    (tmp_path / "docs").mkdir()
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_real.py").write_text("def test_there():\n    pass\n", encoding="utf-8")
    (tmp_path / "docs" / "a.md").write_text(
        "# Top\n\nSee [b](b.md), [gone](gone.md#x), [web](https://example.org), [here](#top), `[code](nope.md)`.\n"
        "![img](../pic.png) [sec](b.md#a-μ-section-2) [nosec](b.md#missing) [self](#nowhere)\n\n"
        "```\n[fenced](nope.md)\n# not a heading\n```\n", encoding="utf-8")
    (tmp_path / "docs" / "b.md").write_text("## A μ section (2.)\n", encoding="utf-8")
    (tmp_path / "tests" / "test_data.py").write_text("LOG = 'test_CanMessage.blf'  # tests/test_real.py\n")
    (tmp_path / "pic.png").write_bytes(b"")
    outside = "../" + "shared" + "/spec/x.md"
    (tmp_path / "code.py").write_text(
        f'"""See {outside}; tests/test_real.py::test_there, tests/test_real.py::test_gone,\n'
        'tests/test_missing.py, test_there, test_real, test_nothing, tests/test_re*.py."""\n', encoding="utf-8")
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    files = ["docs/a.md", "docs/b.md", "code.py", "tests/test_real.py", "tests/test_data.py"]
    assert outside_references(files) == [f'code.py:1: """See {outside}; tests/test_real.py::test_there, '
                                         "tests/test_real.py::test_gone,"]
    assert dead_links(files) == ["docs/a.md: gone.md#x", "docs/a.md: b.md#missing", "docs/a.md: #nowhere"]
    assert missing_citations(files) == ["code.py: tests/test_real.py::test_gone", "code.py: tests/test_missing.py",
                                        "code.py: test_nothing"]
