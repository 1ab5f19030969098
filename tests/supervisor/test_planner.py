"""Deployment target choice (method §5): planner ``nearest`` and the planner registry (supcov.planners)."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supcov.field import CoverageParams
from supcov.grid import Grid
from supcov.planners import REGISTRY as PLANNERS
from supcov.planners import PlanContext, nearest, partition, project_to_disk
from supcov.transition import Mode

CP = CoverageParams()
GRID = Grid(0.0, 0.0, 40.0, 40.0, 0.5)
C = GRID.centres()
R = 4.0
NONE = np.zeros((0, 2))


def ctx(a, phi=None, p=(20.0, 20.0), ps=(20.0, 20.0), r_p=26.5, claimed=NONE, covering=NONE):
    return PlanContext(grid=GRID, a=a, phi=np.ones(GRID.shape) if phi is None else phi, cp=CP, R=R, r_p=r_p,
                       ps=np.asarray(ps, dtype=float), p=np.asarray(p, dtype=float),
                       claimed=np.asarray(claimed, dtype=float).reshape(-1, 2),
                       covering=np.asarray(covering, dtype=float).reshape(-1, 2))


def field_with_uncovered(mask):
    return np.where(mask, 0.0, 1.01 * CP.a_star)


def blobs(*disks):
    mask = np.zeros(GRID.shape, dtype=bool)
    for (x, y), r in disks:
        mask |= ((C - (x, y)) ** 2).sum(-1) <= r * r
    return mask


@settings(max_examples=40, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), density=st.floats(0.001, 0.2), px=st.floats(0, 40), py=st.floats(0, 40))
def test_nearest_picks_the_nearest_uncovered_cell(seed, density, px, py):
    rng = np.random.default_rng(seed)
    mask = rng.random(GRID.shape) < density
    phi = np.where(rng.random(GRID.shape) < 0.1, 0.0, rng.uniform(0.1, 1.0, GRID.shape))  # some φ = 0 cells
    a = field_with_uncovered(mask)
    p = np.array([px, py])
    target = nearest(ctx(a, phi, p=p, r_p=100.0))    # r_p large: no projection
    cand = C[mask & (phi > 0)]
    if len(cand) == 0:
        assert target is None
        return
    d = np.linalg.norm(cand - p, axis=1)
    assert np.linalg.norm(target - p) == pytest.approx(d.min(), abs=1e-9)
    i, j = GRID.cell_of(*target)
    assert mask[i, j] and phi[i, j] > 0                # an uncovered cell of the domain ...
    assert np.allclose(target, (GRID.xc[j], GRID.yc[i]))  # ... and exactly its centre


def test_nothing_uncovered_gives_none():
    a = np.full(GRID.shape, 2 * CP.a_star)
    assert nearest(ctx(a)) is None
    # Uncovered cells with φ = 0 (holes) do not count.
    phi = np.ones(GRID.shape)
    mask = blobs(((10, 10), 2))
    phi[mask] = 0.0
    assert nearest(ctx(field_with_uncovered(mask), phi)) is None


def test_claimed_targets_exclude_2r():
    near, far = ((14.0, 20.0), 1.0), ((33.0, 20.0), 1.0)
    a = field_with_uncovered(blobs(near, far))
    p = (18.0, 20.0)
    assert np.linalg.norm(nearest(ctx(a, p=p)) - near[0]) <= 1.0
    claim = np.array([[13.0, 21.0]])
    t = nearest(ctx(a, p=p, claimed=claim))
    assert np.linalg.norm(t - far[0]) <= 1.0
    assert np.linalg.norm(t - claim[0]) > 2 * R


def test_covering_agents_exclude_2r():
    near, far = ((14.0, 20.0), 1.0), ((33.0, 20.0), 1.0)
    a = field_with_uncovered(blobs(near, far))
    t = nearest(ctx(a, p=(18.0, 20.0), covering=[[10.0, 20.0]]))
    assert np.linalg.norm(t - far[0]) <= 1.0


def test_exclusions_relaxed_when_nothing_else_is_left():
    only = ((14.0, 20.0), 1.0)
    a = field_with_uncovered(blobs(only))
    p = (20.0, 20.0)
    best = nearest(ctx(a, p=p))
    # Covering exclusions go first ...
    assert np.allclose(nearest(ctx(a, p=p, covering=[[14.0, 20.0]])), best)
    # ... then claims: with every uncovered cell claimed around, the nearest is still returned.
    assert np.allclose(nearest(ctx(a, p=p, claimed=[[14.0, 20.0]])), best)
    assert np.allclose(nearest(ctx(a, p=p, claimed=[[14.0, 20.0]], covering=[[14.0, 19.0]])), best)


def test_covering_exclusion_dropped_before_claims():
    """Blob A is near a covering agent, blob B near a claim, nothing else: the claim still holds."""
    a_blob, b_blob = ((10.0, 10.0), 1.0), ((30.0, 30.0), 1.0)
    a = field_with_uncovered(blobs(a_blob, b_blob))
    t = nearest(ctx(a, p=(28.0, 28.0), claimed=[[30.0, 30.0]], covering=[[10.0, 10.0]]))
    assert np.linalg.norm(t - a_blob[0]) <= 1.0


@settings(max_examples=30, deadline=None, database=None)
@given(ang=st.floats(0, 2 * np.pi), r_p=st.floats(5.0, 12.0))
def test_target_outside_the_disk_is_projected_onto_it(ang, r_p):
    ps = np.array([20.0, 20.0])
    cell = ps + (r_p + 1.5) * np.array([np.cos(ang), np.sin(ang)])   # beyond r_p, within r_p + R/2
    i, j = GRID.cell_of(*cell)
    mask = np.zeros(GRID.shape, dtype=bool)
    mask[i, j] = True
    c = np.array([GRID.xc[j], GRID.yc[i]])
    t = nearest(ctx(field_with_uncovered(mask), p=ps, ps=ps, r_p=r_p))
    dc = np.linalg.norm(c - ps)
    if dc <= r_p:
        assert np.allclose(t, c)
        return
    assert np.linalg.norm(t - ps) == pytest.approx(r_p, rel=1e-12)          # on the circle ...
    assert abs((t - ps)[0] * (c - ps)[1] - (t - ps)[1] * (c - ps)[0]) <= 1e-9  # ... on the ray to the cell
    assert float((t - ps) @ (c - ps)) > 0
    assert np.linalg.norm(c - t) <= R / 2 + 1e-9    # and the sensor reaches the cell from there


def test_cells_beyond_the_feasibility_radius_are_not_candidates():
    """Only cells within r_p + R/2 of the (current) supervisor position are targets."""
    ps = np.array([5.0, 5.0])
    mask = blobs(((35.0, 35.0), 1.0), ((12.0, 5.0), 0.6))
    t = nearest(ctx(field_with_uncovered(mask), p=(30.0, 30.0), ps=ps, r_p=8.0))
    assert np.linalg.norm(t - (12.0, 5.0)) <= 0.6
    assert nearest(ctx(field_with_uncovered(blobs(((35.0, 35.0), 1.0))), ps=ps, r_p=8.0)) is None


def test_project_to_disk():
    c = np.array([3.0, 4.0])
    assert np.allclose(project_to_disk(c, np.zeros(2), 10.0), c)
    assert np.allclose(project_to_disk(c, np.zeros(2), 2.5), (1.5, 2.0))
    out = project_to_disk(c, np.zeros(2), 10.0)
    out[0] = 99.0
    assert c[0] == 3.0  # a copy, not a view


def test_registry():
    """`nearest` is the faithful default and must stay (method §5); every planner is a named option."""
    from supcov.scenario import PLANNERS as NAMES

    assert set(PLANNERS) == set(NAMES)
    assert PLANNERS["nearest"].choose is nearest and PLANNERS["nearest"].dwell == 0.0
    for name, planner in PLANNERS.items():
        assert planner.name == name and planner.dwell >= 0.0


# --- planners `partition` and `swift` (the same targets) -------------------------------

# Planners whose targets are partition's (swift changes only the reference's speed): the property
# tests below run on each through the registry, so a planner that stops using them is caught.
SHARE_PLANNERS = ["partition", "swift"]


def test_swift_takes_partitions_targets_and_dwells_like_it():
    assert PLANNERS["swift"].choose is partition and PLANNERS["swift"].dwell == PLANNERS["partition"].dwell
    assert PLANNERS["swift"].peak == 1.0
    assert all(PLANNERS[n].peak == 0.0 for n in ("nearest", "dwell", "partition"))   # v_ref, the paper's

def _uncovered_within(a, phi, point, radius):
    d2 = ((C - point) ** 2).sum(-1)
    return bool(((d2 <= radius * radius + 1e-9) & (a < CP.a_star) & (phi > 0)).any())


def _agents(rng, k):
    return rng.uniform(0.0, 40.0, (k, 2))


@pytest.mark.parametrize("name", SHARE_PLANNERS)
@settings(max_examples=40, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), density=st.floats(0.0005, 0.1), r_p=st.floats(6.0, 30.0),
       n_claimed=st.integers(0, 4), n_covering=st.integers(0, 4))
def test_partition_targets_serve_uncovered_ground_from_within_r_p(name, seed, density, r_p, n_claimed, n_covering):
    """Every target lies in B(p_s, r_p) and has an uncovered cell (φ > 0) within R/2; None only when no such cell is left."""
    rng = np.random.default_rng(seed)
    mask = rng.random(GRID.shape) < density
    phi = np.where(rng.random(GRID.shape) < 0.1, 0.0, 1.0)
    a = field_with_uncovered(mask)
    ps = rng.uniform(10.0, 30.0, 2)
    c = ctx(a, phi, p=rng.uniform(0, 40, 2), ps=ps, r_p=r_p, claimed=_agents(rng, n_claimed),
            covering=_agents(rng, n_covering))
    target = PLANNERS[name].choose(c)
    reachable = mask & (phi > 0) & (((C - ps) ** 2).sum(-1) <= (r_p + R / 2) ** 2)
    if not reachable.any():
        assert target is None
        return
    assert target is not None
    assert np.linalg.norm(target - ps) <= r_p + 1e-9
    assert _uncovered_within(a, phi, target, R / 2)


@pytest.mark.parametrize("name", SHARE_PLANNERS)
@settings(max_examples=40, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), density=st.floats(0.0005, 0.05), n_claimed=st.integers(1, 4))
def test_partition_never_overlaps_a_claimed_disc_while_other_ground_is_left(name, seed, density, n_claimed):
    """Sensing discs (radius R) of two deployments overlap only when every uncovered cell is within 2R of a claim."""
    rng = np.random.default_rng(seed)
    mask = rng.random(GRID.shape) < density
    a = field_with_uncovered(mask)
    claimed = _agents(rng, n_claimed)
    target = PLANNERS[name].choose(ctx(a, p=rng.uniform(0, 40, 2), r_p=100.0, claimed=claimed))  # r_p large: no projection
    if not mask.any():
        assert target is None
        return
    free = mask & (np.min(((C[:, :, None, :] - claimed) ** 2).sum(-1), axis=-1) > (2 * R) ** 2)
    gap = np.linalg.norm(claimed - target, axis=1).min()
    if free.any():
        assert gap > 2 * R
    else:
        assert mask[GRID.cell_of(*target)]          # nothing else left: still an uncovered cell, never None


def test_partition_leaves_ground_another_agent_is_nearer_to():
    """A blob 12 m away but 9 m from a covering agent (beyond 2R) is that agent's; the agent takes a farther one."""
    mine, theirs = ((3.0, 5.0), 0.6), ((14.0, 30.0), 0.6)
    a = field_with_uncovered(blobs(mine, theirs))
    p, other = (3.0, 26.0), (23.0, 30.0)
    c = ctx(a, p=p, covering=[other])
    assert np.linalg.norm(nearest(c) - theirs[0]) <= 0.6        # the nearest rule takes the other's blob ...
    assert np.linalg.norm(partition(c) - mine[0]) <= 0.6        # ... partition its own
    # When the agent's share is empty, the others' ground is still served (no agent stays idle with ground left).
    only = field_with_uncovered(blobs(theirs))
    assert np.linalg.norm(partition(ctx(only, p=p, covering=[other])) - theirs[0]) <= 0.6


def test_partition_takes_the_nearest_cell_of_its_share():
    rng = np.random.default_rng(7)
    mask = rng.random(GRID.shape) < 0.02
    a = field_with_uncovered(mask)
    p, others = np.array([20.0, 20.0]), np.array([[5.0, 5.0], [35.0, 35.0]])
    target = partition(ctx(a, p=p, r_p=100.0, covering=others))
    d_me = np.linalg.norm(C - p, axis=-1)
    d_other = np.linalg.norm(C[:, :, None, :] - others, axis=-1).min(-1)
    share = mask & (d_me <= d_other) & (d_other > 2 * R)
    assert share.any()
    assert np.linalg.norm(target - p) == pytest.approx(d_me[share].min(), abs=1e-9)


@functools.lru_cache(maxsize=None)
def _nearest_on(scenario: str) -> dict:
    """Summary of supervised `nearest` on ``scenario`` seed 0: the continuity baseline, run once per session."""
    from supcov.app.sim import simulate
    from supcov.scenario import resolve_run

    return simulate(resolve_run(scenario, seed=0, planner="nearest"))[1]


@pytest.mark.timeout(900)
@pytest.mark.parametrize("name,strategy", [*((n, "supervised") for n in PLANNERS), ("swift", "supervised-sensing")])
def test_every_planner_finishes_the_task_safely(name, strategy):
    """Termination: with each registered planner the supervised scheme (and swift with sensing kept on while
    tracking) reaches the goal on a small scenario, collision-free and in range, and p99 |du/dt| stays within
    2× that of supervised `nearest` (continuity kept)."""
    from pathlib import Path

    from supcov.app.sim import simulate
    from supcov.scenario import resolve_run

    tiny = str(Path(__file__).resolve().parents[1] / "data" / "tiny.toml")
    spec = resolve_run(tiny, seed=0, planner=name, strategy=strategy)
    sc = spec.scenario
    result, s = simulate(spec)
    assert s["goal_reached"] and s["covered_fraction"] >= sc.run.goal, s
    assert s["collision_free"] and s["proximity_kept"], s
    arr = result.log.arrays()
    tracking = arr.mode == Mode.TRACKING
    assert tracking.any()                      # deployments happened, sensing on or off as the strategy says
    assert (arr.sense[tracking] == (1.0 if strategy == "supervised-sensing" else 0.0)).all()
    base = s if (name, strategy) == ("nearest", "supervised") else _nearest_on(tiny)
    assert s["p99_du_dt"] <= 2.0 * base["p99_du_dt"], (s["p99_du_dt"], base["p99_du_dt"])
