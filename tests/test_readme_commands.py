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


def _ci_sandbox(tmp_path: Path, pytest_status: int) -> subprocess.CompletedProcess:
    """Run a copy of .ci/run with stand-ins for python3, pip, npm's installer and ip: the test command's
    pytest exits with ``pytest_status``; nothing is installed and no test runs."""
    repo, shims = tmp_path / "repo", tmp_path / "shims"
    (repo / ".ci").mkdir(parents=True)
    (repo / "tests" / "js").mkdir(parents=True)
    shims.mkdir()
    (repo / ".ci" / "run").write_text((ROOT / ".ci" / "run").read_text())
    (repo / "tests" / "js" / "install.sh").write_text("exit 0\n")
    calls = tmp_path / "calls"
    stand_ins = {
        # `python3 -m venv .venv` makes an activate script that puts the stand-ins first on PATH.
        "python3": f'mkdir -p .venv/bin && echo "PATH={shims}:$PATH" > .venv/bin/activate\n',
        "python": f'echo "python $*" >> {calls}\n[ "$1 $2" = "-m pytest" ] && exit {pytest_status}\nexit 0\n',
        "pip": f'echo "pip $*" >> {calls}\n',
        "ip": "exit 0\n",   # present: the script must not try to install iproute2
    }
    for name, body in stand_ins.items():
        (shims / name).write_text("#!/bin/sh\n" + body)
        (shims / name).chmod(0o755)
    res = subprocess.run(["bash", str(repo / ".ci" / "run")], capture_output=True, text=True, timeout=60,
                         env={"PATH": f"{shims}:/usr/bin:/bin", "HOME": str(tmp_path)})
    res.calls = calls.read_text().splitlines() if calls.exists() else []
    return res


def test_ci_exits_non_zero_when_the_tests_fail_and_zero_when_they_pass(tmp_path):
    for status in (1, 2, 5):
        res = _ci_sandbox(tmp_path / str(status), status)
        assert res.returncode == status, (status, res.stdout, res.stderr)
        assert res.calls[-1] == "python -m pytest -n 2 -q", res.calls   # it really ran the test command
    res = _ci_sandbox(tmp_path / "ok", 0)
    assert res.returncode == 0, res.stderr
