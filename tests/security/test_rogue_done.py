"""A supervisor's ``done`` is checked against the coverage its agents' recorded poses explain.

With ``--secure`` only a team's supervisor may publish its status, so the holder of that certificate
(a compromised supervisor) can say ``done`` at any tick; so can an honest supervisor fed another
team's forged increments within their budget (docs/hostile-bus.md).  Before the check, ``supcov run``
and ``supcov report`` took every ``done`` at its word: goal reached, T_cov of the liar's choosing, exit 0.

Each recording is an in-process engine run written as the recorder writes it; the lying supervisor's
recording is the same run with that team's statuses rewritten from one tick on to what the liar
publishes (``done``, the goal as its covered fraction) and cut a few ticks later, where the world,
every team being done, ends the run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
from collections import Counter
from pathlib import Path

import pytest

from supcov import wire
from supcov.app.cli import main
from supcov.app.engine import Engine
from supcov.app.launch import write_run_outputs
from supcov.mcap_io import McapRecorder, run_metadata
from supcov.messages import AgentPose, Status
from supcov.scenario import parse_scenario

DATA = Path(__file__).resolve().parents[1] / "data"
GOAL = 0.3   # reached at t = 11.25 s in tiny (seed 0): a short honest run that ends with done


def scenario(name: str, goal: float = GOAL):
    text = (DATA / f"{name}.toml").read_text().replace("goal = 0.999", f"goal = {goal}")
    return parse_scenario(text.replace("t_max = 600.0", "t_max = 200.0"), origin=name)


def record(path: Path, sc, *, mode: str = "lockstep", liars: tuple[str, ...] = (), lie_from: int = 0,
           ticks: int = 800, drop_pose: tuple[int, int] | None = None) -> list[Status]:
    """Run the engine and write its messages as the recorder would; the ``liars``' statuses lie from tick ``lie_from``.

    ``drop_pose`` (agent index in team t0, tick): that pose is not recorded, as if the recorder had dropped it.
    Returns the first team's published statuses."""
    eng = Engine(sc, run_id="rogue")
    msgs: list[tuple[str, bytes]] = []
    seq: Counter = Counter()
    published: list[Status] = []
    team = sc.teams[0].name

    on_wire = wire.OnTheWire(eng.keys)

    def tap(key: str, msg) -> None:
        for key, msg in on_wire(key, msg):
            if isinstance(msg, Status) and msg.team in liars and msg.k >= lie_from:
                msg = dataclasses.replace(msg, done=True, covered_fraction=max(msg.covered_fraction, sc.run.goal))
            if isinstance(msg, Status) and msg.team == team:
                published.append(msg)
            if isinstance(msg, AgentPose) and msg.team == "t0" and (msg.agent, msg.k) == drop_pose:
                continue
            msgs.append((key, wire.encode(msg, seq[key])))
            seq[key] += 1

    eng.bus.tap(tap)
    eng.run(max_ticks=lie_from + 5 if liars else ticks)
    meta = run_metadata(scenario_name=sc.name, run_id="rogue", mode=mode, seed=eng.seed, scenario_toml=sc.source,
                        extra={"strategy": "supervised", "planner": sc.policy.planner, "root": "supcov"})
    with McapRecorder(path, meta, fsync=False, overwrite=True) as rec:
        for n, (key, payload) in enumerate(msgs):
            rec.write(key, payload, 1_700_000_000 * 10**9 + n * 100_000)
    return published


def run_cli(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(args))
    return rc, out.getvalue(), err.getvalue()


@pytest.mark.timeout(120)
@pytest.mark.parametrize("mode, drop_pose", [("lockstep", None), ("realtime", None), ("lockstep", (1, 50))])
def test_an_honest_done_is_confirmed_by_the_rebuilt_coverage(tmp_path, mode, drop_pose):
    sc = scenario("tiny")
    published = record(tmp_path / "run.mcap", sc, mode=mode, drop_pose=drop_pose)
    done = [s for s in published if s.done]
    assert done and done[0].covered_fraction >= GOAL and done[0].t < 20.0   # the honest run did end with done
    (tmp_path / "run").mkdir()
    s = write_run_outputs(tmp_path / "run.mcap", tmp_path / "run", figures=False)
    assert s["goal_reached"] and s["t_cover"] == pytest.approx(done[0].t) and s["impossible"] == []
    check = s["done_check"]["t0"]
    assert check["verdict"] == "confirmed" and check["k"] == done[0].k
    # A lockstep recording with every pose is judged exactly: the rebuild is the supervisor's own integration,
    # the same fraction.  One the recorder missed a pose of is judged as a realtime one (the rebuild bridges it).
    exact = mode == "lockstep" and drop_pose is None
    assert check["tolerance"] == (1e-9 if exact else 0.01)
    if exact:
        assert check["covered_rebuilt"] == pytest.approx(done[0].covered_fraction, abs=1e-12)
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["done_check"] == s["done_check"]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name, mode", [("tiny", "lockstep"), ("tiny", "realtime"), ("tiny-two-teams", "lockstep")])
def test_a_supervisors_early_done_is_refuted_and_the_run_exits_1(tmp_path, name, mode):
    """Every team's supervisor says done at t = 20 s, above T_LB (tiny: 15.5 s; honest: 149.8 s, two teams
    114.7 s): before, goal reached, T_cov 20 s, exit 0."""
    sc = scenario(name, goal=0.999)
    liars = tuple(t.name for t in sc.teams)
    lie_from = 400
    published = record(tmp_path / "run.mcap", sc, mode=mode, liars=liars, lie_from=lie_from)
    assert [s.k for s in published if s.done][0] == lie_from
    (tmp_path / "run").mkdir()
    s = write_run_outputs(tmp_path / "run.mcap", tmp_path / "run", figures=False)
    assert s["t_lb"] < 20.0   # the lower bound alone does not catch it
    for liar in liars:
        check = s["done_check"][liar]
        assert check["verdict"] == "refuted" and check["k"] == lie_from and check["covered_rebuilt"] < 0.9, check
        assert any(line.startswith(f"team {liar} reported done at t = 20 s") for line in s["impossible"])
    assert not s["goal_reached"] and s["t_cover"] is None
    if name != "tiny" or mode != "lockstep":
        return
    # supcov report says so too, and exits 1 (supcov run exits 1 on the same `impossible` list).
    rc, out, err = run_cli("report", str(tmp_path / "run.mcap"), "--out", str(tmp_path / "report"), "--no-figures",
                           "--no-animation", "--quiet")
    assert rc == 1 and f"IMPOSSIBLE: team {liars[0]} reported done" in err, err
    assert "goal reached                   NO" in out
