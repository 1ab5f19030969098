"""Helpers shared by the security tests: the CLI called in process, the recordings of test_report, bounded waits."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import sys
from pathlib import Path

from supcov.app.cli import main

REPO = Path(__file__).resolve().parents[2]
TINY = str(REPO / "tests" / "data" / "tiny.toml")

sys.path.insert(0, str(REPO / "tests" / "supcov" / "app"))
from test_launch import wait_for  # noqa: E402,F401  (the suite's one bounded wait, re-exported)


def run_cli(*args: str) -> tuple[int, str, str]:
    """``supcov ARGS`` in this process: (exit status, stdout, stderr); an argparse exit is its status."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(list(args))
        except SystemExit as exc:  # argparse
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def report_tests():
    """tests/supcov/app/test_report.py as a module, for its recording helpers (tests are not a package:
    --import-mode=importlib, so the sibling module is loaded by path)."""
    spec = importlib.util.spec_from_file_location("_report_tests", REPO / "tests" / "supcov" / "app" / "test_report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def wait_run_info(run_dir: Path, timeout: float = 120) -> dict:
    """The launcher's run.json of ``run_dir`` once it has been written (its children started)."""
    path = run_dir / "run.json"
    return wait_for(lambda: path.exists() and json.loads(path.read_text() or "null"), timeout, "run.json")
