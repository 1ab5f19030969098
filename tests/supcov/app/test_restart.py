"""No single process failure loses the run: `supcov run --restart` (the default) with real SIGKILLs.

Lockstep: the supervisor and then an agent are SIGKILLed mid-run; each is restarted, resumes from
its checkpoint, and the run still equals `supcov sim` bit for bit.  Realtime (the chaos test): a
random non-router process is SIGKILLed every few seconds; the goal is reached, the world's states
break no guarantee, and every kill is listed as a restart.  Waits are bounded waits on observable
events (a new PID in run.json, the world's clock advancing).
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_launch import TINY, LiveRun, wait_for  # noqa: E402
from test_slow import _equals_engine, _log, _quick_scenario  # noqa: E402


@contextlib.contextmanager
def _stopped_on_failure(run: LiveRun):
    """A failed assertion mid-run stops the launcher (Ctrl-C: it stops every child) rather than leave it running."""
    try:
        yield run
    except BaseException:
        if run.proc.poll() is None:
            run.proc.send_signal(signal.SIGINT)
            try:
                run.finish(timeout=60)
            except Exception:  # noqa: BLE001 - the original failure is what matters
                run.proc.kill()
        raise


def _pid(run: LiveRun, name: str) -> int:
    return json.loads((run.dir / "run.json").read_text())["children"][name]


def _kill_and_wait_for_restart(run: LiveRun, name: str, timeout: float = 120) -> float:
    """SIGKILL ``name``; return the simulated time once its new process is up and the run has moved on by 1 s."""
    old = _pid(run, name)
    os.kill(old, signal.SIGKILL)
    wait_for(lambda: _pid(run, name) != old, timeout, f"a new {name} process in run.json")
    t = run.sim_time()
    run.wait_sim_time(t + 1.0, timeout=timeout)
    return run.sim_time()


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_lockstep_supervisor_agent_and_world_killed_and_restarted_equals_the_engine(tmp_path):
    run = LiveRun(tmp_path, TINY, "--timeout", "800")
    with _stopped_on_failure(run):
        run.wait_sim_time(3.0)
        _kill_and_wait_for_restart(run, "supervisor/t0")
        _kill_and_wait_for_restart(run, "agent/t0/1")
        _kill_and_wait_for_restart(run, "world")
        code, out, err = run.finish(timeout=860)
    assert code == 0, err[-3000:]
    s = run.summary()
    assert [r["process"] for r in s["restarts"]] == ["supervisor/t0", "agent/t0/1", "world"], s["restarts"]
    for r in s["restarts"]:
        assert r["reason"] == "killed by SIGKILL" and r["pid"] != r["old_pid"]
        assert r["tick_resumed"] is not None and r["tick_resumed"] >= round(3.0 / 0.05) - 1, r
    assert s["lost_agents"] == [] and s["failed"] == []
    assert "resumed from the checkpoint" in _log(run, "supervisor-t0")
    assert "resumed from the checkpoint" in _log(run, "agent-t0-1")
    assert "resumed from the checkpoint" in _log(run, "world")
    _equals_engine(run.dir)


def _segments(run_dir: Path) -> list[Path]:
    """Every file of the recording: the current one and, for a recorder restarted without --continue, the parts."""
    return sorted(run_dir.glob("run-part*.mcap")) + [run_dir / "run.mcap"]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_chaos_realtime_random_sigkills_the_goal_is_reached_and_every_restart_is_listed(tmp_path):
    from supcov.analysis.recording import load_recording
    from supcov.analysis.summary import summarise

    run = LiveRun(tmp_path, _quick_scenario(tmp_path, goal=0.8), "--mode", "realtime", "--speed", "2",
                  "--timeout", "500")
    rng = random.Random(9)
    victims = ["world", "supervisor/t0", "recorder", "agent/t0/0", "agent/t0/1", "agent/t0/2"]
    killed: list[str] = []
    with _stopped_on_failure(run):
        run.wait_sim_time(2.0)
        # Every few seconds of the run, one random process; each at most twice (the limit is 5).
        while run.proc.poll() is None and len(killed) < 6:
            name = rng.choice([v for v in victims if killed.count(v) < 2])
            old = _pid(run, name)
            try:
                os.kill(old, signal.SIGKILL)
            except ProcessLookupError:
                break  # the run ended meanwhile
            killed.append(name)
            try:
                wait_for(lambda: run.proc.poll() is not None or _pid(run, name) != old, 120, f"{name} restarted")
                t = run.sim_time()
                wait_for(lambda: run.proc.poll() is not None or run.sim_time() >= t + 3.0, 120, "3 s more of the run")
            except (OSError, ValueError):
                break  # run.json gone with the run's end
        code, out, err = run.finish(timeout=560)
    assert len(killed) >= 3, f"the run ended after only {killed}: the test proves little"
    assert code == 0, err[-3000:]
    s = run.summary()
    assert s["goal_reached"] and s["failed"] == [] and s["impossible"] == []
    assert [r["process"] for r in s["restarts"]] == killed, (s["restarts"], killed)
    assert all(r["reason"] == "killed by SIGKILL" and r["pid"] not in (None, r["old_pid"]) for r in s["restarts"])
    # No guarantee broken, judged on the world's states in every file of the recording.
    for path in _segments(run.dir):
        rec = load_recording(path)
        seg = summarise(rec.scenario, rec.log.arrays(), strategy=rec.strategy, seed=rec.seed, wall_time=1.0,
                        mode=rec.mode)
        assert seg["collision_free"] and seg["proximity_kept"], (path.name, seg["min_pair_distance"],
                                                                 seg["max_supervisor_distance"])
        assert seg["impossible"] == [], (path.name, seg["impossible"])
