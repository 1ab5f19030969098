"""docs/claims.md names tests that exist: every `tests/…py` file, and every `::test_name` in it (a name
after a bare `::` belongs to the file named last), is defined; a renamed or removed test fails here."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REF = re.compile(r"(tests/[\w/.-]+\.py)((?:::\w+)*)|(?<![\w/])::(\w+)")


def references(text: str) -> list[tuple[str, str | None]]:
    """(file, test function or None) of every test reference, in order."""
    out, last = [], None
    for m in REF.finditer(text):
        if m[1]:
            last = m[1]
            names = [n for n in m[2].split("::") if n]
            out.append((last, names[-1] if names else None))
        elif last is not None:
            out.append((last, m[3]))
    return out


def defined(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}


def test_the_reference_parser_sees_files_names_and_continuations():
    got = references("`tests/a/test_x.py::test_one`, `::test_two` and tests/b.py (all), tests/c.py::K::test_m")
    assert got == [("tests/a/test_x.py", "test_one"), ("tests/a/test_x.py", "test_two"), ("tests/b.py", None),
                   ("tests/c.py", "test_m")]


def test_every_test_named_in_claims_md_exists():
    refs = references((ROOT / "docs" / "claims.md").read_text(encoding="utf-8"))
    assert len(refs) > 100
    missing = []
    cache: dict[str, set[str]] = {}
    for file, name in refs:
        path = ROOT / file
        if not path.is_file():
            missing.append(file)
            continue
        names = cache.setdefault(file, defined(path))
        if name is not None and name not in names:
            missing.append(f"{file}::{name}")
    assert not missing, f"docs/claims.md names tests that do not exist: {sorted(set(missing))}"
