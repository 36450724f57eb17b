"""The documentation points at real code and at itself: the equation index, the anchors, the links, the length.

Pure (no ROS graph, no processes): the table "Equation index" of docs/equations.md maps each numbered item of
the paper to ``module:name`` entries, and every entry must import and have that attribute (dotted names such as
``Class.method`` are walked attribute by attribute). Every ``docs/decisions.md#anchor`` cited in the code
(src/, bringup/, tests/, examples/), in README.md or in docs/ must name an existing heading of
docs/decisions.md, with GitHub's anchor rules; likewise every ``docs/<file>.md#anchor`` the code cites. Every
relative Markdown link of README.md and docs/*.md (``docs/running.md#scenario-files``, ``decisions.md#start-up``,
``#local``) names a file that exists and, with an anchor, a heading of it. README.md stays a page a newcomer
reads in one sitting (at most :data:`README_MAX_LINES` lines). And the repository stands alone: no file of it
cites a file outside it.
"""

from __future__ import annotations

import importlib
import re
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
DECISIONS = DOCS / "decisions.md"
EQUATIONS = DOCS / "equations.md"
README_MAX_LINES = 300  # issue 27: a README a newcomer reads in one sitting; every other subject has its page
CODE_DIRS = ("src", "bringup", "tests", "examples")

# What the equation index must cover (substrings of its "paper" column).
REQUIRED_ITEMS = (
    "eq. (6)",
    "eq. (7)",
    "eq. (9)",
    "eq. (10)",
    "eqs. (11)–(15)",
    "eq. (25)",
    "eq. (26)",
    "eqs. (31)–(33)",
    "Algorithm 1",
    "Table 1",
    "Table 2",
    "Table 3",
    "Table 4",
    "Table 5",
    "Table 6",
    "Table 7",
)

# Anchors the code is expected to cite; renaming one of these headings breaks citations.
STABLE_ANCHORS = (
    "model-parameters",
    "initial-state",
    "disturbance-cases",
    "timing-convention",
    "ts-and-dt",
    "lockstep-and-real-time",
    "table-1-pole-signs",
    "feedforward-eq-25",
    "bezier-reference",
    "gpi-integrators-and-anti-windup",
    "integral-reconstructor",
    "velocities-from-friction-eq-7",
    "identification-data",
    "cnn-input-transform-and-initialisation",
    "training-and-baselines",
    "metric-windows",
    "what-the-paper-leaves-open",
)

ENTRY_RE = re.compile(r"`([A-Za-z_][\w.]*):([A-Za-z_][\w.]*)`")
CITATION_RE = re.compile(r"decisions\.md#([\w-]+)")
HEADING_RE = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
FENCE_RE = re.compile(r"^\s*(```|~~~)")


# ------------------------------------------------------------------------------- docs/equations.md table
def equation_index_rows(text: str) -> list[tuple[str, str, str]]:
    """(paper, what, implemented in) cells of the table under '## Equation index'."""
    lines = text.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "## Equation index")
    except StopIteration:
        raise AssertionError("docs/equations.md has no '## Equation index' section") from None
    rows = []
    for line in lines[start + 1 :]:
        if line.startswith("## "):
            break
        if not line.lstrip().startswith("|"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3:
            raise AssertionError(f"equation index row does not have 3 cells: {line!r}")
        if cells == ["paper", "what", "implemented in"] or all(set(c) <= set("-: ") for c in cells):
            continue
        rows.append((cells[0], cells[1], cells[2]))
    return rows


def equation_index_entries() -> list[tuple[str, str, str]]:
    """(paper item, module, dotted name) for every `module:name` of the table."""
    entries = []
    for paper, _what, implemented in equation_index_rows(EQUATIONS.read_text(encoding="utf-8")):
        found = ENTRY_RE.findall(implemented)
        if not found:
            raise AssertionError(f"equation index row {paper!r} names no `module:name`")
        entries += [(paper, module, name) for module, name in found]
    return entries


def entry_params():
    return [
        pytest.param(module, name, id=f"{paper} {module}:{name}") for paper, module, name in equation_index_entries()
    ]


def test_equation_index_covers_the_paper():
    papers = " ; ".join(paper for paper, _, _ in equation_index_rows(EQUATIONS.read_text(encoding="utf-8")))
    missing = [item for item in REQUIRED_ITEMS if item not in papers]
    assert not missing, f"docs/equations.md: the equation index lacks {missing}"


@pytest.mark.parametrize(("module", "name"), entry_params())
def test_equation_index_entry_exists(module: str, name: str):
    obj = importlib.import_module(module)
    walked = module
    for part in name.split("."):
        assert hasattr(obj, part), (
            f"docs/equations.md equation index: {walked} has no attribute {part!r} ({module}:{name})"
        )
        obj = getattr(obj, part)
        walked = f"{walked}.{part}"


# ------------------------------------------------------------------------------ docs/decisions.md anchors
def github_anchor(heading: str) -> str:
    """GitHub's heading anchor: rendered text, lowercase, punctuation other than '-' and '_' dropped,
    spaces to '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images: their text
    text = text.replace("`", "").lower()
    kept = "".join(c for c in text if c.isalnum() or c in " -_" or unicodedata.category(c).startswith("M"))
    return kept.replace(" ", "-")


def decision_anchors(text: str) -> list[str]:
    """Anchors of every heading outside code fences, with GitHub's -1, -2 … suffixes for repeats."""
    anchors: list[str] = []
    seen: dict[str, int] = {}
    in_fence = False
    for line in text.splitlines():
        if FENCE_RE.match(line):
            in_fence = not in_fence
            continue
        if in_fence:
            continue
        match = HEADING_RE.match(line)
        if not match:
            continue
        base = github_anchor(match.group(2))
        count = seen.get(base, 0)
        seen[base] = count + 1
        anchors.append(base if count == 0 else f"{base}-{count}")
    return anchors


def doc_pages() -> list[Path]:
    """README.md and every page under docs/."""
    return [README, *sorted(DOCS.glob("*.md"))]


def code_files() -> list[Path]:
    files = []
    for d in CODE_DIRS:
        files += sorted(p for p in (ROOT / d).rglob("*.py") if p.resolve() != Path(__file__).resolve())
    return files


def cited_anchors() -> list[tuple[str, str]]:
    """(file:line, anchor) of every decisions.md#anchor in the code, README.md and docs/."""
    cites = []
    for path in [*doc_pages(), *code_files()]:
        for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            cites += [(f"{path.relative_to(ROOT)}:{lineno}", a) for a in CITATION_RE.findall(line)]
    return cites


def test_github_anchor_rules():
    assert github_anchor("Timing convention") == "timing-convention"
    assert github_anchor("Feedforward (eq. (25))") == "feedforward-eq-25"
    assert github_anchor("Ts and dt") == "ts-and-dt"
    assert github_anchor("`snake_case` and Tables 5–7") == "snake_case-and-tables-57"
    assert decision_anchors("# A\n```\n# not a heading\n```\n## A\n") == ["a", "a-1"]


def test_decisions_has_the_stable_anchors():
    anchors = set(decision_anchors(DECISIONS.read_text(encoding="utf-8")))
    missing = [a for a in STABLE_ANCHORS if a not in anchors]
    assert not missing, f"docs/decisions.md lacks headings for {missing}"


def test_decisions_internal_links_resolve():
    text = DECISIONS.read_text(encoding="utf-8")
    anchors = set(decision_anchors(text))
    broken = sorted({a for a in re.findall(r"\]\(#([\w-]+)\)", text) if a not in anchors})
    assert not broken, f"docs/decisions.md links to missing anchors {broken}"


def test_cited_decision_anchors_exist():
    anchors = set(decision_anchors(DECISIONS.read_text(encoding="utf-8")))
    broken = [f"{where}: #{anchor}" for where, anchor in cited_anchors() if anchor not in anchors]
    assert not broken, "docs/decisions.md anchors cited but missing:\n" + "\n".join(broken)


# ------------------------------------------------------------------------------------- links between pages
LINK_RE = re.compile(r"\]\(([^)\s]+)\)")  # [text](target)
CODE_DOC_CITATION_RE = re.compile(r"docs/([\w-]+\.md)#([\w-]+)")


def page_anchors(path: Path) -> set[str]:
    return set(decision_anchors(path.read_text(encoding="utf-8")))


def relative_links(path: Path) -> list[tuple[int, str]]:
    """(line, target) of every relative Markdown link of a page outside code fences (URLs left out)."""
    links, in_fence = [], False
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if FENCE_RE.match(line):
            in_fence = not in_fence
            continue
        if not in_fence:
            links += [(lineno, t) for t in LINK_RE.findall(line) if not re.match(r"[a-z][a-z0-9+.-]*:", t)]
    return links


def broken_link(page: Path, target: str) -> str | None:
    """Why ``target`` (relative to ``page``) does not resolve, or None."""
    file_part, _, anchor = target.partition("#")
    linked = (page.parent / file_part).resolve() if file_part else page
    if not linked.exists():
        return f"no file {file_part}"
    if anchor and linked.suffix == ".md" and anchor not in page_anchors(linked):
        where = linked.relative_to(ROOT) if linked.is_relative_to(ROOT) else linked.name
        return f"no heading #{anchor} in {where}"
    return None


def test_the_readme_is_read_in_one_sitting():
    lines = len(README.read_text(encoding="utf-8").splitlines())
    assert lines <= README_MAX_LINES, (
        f"README.md has {lines} lines (at most {README_MAX_LINES}): move a subject to docs/"
    )


def test_every_relative_link_of_the_readme_and_docs_resolves():
    broken = [
        f"{page.relative_to(ROOT)}:{lineno}: ({target}) {why}"
        for page in doc_pages()
        for lineno, target in relative_links(page)
        if (why := broken_link(page, target))
    ]
    assert not broken, "links that do not resolve:\n" + "\n".join(broken)


def test_docs_anchors_cited_in_the_code_exist():
    broken = []
    for path in code_files():
        for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for name, anchor in CODE_DOC_CITATION_RE.findall(line):
                if (why := broken_link(README, f"docs/{name}#{anchor}")) is not None:
                    broken.append(f"{path.relative_to(ROOT)}:{lineno}: docs/{name}#{anchor}: {why}")
    assert not broken, "docs anchors cited but missing:\n" + "\n".join(broken)


def test_the_link_checker_finds_a_broken_link(tmp_path):
    page = tmp_path / "a.md"
    (tmp_path / "b.md").write_text("# B\n\n## Two words\n", encoding="utf-8")
    page.write_text(
        "[x](b.md#two-words) [y](b.md#three) [z](c.md) [w](#a) [u](https://e.org/x.md#q)\n```\n[v](d.md)\n```\n# A\n"
    )
    assert [t for _, t in relative_links(page)] == ["b.md#two-words", "b.md#three", "c.md", "#a"]
    assert broken_link(page, "b.md#two-words") is None and broken_link(page, "#a") is None
    assert broken_link(page, "c.md") == "no file c.md"
    assert broken_link(page, "b.md#three").startswith("no heading #three")


# Text files of the repository (the generated and installed trees excluded) and what citing outside it looks like.
OWN_DIRS = ("src", "bringup", "tests", "tools", "docs", "examples", "sweeps", ".ci")
TEXT_SUFFIXES = {".py", ".md", ".sh", ".yaml", ".yml", ".toml", ".cfg", ".txt", ".xml", ""}
OUTSIDE = re.compile(r"\.\./shared/|/work/shared|ROS2_FROM_PIP")


def test_the_repository_cites_no_file_outside_it():
    files = [p for p in ROOT.iterdir() if p.is_file() and p.suffix in TEXT_SUFFIXES]
    for d in OWN_DIRS:
        files += [p for p in (ROOT / d).rglob("*") if p.is_file() and p.suffix in TEXT_SUFFIXES]
    cited = [
        f"{p.relative_to(ROOT)}: {m.group(0)}"
        for p in files
        if p.name != Path(__file__).name
        for m in OUTSIDE.finditer(p.read_text(encoding="utf-8", errors="replace"))
    ]
    assert cited == []
