"""The run log's world states: the truth the safety metrics are computed from."""

from __future__ import annotations

import numpy as np

from supcov.analysis.log import RunLog
from supcov.analysis.summary import min_pair_distance_per_tick, world_control_points, world_speeds
from supcov.messages import AgentState
from supcov.scenario import load_scenario

SC = load_scenario("default")   # 4 agents of team t0


def _state(k, agent, x, y):
    return AgentState(t=k * SC.run.dt, k=k, team="t0", agent=agent, x=x, y=y, theta=0.0,
                      neighbours=np.zeros((0, 2)))


def test_a_robot_the_world_stops_publishing_is_held_where_it_stopped_and_still_counts():
    log = RunLog(SC)
    for k in range(6):
        for a in range(4):
            if a == 3 and k >= 2:
                continue   # lost at tick 2: the world no longer publishes its state
            log.add("", _state(k, a, 10.0 * a + 0.01 * k, 0.0))
    arr = log.arrays()
    assert list(arr.wk) == list(range(6))
    assert arr.wfresh[:2, 3].all() and not arr.wfresh[2:, 3].any()
    assert (arr.wstate[2:, 3, 0] == 0.01 + 30.0).all()        # held at its last state
    # Agent 2 drives into the held robot's spot: the pair distance sees the lost robot.
    log.add("", _state(6, 2, 30.01, 0.0))
    for a in range(2):
        log.add("", _state(6, a, 10.0 * a, 0.0))
    arr = log.arrays()
    pair = min_pair_distance_per_tick(world_control_points(SC, arr))
    assert pair[-1] == 0.0
    # Speeds only between two published states: none for the held robot.
    sp = world_speeds(arr, SC.run.dt)
    assert np.isnan(sp[2:, 3]).all() and np.isfinite(sp[:1, 3]).all()


def test_two_different_states_of_one_tick_are_counted_as_a_conflict():
    log = RunLog(SC)
    log.add("", _state(0, 0, 1.0, 1.0))
    log.add("", _state(0, 0, 1.0, 1.0))    # an exact copy: no conflict
    assert log.arrays().wconflicts == 0
    log.add("", _state(0, 0, 5.0, 1.0))
    arr = log.arrays()
    assert arr.wconflicts == 1 and not arr.wfresh[0, 0]


def test_a_tick_with_two_states_gives_no_speed_whichever_arrived_first():
    # A forged state 4 m off may be recorded before the world's own (under load it often is): the
    # speed check must not judge the world by it, nor by the genuine one, since it cannot tell which.
    for order in ((1.0, 5.0), (5.0, 1.0)):
        log = RunLog(SC)
        log.add("", _state(0, 0, 1.0, 1.0))
        for x in order:
            log.add("", _state(1, 0, x, 1.0))
        log.add("", _state(2, 0, 1.0, 1.0))
        arr = log.arrays()
        assert arr.wconflicts == 1 and not arr.wfresh[1, 0]
        assert np.isnan(world_speeds(arr, SC.run.dt)[:, 0]).all()


def _status(k, frac, done):
    from supcov.messages import Status
    from supcov.transition import Mode

    return Status(t=k * SC.run.dt, k=k, team="t0", covered_fraction=frac, e=1.0,
                  modes={int(Mode.DONE if done else Mode.COVERAGE): 4}, done=done, lost=[])


def test_a_forged_done_status_beside_the_real_one_of_its_tick_is_no_goal_and_is_flagged():
    """A forged status with done, sent for the current tick on an insecure bus, made the world end the run and
    the summary say "goal reached" (exit 0): the recording holds it beside the supervisor's own of that tick."""
    from supcov.analysis.summary import impossible_results

    for forged_first in (False, True):   # whichever arrived (and was recorded) first
        log = RunLog(SC)
        for k in range(5):
            log.add("", _status(k, 0.1 * k, False))
            log.add("", _status(k, 0.1 * k, False))    # a republished exact copy: no conflict
        real, forged = _status(5, 0.5, False), _status(5, 1.0, True)
        for st in ((forged, real) if forged_first else (real, forged)):
            log.add("", st)
        arr = log.arrays()
        assert arr.sconflicts == 1
        assert arr.done_t == [None]                    # the tick of the two statuses has none
        assert list(arr.status_t[0]) == [k * SC.run.dt for k in range(5)]
        lines = impossible_results({}, SC, arr)
        assert len(lines) == 1 and "statuses were recorded twice" in lines[0]
    # A genuine run's statuses, one per tick (repeats identical), give no conflict and keep their done.
    log = RunLog(SC)
    for k in range(3):
        log.add("", _status(k, 0.5 * k, k == 2))
    arr = log.arrays()
    assert arr.sconflicts == 0 and arr.done_t == [2 * SC.run.dt] and impossible_results({}, SC, arr) == []
