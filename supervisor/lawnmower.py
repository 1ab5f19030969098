"""Boustrophedon lanes for the lawnmower baseline, sized from the sensor profile.

A straight pass at speed v leaves, at lateral offset y, the accumulated sensing
A₁(y) = (16 M / (15 R⁴ v)) · max(0, R² − y²)^{5/2}.  Lanes w apart add up; the
lane spacing w and speed v are chosen to maximise the swept area rate w·v subject
to min_y Σ_n A₁(y − n w) ≥ margin · A* and v ≤ v_max, so one pass covers.
"""

from __future__ import annotations

import numpy as np

from supcov.grid import Grid


def pass_profile(y: np.ndarray, m: float, r: float, v: float) -> np.ndarray:
    """A left at lateral offset ``y`` (m) by one straight pass at speed ``v`` (m/s)."""
    return 16.0 * m / (15.0 * r ** 4 * v) * np.maximum(0.0, r * r - y * y) ** 2.5


def lane_design(m: float, r: float, a_star: float, v_max: float, margin: float = 1.1) -> tuple[float, float]:
    """(spacing w in m, speed v in m/s) maximising w·v with every point receiving ≥ margin·A*."""
    best = (0.0, 0.0, 0.0)
    for w in np.linspace(0.05 * r, 2.0 * r, 400):
        y = np.linspace(0.0, w, 64)
        n = np.arange(-int(np.ceil(r / w)) - 1, int(np.ceil(r / w)) + 2)
        total_at_unit_speed = pass_profile(y[:, None] - n[None, :] * w, m, r, 1.0).sum(axis=1).min()
        v = min(v_max, total_at_unit_speed / (margin * a_star))
        if w * v > best[0]:
            best = (w * v, w, v)
    return best[1], best[2]


def plan_lanes(grid: Grid, phi: np.ndarray, spacing: float, along_x: bool) -> list[np.ndarray]:
    """Lanes (each a (2, 2) start/end array, m) covering every cell with φ > 0, in sweep order."""
    ii, jj = np.nonzero(phi > 0)
    xs, ys = grid.xc[jj], grid.yc[ii]
    across, along = (ys, xs) if along_x else (xs, ys)
    lo, hi = across.min() - grid.h / 2, across.max() + grid.h / 2
    n = max(1, int(np.ceil((hi - lo) / spacing)))
    centres = lo + (np.arange(n) + 0.5) * (hi - lo) / n
    lanes = []
    half = (hi - lo) / n / 2 + grid.h / 2
    for c in centres:
        sel = np.abs(across - c) <= half
        if not sel.any():
            continue
        a0, a1 = along[sel].min(), along[sel].max()
        pts = [(a0, c), (a1, c)] if along_x else [(c, a0), (c, a1)]
        lanes.append(np.array(pts, dtype=float))
    return lanes


def assign_lanes(lanes: list[np.ndarray], starts: np.ndarray, interleave: bool) -> list[list[np.ndarray]]:
    """Split lanes among agents: contiguous blocks of similar total length, or every N-th lane.

    Blocks go to agents in order of their position across the lanes; each agent's
    lanes alternate direction, beginning at the end nearest to it.
    """
    n_agents = len(starts)
    if interleave:
        groups = [lanes[i::n_agents] for i in range(n_agents)]
    else:
        lengths = np.array([np.linalg.norm(l[1] - l[0]) + 1e-9 for l in lanes])
        bounds = np.searchsorted(np.cumsum(lengths), np.linspace(0, lengths.sum(), n_agents + 1)[1:-1])
        groups = [list(g) for g in np.split(np.array(lanes, dtype=object), bounds)]
        groups = [[np.asarray(x, dtype=float) for x in g] for g in groups]
    # Match agents to groups by their position across the lanes.
    def across(pt: np.ndarray, lane: np.ndarray) -> float:
        d = lane[1] - lane[0]
        normal = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-12)
        return float(pt @ normal)
    ref_lane = lanes[0]
    agent_order = np.argsort([across(s, ref_lane) for s in starts])
    group_order = np.argsort([across(g[0].mean(axis=0), ref_lane) if g else 0.0 for g in groups])
    out: list[list[np.ndarray]] = [[] for _ in range(n_agents)]
    for a, g in zip(agent_order, group_order):
        out[a] = groups[g]
    return out


def route(start: np.ndarray, lanes: list[np.ndarray]) -> np.ndarray:
    """Waypoints from ``start`` through ``lanes`` in boustrophedon order, (K, 2) m."""
    pts = [np.asarray(start, dtype=float)]
    for lane in lanes:
        a, b = lane
        if np.linalg.norm(a - pts[-1]) > np.linalg.norm(b - pts[-1]):
            a, b = b, a
        pts.extend([a, b])
    return np.array(pts)
