"""No single process failure loses the run: `supcov run --restart` with real SIGKILLs.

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
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_launch import TINY, LiveRun, assert_bit_for_bit, wait_for  # noqa: E402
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
    # To 0.6 (741 ticks, not 2,997): the three kills are over within the first 10 s or so of simulated time.
    run = LiveRun(tmp_path, _quick_scenario(tmp_path), "--restart", "--timeout", "800")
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
    # The restored world's done gate has its histogram (world/donegate.py): it is not blind.
    assert "takes every done" not in _log(run, "world"), _log(run, "world")[-2000:]
    _equals_engine(run.dir)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_chaos_realtime_random_sigkills_the_goal_is_reached_and_every_restart_is_listed(tmp_path):
    run = LiveRun(tmp_path, _quick_scenario(tmp_path, goal=0.8), "--restart", "--time-mode", "realtime", "--speed", "2",
                  "--timeout", "500")
    rng = random.Random(9)
    victims = ["world", "supervisor/t0", "agent/t0/0", "agent/t0/1", "agent/t0/2", "recorder"]
    killed: list[str] = []
    with _stopped_on_failure(run):
        run.wait_sim_time(2.0)
        # Every few seconds of the run one process: each once in a random order, then one more at random.
        order = rng.sample(victims, len(victims)) + [rng.choice(victims)]
        while run.proc.poll() is None and len(killed) < len(order):
            name = order[len(killed)]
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
    assert len(killed) >= 4, f"the run ended after only {killed}: the test proves little"
    assert code == 0, err[-3000:]
    s = run.summary()
    assert s["goal_reached"] and s["failed"] == [] and s["impossible"] == []
    assert [r["process"] for r in s["restarts"]] == killed, (s["restarts"], killed)
    assert all(r["reason"] == "killed by SIGKILL" and r["pid"] not in (None, r["old_pid"]) for r in s["restarts"])
    # No guarantee broken, judged on the world's states over the whole recording (all its segments:
    # the recorder was among the victims).
    assert s["collision_free"] and s["proximity_kept"], (s["min_pair_distance"], s["max_supervisor_distance"])
    if "recorder" in killed:
        assert sorted(run.dir.glob("run.seg*.mcap")), "the restarted recorder wrote no later segment"


@pytest.mark.timeout(120)
@pytest.mark.parametrize("role", [["agent", "--team", "t0", "--agent", "0"], ["supervisor", "--team", "t0"],
                                  ["world"]])
def test_a_role_refuses_another_runs_checkpoint_with_one_line(tmp_path, role):
    import subprocess

    from supcov.checkpoint import Identity, StateDir, scenario_sha
    from supcov.scenario import load_scenario
    from supcov.zenoh_io import open_router

    from test_launch import CLI

    sc = load_scenario(TINY)
    name = {"agent": "t0/0", "supervisor": "t0", "world": ""}[role[0]]
    theirs = Identity(run_id="another", role=role[0], name=name, scenario_sha=scenario_sha(sc.source), seed=0,
                      strategy="supervised", mode="lockstep")
    StateDir(tmp_path / "state", theirs).save({"k": 5})
    with open_router() as router:
        res = subprocess.run([*CLI, *role[:1], TINY, *role[1:], "--run-id", "mine", "--connect", router.endpoint,
                              "--state-dir", str(tmp_path / "state"), "--startup-timeout", "30"],
                             capture_output=True, text=True, timeout=100, stdin=subprocess.DEVNULL)
    assert res.returncode == 2, res.stderr[-2000:]
    assert "Traceback" not in res.stderr, res.stderr[-2000:]
    refusals = [ln for ln in res.stderr.splitlines() if "another run" in ln]
    assert len(refusals) == 1 and "run_id" in refusals[0], res.stderr[-2000:]


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_roles_restarted_by_hand_with_the_same_arguments_resume_and_equal_the_engine(tmp_path):
    """No launcher (a multi-host layout, a service manager): the supervisor and an agent are SIGKILLed at the
    same moment and started again with exactly their own arguments; the lockstep run equals the engine."""
    import subprocess

    from supcov import wire
    from supcov.keys import Keys
    from supcov.scenario import load_scenario
    from supcov.zenoh_io import Inbox, ZenohArgs, ZenohNode, make_config, open_router

    from test_launch import CLI

    scenario = tmp_path / "short.toml"
    scenario.write_text(Path(TINY).read_text().replace("t_max = 600.0", "t_max = 12.0"))
    sc = load_scenario(str(scenario))
    ctx = wire.WireContext.from_scenario(sc)
    keys = Keys(run="by-hand")
    with open_router() as router:
        common = [str(scenario), "--run-id", "by-hand", "--connect", router.endpoint, "--startup-timeout", "90",
                  "--expect-recorder", "--state-dir", str(tmp_path / "state"), "--rejoin-grace", "60"]
        roles = {"world": ["world"], "recorder": ["record", "--output", str(tmp_path / "run.mcap")],
                 "supervisor": ["supervisor", "--team", "t0"],
                 **{f"agent{i}": ["agent", "--team", "t0", "--agent", str(i)] for i in range(3)}}

        def start(name: str) -> subprocess.Popen:
            argv = roles[name]
            with open(tmp_path / f"{name}.log", "ab") as log:
                return subprocess.Popen([*CLI, argv[0], *common, *argv[1:]], stdin=subprocess.DEVNULL, stdout=log,
                                        stderr=subprocess.STDOUT)

        procs = {name: start(name) for name in roles}
        inbox = Inbox()
        z = ZenohNode(make_config(ZenohArgs(mode="client", connect=[router.endpoint]))).start()
        try:
            z.subscribe(keys.clock(), inbox.on_sample)
            newest = [-1.0]

            def sim_time() -> float:
                for m in inbox.drain():
                    newest[0] = max(newest[0], wire.decode("clock", m.payload, ctx)[0].t)
                return newest[0]

            wait_for(lambda: sim_time() >= 3.0, 150, "3 s of simulated time")
            for name in ("supervisor", "agent2"):
                procs[name].send_signal(signal.SIGKILL)
            for name in ("supervisor", "agent2"):
                procs[name].wait(timeout=30)
                procs[name] = start(name)   # exactly the same arguments, as a service manager would
            codes = {name: p.wait(timeout=200) for name, p in procs.items()}
        finally:
            z.close()
            for p in procs.values():
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for p in procs.values():
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
    logs = {name: (tmp_path / f"{name}.log").read_text() for name in procs}
    assert codes == {name: 0 for name in procs}, logs
    assert not any("Traceback" in t for t in logs.values()), logs
    assert "resumed from the checkpoint" in logs["supervisor"] and "resumed from the checkpoint" in logs["agent2"]
    assert_bit_for_bit(tmp_path / "run.mcap")


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_lockstep_two_teams_a_restarted_supervisor_takes_up_the_team_exchange_exactly(tmp_path):
    """The team exchange survives: peers wait for a supervisor being restarted and republish their last
    increments and claims to it; the restarted one merges each exactly once.  Equal to the engine."""
    two = Path(TINY).parent / "tiny-two-teams.toml"
    scenario = tmp_path / "two.toml"
    scenario.write_text(two.read_text().replace("goal = 0.999", "goal = 0.6"))
    run = LiveRun(tmp_path, str(scenario), "--restart", "--timeout", "500")
    with _stopped_on_failure(run):
        run.wait_sim_time(3.0)
        _kill_and_wait_for_restart(run, "supervisor/t0")
        code, out, err = run.finish(timeout=560)
    assert code == 0, err[-3000:]
    s = run.summary()
    assert [r["process"] for r in s["restarts"]] == ["supervisor/t0"], s["restarts"]
    assert s["lost_agents"] == [] and s["failed"] == []
    _equals_engine(run.dir)
