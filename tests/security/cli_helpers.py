"""Helpers shared by the tests of hostile files: the CLI called in process, and the recordings of test_report."""

from __future__ import annotations

import contextlib
import importlib.util
import io
from pathlib import Path

from supcov.app.cli import main

REPO = Path(__file__).resolve().parents[2]
TINY = str(REPO / "tests" / "data" / "tiny.toml")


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
