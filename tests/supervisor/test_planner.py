"""Deployment target choice (method §5): planner ``nearest`` and the planner registry (supcov.planners)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supcov.field import CoverageParams
from supcov.grid import Grid
from supcov.planners import REGISTRY as PLANNERS
from supcov.planners import PlanContext, nearest, project_to_disk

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
