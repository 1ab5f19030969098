"""Helpers shared by the security tests: the CLI called in process, the recordings of test_report, bounded waits."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import time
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


def wait_for(cond, timeout: float, what: str, step: float = 0.05):
    """``cond()``'s first truthy value, polled every ``step`` s; AssertionError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def wait_run_info(run_dir: Path, timeout: float = 120) -> dict:
    """The launcher's run.json of ``run_dir`` once it has been written (its children started)."""
    path = run_dir / "run.json"
    return wait_for(lambda: path.exists() and json.loads(path.read_text() or "null"), timeout, "run.json")
