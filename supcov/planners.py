"""Deployment planners (method §5): the one registry of their names, help texts and code.

Scenario validation, the CLI's ``--planner`` choices and help, ``supcov bench coverage`` and the
supervisor all read :data:`REGISTRY`; adding a planner means adding its function and one
:class:`Planner` entry here (and its docs: a test checks README and docs/choices.md name it).

``nearest`` is the faithful default: the nearest uncovered cell (φ > 0), excluding
cells within 2R of other agents' targets and of agents that are covering, projected
onto the disk B(p_s, r_p) when it lies outside.  If the exclusions leave nothing,
they are dropped (first the covering agents, then the targets) rather than leaving
an agent stuck with uncovered ground left.  Candidates are the uncovered cells the
sensor can reach from that disk, i.e. within r_p + R/2 of the supervisor's current
position (the feasibility radius of method §5): for a fixed supervisor that is every
cell; a moving supervisor brings the rest within reach later.

``dwell`` is this project's planner (docs/choices.md): the same target, but an agent
is deployed only once no uncovered cell is left within R/2 of it.  W, and with it ℓ̂,
all but vanishes on nearly covered ground (Q = 0.75 C* already gives ℓ̂ ≈ 0.01 with
60 % of A* still missing), so condition 1 alone redeploys agents from ground they are
finishing, to the nearest uncovered cell, which is just as nearly covered.

``partition`` (ours, docs/choices.md) dwells like ``dwell`` and splits the uncovered ground among
the agents: an agent is sent only to cells no other agent is nearer to, while any are left.

``swift`` (ours, docs/choices.md) takes ``partition``'s targets and dwell rule and times the
deployment's minimum-jerk reference for a peak speed of the robot's v_max instead of the
scenario's ``policy.v_ref`` (:attr:`Planner.peak`); the reference stays minimum-jerk, so the
scheme is still the paper's.

``richest`` (ours, docs/choices.md) has swift's dwell rule and references but scores targets by the
sensing still owed within 2R of them per second of deployment instead of by nearness, and lands on the
edge of that uncovered ground. It is slower than ``swift`` on the shipped scenarios (docs/choices.md
says by how much and why); it stays a named option for that comparison.

``ends`` (ours, docs/choices.md) has swift's dwell rule, references and cascade, but of the cells about
as near it takes the one with the least uncovered ground around it: loose ends (specks, slivers) before
the body of a region, so what the coverage law leaves behind is collected while the agent is beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from supcov.field import CoverageParams
from supcov.grid import Grid, Window
from supcov.reference import MINJERK_PEAK


@dataclass
class PlanContext:
    grid: Grid
    a: np.ndarray            # accumulated sensing A, (ny, nx)
    phi: np.ndarray          # importance φ, (ny, nx)
    cp: CoverageParams
    R: float                 # sensing radius, m
    r_p: float               # proximity radius, m
    ps: np.ndarray           # supervisor position, m
    p: np.ndarray            # position of the agent being deployed, m
    claimed: np.ndarray      # (n, 2) targets of other agents (own team and peers), m
    covering: np.ndarray     # (m, 2) other agents that are covering, m
    # What a deployment costs, for planners that weigh ground against travel (``richest``): the
    # reference's peak speed (m/s), its shortest duration (s) and the two γ ramps around it (s).
    v_peak: float = 1.0
    t_min: float = 0.0
    t_ramps: float = 0.0


def project_to_disk(c: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    d = c - centre
    n = float(np.hypot(d[0], d[1]))
    return c.copy() if n <= radius else centre + d * (radius / n)


def _within(grid: Grid, centres: np.ndarray, radius: float, shape: tuple[int, int]) -> np.ndarray:
    """Cells whose centres lie within ``radius`` (m) of any of ``centres``, stamped disk by disk."""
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


def _candidates(ctx: PlanContext) -> np.ndarray:
    """Uncovered cells (φ > 0, A < A*) within r_p + R/2 of the supervisor: the ones a target may serve."""
    candidates = (ctx.phi > 0) & (ctx.a < ctx.cp.a_star)
    candidates &= _within(ctx.grid, ctx.ps[None, :], ctx.r_p + ctx.R / 2, candidates.shape)
    return candidates


def _exclusions(ctx: PlanContext, candidates: np.ndarray) -> list[np.ndarray]:
    """nearest's cascade: away from claims and covering agents by 2R, then from claims, then anything."""
    near_claims = _within(ctx.grid, ctx.claimed, 2 * ctx.R, candidates.shape)
    near_covering = _within(ctx.grid, ctx.covering, 2 * ctx.R, candidates.shape)
    return [candidates & ~near_claims & ~near_covering, candidates & ~near_claims, candidates]


def _nearest_of(ctx: PlanContext, levels: list[np.ndarray]) -> np.ndarray | None:
    """The cell nearest the agent in the first non-empty mask of ``levels``, projected onto B(p_s, r_p)."""
    grid = ctx.grid
    for keep in levels:
        ii, jj = np.nonzero(keep)
        if len(ii):
            d2 = (grid.xc[jj] - ctx.p[0]) ** 2 + (grid.yc[ii] - ctx.p[1]) ** 2
            n = int(np.argmin(d2))
            return project_to_disk(np.array([grid.xc[jj[n]], grid.yc[ii[n]]]), ctx.ps, ctx.r_p)
    return None


def _stamp(grid: Grid, mask: np.ndarray, at: Window, centres: np.ndarray, radius: float) -> None:
    """``_within`` restricted to the block ``at``: OR into ``mask`` (the block's cells) the disks around ``centres``.

    Each cell gets exactly the value ``_within`` gives it (the same disk windows, the same arithmetic
    per cell), so a block of the whole-grid mask and this one are equal bit for bit.
    """
    r2 = radius * radius
    for x, y in np.asarray(centres, dtype=float).reshape(-1, 2):
        win = grid.disk_window(x, y, radius).intersect(at)
        if win.empty:
            continue
        dx = grid.xc[win.cols] - x
        dy = grid.yc[win.rows] - y
        mask[win.i0 - at.i0:win.i1 - at.i0, win.j0 - at.j0:win.j1 - at.j0] |= \
            (dy * dy)[:, None] + (dx * dx)[None, :] <= r2


# First half-width (units of R) of the block around the agent in which ``_local_nearest`` looks; doubled
# until the nearest cell found is certainly the nearest of the whole grid.
FIRST_REACH = 4.0


def _local_nearest(ctx: PlanContext, shared: bool) -> np.ndarray | None:
    """``nearest`` (``shared``: ``partition``) computed on a block around the agent instead of the whole grid.

    Only the cells of the feasibility disk's window can be candidates, and the first level of the cascade
    (2R from claims and covering agents, of the agent's own share if ``shared``) usually has a cell near
    the agent: this looks for it (``nearest``; ``partition`` starts at the whole window, see below) in a
    square block of half-width s around the agent, doubling s. The
    nearest cell of the block at most s − h (m) from the agent is the nearest of the whole grid, since
    every cell that near lies in the block; ties resolve as on the whole grid (row-major), because the
    block is a rectangle of it and every tied cell is in it. Once the block is the whole feasibility
    window, the whole cascade runs on it: what lies outside is no candidate. Each cell's masks and
    distances are computed with the same per-cell arithmetic as the whole-grid path, so the target is
    the same to the bit (tests/supervisor/test_planner_local.py compares the two).
    """
    grid, R = ctx.grid, ctx.R
    reach = grid.disk_window(float(ctx.ps[0]), float(ctx.ps[1]), ctx.r_p + R / 2)
    if reach.empty:
        return None
    px, py = float(ctx.p[0]), float(ctx.p[1])
    others = np.vstack([ctx.claimed, ctx.covering]) if shared else None
    # Beyond this half-width the block around the agent holds the whole grid (and a non-finite position
    # has no block): go straight to the whole feasibility window, as the whole-grid path would.
    whole = abs(px) + abs(py) + 2 * (abs(grid.x0) + abs(grid.x1) + abs(grid.y0) + abs(grid.y1))
    if not math.isfinite(whole):
        whole = -1.0
    # partition's first level (its own share) often lies far from an agent among others (its Voronoi cell
    # reaches outwards), so growing blocks cost more than the whole window at once (measured in
    # docs/performance.md, round six): it computes the whole feasibility window in one step.
    s = math.inf if shared else FIRST_REACH * R
    while True:
        block = grid.disk_window(px, py, s).intersect(reach) if s <= whole else reach
        final = block == reach
        if not block.empty:
            idx = block.index
            cand = (ctx.phi[idx] > 0) & (ctx.a[idx] < ctx.cp.a_star)
            feasible = np.zeros(block.shape, dtype=bool)
            _stamp(grid, feasible, block, ctx.ps, ctx.r_p + R / 2)
            cand &= feasible
            near_claims = np.zeros(block.shape, dtype=bool)
            _stamp(grid, near_claims, block, ctx.claimed, 2 * R)
            near_covering = np.zeros(block.shape, dtype=bool)
            _stamp(grid, near_covering, block, ctx.covering, 2 * R)
            unclaimed = cand & ~near_claims
            away = unclaimed & ~near_covering
            if shared:
                ii, jj = np.nonzero(cand)
                xs, ys = grid.xc[jj + block.j0], grid.yc[ii + block.i0]
                d_mine = (xs - px) ** 2 + (ys - py) ** 2
                closer = np.zeros(len(ii), dtype=bool)
                for ox, oy in others:
                    closer |= (xs - ox) ** 2 + (ys - oy) ** 2 < d_mine
                mine = np.zeros_like(cand)
                mine[ii[~closer], jj[~closer]] = True
                levels = [away & mine, unclaimed & mine, away, unclaimed, cand & mine, cand]
            else:
                levels = [away, unclaimed, cand]
            for keep in levels if final else levels[:1]:
                ii, jj = np.nonzero(keep)
                if not len(ii):
                    continue
                xs, ys = grid.xc[jj + block.j0], grid.yc[ii + block.i0]
                d2 = (xs - px) ** 2 + (ys - py) ** 2
                n = int(np.argmin(d2))
                if final or d2[n] <= (s - grid.h) ** 2:
                    return project_to_disk(np.array([xs[n], ys[n]]), ctx.ps, ctx.r_p)
                break
        if final:
            return None
        s *= 2


def nearest(ctx: PlanContext) -> np.ndarray | None:
    return _local_nearest(ctx, shared=False)


def own_share(ctx: PlanContext, cells: np.ndarray) -> np.ndarray:
    """The cells of ``cells`` (bool, (ny, nx)) no other agent is nearer to than the deploying one.

    "Other agents" are the covering agents' positions and the claimed targets of deploying ones
    (own team and, through claims, other teams): where each of them is, or is about to be. Ties
    count as the deploying agent's. O(cells × agents).
    """
    grid = ctx.grid
    ii, jj = np.nonzero(cells)
    xs, ys = grid.xc[jj], grid.yc[ii]
    mine = (xs - ctx.p[0]) ** 2 + (ys - ctx.p[1]) ** 2
    closer = np.zeros(len(ii), dtype=bool)
    for ox, oy in np.vstack([ctx.claimed, ctx.covering]):
        closer |= (xs - ox) ** 2 + (ys - oy) ** 2 < mine
    out = np.zeros_like(cells)
    out[ii[~closer], jj[~closer]] = True
    return out


def partition(ctx: PlanContext) -> np.ndarray | None:
    """Planner ``partition``: the nearest uncovered cell of the agent's own share of the uncovered ground.

    The uncovered ground is split as a Voronoi partition among the agents (covering agents where
    they are, deploying ones at their targets). The agent takes the nearest cell of its own share
    that is 2R from claims (and, if it can, from covering agents too: ground of its share near a
    covering agent is still nearer to it than to that agent); only when its share has none, the
    nearest such cell of anyone's; and only when no cell is 2R from every claim, the nearest cell
    of its share, then of anyone's. So a cell another agent is nearer to is left to that one while
    the agent has ground of its own, and a claimed disc is overlapped only when nothing else is left.
    """
    return _local_nearest(ctx, shared=True)


def disk_sums(grid: Grid, values: np.ndarray, radius: float) -> np.ndarray:
    """For every cell, the sum of ``values`` over the cells whose centres lie within ``radius`` (m) of its centre.

    A linear convolution with the disc's cell mask, done by FFT on a zero-padded grid (no wrap-around),
    so it costs O(cells · log cells) whatever the radius. Round-off is ~1e-12 of the total.
    """
    k = int(np.floor(radius / grid.h))
    off = np.arange(-k, k + 1) * grid.h
    disc = (off[:, None] ** 2 + off[None, :] ** 2 <= radius * radius + 1e-12).astype(float)
    ny, nx = values.shape
    shape = (ny + 2 * k, nx + 2 * k)
    full = np.fft.irfft2(np.fft.rfft2(values, shape) * np.fft.rfft2(disc, shape), shape)
    return full[k:k + ny, k:k + nx]


# Planner ``richest``: the radius (in units of R) of the ground a target is worth, and the radius
# (units of R) within which a candidate must have covered ground to count as the uncovered region's edge.
REACH = 2.0
FRONTIER = 0.5


def richest(ctx: PlanContext) -> np.ndarray | None:
    """Planner ``richest``: the edge of the most uncovered ground within reach per second of deployment.

    Each candidate cell (as for ``nearest``: uncovered, within r_p + R/2 of the supervisor) proposes
    its projection onto B(p_s, r_p) as a target. Its worth is the sensing still owed, φ·(A* − A)·h²
    summed (m²·s) within ``REACH``·R of that target, leaving out ground within R of other agents'
    targets and of covering agents (theirs to sense); its cost is the deployment's duration in s: the
    two γ ramps plus the minimum-jerk reference's max(t_min, 1.875 d / v_peak). The highest worth/cost
    wins (ties: the nearer, then row-major). Candidates go in nearest's cascade (2R from claims and
    covering agents, then from claims, then any; so a claimed disc is overlapped only when nothing else
    is left), and within each level first those on the edge of the uncovered ground (a covered cell
    within ``FRONTIER``·R): in the middle of a uniformly uncovered region the coverage law's gradient
    balances to zero, on its edge it points into the region.
    """
    candidates = _candidates(ctx)
    if not candidates.any():
        return None
    grid = ctx.grid
    owed = np.where(candidates, ctx.phi * (ctx.cp.a_star - ctx.a), 0.0) * grid.cell_area
    taken = _within(grid, np.vstack([ctx.claimed, ctx.covering]), ctx.R, owed.shape)
    worth = disk_sums(grid, np.where(taken, 0.0, owed), REACH * ctx.R)
    levels = _exclusions(ctx, candidates)
    if FRONTIER > 0:
        done = (ctx.phi > 0) & (ctx.a >= ctx.cp.a_star)
        edge = disk_sums(grid, done.astype(float), FRONTIER * ctx.R) > 0.5
        levels = [lv & edge for lv in levels[:-1]] + levels
    for keep in levels:
        ii, jj = np.nonzero(keep)
        if not len(ii):
            continue
        pts = np.stack([grid.xc[jj], grid.yc[ii]], axis=1)
        d = pts - ctx.ps
        n = np.hypot(d[:, 0], d[:, 1])
        scale = np.where(n > ctx.r_p, ctx.r_p / np.maximum(n, 1e-300), 1.0)
        targets = ctx.ps + d * scale[:, None]           # projected onto B(p_s, r_p)
        ti = np.clip(((targets[:, 1] - grid.y0) / grid.h).astype(int), 0, grid.ny - 1)
        tj = np.clip(((targets[:, 0] - grid.x0) / grid.h).astype(int), 0, grid.nx - 1)
        dist = np.hypot(targets[:, 0] - ctx.p[0], targets[:, 1] - ctx.p[1])
        cost = ctx.t_ramps + np.maximum(ctx.t_min, MINJERK_PEAK * dist / ctx.v_peak)
        score = worth[ti, tj] / np.maximum(cost, 1e-9)
        # Ties (equal worth and cost, e.g. a uniformly uncovered field) go to the nearest, then row-major.
        best = int(np.lexsort((dist, -score))[0])
        return targets[best]
    return None



# Planner ``ends``: metres of extra trip one uncovered neighbourhood (the whole disc of radius
# ``THIN_RADIUS``·R around a cell uncovered) is worth avoiding.
THIN_WEIGHT = 2.0
THIN_RADIUS = 1.0


def uncovered_share(ctx: PlanContext, radius: float) -> np.ndarray:
    """Per cell, the fraction (0–1) of the cells with φ > 0 within ``radius`` (m) of it that are uncovered (A < A*)."""
    ground = ctx.phi > 0
    uncovered = (ground & (ctx.a < ctx.cp.a_star)).astype(float)
    return disk_sums(ctx.grid, uncovered, radius) / np.maximum(disk_sums(ctx.grid, ground.astype(float), radius), 1.0)


def ends(ctx: PlanContext) -> np.ndarray | None:
    """Planner ``ends``: the uncovered cell nearest in d + THIN_WEIGHT·R·(uncovered share within THIN_RADIUS·R).

    ``partition``'s candidates, exclusions and share cascade (so a claimed disc is overlapped only when
    nothing else is left), but within each level the cell minimising the trip d (m) plus a penalty for
    landing in the middle of uncovered ground: the share of the ground within R of the cell that is
    still uncovered, times THIN_WEIGHT·R m. So among cells about as near, the agent takes a speck, a
    sliver before the body of a region (up to THIN_WEIGHT·R m farther for a wholly uncovered
    neighbourhood against none): what the coverage law leaves behind is collected while the agent is
    beside it, instead of by a later trip across the field. Ties: row-major. Projected onto B(p_s, r_p).
    """
    candidates = _candidates(ctx)
    if not candidates.any():
        return None
    grid = ctx.grid
    share = uncovered_share(ctx, THIN_RADIUS * ctx.R)
    mine = own_share(ctx, candidates)
    away, unclaimed, anything = _exclusions(ctx, candidates)
    for keep in (away & mine, unclaimed & mine, away, unclaimed, anything & mine, anything):
        ii, jj = np.nonzero(keep)
        if len(ii):
            d = np.hypot(grid.xc[jj] - ctx.p[0], grid.yc[ii] - ctx.p[1])
            n = int(np.argmin(d + THIN_WEIGHT * ctx.R * share[ii, jj]))
            return project_to_disk(np.array([grid.xc[jj[n]], grid.yc[ii[n]]]), ctx.ps, ctx.r_p)
    return None


@dataclass(frozen=True)
class Planner:
    """Where to deploy a stuck agent, and how long to let it dwell before that."""

    name: str
    help: str                                        # one line for --help and error messages
    choose: Callable[[PlanContext], np.ndarray | None]
    # An agent is not deployed while an uncovered cell (φ > 0) lies within dwell·R of it,
    # even with ℓ̂ < ε_stuck; 0 applies condition 1 of method §5 alone.
    dwell: float
    # Peak speed of the deployment's minimum-jerk reference as a fraction of the robot's v_max;
    # 0 uses the scenario's policy.v_ref (the paper's reference, unchanged).
    peak: float = 0.0


REGISTRY: dict[str, Planner] = {p.name: p for p in (
    Planner("nearest", "the faithful target rule: the nearest uncovered cell", nearest, 0.0),
    Planner("dwell", "nearest's targets, no redeployment while uncovered ground lies within R/2", nearest, 0.5),
    Planner("partition", "the nearest uncovered cell no other agent is nearer to, dwelling like dwell",
            partition, 0.5),
    Planner("swift", "partition's targets, deployments whose reference peaks at v_max", partition, 0.5, peak=1.0),
    Planner("richest", "the edge of the most uncovered ground within 2R per second of travel, swift's references",
            richest, 0.5, peak=1.0),
    Planner("ends", "swift, but of cells about as near the one with the least uncovered ground around it "
            "(specks and slivers first)", ends, 0.5, peak=1.0),
)}
NAMES: tuple[str, ...] = tuple(REGISTRY)


def describe() -> str:
    """``name (help); name (help)`` for --help texts."""
    return "; ".join(f"{p.name}: {p.help}" for p in REGISTRY.values())
