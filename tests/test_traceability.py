"""Traceability: the code cites the thesis by equation numbers that docs/design.md lists, and
docs/design.md (never a document outside the repository) for its conventions and decisions."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("gs_core", "mavbridge", "sim", "tools")
DESIGN = ROOT / "docs" / "design.md"
#: an equation label of the thesis' chapters 2 and 4-6 as the code writes it, e.g. "(5.2)"
EQUATION = re.compile(r"\(([2456]\.[1-9][0-9]?)\)")
#: a citation of a docs/design.md section, e.g. "docs/design.md §The yaw rotation T(psi)"
SECTION = re.compile(r"design\.md §([A-Z][A-Za-z ]*?(?: T\(psi\))?)(?=[),.;:\"\n]| \()")


def _sources(*dirs: str):
    for d in dirs:
        yield from sorted((ROOT / d).rglob("*.py"))


def _design_headings() -> set[str]:
    """Headings without their parenthetical, e.g. "Schedulers" of "Schedulers (`schedule.py`)"."""
    return {re.sub(r" \(.*\)$", "", m.group(1).strip()).replace("ψ", "psi")
            for m in re.finditer(r"^#{2,4} (.+)$", DESIGN.read_text(), re.M)}


def test_nothing_cites_a_design_document_outside_the_repository():
    other = "DESIGN" + ".md"  # the repository's own is docs/design.md
    hits = [f"{p.relative_to(ROOT)}:{n}" for p in [*_sources(*PACKAGES, "tests"),
                                                    *sorted((ROOT / "docs").rglob("*.md")),
                                                    ROOT / "README.md"]
            for n, line in enumerate(p.read_text().splitlines(), 1) if other in line]
    assert hits == []


def test_every_cited_equation_is_in_the_design_notes_table():
    text = DESIGN.read_text()
    table = text[text.index("### Thesis references"):text.index("### Frames")]
    listed = set(EQUATION.findall(table))
    # ranges in the table, e.g. (4.9)-(4.10), list both ends; "(2.6), (2.8)" both
    cited = {(str(p.relative_to(ROOT)), eq) for p in _sources(*PACKAGES)
             for eq in EQUATION.findall(p.read_text())}
    assert cited, "the pattern finds the code's labels"
    assert sorted(c for c in cited if c[1] not in listed) == []


def test_cited_design_sections_exist():
    headings = _design_headings()
    cited = {(str(p.relative_to(ROOT)), m) for p in _sources(*PACKAGES, "tests")
             for m in SECTION.findall(p.read_text())}
    assert any(name == "Conventions" for _, name in cited)
    assert sorted(c for c in cited if c[1].strip() not in headings) == []
