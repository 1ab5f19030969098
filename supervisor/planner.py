"""Deployment target choice (SPEC §5).

``nearest`` is the faithful default: the nearest uncovered cell (φ > 0), excluding
cells within 2R of other agents' targets and of agents that are covering, projected
onto the disk B(p_s, r_p) when it lies outside.  If the exclusions leave nothing,
they are dropped (first the covering agents, then the targets) rather than leaving
an agent stuck with uncovered ground left.  Candidates are the uncovered cells the
sensor can reach from that disk, i.e. within r_p + R/2 of the supervisor's current
position (the feasibility radius of SPEC §5): for a fixed supervisor that is every
cell; a moving supervisor brings the rest within reach later.

``dwell`` is this project's planner (docs/choices.md): the same target, but an agent
is deployed only once no uncovered cell is left within R/2 of it.  W, and with it ℓ̂,
all but vanishes on nearly covered ground (Q = 0.75 C* already gives ℓ̂ ≈ 0.01 with
60 % of A* still missing), so condition 1 alone redeploys agents from ground they are
finishing, to the nearest uncovered cell, which is just as nearly covered.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from supcov.field import CoverageParams
from supcov.grid import Grid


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


def project_to_disk(c: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    d = c - centre
    n = float(np.hypot(d[0], d[1]))
    return c.copy() if n <= radius else centre + d * (radius / n)


def _uncovered_points(ctx: PlanContext) -> np.ndarray:
    """Centres (n, 2) of uncovered cells within reach r_p + R/2 of the supervisor, m."""
    ii, jj = np.nonzero((ctx.phi > 0) & (ctx.a < ctx.cp.a_star))
    pts = np.stack([ctx.grid.xc[jj], ctx.grid.yc[ii]], axis=1)
    reach = ctx.r_p + ctx.R / 2
    d = pts - ctx.ps
    return pts[np.einsum("ij,ij->i", d, d) <= reach * reach]


def _far_from(pts: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    keep = np.ones(len(pts), dtype=bool)
    r2 = radius * radius
    for c in centres:
        d = pts - c
        keep &= np.einsum("ij,ij->i", d, d) > r2
    return keep


def nearest(ctx: PlanContext) -> np.ndarray | None:
    pts = _uncovered_points(ctx)
    if len(pts) == 0:
        return None
    far_claims = _far_from(pts, ctx.claimed, 2 * ctx.R)
    far_all = far_claims & _far_from(pts, ctx.covering, 2 * ctx.R)
    for keep in (far_all, far_claims, np.ones(len(pts), dtype=bool)):
        if keep.any():
            cand = pts[keep]
            d = cand - ctx.p
            best = cand[int(np.argmin(np.einsum("ij,ij->i", d, d)))]
            return project_to_disk(best, ctx.ps, ctx.r_p)
    return None


@dataclass(frozen=True)
class Planner:
    """Where to deploy a stuck agent, and how long to let it dwell before that."""

    name: str
    choose: Callable[[PlanContext], np.ndarray | None]
    # An agent is not deployed while an uncovered cell (φ > 0) lies within dwell·R of it,
    # even with ℓ̂ < ε_stuck; 0 applies SPEC condition 1 alone.
    dwell: float


PLANNERS = {
    "nearest": Planner("nearest", nearest, 0.0),
    "dwell": Planner("dwell", nearest, 0.5),
}
