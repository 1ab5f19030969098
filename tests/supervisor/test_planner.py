"""Deployment target choice (method §5): planner ``nearest`` and the planner registry (supcov.planners)."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supcov.field import CoverageParams
from supcov.grid import Grid
from supcov import planners
from supcov.planners import REGISTRY as PLANNERS
from supcov.planners import PlanContext, disk_sums, ends, nearest, partition, project_to_disk, richest
from supcov.transition import Mode

CP = CoverageParams()
GRID = Grid(0.0, 0.0, 40.0, 40.0, 0.5)
C = GRID.centres()
R = 4.0
NONE = np.zeros((0, 2))


def ctx(a, phi=None, p=(20.0, 20.0), ps=(20.0, 20.0), r_p=26.5, claimed=NONE, covering=NONE, **cost):
    return PlanContext(grid=GRID, a=a, phi=np.ones(GRID.shape) if phi is None else phi, cp=CP, R=R, r_p=r_p,
                       ps=np.asarray(ps, dtype=float), p=np.asarray(p, dtype=float),
                       claimed=np.asarray(claimed, dtype=float).reshape(-1, 2),
                       covering=np.asarray(covering, dtype=float).reshape(-1, 2), **cost)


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

# Planners whose targets must serve uncovered ground from within r_p and keep off claimed discs while
# other ground is left: partition, swift (partition's targets), richest and ends. The property tests below
# run on each through the registry, so a planner that stops meeting them is caught.
SHARE_PLANNERS = ["partition", "swift", "richest", "ends"]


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


# --- planner `richest` ------------------------------------------------------------------

COST = dict(v_peak=1.0, t_min=2.0, t_ramps=2.0)   # the shipped scenarios' deployment: v_max, t_min, 2 τ_γ


def test_richest_dwells_and_deploys_like_swift():
    assert PLANNERS["richest"].choose is richest
    assert PLANNERS["richest"].dwell == PLANNERS["swift"].dwell and PLANNERS["richest"].peak == 1.0


def test_richest_passes_a_sliver_for_a_large_uncovered_region():
    """A sliver 3 m away against a 5 m-radius region 14 m away: nearest takes the sliver, richest lands inside the region."""
    sliver, region = ((17.0, 20.0), 0.5), ((20.0, 6.0), 5.0)
    a = field_with_uncovered(blobs(sliver, region))
    c = ctx(a, p=(20.0, 20.0), **COST)
    assert np.linalg.norm(nearest(c) - sliver[0]) <= sliver[1]
    t = richest(c)
    # On the region's ground, at its edge (covered ground within FRONTIER·R: the coverage law has a
    # one-sided gradient to follow there, where the middle of a uniform region would balance it).
    assert np.linalg.norm(t - region[0]) <= region[1]
    assert region[1] - planners.FRONTIER * R - GRID.h <= np.linalg.norm(t - region[0])


def test_richest_takes_the_nearer_of_two_equal_regions():
    """Equal worth, so the one that costs less travel."""
    west, east = ((6.0, 20.0), 4.5), ((36.0, 20.0), 4.5)
    a = field_with_uncovered(blobs(west, east))
    t = richest(ctx(a, p=(26.0, 20.0), **COST))
    assert np.linalg.norm(t - east[0]) <= east[1]


def test_richest_leaves_ground_a_covering_agent_will_sense():
    """Two equal regions equally far: the one with a covering agent in it is that agent's to finish."""
    west, east = ((8.0, 20.0), 4.5), ((32.0, 20.0), 4.5)
    a = field_with_uncovered(blobs(west, east))
    # Without the covering agent, ties go to the first cell in row-major order: the west region's.
    assert np.linalg.norm(richest(ctx(a, p=(20.0, 20.0), **COST)) - west[0]) <= west[1]
    t = richest(ctx(a, p=(20.0, 20.0), covering=[[9.0, 20.0]], **COST))
    assert np.linalg.norm(t - east[0]) <= east[1]


def test_disk_sums_match_a_direct_sum():
    rng = np.random.default_rng(3)
    g = Grid(0.0, 0.0, 8.0, 6.0, 0.5)
    v = rng.random(g.shape)
    got = disk_sums(g, v, 1.7)
    cc = g.centres()
    for i, j in [(0, 0), (5, 7), (11, 15), (3, 0)]:
        near = ((cc - cc[i, j]) ** 2).sum(-1) <= 1.7 ** 2
        assert got[i, j] == pytest.approx(v[near].sum(), rel=1e-9)


@settings(max_examples=25, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), density=st.floats(0.002, 0.05), r_p=st.floats(8.0, 30.0),
       holes=st.booleans())
def test_richest_scores_every_candidate_by_owed_sensing_per_second(seed, density, r_p, holes):
    """No candidate target has more owed sensing within REACH·R per second of deployment than the chosen one.

    Candidates: uncovered cells within r_p + R/2 of p_s, projected onto B(p_s, r_p); those with covered
    ground within FRONTIER·R (the edge of the uncovered region) first. Checked cell by cell, without the FFT.
    """
    rng = np.random.default_rng(seed)
    mask = rng.random(GRID.shape) < density
    if holes:   # uncovered blobs in covered ground, plus a wholly uncovered half: interior cells are not on the edge
        mask |= C[:, :, 0] < 12.0
    a = np.where(mask, rng.uniform(0.0, CP.a_star, GRID.shape), 1.01 * CP.a_star)   # partly covered cells too
    ps, p = rng.uniform(10.0, 30.0, 2), rng.uniform(0.0, 40.0, 2)
    target = richest(ctx(a, p=p, ps=ps, r_p=r_p, **COST))
    cand = mask & (((C - ps) ** 2).sum(-1) <= (r_p + R / 2) ** 2)
    if not cand.any():
        assert target is None
        return
    owed = np.where(cand, CP.a_star - a, 0.0) * GRID.cell_area
    reach, edge_r = planners.REACH * R, planners.FRONTIER * R
    covered = C[~mask]

    def score(t):
        i, j = GRID.cell_of(*t)
        centre = np.array([GRID.xc[j], GRID.yc[i]])
        worth = owed[((C - centre) ** 2).sum(-1) <= reach * reach + 1e-12].sum()
        return worth / (COST["t_ramps"] + max(COST["t_min"], 1.875 * np.linalg.norm(t - p) / COST["v_peak"]))

    cells = list(zip(*np.nonzero(cand)))
    edge = [(i, j) for i, j in cells if (((covered - C[i, j]) ** 2).sum(-1) <= edge_r * edge_r + 1e-12).any()]
    best = score(target)
    ti, tj = GRID.cell_of(*target)
    for i, j in edge or cells:
        assert score(project_to_disk(C[i, j], ps, r_p)) <= best * (1 + 1e-9) + 1e-12
    # The target itself is one of those candidates' projections.
    assert any(np.allclose(project_to_disk(C[i, j], ps, r_p), target) for i, j in edge or cells)


# --- planner `ends` ---------------------------------------------------------------------------

def test_ends_dwells_and_deploys_like_swift():
    assert PLANNERS["ends"].choose is ends
    assert PLANNERS["ends"].dwell == PLANNERS["swift"].dwell and PLANNERS["ends"].peak == 1.0


def test_ends_takes_a_speck_before_the_body_of_a_region_about_as_near():
    """A region's edge 5 m away and a speck 3 m farther: swift takes the edge, ends the speck; a speck
    THIN_WEIGHT·R m farther than the edge is not worth it, and the region's edge is taken."""
    region = ((20.0, 11.0), 4.0)            # its edge is 5 m south of the agent
    p = (20.0, 20.0)
    near_speck, far_speck = ((28.0, 20.0), 0.4), ((20.0 + 5.0 + planners.THIN_WEIGHT * R + 1.0, 20.0), 0.4)
    for speck, takes_speck in ((near_speck, True), (far_speck, False)):
        a = field_with_uncovered(blobs(region, speck))
        c = ctx(a, p=p)
        assert np.linalg.norm(partition(c) - region[0]) <= region[1] + GRID.h
        t = ends(c)
        if takes_speck:
            assert np.linalg.norm(t - speck[0]) <= speck[1] + GRID.h
        else:
            assert np.linalg.norm(t - region[0]) <= region[1] + GRID.h
            assert np.linalg.norm(t - np.asarray(p)) <= 5.0 + GRID.h     # and its nearest edge


def test_ends_takes_a_sliver_before_a_nearer_region_edge():
    """A region's edge 5 m south and a 0.5 m-wide sliver 6 m east: swift takes the edge, ends the sliver
    (the coverage law leaves slivers behind; taken now, they need no trip back later)."""
    region = ((20.0, 11.0), 4.0)
    sliver = (np.abs(C[:, :, 0] - 26.25) <= 0.25) & (np.abs(C[:, :, 1] - 20.0) <= 6.0)
    a = field_with_uncovered(blobs(region) | sliver)
    c = ctx(a, p=(20.0, 20.0))
    assert np.linalg.norm(partition(c) - region[0]) <= region[1] + GRID.h
    t = ends(c)
    assert sliver[GRID.cell_of(*t)]
    assert np.linalg.norm(t - (20.0, 20.0)) <= 6.25 + GRID.h      # its nearest cell


SMALL = Grid(0.0, 0.0, 16.0, 12.0, 0.5)
SC_ = SMALL.centres()


@settings(max_examples=25, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), density=st.floats(0.01, 0.3), r_p=st.floats(3.0, 12.0),
       n_claimed=st.integers(0, 3), n_covering=st.integers(0, 3))
def test_ends_minimises_trip_plus_uncovered_share_level_by_level(seed, density, r_p, n_claimed, n_covering):
    """The target is the projection of the cell minimising d + THIN_WEIGHT·R·share over the first non-empty
    level of partition's cascade, share being the uncovered fraction of φ > 0 ground within THIN_RADIUS·R.
    Checked cell by cell with direct counts and distances (no FFT, no planner helpers)."""
    rng = np.random.default_rng(seed)
    phi = np.where(rng.random(SMALL.shape) < 0.15, 0.0, 1.0)
    mask = rng.random(SMALL.shape) < density
    a = np.where(mask, rng.uniform(0.0, CP.a_star, SMALL.shape), 1.01 * CP.a_star)
    ps, p = rng.uniform(2.0, 14.0, 2), rng.uniform(0.0, 16.0, 2)
    claimed, covering = rng.uniform(0, 16, (n_claimed, 2)), rng.uniform(0, 16, (n_covering, 2))
    c = PlanContext(grid=SMALL, a=a, phi=phi, cp=CP, R=R, r_p=r_p, ps=ps, p=p, claimed=claimed, covering=covering)
    target = ends(c)
    uncovered = mask & (phi > 0)
    cand = uncovered & (((SC_ - ps) ** 2).sum(-1) <= (r_p + R / 2) ** 2)
    if not cand.any():
        assert target is None
        return

    def near(points, radius):
        pts = np.asarray(points).reshape(-1, 2)
        if not len(pts):
            return np.zeros(SMALL.shape, dtype=bool)
        return (((SC_[:, :, None, :] - pts) ** 2).sum(-1) <= radius * radius).any(-1)

    mine_d2 = ((SC_ - p) ** 2).sum(-1)
    others = np.vstack([claimed.reshape(-1, 2), covering.reshape(-1, 2)])
    mine = np.ones(SMALL.shape, dtype=bool)
    for o in others:
        mine &= ((SC_ - o) ** 2).sum(-1) >= mine_d2
    away = cand & ~near(claimed, 2 * R) & ~near(covering, 2 * R)
    unclaimed = cand & ~near(claimed, 2 * R)
    levels = [away & mine, unclaimed & mine, away, unclaimed, cand & mine, cand]
    keep = next(lv for lv in levels if lv.any())
    rad2 = (planners.THIN_RADIUS * R) ** 2
    best, best_cost = None, np.inf
    for i, j in zip(*np.nonzero(keep)):                      # row-major: the first minimum wins ties
        disc = ((SC_ - SC_[i, j]) ** 2).sum(-1) <= rad2
        share = (disc & uncovered).sum() / max((disc & (phi > 0)).sum(), 1)
        cost = np.hypot(*(SC_[i, j] - p)) + planners.THIN_WEIGHT * R * share
        if cost < best_cost - 1e-9:
            best, best_cost = SC_[i, j], cost
    expected = project_to_disk(best, ps, r_p)
    # Round-off in the FFT's share (~1e-12) can swap exact ties: then the cost must tie too.
    if not np.allclose(target, expected):
        ti, tj = next((i, j) for i, j in zip(*np.nonzero(keep)) if np.allclose(project_to_disk(SC_[i, j], ps, r_p), target))
        disc = ((SC_ - SC_[ti, tj]) ** 2).sum(-1) <= rad2
        share = (disc & uncovered).sum() / max((disc & (phi > 0)).sum(), 1)
        assert np.hypot(*(SC_[ti, tj] - p)) + planners.THIN_WEIGHT * R * share == pytest.approx(best_cost, abs=1e-9)


@functools.lru_cache(maxsize=None)
def _nearest_on(scenario: str) -> dict:
    """Summary of supervised `nearest` on ``scenario`` seed 0: the continuity baseline, run once per session."""
    from supcov.app.sim import simulate
    from supcov.scenario import resolve_run

    return simulate(resolve_run(scenario, seed=0, planner="nearest"))[1]


@pytest.mark.timeout(900)
@pytest.mark.parametrize("name,strategy", [*((n, "supervised") for n in PLANNERS), ("swift", "supervised-sensing"),
                                           ("ends", "supervised-sensing")])
def test_every_planner_finishes_the_task_safely(name, strategy):
    """Termination: with each registered planner the supervised scheme (and swift and ends with sensing kept on
    while tracking) reaches the goal on a small scenario, collision-free and in range, and p99 |du/dt| stays within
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
