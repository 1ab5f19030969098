"""A built wheel, installed (not editable) into a fresh virtualenv, works from an unrelated folder.

The wheel is built without build isolation, so no index is needed: the test environment's setuptools
(the `test` extra) builds it. The fresh virtualenv gets only the wheel; its dependencies (numpy, Zenoh,
...) are read from this environment's site-packages through a .pth path line, which adds that folder to
sys.path without running its .pth files, so the checkout's editable install stays invisible there.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

pytestmark = pytest.mark.xdist_group("wheel")  # one worker: the wheel is built and installed once (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]


def _sources() -> list[str]:
    """What the build reads: pyproject.toml, the README it names, and every package folder pyproject.toml
    includes (read from it, so a new role package cannot be left out of this copy and pass unseen)."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())
    packages = [p.rstrip("*") for p in conf["tool"]["setuptools"]["packages"]["find"]["include"]]
    return ["pyproject.toml", "README.md", *packages]


def _run(argv, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, **kw)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    """(the fresh virtualenv's bin folder, an unrelated working folder)."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"   # a copy, so the build leaves nothing in the checkout
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    for name in _sources():
        (shutil.copytree if (ROOT / name).is_dir() else shutil.copy2)(ROOT / name, src / name, **(
            {"ignore": ignore} if (ROOT / name).is_dir() else {}))
    res = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
                "-w", str(base / "dist"), str(src)], timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr
    (wheel,) = (base / "dist").glob("supcov-*.whl")
    venv = base / "venv"
    assert _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], timeout=120).returncode == 0
    py = venv / "bin" / "python"
    res = _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "-q",
                str(wheel)], timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     timeout=60).stdout.strip())
    (site / "_supcov_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    elsewhere = base / "elsewhere"
    elsewhere.mkdir()
    return venv / "bin", elsewhere


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SUPCOV_SCENARIOS", "VIRTUAL_ENV")}
    return dict(env, PYTHONUNBUFFERED="1")


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_installed_wheel_is_the_code_that_runs_and_lists_its_own_scenarios(installed):
    bin_dir, elsewhere = installed
    res = _run([str(bin_dir / "python"), "-c", "import supcov, agent; print(supcov.__file__); print(agent.__file__)"],
               cwd=elsewhere, env=_env(), timeout=60)
    assert res.returncode == 0, res.stderr
    for line in res.stdout.splitlines():   # the wheel's copy, not the checkout
        assert line.startswith(str(bin_dir.parent)), res.stdout
    res = _run([str(bin_dir / "supcov"), "scenarios"], cwd=elsewhere, env=_env(), timeout=60)
    assert res.returncode == 0, res.stderr
    for name in ("default", "irregular", "moving-supervisor", "two-teams"):
        assert any(line.strip().startswith(str(bin_dir.parent)) and line.strip().endswith(f"/{name}.toml")
                   for line in res.stdout.splitlines()), res.stdout


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_installed_wheel_runs_sim_default_and_an_edited_copy_from_an_unrelated_folder(installed):
    bin_dir, elsewhere = installed
    supcov = str(bin_dir / "supcov")
    # `supcov sim default` finds the shipped scenario and runs: its legend comes with the first tick.
    proc = subprocess.Popen([supcov, "sim", "default", "--no-figures", "--out", "full"], cwd=elsewhere, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()   # blocks until the engine has ticked (or the process ended)
        assert first.startswith("modes:"), first + proc.stderr.read()
    finally:
        proc.send_signal(signal.SIGINT)   # the full run takes a while: stop it, as a user's Ctrl-C would
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "supcov: interrupted" in err and "Traceback" not in err, err
    # The copy-and-edit workflow, to the end of a short run.
    shown = _run([supcov, "scenarios", "show", "default"], cwd=elsewhere, env=_env(), timeout=60)
    assert shown.returncode == 0, shown.stderr
    short = shown.stdout.replace("t_max = 3000.0", "t_max = 2.0", 1)
    assert short != shown.stdout
    (elsewhere / "short.toml").write_text(short)
    res = _run([supcov, "sim", "short.toml", "--quiet", "--no-figures", "--out", "short-run"], cwd=elsewhere,
               env=_env(), timeout=240)
    assert res.returncode == 1 and "goal 0.999 not reached within t_max = 2.0 s" in res.stderr, res.stderr
    assert (elsewhere / "short-run" / "summary.json").is_file()
