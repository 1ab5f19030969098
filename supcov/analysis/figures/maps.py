"""The coverage map shared by the trajectories figure and the animation: Q, the domain outline and the
supervisors' proximity circles, laid out by hand in inches."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from supcov.analysis.figures import style as S
from supcov.analysis.log import RunArrays
from supcov.field import q_of_a
from supcov.scenario import Scenario, make_grid

class MapLayout(NamedTuple):
    fig: object
    ax: object           # the map, equal aspect
    cax: object          # its colour bar
    horizontal: bool     # colour bar under the map (wide domains) rather than beside it


def map_figure(width: float, view: tuple[float, float, float, float], top: float = 0.35,
               below: float = 0.0) -> MapLayout:
    """A map figure laid out by hand in inches (no layout engine, so animation frames are cheap and
    identical): the axes box has the view's aspect exactly, the colour bar sits beside it, or under
    it when the view is wide (a bar as short as a flat map would be unreadable).  ``top``: title room,
    ``below``: room under everything (for a legend), in inches."""
    vw, vh = view[1] - view[0], view[3] - view[2]
    aspect = vh / vw
    horizontal = aspect < 0.6
    left = 0.75                                  # y ticks and label
    right = 0.6 if horizontal else 1.55          # half a bar label, or bar and its tick labels and label
    bottom = (1.2 if horizontal else 0.5) + below   # x ticks and label (+ bar, its ticks and label)
    ax_w = max(1.5, width - left - right)
    ax_h = ax_w * aspect
    if ax_h > 1.4 * ax_w:   # tall domains: keep the figure from getting too tall
        ax_h = 1.4 * ax_w
        ax_w = ax_h / aspect
    fw, fh = left + ax_w + right, bottom + ax_h + top
    fig = S.figure(fw, fh, layout=None)
    ax = fig.add_axes((left / fw, bottom / fh, ax_w / fw, ax_h / fh))
    if horizontal:
        cax = fig.add_axes((left / fw, (0.5 + below) / fh, ax_w / fw, 0.14 / fh))
    else:
        cax = fig.add_axes(((left + ax_w + 0.12) / fw, bottom / fh, 0.16 / fw, ax_h / fh))
    return MapLayout(fig, ax, cax, horizontal)


def draw_q(m: MapLayout, sc: Scenario, field: np.ndarray, phi: np.ndarray, *, is_a: bool = True):
    """Draw Q (from A when ``is_a``) masked outside the domain, with its colour bar; returns the image."""
    cmap, norm = S.q_style(sc.coverage)
    ax = m.ax
    ax.set_facecolor(S.OUTSIDE_COLOUR)
    q = q_of_a(field, sc.coverage) if is_a else np.asarray(field, dtype=float)
    x0, y0, x1, y1 = sc.domain.bounds
    im = ax.imshow(np.ma.masked_where(phi <= 0, q), origin="lower", extent=(x0, x1, y0, y1), cmap=cmap,
                   norm=norm, interpolation="nearest", zorder=0)
    cb = m.fig.colorbar(im, cax=m.cax, orientation="horizontal" if m.horizontal else "vertical")
    cb.set_label("Q (coverage level)")
    c_star, c_max = sc.coverage.c_star, sc.coverage.c_max
    ticks = [0.0, 0.25 * c_star, 0.5 * c_star, 0.75 * c_star, c_star, c_max]
    cb.set_ticks(ticks)
    cb.set_ticklabels([f"{v:.3g}" for v in ticks[:-2]] + [f"C* = {c_star:g}", f"C** = {c_max:g}"])
    (cb.ax.axvline if m.horizontal else cb.ax.axhline)(c_star, color="k", lw=1.2)
    return im


def draw_c_star_contour(ax, sc: Scenario, q: np.ndarray, phi: np.ndarray) -> bool:
    """Contour Q = C* inside the domain (the edge of the covered set); True if one was drawn."""
    c_star = sc.coverage.c_star
    inside = phi > 0
    if not inside.any():
        return False
    qq = np.where(inside, q, np.nan)
    lo, hi = np.nanmin(qq), np.nanmax(qq)
    if not (lo < c_star < hi):
        return False
    grid = make_grid(sc)
    ax.contour(grid.xc, grid.yc, qq, levels=[c_star], colors="k", linewidths=0.7, zorder=2)
    return True


def outline(ax, sc: Scenario) -> None:
    """Domain boundary and holes (holes hatched: φ = 0 there)."""
    from matplotlib.patches import Polygon, Rectangle

    d = sc.domain
    x0, y0, x1, y1 = d.bounds
    if d.polygon:
        ax.add_patch(Polygon(np.asarray(d.polygon), closed=True, fill=False, ec="k", lw=1.2, zorder=3))
    else:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="k", lw=1.2, zorder=3))
    for hole in d.holes:
        ax.add_patch(Polygon(np.asarray(hole), closed=True, fc="#e6e6e6", ec="k", lw=1.0, hatch="///", zorder=3))


def map_view(sc: Scenario, *point_sets: np.ndarray, margin: float = 0.03) -> tuple[float, float, float, float]:
    """Axis limits: the domain box and every finite point given, with a small margin (m)."""
    x0, y0, x1, y1 = sc.domain.bounds
    for pts in point_sets:
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts):
            x0, y0 = min(x0, pts[:, 0].min()), min(y0, pts[:, 1].min())
            x1, y1 = max(x1, pts[:, 0].max()), max(y1, pts[:, 1].max())
    m = margin * max(x1 - x0, y1 - y0)
    return x0 - m, x1 + m, y0 - m, y1 + m


def circle_visible(c: np.ndarray, r: float, view: tuple[float, float, float, float]) -> bool:
    """Does the circle of radius r around c cross the view rectangle?"""
    x0, x1, y0, y1 = view
    near = np.hypot(np.clip(c[0], x0, x1) - c[0], np.clip(c[1], y0, y1) - c[1])
    far = max(np.hypot(x - c[0], y - c[1]) for x in (x0, x1) for y in (y0, y1))
    return near <= r <= far


def sup_fixed(sc: Scenario, team: int) -> bool:
    if team >= len(sc.teams):
        return True
    sv = sc.teams[team].supervisor
    return len(sv.path) == 1 or sv.speed == 0.0


def sup_track(sc: Scenario, arr: RunArrays, team: int) -> np.ndarray:
    """(K', 2) recorded positions of a supervisor, or its scenario path if none was recorded."""
    ps = arr.ps[:, team] if arr.ps.ndim == 3 and team < arr.ps.shape[1] else np.zeros((0, 2))
    ps = ps[np.isfinite(ps).all(axis=1)]
    if len(ps) == 0 and team < len(sc.teams):
        ps = np.asarray(sc.teams[team].supervisor.path, dtype=float)
    return ps


def proximity_circles(ax, sc: Scenario, centres: list[np.ndarray], view) -> list:
    """Dashed r_p and R_p circles around the given (fixed) supervisor positions; legend handles."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    px = sc.proximity
    handles = []
    for r, name, colour in ((px.r_p, "r_p", "0.25"), (px.R_p, "R_p", "#b2182b")):
        seen = False
        for c in centres:
            ax.add_patch(Circle(c, r, fill=False, ls="--", lw=1.0, ec=colour, zorder=4, clip_on=True))
            seen |= circle_visible(c, r, view)
        label = f"{name} = {r:g} m" + ("" if seen else " (outside view)")
        handles.append(Line2D([], [], ls="--", color=colour, lw=1.0, label=label))
    return handles

