"""Guarantees over full runs of every shipped scenario (method §6, §7, §11), through the in-process engine."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from supcov.analysis.summary import summary_table
from supcov.app.engine import Engine
from supcov.app.sim import sim_summary, simulate
from supcov.messages import AgentPose, Guidance
from supcov.scenario import load_scenario, resolve_run
from supcov.transition import Mode

TINY = Path(__file__).resolve().parents[2] / "data" / "tiny.toml"

SCENARIOS = ["default", "moving-supervisor", "two-teams", "irregular"]


def check_guarantees(sc, result, summary) -> None:
    """Goal, safety and monotonicity of one whole run, from the summary and again from the raw arrays."""
    assert summary["goal_reached"], summary
    assert summary["collision_free"] and summary["proximity_kept"], summary
    assert summary["covered_fraction"] >= sc.run.goal
    # No strategy can beat the sensing-limited lower bound T_LB (method §11).
    assert summary["ratio"] >= 1.0
    # The same guarantees recomputed from the raw arrays, independently of the summary code.
    arr = result.log.arrays()
    p = arr.p                                             # (K, N, 2)
    n = p.shape[1]
    iu, ju = np.triu_indices(n, 1)
    pair = np.linalg.norm(p[:, iu] - p[:, ju], axis=-1)
    assert np.isfinite(pair).all()
    assert pair.min() > sc.avoidance.r_a                  # d > r_a at all times (method §6)
    sup = np.linalg.norm(p - arr.ps[:, arr.team_of], axis=-1)
    assert np.isfinite(sup).all()
    assert sup.max() < sc.proximity.R_p                    # d < R_p always (method §7)
    for t, team in enumerate(sc.teams):
        if team.supervisor.physical:                       # a vehicle is an obstacle too
            assert sup[:, arr.team_of == t].min() > sc.avoidance.r_a
    for e, cov in zip(arr.error, arr.covered):
        assert (np.diff(e) <= 0).all()                     # e non-increasing (method §3)
        assert (np.diff(cov) >= 0).all()
        assert cov[-1] >= sc.run.goal


README_SAMPLE = re.compile(r"```\n(  scenario / strategy / planner .*?)```", re.S)


def readme_sample() -> list[str]:
    """The summary table the README shows "as printed" for `supcov run` of the default scenario."""
    text = (Path(__file__).resolve().parents[3] / "README.md").read_text()
    return README_SAMPLE.search(text).group(1).rstrip("\n").splitlines()


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_reaches_its_goal_safely(name):
    spec = resolve_run(name, strategy="supervised")
    sc = spec.scenario
    result, summary = simulate(spec)
    check_guarantees(sc, result, summary)
    if name == "default":
        # The README's sample is `supcov run`'s table: this run's figures (a lockstep run's are the engine's bit
        # for bit, tested in test_launch), every one but the wall time and the folder, and a clean run's counts.
        clean = dict(lost_agents=[], deadline_misses=0, invalid_messages=0, implausible_messages=0, dropped_messages=0)
        printed = summary_table({**summary, **clean}).splitlines()
        sample = readme_sample()
        assert sample[-1].startswith("  run folder ") and len(sample) == len(printed) + 1
        for mine, theirs in zip(printed, sample):
            if mine.startswith("  sim time / wall time"):
                mine, theirs = mine.split(" / ")[1].split()[-2], theirs.split(" / ")[1].split()[-2]
            assert mine == theirs


@pytest.mark.parametrize("strategy, planner", [("switching", None), ("lawnmower", None), ("supervised", "dwell")])
def test_every_strategy_and_planner_reaches_the_goal_safely(strategy, planner):
    """A whole run of each baseline and of the dwell planner on tests/data/tiny.toml (a few seconds each)."""
    spec = resolve_run(str(TINY), strategy=strategy, planner=planner)
    sc = spec.scenario
    result, summary = simulate(spec)
    check_guarantees(sc, result, summary)
    assert summary["strategy"] == strategy and summary["planner"] == ("lanes" if strategy == "lawnmower" else
                                                                      planner or sc.policy.planner)
    modes = set(np.unique(result.log.arrays().mode).tolist())
    if strategy == "switching":      # a hard switch: no ramps
        assert Mode.TRACKING in modes and not modes & {Mode.TO_TRACKING, Mode.TO_COVERAGE}
    else:
        assert Mode.TRACKING in modes


@pytest.mark.timeout(120)
def test_summary_timeouts_are_the_deployments_that_ended_short_of_their_target():
    """`supcov sim`'s `timeouts` is the supervisors' own per-agent count, and both are what the messages show.

    With δ = 4 mm and a 0.2 s timeout most deployments end by the timeout and a few by arrival. The messages
    on the bus decide each independently of the counters: a guidance that turns TRACKING into TO_COVERAGE
    ended a deployment, by the timeout when the agent's pose of that tick lies farther than δ from the
    target of the reference it was tracking. The summary, the tracks' counters, the logged events and this
    count must all agree (a counter not kept, or a summary that counts anything else, breaks one equality).
    """
    sc = _with_policy(goal=0.95, delta=0.004, timeout=0.2)
    engine = Engine(sc)
    pose, last, ends = {}, {}, []

    def watch(key, msg):
        if isinstance(msg, AgentPose):
            pose[msg.agent] = np.asarray(msg.p, dtype=float)
        elif isinstance(msg, Guidance):
            prev = last.get(msg.agent)
            if prev is not None and prev.mode == Mode.TRACKING and msg.mode == Mode.TO_COVERAGE:
                ends.append(float(np.linalg.norm(pose[msg.agent] - np.asarray(prev.reference.target))))
            last[msg.agent] = msg

    engine.bus.tap(watch)
    result = engine.run()
    summary = sim_summary(resolve_run(sc), result)     # what `supcov sim` writes of this run
    short = sum(d > sc.policy.delta for d in ends)
    assert 0 < short < len(ends), ends                 # both endings happen, so the count has something to tell
    per_agent = [tr.timeouts for s in result.supervisors for tr in s.tracks]
    assert summary["timeouts"] == sum(per_agent) == short
    assert sum("timed out" in e for e in result.events) == short


def _with_policy(goal: float, **policy):
    """tests/data/tiny.toml with another goal and other [policy] values."""
    from supcov.scenario import parse_scenario

    text = re.sub(r"(?m)^goal = [0-9.]+", f"goal = {goal}", TINY.read_text())
    for name, value in policy.items():
        text, n = re.subn(rf"(?m)^{name} = [0-9.]+", f"{name} = {value}", text)
        assert n == 1, name
    return parse_scenario(text, origin="tiny with other policy values")


def test_done_agents_hold_still():
    """After the task is done every agent is told DONE and holds: u = 0, zero commands, the robots stay put."""
    sc = _with_goal(0.6)
    eng = Engine(sc)
    eng.run()
    assert eng.done
    done_k = eng.world.k
    for _ in range(10):            # the engine stops at done; the distributed world runs on for the last acks
        eng.tick()
    arr = eng.log.arrays()
    after = arr.k > done_k          # guidance of the done tick reaches the agents one tick later
    assert after.sum() == 9
    assert (arr.mode[after] == Mode.DONE).all()
    assert (arr.u[after] == 0).all() and (arr.cmd[after] == 0).all()
    hold = arr.wk > done_k + 1      # states after the first zero command
    assert hold.sum() >= 8
    assert (arr.wstate[hold] == arr.wstate[hold][0]).all()
    assert (arr.sense[after] == 0).all()       # and sense nothing more


def _with_goal(goal: float):
    return _with_policy(goal)


def test_engine_is_deterministic():
    """Same scenario + seed ⇒ same run (architecture §3): the oracle for the distributed lockstep run."""
    sc = load_scenario("two-teams")
    a = Engine(sc).run(max_ticks=120).log.arrays()
    b = Engine(sc).run(max_ticks=120).log.arrays()
    for name in ("p", "theta", "gamma", "u", "cmd", "ps"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert all(np.array_equal(x, y) for x, y in zip(a.error, b.error))
    c = Engine(sc, seed=sc.run.seed + 1).run(max_ticks=5).log.arrays()
    assert not np.array_equal(a.p[0], c.p[0])


def test_engine_max_ticks_is_a_maximum():
    result = Engine(load_scenario("default")).run(max_ticks=10)
    assert result.ticks <= 10
    assert len(result.log.arrays().t) <= 10
