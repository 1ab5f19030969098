"""Guarantees over full runs of every shipped scenario (method §6, §7, §11), through the in-process engine."""

from __future__ import annotations

import numpy as np
import pytest

from supcov.app.engine import Engine
from supcov.app.sim import simulate
from supcov.scenario import load_scenario, resolve_run

SCENARIOS = ["default", "moving-supervisor", "two-teams", "irregular"]


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_reaches_its_goal_safely(name):
    spec = resolve_run(name, strategy="supervised")
    sc = spec.scenario
    result, summary = simulate(spec)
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
    # Once done, agents hold still.
    done_k = int(np.argmax(np.all(arr.mode == 5, axis=1))) if np.all(arr.mode[-1] == 5) else None
    if done_k is not None:
        assert np.allclose(arr.u[done_k:], 0.0)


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
