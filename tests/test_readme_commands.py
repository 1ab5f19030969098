"""The README's set-up commands are what CI runs, and the test command works without npm."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INSTALL_JS = ROOT / "tests" / "js" / "install.sh"


def _readme_commands() -> list[str]:
    block = re.search(r"## Set-up: two commands.*?```sh\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert block, "README has no set-up block"
    return [line for line in block.group(1).splitlines() if line and not line.startswith("#")]


def test_ci_runs_the_readme_test_command_verbatim():
    install_and_test = _readme_commands()[1]
    venv = "python3 -m venv .venv && . .venv/bin/activate && "
    assert install_and_test.startswith(venv)
    assert install_and_test.removeprefix(venv) in (ROOT / ".ci" / "run").read_text().splitlines()


def test_js_install_without_npm_says_why_and_lets_the_tests_run():
    res = subprocess.run(["/bin/sh", str(INSTALL_JS)], capture_output=True, text=True,
                         env={"PATH": "/nonexistent"})
    assert res.returncode == 0
    assert "npm not found" in res.stdout and "skipped" in res.stdout


def test_js_install_without_npm_fails_when_ci_requires_the_check():
    res = subprocess.run(["/bin/sh", str(INSTALL_JS)], capture_output=True, text=True,
                         env={"PATH": "/nonexistent", "SUPCOV_REQUIRE_JS": "1"})
    assert res.returncode == 1 and "SUPCOV_REQUIRE_JS" in res.stderr
