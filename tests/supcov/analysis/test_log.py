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
