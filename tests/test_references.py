"""Every document the package, its tests, notebooks, benchmarks and README cite is in the repository."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Files the package or a benchmark writes (named as outputs, not cited as documents).
WRITTEN = {"report.md", "table.md"}
CITED = re.compile(r"\b[\w./-]+\.md\b")


def _sources():
    for folder in ("mosaic_drake", "tests", "benchmarks", "notebooks", "docs", ".ci"):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and path.suffix in (".py", ".ipynb", ".md", "") and "__pycache__" not in path.parts:
                yield path
    yield ROOT / "README.md"


def test_every_cited_document_exists_and_no_issue_number_is_cited():
    checked = 0
    for path in _sources():
        if path.name == Path(__file__).name:  # this file names a missing document on purpose
            continue
        text = path.read_text(errors="replace")
        for name in CITED.findall(text):
            checked += 1
            if name in WRITTEN:
                continue
            assert (ROOT / name).is_file() or (path.parent / name).is_file(), f"{path.relative_to(ROOT)} cites {name}"
        found = re.search(r"\b[Ii]ssues? #?\d+|\(issue[ :]", text)
        assert found is None, f"{path.relative_to(ROOT)} cites an issue nobody can look up: {found.group()!r}"
    assert checked >= 3  # README.md is cited; the scan sees the files


def test_the_check_sees_a_missing_document(tmp_path):
    assert CITED.findall("as DESIGN.md fixes, and README.md") == ["DESIGN.md", "README.md"]
    assert not (ROOT / "DESIGN.md").exists()
