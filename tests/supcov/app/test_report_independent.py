"""``supcov report``'s independent rebuild (method §13): exact quadrature against the supervisors' fields.

The recordings come from the in-process engine with two faults injected the way a distributed
run shows them: one agent's poses lost on the bus for 40 ticks (a NaN gap the supervisor bridges
with one long segment) and another agent lost and re-admitted (its supervisor restarts its
sensing). The runs include γ ramps and tracking.
"""

from __future__ import annotations

import dataclasses

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from supcov import field, wire
from supcov.analysis.quadrature import IndependentRebuild, exact_sensing, midpoint_error_bound
from supcov.analysis.recording import load_recording
from supcov.app import report as rpt
from supcov.app.engine import Engine
from supcov.mcap_io import McapRecorder, run_metadata
from supcov.messages import AgentCmd, AgentPose
from supcov.scenario import load_scenario, make_grid
from supcov.transition import Mode

pytestmark = pytest.mark.xdist_group("report_independent")  # one worker: the whole run is recorded once (tests/conftest.py)

DATA = Path(__file__).resolve().parents[2] / "data"
GAP = (100, 140)     # ticks whose poses of the first agent never arrive
LOSS = (160, 200)    # ticks over which the last agent is lost (stopped), re-admitted at the end


class FaultyEngine(Engine):
    """The engine with a gap in one agent's poses and another agent lost, then re-admitted."""

    def tick(self) -> None:
        keys, bus, world = self.keys, self.bus, self.world
        k, t = world.k, world.t
        gap_id, lost_id = self.agents[0], self.agents[-1]
        lost_n = len(self.agents) - 1
        sup = next(s for s in self.supervisors if s.team == lost_id.team)
        if k == LOSS[0]:
            sup.mark_lost(lost_id.agent, t)
            world.mark_lost(lost_id.team, lost_id.agent)
        if k == LOSS[1]:                          # back before its pose of this tick, as a node re-admits
            sup.readmit(lost_id.agent, t)
            world.lost[lost_n] = False
        bus.publish(keys.clock(), world.clock())
        for st, agent in zip(world.sense(), self.agents):
            if agent is lost_id and LOSS[0] <= k < LOSS[1]:
                continue                          # a stopped process publishes nothing
            bus.publish(keys.state(st.team, st.agent), st)
            pose, cmd = agent.step(st)
            if not (agent is gap_id and GAP[0] <= k < GAP[1]):
                bus.publish(keys.pose(pose.team, pose.agent), pose)
            bus.publish(keys.cmd(cmd.team, cmd.agent), cmd)
        for s in self.supervisors:
            out = s.step(t, k)
            self.events.extend(out.events)
            out.publish(bus.publish, keys)
        world.advance()


def record(path: Path, scenario: str, max_ticks: int | None) -> FaultyEngine:
    sc = load_scenario(scenario)
    eng = FaultyEngine(sc, run_id="q")
    msgs: list[tuple[str, bytes]] = []
    seq: Counter = Counter()

    held: dict = {}

    def tap(key: str, msg) -> None:
        if isinstance(msg, AgentPose):
            held[msg.team, msg.agent] = msg
            return
        if isinstance(msg, AgentCmd):
            # On the wire (schema 3) the command rides on the pose of its tick: a command whose pose was
            # withheld (the gap) has nothing to ride on, as a real agent's lost pose takes its command along.
            pose = held.pop((msg.team, msg.agent), None)
            if pose is None or pose.k != msg.k:
                return
            msg, key = dataclasses.replace(pose, cmd=msg), eng.keys.pose(pose.team, pose.agent)
        msgs.append((key, wire.encode(msg, seq[key])))
        seq[key] += 1

    eng.bus.tap(tap)
    eng.run(max_ticks=max_ticks)
    meta = run_metadata(scenario_name=sc.name, run_id="q", mode="lockstep", seed=eng.seed, scenario_toml=sc.source,
                        extra={"strategy": "supervised", "planner": sc.policy.planner, "root": "supcov"})
    with McapRecorder(path, meta, fsync=False, overwrite=True) as rec:
        for n, (key, payload) in enumerate(msgs):
            rec.write(key, payload, 1_700_000_000 * 10**9 + n * 100_000)
    return eng


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """A whole tiny two-team run (to its goal) with the gap and the loss."""
    path = tmp_path_factory.mktemp("quad") / "run.mcap"
    eng = record(path, str(DATA / "tiny-two-teams.toml"), None)
    return path, eng


# --------------------------------------------------------------------------- the quadrature itself


def test_exact_sensing_is_the_limit_of_ever_finer_sub_steps():
    """Closed form against a brute-force 4000-step midpoint sum, written from method §2 without the code."""
    xc = np.arange(-6.0, 6.0, 0.25) + 0.125
    yc = np.arange(-5.0, 5.0, 0.25) + 0.125
    m, r, dt = 1.3, 4.0, 0.7
    p0, p1, s0, s1 = np.array([-1.0, 0.5]), np.array([2.5, -1.2]), 0.2, 0.9
    inc, reach = exact_sensing(xc, yc, p0, p1, s0, s1, dt, m, r)
    n = 4000
    brute = np.zeros_like(inc)
    for f in (np.arange(n) + 0.5) / n:
        q = p0 + f * (p1 - p0)
        d2 = (xc[None, :] - q[0]) ** 2 + (yc[:, None] - q[1]) ** 2
        brute += (s0 + f * (s1 - s0)) * m / r ** 4 * np.clip(r * r - d2, 0, None) ** 2 * dt / n
    assert np.abs(inc - brute).max() < 1e-7 * inc.max()
    assert inc.max() > 0.1 and (inc[~reach] == 0).all() and (inc[reach] >= 0).all()
    # A standing agent at full power lays down π M R²/3 per second over the plane (method §2).
    xs = np.arange(-5.0, 5.0, 0.05) + 0.025
    still, _ = exact_sensing(xs, xs, (0.0, 0.0), (0.0, 0.0), 1.0, 1.0, 1.0, m, r)
    assert still.sum() * 0.05 ** 2 == pytest.approx(math.pi * m * r * r / 3, rel=1e-3)


def test_the_midpoint_bound_holds_and_is_not_vacuous():
    """The supervisor's integration of one segment stays within the bound, which is within 10× of its error."""
    sc = load_scenario("default")
    grid = make_grid(sc)
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(40):
        p0 = rng.uniform(8, 32, 2)
        p1 = p0 + rng.normal(0, 0.05 if rng.random() < 0.5 else 1.5, 2)
        s0, s1 = rng.uniform(0, 1, 2)
        win, inc = field.segment_increment(grid, p0, p1, s0, s1, 0.05, 1.0, 4.0)
        exact, _ = exact_sensing(grid.xc[win.cols], grid.yc[win.rows], p0, p1, s0, s1, 0.05, 1.0, 4.0)
        ratios.append(np.abs(inc - exact).max() / midpoint_error_bound(p0, p1, s0, s1, 0.05, 1.0, 4.0))
    assert max(ratios) <= 1.0
    assert max(ratios) > 0.1


# --------------------------------------------------------------------------- whole runs


def test_whole_run_with_ramps_tracking_gaps_and_a_lost_agent_agrees_within_the_bound(whole):
    path, eng = whole
    rec = load_recording(path)
    arr = rec.log.arrays()
    # The run has what the check must survive.
    modes = set(np.unique(arr.mode).tolist())
    assert {Mode.TO_TRACKING, Mode.TRACKING, Mode.TO_COVERAGE} <= modes
    assert np.isnan(arr.p[GAP[0]:GAP[1], 0]).all() and np.isfinite(arr.p[GAP[1], 0]).all()
    assert np.isnan(arr.p[LOSS[0]:LOSS[1], -1]).all()
    assert all(s.done for s in (sts[-1] for sts in rec.log.statuses.values()))          # a whole run
    res = rpt.check(rec, n_frames=0, status_checks=50)
    c = res.consistency
    assert c.exact_ratio <= 1.0, [t.exact_worst for t in c.teams]
    assert c.problems() == []
    for t in c.teams:
        assert t.patches > 1000 and t.statuses_checked >= 50
        # Not exact (a different rule) and not large: the midpoint error, largest on the gap's long segment.
        assert 0 < t.exact_patch_max_abs < 1e-2 and t.exact_e_max_abs > 0
    # The same numbers hold for each supervisor's final field, independently of the patches.
    grid = make_grid(rec.scenario)
    ex = IndependentRebuild(grid.xc, grid.yc, rec.scenario.sensor.M, rec.scenario.sensor.R, arr.t, arr.p, arr.sense,
                            arr.team_of, rpt.lost_array(rec, arr), len(rec.scenario.teams))
    for _ in arr.k:
        ex.step()
    for ti, sup in enumerate(eng.supervisors):
        view = ex.view(ti)
        assert (np.abs(view - sup.field.a) <= ex.tolerance(view)).all()



def test_summary_of_a_run_with_an_agent_lost_and_readmitted_says_when_and_does_not_fail_it(whole):
    """The summary `supcov run` and `supcov report` write of the whole run: the agent lost over ticks 160–199
    is listed with that spell and its return at tick 200, none is lost at the end, the table says so, and
    the run still reaches its goal (what `supcov run`'s exit status follows: a return is no failure)."""
    from supcov.analysis.summary import summary_table

    path, eng = whole
    lost_id, dt = eng.agents[-1], eng.sc.run.dt
    rec = load_recording(path)
    s = rpt.run_summary(rec, rec.log.arrays())
    name = f"{lost_id.team}/{lost_id.agent}"
    assert s["lost_agents"] == [{"agent": name, "t": pytest.approx(LOSS[0] * dt), "at_end": False,
                                 "spells": [{"lost": pytest.approx(LOSS[0] * dt), "back": pytest.approx(LOSS[1] * dt)}]}]
    assert s["lost_at_end"] == 0 and s["goal_reached"] and s["impossible"] == []
    rows = {ln.strip().split("  ", 1)[0]: ln.strip().split("  ", 1)[1].strip() for ln in summary_table(s).splitlines()
            if ln.startswith("  lost")}
    assert rows == {"lost agents": f"{name} (lost {LOSS[0] * dt:.4g} s, back {LOSS[1] * dt:.4g} s); "
                                   "still lost at the end: 0"}

BUGS = {
    # sensing at the segment's end for the whole segment: wrong only while γ ramps
    "sense taken at the end": lambda f: lambda g, x0, y0, x1, y1, s0, s1, dt, m, r: f(g, x0, y0, x1, y1, s1, s1, dt,
                                                                                       m, r),
    # a 0.1 % gain error in every increment
    "0.1 % too much": lambda f: lambda *a: _scaled(f(*a), 1.001),
    # the long segment that bridges a gap in the poses is not integrated
    "gap not bridged": lambda f: lambda g, x0, y0, x1, y1, s0, s1, dt, m, r: (
        f(g, x0, y0, x1, y1, s0, s1, dt, m, r) if dt < 0.06 else (field.Window(0, 0, 0, 0), None)),
}


def _scaled(out, factor):
    win, inc = out
    return win, (None if inc is None else inc * factor)


@pytest.mark.parametrize("bug", sorted(BUGS))
def test_a_wrong_integration_in_the_supervisor_is_flagged(bug, tmp_path, monkeypatch):
    """The integration code itself made wrong: the old rebuild shares it and agrees; the quadrature flags it."""
    monkeypatch.setattr(field, "_segment_increment", BUGS[bug](field._segment_increment.__wrapped__))
    path = tmp_path / "run.mcap"
    record(path, str(DATA / "tiny.toml"), 340)
    res = rpt.check(load_recording(path), n_frames=0, status_checks=20)
    c = res.consistency
    assert c.max_difference <= 1e-9          # the rebuild written like the supervisor cannot see it
    assert c.exact_ratio > 1.0, c.exact_ratio
    assert any("independent quadrature" in line for line in c.problems())
