"""The documentation holds together: every relative link in README.md and docs/ reaches a file of
the repository (and a heading, when it names one), and the README stays a five-minute read."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
README_MAX_LINES = 300

#: ``[text](target)`` and ``![alt](target)``, the target up to a space (a title may follow) or ")".
INLINE_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
#: ``[label]: target`` reference definitions.
REFERENCE_LINK = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.MULTILINE)
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
INLINE_CODE = re.compile(r"`[^`\n]*`")
EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")  # https:, mailto:, ...


def prose(text: str) -> str:
    """``text`` without code: links shown inside code are examples, not links."""
    return INLINE_CODE.sub("", FENCE.sub("", text))


def links(path: Path) -> list[str]:
    text = prose(path.read_text())
    return INLINE_LINK.findall(text) + REFERENCE_LINK.findall(text)


def anchors(path: Path) -> set[str]:
    """The anchors GitHub gives the headings of a markdown file."""
    found = set()
    for line in FENCE.sub("", path.read_text()).splitlines():
        heading = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if heading:
            text = heading.group(1).replace("`", "").lower()
            found.add(re.sub(r"[^\w\- ]", "", text).replace(" ", "-"))
    return found


def relative_links() -> list[tuple[Path, str]]:
    return [(doc, target) for doc in DOCUMENTS for target in links(doc) if not EXTERNAL.match(target)]


def test_the_documents_are_found():
    assert ROOT / "README.md" in DOCUMENTS
    assert ROOT / "docs" / "README.md" in DOCUMENTS
    assert relative_links()  # the README links into docs/


@pytest.mark.parametrize(
    ("document", "target"), relative_links(), ids=lambda v: v.relative_to(ROOT).as_posix() if isinstance(v, Path) else v
)
def test_every_relative_link_reaches_a_file_of_the_repository(document, target):
    file_part, _, anchor = target.partition("#")
    linked = (document.parent / file_part).resolve() if file_part else document
    assert linked.exists(), f"{document.relative_to(ROOT)} links to {target}, which does not exist"
    assert linked.is_relative_to(ROOT), f"{document.relative_to(ROOT)} links outside the repository: {target}"
    if anchor and linked.suffix == ".md":
        assert anchor in anchors(linked), f"{document.relative_to(ROOT)} links to {target}: no such heading"


def test_the_readme_is_a_five_minute_read():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES


@pytest.mark.parametrize("name", ["my_robot.py", "scenario.toml", "test_my_robot.py"])
def test_the_readmes_own_robot_is_the_example_the_tests_run(name):
    # "Write your own robot" shows examples/first-robot file by file; CI runs that example.
    block = re.search(rf"^```\w*\n# {re.escape(name)}\n(.*?)^```", (ROOT / "README.md").read_text(), re.MULTILINE | re.DOTALL)
    assert block is not None, f"README.md shows no {name}"
    assert block.group(1) == (ROOT / "examples" / "first-robot" / name).read_text()
