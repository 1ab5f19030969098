"""Command paths that had no test: `supcov sim`, `supcov scenarios`, `supcov bench coverage`, and the
watchdog that stops a role whose launcher died."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from supcov import zenoh_io as zio
from supcov.analysis.summary import summary_table

sys.path.insert(0, str(Path(__file__).parent))
from test_launch import process_gone, wait_for  # noqa: E402  (the bounded poll and the zombie-aware check)

ROOT = Path(__file__).resolve().parents[3]
TINY = ROOT / "tests" / "data" / "tiny.toml"
CLI = [sys.executable, "-m", "supcov.app.cli"]


def quick(tmp_path: Path, goal: float = 0.6, **replace: str) -> Path:
    """tiny.toml with a lower goal (a few seconds in process); ``replace`` swaps more `key = value` lines."""
    text = TINY.read_text()
    text = re.sub(r"(?m)^goal = [0-9.]+", f"goal = {goal}", text)
    for key, value in replace.items():
        text = re.sub(rf"(?m)^{key} = [^#\n]+", f"{key} = {value} ", text)
    path = tmp_path / "quick.toml"
    path.write_text(text)
    return path


def cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.timeout(300)
def test_sim_prints_the_summary_of_the_run_folder_and_draws_its_figures(tmp_path):
    out = tmp_path / "run"
    res = cli("sim", str(quick(tmp_path)), "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "inprocess" and summary["goal_reached"] and summary["scenario"] == "tiny"
    # What it prints is the table of the summary it wrote, then the run folder.
    assert res.stdout == summary_table(summary) + f"\n  run folder                     {out}\n"
    pngs = {p.name for p in out.glob("*.png")}
    assert len(pngs) >= 4 and all((out / p).stat().st_size > 10_000 for p in pngs), pngs


@pytest.mark.timeout(120)
def test_sim_that_misses_its_goal_exits_1_naming_it(tmp_path):
    res = cli("sim", str(quick(tmp_path, t_max="3.0")), "--out", str(tmp_path / "run"), "--quiet", "--no-figures")
    assert res.returncode == 1
    assert "goal 0.6 not reached within t_max = 3.0 s" in res.stderr
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["goal_reached"] is False


def test_sim_bad_input_is_one_line(tmp_path):
    res = cli("sim", str(tmp_path / "missing.toml"), "--quiet", "--no-figures")
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "missing.toml" in res.stderr


@pytest.mark.timeout(300)
def test_bench_coverage_prints_one_cell_per_row_and_scenario(tmp_path):
    scenario = quick(tmp_path)
    out = tmp_path / "bench.json"
    res = cli("bench", "coverage", "--scenarios", str(scenario), "--seeds", "0", "--strategies", "supervised/nearest",
              "lawnmower", "--jobs", "2", "--out", str(out))
    assert res.returncode == 0, res.stderr[-2000:]
    results = {r["row"]: r for r in json.loads(out.read_text())}
    assert set(results) == {"supervised/nearest", "lawnmower"}
    for row, r in results.items():
        assert r["goal_reached"] and r["collision_free"] and r["proximity_kept"] and r["ratio"] >= 1.0, r
        line = next(x for x in res.stdout.splitlines() if x.startswith(row + " "))
        ratio, du, p99, sep = line.split()[1:5]
        assert float(ratio) == pytest.approx(r["ratio"], abs=0.005)
        assert float(du) == pytest.approx(r["max_du_dt"], abs=0.05)
        assert float(p99) == pytest.approx(r["p99_du_dt"], abs=0.005)
        assert float(sep) == pytest.approx(r["min_pair_distance"], abs=0.005)   # no "!": no guarantee broken


@pytest.mark.timeout(120)
def test_a_role_whose_launcher_dies_stops_by_itself(tmp_path):
    """A role started with --parent-pid stops within a few stats periods once that process is gone (no orphans)."""
    log = tmp_path / "world.log"
    with zio.open_router() as router:
        # A stand-in launcher: starts the world with its own pid as --parent-pid, prints the world's pid, waits.
        launcher = subprocess.Popen([sys.executable, "-c", (
            "import os, subprocess, sys, time\n"
            f"p = subprocess.Popen({CLI!r} + ['world', {str(TINY)!r}, '--run-id', 'orphan', '--connect', "
            f"{router.endpoint!r}, '--startup-timeout', '100', '--parent-pid', str(os.getpid())], "
            f"stderr=open({str(log)!r}, 'w'), start_new_session=True)\n"
            "print(p.pid, flush=True)\n"
            "time.sleep(600)\n")], stdout=subprocess.PIPE, text=True, start_new_session=True)
        world = int(launcher.stdout.readline())
        try:
            # The world is up once its stats appear on the bus: then the launcher dies.
            up = []
            with zio.ZenohNode(router.client_args()) as watch:
                watch.subscribe("supcov/orphan/stats/world", lambda k, p: up.append(k))
                wait_for(lambda: up, 60, "the world's first stats report")
            launcher.kill()
            launcher.wait(timeout=10)
            wait_for(lambda: process_gone(world), 30, "the world to stop after its launcher died")
            assert f"the launcher (pid {launcher.pid}) is gone: stopping" in log.read_text()
        finally:
            if not process_gone(world):
                os.kill(world, signal.SIGKILL)
            if launcher.poll() is None:
                launcher.kill()

