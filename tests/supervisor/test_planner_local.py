"""``nearest`` and ``partition`` on a block around the agent equal their whole-grid form bit for bit.

The reference below is the whole-grid code the planners ran before they searched a block around the
agent (kept here verbatim in substance, independent of supcov.planners' helpers), so a change of the
block search that moves any target by one bit, or picks the other of two tied cells, fails here.
"""

from __future__ import annotations

import numpy as np
import pytest

from supcov import planners
from supcov.field import CoverageParams
from supcov.grid import Grid
from supcov.planners import PlanContext, project_to_disk

CP = CoverageParams()


def _within(grid, centres, radius, shape):
    mask = np.zeros(shape, dtype=bool)
    r2 = radius * radius
    for x, y in np.asarray(centres, dtype=float).reshape(-1, 2):
        win = grid.disk_window(x, y, radius)
        if win.empty:
            continue
        dx = grid.xc[win.cols] - x
        dy = grid.yc[win.rows] - y
        mask[win.index] |= (dy * dy)[:, None] + (dx * dx)[None, :] <= r2
    return mask


def _levels(ctx):
    cand = (ctx.phi > 0) & (ctx.a < ctx.cp.a_star)
    cand &= _within(ctx.grid, ctx.ps[None, :], ctx.r_p + ctx.R / 2, cand.shape)
    near_claims = _within(ctx.grid, ctx.claimed, 2 * ctx.R, cand.shape)
    near_covering = _within(ctx.grid, ctx.covering, 2 * ctx.R, cand.shape)
    return cand, [cand & ~near_claims & ~near_covering, cand & ~near_claims, cand]


def _first_nearest(ctx, levels):
    grid = ctx.grid
    for keep in levels:
        ii, jj = np.nonzero(keep)
        if len(ii):
            d2 = (grid.xc[jj] - ctx.p[0]) ** 2 + (grid.yc[ii] - ctx.p[1]) ** 2
            n = int(np.argmin(d2))
            return project_to_disk(np.array([grid.xc[jj[n]], grid.yc[ii[n]]]), ctx.ps, ctx.r_p)
    return None


def whole_grid_nearest(ctx):
    cand, levels = _levels(ctx)
    return _first_nearest(ctx, levels) if cand.any() else None


def whole_grid_partition(ctx):
    cand, (away, unclaimed, anything) = _levels(ctx)
    if not cand.any():
        return None
    grid = ctx.grid
    ii, jj = np.nonzero(cand)
    xs, ys = grid.xc[jj], grid.yc[ii]
    d = (xs - ctx.p[0]) ** 2 + (ys - ctx.p[1]) ** 2
    closer = np.zeros(len(ii), dtype=bool)
    for ox, oy in np.vstack([ctx.claimed, ctx.covering]):
        closer |= (xs - ox) ** 2 + (ys - oy) ** 2 < d
    mine = np.zeros_like(cand)
    mine[ii[~closer], jj[~closer]] = True
    return _first_nearest(ctx, [away & mine, unclaimed & mine, away, unclaimed, anything & mine, anything])


def _point(rng, grid, h):
    """A position: anywhere, on a cell centre or a cell corner (ties between cells), or off the grid."""
    kind = rng.integers(4)
    x = rng.uniform(grid.x0 - 3, grid.x1 + 3)
    y = rng.uniform(grid.y0 - 3, grid.y1 + 3)
    if kind == 1:
        x, y = grid.x0 + (np.floor((x - grid.x0) / h) + 0.5) * h, grid.y0 + (np.floor((y - grid.y0) / h) + 0.5) * h
    elif kind == 2:
        x, y = grid.x0 + np.round((x - grid.x0) / h) * h, grid.y0 + np.round((y - grid.y0) / h) * h
    return np.array([x, y])


def _case(rng):
    h = float(rng.choice([0.25, 0.5]))
    grid = Grid(-7.0, 3.0, -7.0 + h * int(rng.integers(40, 120)), 3.0 + h * int(rng.integers(40, 120)), h)
    R = float(rng.choice([0.5, 1.0, 2.0]))
    c = grid.centres()
    # Covered ground in discs (as the coverage law leaves it), plus specks; φ = 0 in a few discs.
    covered = rng.random(grid.shape) < rng.choice([0.0, 0.01, 0.3])
    for _ in range(int(rng.integers(0, 12))):
        centre = rng.uniform([grid.x0, grid.y0], [grid.x1, grid.y1])
        covered |= ((c - centre) ** 2).sum(-1) <= rng.uniform(0.5, 12.0) ** 2
    if rng.random() < 0.2:
        covered |= rng.random(grid.shape) < 0.995   # nearly covered: the cascade's later levels
    a = np.where(covered, CP.a_star * rng.uniform(1.0, 1.5), CP.a_star * rng.uniform(0.0, 1.0, grid.shape))
    phi = np.ones(grid.shape)
    for _ in range(int(rng.integers(0, 4))):
        centre = rng.uniform([grid.x0, grid.y0], [grid.x1, grid.y1])
        phi[((c - centre) ** 2).sum(-1) <= rng.uniform(1.0, 8.0) ** 2] = 0.0
    ps = _point(rng, grid, h)
    r_p = float(rng.choice([rng.uniform(1.0, 10.0), rng.uniform(10.0, 80.0)]))
    others = [_point(rng, grid, h) for _ in range(int(rng.integers(0, 14)))]
    split = int(rng.integers(0, len(others) + 1))
    return PlanContext(grid=grid, a=a, phi=phi, cp=CP, R=R, r_p=r_p, ps=ps, p=_point(rng, grid, h),
                       claimed=np.array(others[:split]).reshape(-1, 2),
                       covering=np.array(others[split:]).reshape(-1, 2))


def _same(got, want):
    if want is None:
        return got is None
    return got is not None and got.dtype == want.dtype and got.tobytes() == want.tobytes()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("seed", range(4))
def test_block_search_gives_the_whole_grid_targets_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    answered = {"none": 0, "target": 0}
    for _ in range(150):
        ctx = _case(rng)
        for name, local, whole in (("nearest", planners.nearest, whole_grid_nearest),
                                   ("partition", planners.partition, whole_grid_partition)):
            want, got = whole(ctx), local(ctx)
            assert _same(got, want), (name, ctx.p, ctx.ps, ctx.r_p, got, want)
            answered["none" if want is None else "target"] += 1
    # The cases reach both outcomes (a target, and nothing left within reach).
    assert answered["none"] > 0 and answered["target"] > 100


@pytest.mark.timeout(30)
def test_block_search_ties_and_non_finite_positions():
    """Tied cells (an agent on a cell corner in uniform ground) and a NaN position resolve as on the whole grid."""
    grid = Grid(0.0, 0.0, 20.0, 20.0, 0.5)
    a = np.zeros(grid.shape)
    a[:, :20] = 2 * CP.a_star          # the left half covered: the nearest uncovered column is j = 20
    with np.errstate(over="ignore"):
        _ties(grid, a)


def _ties(grid, a):
    for p in ([10.0, 10.0], [3.0, 7.5], [9.75, 0.0], [float("nan"), 5.0], [5.0, float("inf")], [1e300, 1e300]):
        ctx = PlanContext(grid=grid, a=a, phi=np.ones(grid.shape), cp=CP, R=1.0, r_p=30.0,
                          ps=np.array([10.0, 10.0]), p=np.array(p), claimed=np.zeros((0, 2)),
                          covering=np.array([[12.0, 3.0]]))
        for local, whole in ((planners.nearest, whole_grid_nearest), (planners.partition, whole_grid_partition)):
            assert _same(local(ctx), whole(ctx)), p
