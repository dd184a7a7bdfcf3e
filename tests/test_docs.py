"""The docs exist: every file the code and docs cite, every section of docs/model.md they name.

Also what the README documents of interfaces that change with the code: the `[study]` keys and
their defaults, and the one-line summaries `ltvff blocks` prints.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

from ltvff.cli import main
from ltvff.study import STUDY_KEYS, study_settings

ROOT = Path(__file__).resolve().parents[1]
MODEL_NAME = "docs/model.md"
MODEL = ROOT / MODEL_NAME
SKIPPED = {"out", "build", "dist", "__pycache__"}  # outputs and build trees, not the repository
TEXT_SUFFIXES = {".py", ".md", ".toml"}
TOP_LEVEL = r"(?:docs|benchmarks|blocks|plants|controllers|ltvff|tests|\.ci)"
CITED_PATH = re.compile(rf"(?<![\w/.$~-])((?:\.\./)*{TOP_LEVEL}/[\w./*-]*)")
BARE_MD = re.compile(r"(?<![\w/.-])([\w-]+\.md)\b")
LINK = re.compile(r"\]\(([^)\s]+)\)")
REF = r"\d+[a-z]?(?:\.\d+)?"
REF_LIST = rf"{REF}(?:(?:\s*,\s*|\s+and\s+|-){REF})*"
MODEL_CITATION = re.compile(rf"{re.escape(MODEL_NAME)}`?(?:'s)?,?\s+(?:sections?\s+)?({REF_LIST})")
SECTION_CITATION = re.compile(rf"\bsections?\s+({REF_LIST})")
HEADING = re.compile(rf"^#{{2,3}} ({REF})\.?\s", re.M)


def text_files() -> Iterator[Path]:
    """The repository's Python, Markdown and TOML files (no hidden folders, outputs or builds)."""
    for path in sorted(ROOT.rglob("*")):
        parts = path.relative_to(ROOT).parts
        hidden = any(p.startswith(".") or p in SKIPPED or p.endswith(".egg-info") for p in parts)
        if path.suffix in TEXT_SUFFIXES and path.is_file() and not hidden:
            yield path


def flat(text: str) -> str:
    """The text with line breaks, and the comment markers starting lines, as single spaces."""
    return re.sub(r"\s*\n\s*(?:#+\s*)?", " ", text)


def exists(cited: str, citing: Path) -> bool:
    """Whether a cited path (a glob with `*`; `../` relative to the citing file) is in the repo."""
    cited = cited.rstrip(".,:;")
    base = citing.parent if cited.startswith("../") else ROOT
    if "*" in cited:
        return any(base.glob(cited))
    target = (base / cited).resolve()
    return target.is_relative_to(ROOT) and target.exists()


def written_by_ltvff(name: str) -> bool:
    """Whether ltvff writes a file of this name (e.g. comparison.md): an output, not a doc."""
    sources = (p.read_text() for p in (ROOT / "ltvff").rglob("*.py"))
    return any(f'"{name}"' in source for source in sources)


def refs(listed: str) -> set[str]:
    """The section numbers of a list such as `1, 7.6, 9`, `6.1 and 8` or `3-5` (a range: each)."""
    found: set[str] = set()
    for part in re.split(r"\s*,\s*|\s+and\s+", listed):
        ends = part.split("-")
        if len(ends) == 2 and all(e.isdigit() for e in ends):
            found |= {str(n) for n in range(int(ends[0]), int(ends[1]) + 1)}
        else:
            found |= set(ends)
    return found


def model_sections() -> set[str]:
    """The section numbers that head a section of docs/model.md."""
    return set(HEADING.findall(MODEL.read_text()))


def test_every_cited_file_exists():
    """Paths under the repository's folders (code, docs, README, scenario comments) and links."""
    missing = []
    for path in text_files():
        text = path.read_text()
        cited = CITED_PATH.findall(text)
        if path.suffix == ".md":
            cited += [t for t in LINK.findall(text) if "://" not in t and not t.startswith("#")]
        missing += [f"{path.relative_to(ROOT)}: {c}" for c in cited if not exists(c, path)]
    assert not missing


def test_no_text_cites_files_outside_the_repository():
    """A bare Markdown file name is a file of the repository (or an output ltvff writes); nothing
    cites the folder beside the checkout."""
    this = Path(__file__).resolve()
    outside = []
    for path in text_files():
        text = path.read_text()
        for name in set(BARE_MD.findall(text)):
            in_repository = any((ROOT / d / name).is_file() for d in ("", "docs"))
            if not (in_repository or written_by_ltvff(name)):
                outside.append(f"{path.relative_to(ROOT)}: {name}")
        if "../shared" in text and path != this:
            outside.append(f"{path.relative_to(ROOT)}: ../shared")
    assert not outside


def test_every_cited_section_of_the_model_exists():
    """'docs/model.md section 6b', 'docs/model.md 6.2, 8', and the page's own 'section N'."""
    sections = model_sections()
    assert {"1", "2", "3", "4", "4.5", "5", "6", "6.3", "6b", "7.3", "7.6", "8", "9"} <= sections
    unknown, citations = [], 0
    for path in text_files():
        text = flat(path.read_text())
        cited = MODEL_CITATION.findall(text)
        if path == MODEL:
            cited += SECTION_CITATION.findall(text)
        citations += len(cited)
        unknown += [f"{path.relative_to(ROOT)}: {r}" for c in cited for r in refs(c) - sections]
    assert citations >= 40  # the code, tests and README cite the model by section
    assert not unknown


def test_the_study_keys_are_documented_with_their_defaults():
    """The README's [study] table lists every key ltvff takes, each with its actual default."""
    readme = (ROOT / "README.md").read_text()
    rows = re.findall(r"^\| `(\w+)` \| ([^|]+) \|", readme, flags=re.M)
    documented = {key: default.strip().strip("`") for key, default in rows if key in STUDY_KEYS}
    assert sorted(documented) == sorted(STUDY_KEYS)
    defaults = study_settings(SimpleNamespace(data={}))
    for key, default in documented.items():
        actual = getattr(defaults, key)
        assert (str(actual) if actual is not None else "none") == default.strip('"'), key


def test_block_summaries_are_whole_sentences(capsys):
    """`ltvff blocks` gives each type a summary that ends its sentence (the table's was cut)."""
    assert main(["blocks"]) == 0
    summaries = [line for line in capsys.readouterr().out.splitlines() if not line[:1].isspace()]
    assert len(summaries) >= 20
    assert [s for s in summaries if not s.endswith(".")] == []
    table = next(s for s in summaries if s.startswith("table: "))
    assert table.endswith("when `times` is empty (an array source).")
