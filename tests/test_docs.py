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


PATH_TOKEN = re.compile(r"(?<![\w./-])((?:[\w-]+/)+[\w.-]+\.(?:py|sh|yaml|md|png|msg|npz|txt))\b")
PACKAGES = ("sprbm_sim", "sprbm_control", "sprbm_bringup", "sprbm_interfaces")


def _resolves(token):
    """Whether a path written in the docs names a file of the repository: from the top, from a
    package's folder (sprbm_control/gains.py), or inside a package (controllers/dft.py)."""
    candidates = [os.path.join(TOP, token)]
    for pkg in PACKAGES:
        candidates += [os.path.join(TOP, "src", pkg, token), os.path.join(TOP, "src", pkg, pkg, token)]
    return any(os.path.exists(c) for c in candidates)


def _doc_files():
    yield os.path.join(TOP, "README.md")
    for f in sorted(os.listdir(os.path.join(TOP, "docs"))):
        if f.endswith(".md"):
            yield os.path.join(TOP, "docs", f)


def test_every_path_named_in_the_docs_exists():
    """A file path written in README.md or docs/ (src/..., sprbm_control/gains.py,
    controllers/dft.py, tools/bench.py) names a file that exists; out/ and other run outputs are
    not files of the repository and are skipped."""
    missing = []
    for path in _doc_files():
        text = open(path).read()
        for token in set(PATH_TOKEN.findall(text)):
            first = token.split("/")[0]
            if first in ("out", "install", "build", "log") or first.isupper() or "<" in token or "*" in token:
                continue                        # run outputs and placeholders (DIR/report.md)
            if not _resolves(token):
                missing.append(f"{os.path.relpath(path, TOP)}: {token}")
    assert not missing, "\n".join(sorted(missing))


def test_every_make_target_in_the_readme_exists():
    makefile = open(os.path.join(TOP, "Makefile")).read()
    targets = set(re.findall(r"^([\w-]+):", makefile, re.M))
    # `make x` in the text, and make x at the start of a line of a code block
    named = set(re.findall(r"(?:`|^)make ([a-z][\w-]*)", open(os.path.join(TOP, "README.md")).read(), re.M))
    assert named and not named - targets, f"targets the README names and the Makefile lacks: {sorted(named - targets)}"


def test_the_path_check_sees_a_missing_file():
    assert PATH_TOKEN.findall("see sprbm_control/dft.py and docs/model.md") == ["sprbm_control/dft.py", "docs/model.md"]
    assert not _resolves("sprbm_control/dft.py") and _resolves("controllers/dft.py") and _resolves("docs/model.md")
