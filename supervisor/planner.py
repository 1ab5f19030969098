"""Deployment target choice (SPEC §5).

``nearest`` is the faithful default: the nearest uncovered cell (φ > 0), excluding
cells within 2R of other agents' targets and of agents that are covering, projected
onto the disk B(p_s, r_p) when it lies outside.  If the exclusions leave nothing,
they are dropped (first the covering agents, then the targets) rather than leaving
an agent stuck with uncovered ground left.

``frontier`` is this project's planner, documented in docs/choices.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from supcov.field import CoverageParams, error_density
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
    v_ref: float = 0.8       # deployment peak speed, m/s
    overhead: float = 2.0    # fixed cost of one deployment (two γ ramps), s


def project_to_disk(c: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    d = c - centre
    n = float(np.hypot(d[0], d[1]))
    return c.copy() if n <= radius else centre + d * (radius / n)


def _uncovered_points(ctx: PlanContext) -> np.ndarray:
    ii, jj = np.nonzero((ctx.phi > 0) & (ctx.a < ctx.cp.a_star))
    return np.stack([ctx.grid.xc[jj], ctx.grid.yc[ii]], axis=1)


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


def _sensing_kernel(grid: Grid, R: float) -> np.ndarray:
    n = int(np.ceil(R / grid.h))
    off = (np.arange(-n, n + 1) * grid.h)
    d2 = off[None, :] ** 2 + off[:, None] ** 2
    return np.maximum(0.0, R * R - d2) ** 2 / R ** 4


def _correlate(field: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Same-size 2-D correlation by FFT (kernel symmetric, so equal to convolution)."""
    ny, nx = field.shape
    ky, kx = kernel.shape
    sy, sx = ny + ky - 1, nx + kx - 1
    f = np.fft.rfft2(field, s=(sy, sx))
    g = np.fft.rfft2(kernel, s=(sy, sx))
    full = np.fft.irfft2(f * g, s=(sy, sx))
    oy, ox = ky // 2, kx // 2
    return full[oy:oy + ny, ox:ox + nx]


def frontier(ctx: PlanContext) -> np.ndarray | None:
    """Best standpoint by remaining error within sensor reach per second of travel.

    Scores every cell centre inside B(p_s, r_p) by the φ-weighted error the sensor
    disk would see there (a correlation of the error density with the sensor
    profile), divided by the deployment time to reach it, with the same exclusions
    as ``nearest``.  Uncovered cells beyond r_p still count through the disk.
    """
    grid = ctx.grid
    uncovered = (ctx.phi > 0) & (ctx.a < ctx.cp.a_star)
    if not uncovered.any():
        return None
    err = error_density(ctx.a, ctx.cp) * ctx.phi * uncovered
    value = _correlate(err, _sensing_kernel(grid, ctx.R))
    xx, yy = np.meshgrid(grid.xc, grid.yc)
    pts = np.stack([xx.ravel(), yy.ravel()], axis=1)
    val = value.ravel()
    inside = np.einsum("ij,ij->i", pts - ctx.ps, pts - ctx.ps) <= ctx.r_p ** 2
    useful = inside & (val > 1e-12 * max(val.max(), 1e-300))
    if not useful.any():
        return nearest(ctx)
    far_claims = _far_from(pts, ctx.claimed, 2 * ctx.R)
    far_all = far_claims & _far_from(pts, ctx.covering, 2 * ctx.R)
    for keep in (useful & far_all, useful & far_claims, useful):
        if keep.any():
            cand, v = pts[keep], val[keep]
            travel = 1.875 * np.linalg.norm(cand - ctx.p, axis=1) / ctx.v_ref
            score = v / (travel + ctx.overhead)
            return cand[int(np.argmax(score))].copy()
    return None


PLANNERS = {"nearest": nearest, "frontier": frontier}
