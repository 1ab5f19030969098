"""tests/conftest.py's order: test files heaviest first, each file's tests together and in their order."""

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("suite_conftest", ROOT / "conftest.py")
conftest = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(conftest)


class Item(SimpleNamespace):
    def get_closest_marker(self, name):
        return self.marks.get(name)


def item(path: str, name: str, timeout: float | None = None, slow: bool = False) -> Item:
    marks = {}
    if timeout is not None:
        marks["timeout"] = pytest.mark.timeout(timeout).mark
    if slow:
        marks["slow"] = pytest.mark.slow.mark
    return Item(path=Path(path), name=name, marks=marks)


def test_files_run_heaviest_first_with_their_tests_together_and_in_order():
    items = [item("a.py", "a1"), item("a.py", "a2", timeout=60),
             item("b.py", "b1", timeout=900), item("b.py", "b2"),
             item("c.py", "c1"), item("c.py", "c2", timeout=120, slow=True), item("c.py", "c3"),
             item("d.py", "d1"), item("a.py", "a3")]
    conftest.pytest_collection_modifyitems(None, None, items)
    # c has a slow test (above any timeout), then b (900 s), a (60 s), d (no mark): ties keep collection order.
    assert [i.name for i in items] == ["c1", "c2", "c3", "b1", "b2", "a1", "a2", "a3", "d1"]


def test_the_suite_runs_with_loadgroup_and_without_xdist_reordering():
    text = (ROOT.parent / "pyproject.toml").read_text()
    assert "--dist loadgroup --no-loadscope-reorder" in text
