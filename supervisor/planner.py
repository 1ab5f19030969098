"""Deployment target choice (SPEC §5).

``nearest`` is the faithful default: the nearest uncovered cell (φ > 0), excluding
cells within 2R of other agents' targets and of agents that are covering, projected
onto the disk B(p_s, r_p) when it lies outside.  If the exclusions leave nothing,
they are dropped (first the covering agents, then the targets) rather than leaving
an agent stuck with uncovered ground left.  Candidates are the uncovered cells the
sensor can reach from that disk, i.e. within r_p + R/2 of the supervisor's current
position (the feasibility radius of SPEC §5): for a fixed supervisor that is every
cell; a moving supervisor brings the rest within reach later.

``frontier`` is this project's planner, documented in docs/choices.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from supcov.field import CoverageParams, sensing_mass, w_of_a
from supcov.grid import Grid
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
    v_ref: float = 0.8       # deployment peak speed, m/s
    t_min: float = 2.0       # shortest deployment, s
    overhead: float = 2.0    # fixed cost of one deployment (two γ ramps), s
    eps_stuck: float = 0.01  # ℓ̂ below which an agent counts as stuck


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


def standpoint_potential(ctx: PlanContext) -> np.ndarray:
    """ℓ̂ an agent would have standing at each cell centre: (W φ) ⋆ S̃, normalised (SPEC §4). O(grid log grid)."""
    w = w_of_a(ctx.a, ctx.cp) * ctx.phi
    ell = _correlate(w, _sensing_kernel(ctx.grid, ctx.R)) * ctx.grid.cell_area  # M = 1 profile
    return ell / (sensing_mass(1.0, ctx.R) * ctx.cp.w_uncovered)


def frontier(ctx: PlanContext) -> np.ndarray | None:
    """The standpoint that buys the most useful sensing per second of deployment.

    Value of a standpoint c: (δ ⋆ S̃)(c), the remaining deficit δ = max(0, A* − A)·φ
    (seconds of full sensing still needed) weighted by the sensor profile around c.
    Cost: the deployment's dead time, two γ ramps plus the minimum-jerk travel.
    Candidates are cell centres in B(p_s, r_p) with the exclusions of ``nearest``.
    W (hence ℓ̂ and ``nearest``'s arrival point) all but vanishes on nearly covered
    ground, which is most of the tail; δ does not.
    """
    grid = ctx.grid
    deficit = np.maximum(0.0, ctx.cp.a_star - ctx.a) * ctx.phi
    if not deficit.any():
        return None
    value = _correlate(deficit, _sensing_kernel(grid, ctx.R)).ravel()
    xx, yy = np.meshgrid(grid.xc, grid.yc)
    pts = np.stack([xx.ravel(), yy.ravel()], axis=1)
    d = pts - ctx.ps
    useful = (np.einsum("ij,ij->i", d, d) <= ctx.r_p ** 2) & (value > 1e-9 * value.max())
    if not useful.any():
        return nearest(ctx)
    far_claims = _far_from(pts, ctx.claimed, 2 * ctx.R)
    far_all = far_claims & _far_from(pts, ctx.covering, 2 * ctx.R)
    for keep in (useful & far_all, useful & far_claims, useful):
        if keep.any():
            cand, v = pts[keep], value[keep]
            travel = np.maximum(ctx.t_min, MINJERK_PEAK * np.linalg.norm(cand - ctx.p, axis=1) / ctx.v_ref)
            return cand[int(np.argmax(v / (travel + ctx.overhead)))].copy()
    return None


PLANNERS = {"nearest": nearest, "frontier": frontier}
