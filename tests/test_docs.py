"""Every reference to a document in the code and the docs points to a file (and a section) of the
repository, and nothing points outside it."""
import os
import re

TOP = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
SOURCES = ("src", "tests", "tools", "docs", "README.md", "Makefile", ".ci")
TEXT = (".py", ".md", ".sh", ".msg", ".yaml", ".txt", ".cmake", "Makefile", "run")
# a document named with a section: README, "Section" / docs/x.md, "Section" / README "Section"
SECTION = re.compile(r"""(README(?:\.md)?|docs/[\w.-]+\.md),?\s+["']([^"']+)["']""")
DOC = re.compile(r"\bdocs/[\w.-]+\.(?:md|png)")
OUTSIDE = re.compile(r"control-notes|design card|\bshared/|\bissue \d+|\.\./shared")


def _files():
    for entry in SOURCES:
        path = os.path.join(TOP, entry)
        if os.path.isfile(path):
            yield path
            continue
        for root, dirs, files in os.walk(path):
            dirs[:] = [d for d in dirs if d not in ("__pycache__", "data", "build")]
            for f in files:
                if f.endswith(TEXT) and f != os.path.basename(__file__):
                    yield os.path.join(root, f)


def _headings(doc):
    with open(os.path.join(TOP, doc)) as fh:
        return [line.lstrip("#").strip().lower() for line in fh if line.startswith("#")]


def test_every_referenced_document_and_section_exists():
    missing = []
    for path in _files():
        rel = os.path.relpath(path, TOP)
        with open(path, errors="replace") as fh:
            text = " ".join(fh.read().split())         # a reference may wrap over lines
        for doc in DOC.findall(text):
            if not os.path.exists(os.path.join(TOP, doc)):
                missing.append(f"{rel}: {doc}")
        for doc, section in SECTION.findall(text):
            doc = "README.md" if doc.startswith("README") else doc
            if not os.path.exists(os.path.join(TOP, doc)):
                continue                                # reported above
            if not any(section.lower() in h for h in _headings(doc)):
                missing.append(f"{rel}: {doc}, section {section!r}")
        for m in OUTSIDE.finditer(text):
            missing.append(f"{rel}: points outside the repository ({m.group(0)!r})")
    assert not missing, "\n".join(missing)


def test_the_check_sees_a_missing_section(tmp_path):
    """The pattern the check relies on finds a section reference and a document reference."""
    text = 'see (README, "No such section") and docs/none.md; (docs/model.md, "Coordinates")'
    assert SECTION.findall(text) == [("README", "No such section"), ("docs/model.md", "Coordinates")]
    assert DOC.findall(text) == ["docs/none.md", "docs/model.md"]
    assert "coordinates" in _headings("docs/model.md")
    assert OUTSIDE.search("as in control-notes 6") and not OUTSIDE.search("docs/control-design.md")
