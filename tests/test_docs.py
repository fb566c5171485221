"""The documentation names tests that exist: every `file::test` of `docs/*.md` and the README
(the error inventory cites the test that shows each row) is a test function of that file."""

import ast
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
# `test_x.py::test_name[param]`, or `…::test_name` for the file cited just before it.
REFERENCE = re.compile(r"`((?:tests/)?test_\w+\.py|…)::(\w+)(?:\[[^`]*\])?`")


def _tests(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {
        node.name
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name.startswith("test")
    }


def _references() -> list[tuple[str, str, str]]:
    out = []
    for doc in DOCS:
        if not doc.exists():
            continue
        previous = None
        for match in REFERENCE.finditer(doc.read_text()):
            file, name = match.groups()
            file = previous if file == "…" else file.removeprefix("tests/")
            previous = file
            out.append((doc.name, file, name))
    return out


def test_every_cited_test_exists():
    references = _references()
    assert len(references) >= 50  # the reader finds them
    missing = []
    for doc, file, name in references:
        path = ROOT / "tests" / file
        if not path.exists():
            missing.append(f"{doc}: {file}::{name} (no tests/{file})")
        elif name not in _tests(path):
            missing.append(f"{doc}: {file}::{name} (not defined in tests/{file})")
    assert not missing, "the documentation cites tests that do not exist:\n" + "\n".join(missing)
