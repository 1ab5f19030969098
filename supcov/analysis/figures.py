"""Paper-style figures of a run and an animation of the coverage map (method §11, architecture §6).

Inputs are a :class:`~supcov.analysis.log.RunArrays` (K ticks, N agents, T teams),
the scenario and the final accumulated sensing A, shape ``(ny, nx)``.  Figures are
PNG files; the animation is an animated GIF (Pillow) or an MP4 when ``ffmpeg`` is
on PATH.

Everything is drawn on fresh :class:`matplotlib.figure.Figure` objects with the
Agg canvas: pyplot is never imported, so the caller's backend, open figures and
rcParams are untouched and no figure leaks.  matplotlib is imported inside the
functions so that importing this module costs nothing.

Long runs are drawn from at most :data:`MAX_LINE_POINTS` samples per line; the
samples keep the ends of NaN gaps (lost agents: lines break there) and, where the
extreme matters (distances), each bin's minimum and maximum.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import warnings
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from supcov.analysis.log import RunArrays
from supcov.analysis.rebuild import Rebuild
from supcov.analysis.summary import min_pair_distance_per_tick, supervisor_distance
from supcov.field import lower_bound_time, q_of_a
from supcov.scenario import Scenario, make_grid, make_importance, sensing_masses
from supcov.transition import Mode

MAX_LINE_POINTS = 5000   # samples per drawn line
DPI = 150                # PNG resolution, dots per inch
OUTSIDE_COLOUR = "#d4d4d4"   # cells with φ = 0 and the margin around the domain

# Pale fills so the γ line on top stays readable; 0 = no sample is hatched instead.
MODE_COLOURS = {
    Mode.COVERAGE: "#c7e9c0",
    Mode.TO_TRACKING: "#fee391",
    Mode.TRACKING: "#c6dbef",
    Mode.TO_COVERAGE: "#dadaeb",
    Mode.DONE: "#d9d9d9",
}
MODE_LABELS = {
    Mode.COVERAGE: "1 coverage",
    Mode.TO_TRACKING: "2 to tracking",
    Mode.TRACKING: "3 tracking",
    Mode.TO_COVERAGE: "4 to coverage",
    Mode.DONE: "5 done",
}
_TEAM_STYLES = ("-", "--", ":", "-.")


# ---------------------------------------------------------------------------
# Small helpers shared by the figures.

def _figure(width: float, height: float, layout: str | None = "constrained"):
    """A new Figure (in inches) on its own Agg canvas (no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | Path, dpi: int = DPI, *, tight: bool = False) -> Path:
    """Write a PNG; ``tight`` crops to the drawn content (an extra draw: only for figures without a
    layout engine)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {"bbox_inches": "tight", "pad_inches": 0.08} if tight else {}
    fig.savefig(path, dpi=dpi, format="png", **extra)
    return path


def _keep_idx(n: int, max_points: int = MAX_LINE_POINTS, valid: np.ndarray | None = None,
              y: np.ndarray | None = None) -> np.ndarray:
    """Indices of about ``max_points`` of ``n`` samples to draw.

    A regular stride plus the first and last sample; the samples on both sides of
    every change of ``valid`` (so a NaN gap still breaks the line); and, given
    ``y``, each stride bin's minimum and maximum (so a short dip or spike survives).
    """
    if n <= max_points:
        return np.arange(n)
    parts = [np.array([0, n - 1])]
    if y is None:
        parts.append(np.arange(0, n, math.ceil(n / max_points)))
    else:
        b = math.ceil(2 * n / max_points)   # two samples per bin
        nb = math.ceil(n / b)
        blk = np.full(nb * b, np.nan)
        blk[:n] = y
        blk = blk.reshape(nb, b)
        fin = np.isfinite(blk)
        base = np.arange(nb) * b
        parts += [base + np.where(fin, blk, np.inf).argmin(1), base + np.where(fin, blk, -np.inf).argmax(1)]
    if valid is not None:
        edges = np.flatnonzero(np.diff(valid.astype(np.int8)))
        parts += [edges, edges + 1]
    idx = np.unique(np.concatenate(parts))
    return idx[idx < n]


# Not blue: the covered part of the map is pale blue.  Purple/orange first: colour-blind safe.
_TEAM_MAPS = ("Purples", "Oranges", "Greens", "Greys", "Reds", "YlOrBr")


def _agent_colours(sc: Scenario, n: int) -> list:
    """One colour per agent, the same in every figure.  With several teams each team gets its own
    colour family (shades of one hue), so team membership reads at a glance."""
    from matplotlib import colormaps

    ids = sc.agent_ids()
    teams = [t.name for t in sc.teams]
    if 1 < len(teams) <= len(_TEAM_MAPS) and len(ids) == n:
        out = []
        for ti, name in enumerate(teams):
            size = sum(1 for team, _ in ids if team == name)
            shades = np.linspace(0.95, 0.6, size) if size > 1 else [0.8]   # dark enough to read on the map
            out += [colormaps[_TEAM_MAPS[ti]](x) for x in shades]
        return out
    if n <= 10:
        return [colormaps["tab10"](i) for i in range(n)]
    if n <= 20:
        return [colormaps["tab20"](i) for i in range(n)]
    return [colormaps["turbo"](x) for x in np.linspace(0.05, 0.95, n)]


def _agent_labels(sc: Scenario, n: int) -> list[str]:
    ids = sc.agent_ids()
    if len(ids) == n:
        return [f"{team}/{i}" for team, i in ids]
    return [f"agent {i}" for i in range(n)]


def _team_names(sc: Scenario, n: int) -> list[str]:
    names = [t.name for t in sc.teams]
    return names if len(names) == n else [f"team {i}" for i in range(n)]


def _t_end(arr: RunArrays) -> float:
    return float(arr.t[-1]) if len(arr.t) else 0.0


def _covered_fraction(q: np.ndarray, phi: np.ndarray, c_star: float) -> float:
    """φ-weighted share of the domain with Q ≥ C* (a hair of tolerance: Q is rebuilt from A)."""
    tot = float(phi.sum())
    return float(phi[q >= c_star * (1.0 - 1e-12)].sum()) / tot if tot > 0 else 1.0


# ---------------------------------------------------------------------------
# The coverage map: Q, the domain and the supervisors' proximity disks.

def _q_style(cp):
    """(cmap, norm) for Q.

    The norm gives [0, C*] and [C*, C**] half of the colours each, so the thin band
    of covered levels (over-coverage) is visible too; the colours step from a dark
    ramp (not yet covered) to pale tints (covered) at C*, so the threshold reads at
    a glance and coloured paths stay visible on the mostly covered final map.
    """
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap, TwoSlopeNorm

    low = colormaps["magma"](np.linspace(0.12, 0.78, 128))
    high = colormaps["Blues"](np.linspace(0.05, 0.45, 128))
    # Outside the domain (φ = 0) is transparent: the axes' grey shows through.
    cmap = ListedColormap(np.vstack([low, high]), name="supcov_q").with_extremes(bad=(0.0, 0.0, 0.0, 0.0))
    return cmap, TwoSlopeNorm(vmin=0.0, vcenter=cp.c_star, vmax=cp.c_max)


class _MapLayout(NamedTuple):
    fig: object
    ax: object           # the map, equal aspect
    cax: object          # its colour bar
    horizontal: bool     # colour bar under the map (wide domains) rather than beside it


def _map_figure(width: float, view: tuple[float, float, float, float], top: float = 0.35) -> _MapLayout:
    """A map figure laid out by hand in inches (no layout engine, so animation frames are cheap and
    identical): the axes box has the view's aspect exactly, the colour bar sits beside it, or under
    it when the view is wide (a bar as short as a flat map would be unreadable).  ``top``: title room."""
    vw, vh = view[1] - view[0], view[3] - view[2]
    aspect = vh / vw
    horizontal = aspect < 0.6
    left = 0.75                                  # y ticks and label
    right = 0.6 if horizontal else 1.55          # half a bar label, or bar and its tick labels and label
    bottom = 1.2 if horizontal else 0.5          # x ticks and label (+ bar, its ticks and label)
    ax_w = max(1.5, width - left - right)
    ax_h = ax_w * aspect
    if ax_h > 1.4 * ax_w:   # tall domains: keep the figure from getting too tall
        ax_h = 1.4 * ax_w
        ax_w = ax_h / aspect
    fw, fh = left + ax_w + right, bottom + ax_h + top
    fig = _figure(fw, fh, layout=None)
    ax = fig.add_axes((left / fw, bottom / fh, ax_w / fw, ax_h / fh))
    if horizontal:
        cax = fig.add_axes((left / fw, 0.5 / fh, ax_w / fw, 0.14 / fh))
    else:
        cax = fig.add_axes(((left + ax_w + 0.12) / fw, bottom / fh, 0.16 / fw, ax_h / fh))
    return _MapLayout(fig, ax, cax, horizontal)


def _draw_q(m: _MapLayout, sc: Scenario, field: np.ndarray, phi: np.ndarray, *, is_a: bool = True):
    """Draw Q (from A when ``is_a``) masked outside the domain, with its colour bar; returns the image."""
    cmap, norm = _q_style(sc.coverage)
    ax = m.ax
    ax.set_facecolor(OUTSIDE_COLOUR)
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


def _draw_c_star_contour(ax, sc: Scenario, q: np.ndarray, phi: np.ndarray) -> bool:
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


def _outline(ax, sc: Scenario) -> None:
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


def _view(sc: Scenario, *point_sets: np.ndarray, margin: float = 0.03) -> tuple[float, float, float, float]:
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


def _circle_visible(c: np.ndarray, r: float, view: tuple[float, float, float, float]) -> bool:
    """Does the circle of radius r around c cross the view rectangle?"""
    x0, x1, y0, y1 = view
    near = np.hypot(np.clip(c[0], x0, x1) - c[0], np.clip(c[1], y0, y1) - c[1])
    far = max(np.hypot(x - c[0], y - c[1]) for x in (x0, x1) for y in (y0, y1))
    return near <= r <= far


def _sup_fixed(sc: Scenario, team: int) -> bool:
    if team >= len(sc.teams):
        return True
    sv = sc.teams[team].supervisor
    return len(sv.path) == 1 or sv.speed == 0.0


def _sup_track(sc: Scenario, arr: RunArrays, team: int) -> np.ndarray:
    """(K', 2) recorded positions of a supervisor, or its scenario path if none was recorded."""
    ps = arr.ps[:, team] if arr.ps.ndim == 3 and team < arr.ps.shape[1] else np.zeros((0, 2))
    ps = ps[np.isfinite(ps).all(axis=1)]
    if len(ps) == 0 and team < len(sc.teams):
        ps = np.asarray(sc.teams[team].supervisor.path, dtype=float)
    return ps


def _proximity_circles(ax, sc: Scenario, centres: list[np.ndarray], view) -> list:
    """Dashed r_p and R_p circles around the given (fixed) supervisor positions; legend handles."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    px = sc.proximity
    handles = []
    for r, name, colour in ((px.r_p, "r_p", "0.25"), (px.R_p, "R_p", "#b2182b")):
        seen = False
        for c in centres:
            ax.add_patch(Circle(c, r, fill=False, ls="--", lw=1.0, ec=colour, zorder=4, clip_on=True))
            seen |= _circle_visible(c, r, view)
        label = f"{name} = {r:g} m" + ("" if seen else " (outside view)")
        handles.append(Line2D([], [], ls="--", color=colour, lw=1.0, label=label))
    return handles


# ---------------------------------------------------------------------------
# 1. Trajectories over the final coverage map.

def _draw_paths(ax, arr: RunArrays, colours: list, labels: list[str]) -> bool:
    """Each agent's path (labelled), start ○ and end ▶ along its final heading, or ✖ where an
    agent's samples stop before the run ends.  Returns whether any agent was lost so."""
    from matplotlib.markers import MarkerStyle
    from matplotlib.transforms import Affine2D

    K, N = arr.p.shape[:2]
    any_lost = False
    for n in range(N):
        pn = arr.p[:, n]
        valid = np.isfinite(pn).all(axis=1)
        if not valid.any():
            continue
        idx = _keep_idx(K, valid=valid)
        ax.plot(pn[idx, 0], pn[idx, 1], color=colours[n], lw=1.1, alpha=0.95, zorder=5, label=labels[n])
        first, last = np.flatnonzero(valid)[[0, -1]]
        style = dict(mfc=colours[n], mec="k", mew=0.8, zorder=7)
        ax.plot(*pn[first], "o", ms=6, **style)
        if last < K - 1:
            any_lost = True
            ax.plot(*pn[last], "X", ms=8, **style)
        else:
            th = float(arr.theta[last, n]) if np.isfinite(arr.theta[last, n]) else math.pi / 2
            ax.plot(*pn[last], marker=MarkerStyle(">", transform=Affine2D().rotate(th)), ms=9, **style)
    return any_lost


def _draw_supervisors(ax, sc: Scenario, tracks: list[np.ndarray]) -> tuple[list[np.ndarray], bool]:
    """★ at each supervisor's last position, its path (dotted, ☆ at the start) if it moved.
    Returns the positions of the fixed supervisors and whether any moved."""
    fixed, moved = [], False
    for ti, track in enumerate(tracks):
        if len(track) == 0:
            continue
        if len(track) > 1 and np.ptp(track, axis=0).max() > 1e-6:
            moved = True
            idx = _keep_idx(len(track))
            ax.plot(track[idx, 0], track[idx, 1], ":", color="k", lw=1.6, zorder=6)
            ax.plot(*track[0], "*", ms=9, mfc="white", mec="k", mew=0.8, zorder=8)
        if _sup_fixed(sc, ti):
            fixed.append(track[-1])
        ax.plot(*track[-1], "*", ms=16, mfc="gold", mec="k", mew=0.9, zorder=8)
    return fixed, moved


def plot_trajectories(sc: Scenario, arr: RunArrays, a_final: np.ndarray, path: str | Path, *,
                      dpi: int = DPI) -> Path:
    """Final coverage level Q (domain-masked, C* contour) with every agent's control-point path.

    Start ○, end ▶ (pointing along the final heading; ✖ if the agent was lost before the
    end), supervisors ★ (dotted path if they moved; dashed r_p / R_p circles if fixed).
    Axes in m, equal aspect.  Writes a PNG at ``path`` and returns it.
    """
    from matplotlib.lines import Line2D

    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    a_final = np.asarray(a_final, dtype=float)
    q = q_of_a(a_final, sc.coverage)
    N = arr.p.shape[1]
    T = arr.ps.shape[1] if arr.ps.ndim == 3 else 0
    sup_tracks = [_sup_track(sc, arr, ti) for ti in range(max(T, len(sc.teams)))]
    view = _view(sc, arr.p, *sup_tracks)

    layout = _map_figure(7.0, view, top=0.6)
    fig, ax = layout.fig, layout.ax
    _draw_q(layout, sc, a_final, phi)
    contour = _draw_c_star_contour(ax, sc, q, phi)
    _outline(ax, sc)
    lost = _draw_paths(ax, arr, _agent_colours(sc, N), _agent_labels(sc, N))
    fixed, moved = _draw_supervisors(ax, sc, sup_tracks)

    handles = [h for h in ax.get_lines() if not h.get_label().startswith("_")]
    if N > 12:   # too many for a readable legend; the colours still match the other figures
        handles = [Line2D([], [], color="0.3", lw=1.1, label=f"{N} agents' paths")]
    marker = dict(ls="", mfc="w", mec="k")
    handles += [Line2D([], [], marker="o", ms=6, label="start", **marker),
                Line2D([], [], marker=">", ms=8, label="end (heading)", **marker)]
    if lost:
        handles.append(Line2D([], [], marker="X", ms=8, label="lost (last sample)", **marker))
    handles.append(Line2D([], [], ls="", marker="*", ms=13, mfc="gold", mec="k",
                          label="supervisor" if len(sup_tracks) <= 1 else "supervisors"))
    if moved:
        handles.append(Line2D([], [], ls=":", color="k", lw=1.6, label="supervisor path"))
    if contour:
        handles.append(Line2D([], [], color="k", lw=0.7, label=f"Q = C* = {sc.coverage.c_star:g}"))
    if fixed:
        handles += _proximity_circles(ax, sc, fixed, view)

    ax.set_xlim(view[0], view[1])
    ax.set_ylim(view[2], view[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    frac = _covered_fraction(q, phi, sc.coverage.c_star)
    ax.set_title(f"{sc.name}: paths over the final coverage map\n"
                 f"t = {_t_end(arr):.1f} s, covered {100 * frac:.2f} % of the domain", fontsize=11)
    # Under everything, centred on the map; the tight crop grows the saved image to include it.
    x_mid = float(np.mean(ax.get_position().intervalx))
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(x_mid, 0.0), ncols=min(4, len(handles)),
               fontsize=8.5, frameon=False, columnspacing=1.4)
    return _save(fig, path, dpi, tight=True)


# ---------------------------------------------------------------------------
# 2. Coverage error and covered fraction.

def plot_error(sc: Scenario, arr: RunArrays, path: str | Path, *, dpi: int = DPI) -> Path:
    """e(t) (m², log axis) and the covered fraction (%, twin axis) per team, with the goal,
    the lower bound T_LB and the time each team reported done.  Writes a PNG; returns its path."""
    from matplotlib.lines import Line2D

    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    t_lb = lower_bound_time(grid, phi, sc.coverage, sensing_masses(sc))
    names = _team_names(sc, len(arr.status_t))
    multi = len(names) > 1
    c_e, c_f = "#1f4e99", "#d95f02"

    fig = _figure(8.0, 4.6)
    ax = fig.add_subplot()
    ax2 = ax.twinx()
    handles, any_pos = [], False
    zero_times = []
    for ti, name in enumerate(names):
        ts = np.asarray(arr.status_t[ti], dtype=float)
        if len(ts) == 0:
            continue
        ls = _TEAM_STYLES[ti % len(_TEAM_STYLES)]
        suffix = f" ({name})" if multi else ""
        e = np.asarray(arr.error[ti], dtype=float)
        idx = _keep_idx(len(ts))
        pos = e > 0
        any_pos |= bool(pos.any())
        # e = 0 cannot sit on a log axis: leave it out of the line and mark when it was reached.
        ax.plot(ts[idx], np.where(pos, e, np.nan)[idx], ls, color=c_e, lw=1.6, label=f"error e{suffix}")
        if (e <= 0).any():
            zero_times.append(float(ts[np.argmax(e <= 0)]))
        cov = np.asarray(arr.covered[ti], dtype=float)
        ax2.plot(ts[idx], 100 * cov[idx], ls, color=c_f, lw=1.6, label=f"covered{suffix}")
    handles += [h for a in (ax, ax2) for h in a.get_lines()]

    if any_pos:
        ax.set_yscale("log")
    goal = 100 * sc.run.goal
    ax2.axhline(goal, color=c_f, ls="--", lw=0.9, alpha=0.8)
    handles.append(Line2D([], [], color=c_f, ls="--", lw=0.9, label=f"goal {goal:g} %"))
    ax2.set_ylim(0, 102)
    ax.axvline(t_lb, color="0.4", ls=":", lw=1.2)
    handles.append(Line2D([], [], color="0.4", ls=":", lw=1.2, label=f"T_LB = {t_lb:.1f} s"))
    done = [(name, d) for name, d in zip(names, arr.done_t) if d is not None]
    for name, d in done:
        ax.axvline(d, color="#1b7837", ls="--", lw=1.0)
    if done:
        label = ("done " + ", ".join(f"{n} {d:.1f} s" for n, d in done) if multi
                 else f"done t = {done[0][1]:.1f} s ({done[0][1] / t_lb:.2f} T_LB)")
        handles.append(Line2D([], [], color="#1b7837", ls="--", lw=1.0, label=label))
    for tz in zero_times:
        ax.plot(tz, 0, "v", color=c_e, ms=8, transform=ax.get_xaxis_transform(), clip_on=False, zorder=6)
    if zero_times:
        handles.append(Line2D([], [], ls="", marker="v", color=c_e, label="e = 0 reached"))

    ax.set_xlabel("time t (s)")
    ax.set_ylabel("coverage error e (m²)", color=c_e)
    ax.tick_params(axis="y", colors=c_e, which="both")
    ax2.set_ylabel("covered fraction (%)", color=c_f)
    ax2.tick_params(axis="y", colors=c_f)
    t_max = max(_t_end(arr), max((d for _, d in done), default=0.0)) or 1.0
    ax.set_xlim(0, 1.02 * t_max)   # room to see a done line at the very end
    ax.grid(True, which="major", alpha=0.3)
    ax.set_title(f"{sc.name}: coverage error and covered fraction", fontsize=11)
    fig.legend(handles=handles, loc="outside lower center", ncols=min(4, len(handles)), fontsize=8.5,
               frameon=False)
    return _save(fig, path, dpi)


# ---------------------------------------------------------------------------
# 3. Transition signals γ_i(t) and modes.

def _mode_runs(t: np.ndarray, col: np.ndarray, dt: float) -> dict[int, list[tuple[float, float]]]:
    """Per mode value: (start, duration) in s of each run of constant mode."""
    K = len(col)
    if K == 0:
        return {}
    cut = np.flatnonzero(np.diff(col)) + 1
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [K]])
    t_next = np.append(t[1:], t[-1] + dt)   # a sample holds until the next one
    runs: dict[int, list[tuple[float, float]]] = {}
    for s, e in zip(starts, ends):
        runs.setdefault(int(col[s]), []).append((float(t[s]), float(t_next[e - 1] - t[s])))
    return runs


def _mode_legend(fig, hatched: bool) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Patch(fc=MODE_COLOURS[m], ec="0.6", label=MODE_LABELS[m]) for m in Mode]
    if hatched:
        handles.append(Patch(fc="white", ec="0.5", hatch="xxx", label="no sample"))
    handles.append(Line2D([], [], color="k", lw=1.2, label="γ_i"))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False,
               handlelength=1.5, columnspacing=1.2)


def plot_gamma(sc: Scenario, arr: RunArrays, path: str | Path, *, dpi: int = DPI, max_panels: int = 16) -> Path:
    """γ_i(t) of every agent over its mode (shaded), one panel per agent sharing the time axis.

    With more than ``max_panels`` agents, two rasters instead (γ and mode, agent × time).
    Writes a PNG; returns its path.
    """
    K, N = arr.gamma.shape
    if N > max_panels:
        return _plot_gamma_raster(sc, arr, path, dpi)
    t = np.asarray(arr.t, dtype=float)
    dt = sc.run.dt
    labels = _agent_labels(sc, N)
    fig = _figure(8.0, 1.3 + 0.62 * max(N, 1))
    axes = fig.subplots(max(N, 1), 1, sharex=True, squeeze=False)[:, 0]
    hatched = False
    for n, ax in enumerate(axes):
        if n < N:
            for m, segs in _mode_runs(t, arr.mode[:, n], dt).items():
                if m == 0:
                    hatched = True
                    ax.broken_barh(segs, (-0.1, 1.2), facecolors="white", edgecolors="0.6", hatch="xxx", lw=0)
                elif m in MODE_COLOURS.keys():
                    ax.broken_barh(segs, (-0.1, 1.2), facecolors=MODE_COLOURS[Mode(m)], lw=0)
            g = arr.gamma[:, n]
            idx = _keep_idx(K, valid=np.isfinite(g), y=g)
            ax.plot(t[idx], g[idx], color="k", lw=1.1)
            ax.set_ylabel(labels[n], rotation=0, ha="right", va="center", fontsize=9)
        ax.set_ylim(-0.1, 1.1)
        ax.set_yticks([0, 1])
        ax.tick_params(axis="y", labelsize=8)
        ax.margins(x=0)
    axes[-1].set_xlabel("time t (s)")
    axes[-1].set_xlim(0, max(_t_end(arr) + (dt if K else 0), dt))
    fig.suptitle(f"{sc.name}: transition signals γ_i(t) and modes", fontsize=11)
    _mode_legend(fig, hatched)
    return _save(fig, path, dpi)


def _plot_gamma_raster(sc: Scenario, arr: RunArrays, path: str | Path, dpi: int) -> Path:
    """Many agents: γ and mode as agent × time images (columns thinned to ≤ 2000)."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    K, N = arr.gamma.shape
    t = np.asarray(arr.t, dtype=float)
    idx = _keep_idx(K, 2000) if K else np.zeros(0, dtype=int)
    edges = np.append(t[idx], (t[idx[-1]] + sc.run.dt) if K else 0.0)
    rows = np.arange(N + 1) - 0.5
    fig = _figure(8.0, 2.0 + 0.12 * N)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    im = ax1.pcolormesh(edges, rows, arr.gamma[idx].T, cmap="Greys", vmin=0, vmax=1, shading="flat")
    fig.colorbar(im, ax=ax1, label="γ", pad=0.01)
    cols = ["white"] + [MODE_COLOURS[m] for m in Mode]
    mcmap = ListedColormap(cols)
    im2 = ax2.pcolormesh(edges, rows, arr.mode[idx].T.astype(float), cmap=mcmap,
                         norm=BoundaryNorm(np.arange(-0.5, len(cols)), len(cols)), shading="flat")
    cb = fig.colorbar(im2, ax=ax2, pad=0.01, ticks=range(len(cols)))
    cb.set_ticklabels(["no sample"] + [MODE_LABELS[m] for m in Mode])
    for ax in (ax1, ax2):
        ax.set_ylabel("agent (global index)")
        ax.invert_yaxis()
    ax2.set_xlabel("time t (s)")
    fig.suptitle(f"{sc.name}: transition signals γ_i(t) (top) and modes (bottom), {N} agents", fontsize=11)
    return _save(fig, path, dpi)


# ---------------------------------------------------------------------------
# 4. Distances: avoidance (§6) and proximity (§7).

def plot_distances(sc: Scenario, arr: RunArrays, path: str | Path, *, dpi: int = DPI) -> Path:
    """Top: minimum pairwise control-point distance (m) with r_a, R_a.  Bottom: each agent's
    distance to its own supervisor (m) with r_p, R_p.  Extremes are annotated.  Writes a PNG."""
    K, N = arr.p.shape[:2]
    t = np.asarray(arr.t, dtype=float)
    colours, labels = _agent_colours(sc, N), _agent_labels(sc, N)
    av, px = sc.avoidance, sc.proximity

    fig = _figure(8.0, 6.4)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    pair = min_pair_distance_per_tick(arr.p) if K else np.zeros(0)
    pair = np.where(np.isfinite(pair), pair, np.nan)   # inf = fewer than two agents present
    if np.isfinite(pair).any():
        idx = _keep_idx(K, valid=np.isfinite(pair), y=pair)
        ax1.plot(t[idx], pair[idx], color="k", lw=1.1, label="min over pairs")
        i = int(np.nanargmin(pair))
        ax1.plot(t[i], pair[i], "o", mfc="none", mec="#b2182b", ms=8, mew=1.3,
                 label=f"minimum {pair[i]:.2f} m\n(t = {t[i]:.1f} s)")
        ax1.set_ylim(0, max(np.nanmax(pair), av.R_a) * 1.08)
    else:
        ax1.text(0.5, 0.5, "fewer than two agents: no pairs", transform=ax1.transAxes, ha="center",
                 va="center", color="0.4")
        ax1.set_ylim(0, av.R_a * 1.5)
    ax1.axhline(av.r_a, color="#b2182b", ls="--", lw=1.1, label=f"r_a = {av.r_a:g} m (avoidance)")
    ax1.axhline(av.R_a, color="0.45", ls=":", lw=1.1, label=f"R_a = {av.R_a:g} m (detection)")
    ax1.set_ylabel("min pairwise distance (m)")
    ax1.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8.5, frameon=False)

    sup = supervisor_distance(arr) if K and arr.ps.size else np.full((K, N), np.nan)
    for n in range(N):
        d = sup[:, n]
        if not np.isfinite(d).any():
            continue
        idx = _keep_idx(K, valid=np.isfinite(d), y=d)
        ax2.plot(t[idx], d[idx], color=colours[n], lw=1.0, label=labels[n] if N <= 12 else None)
    ax2.axhline(px.r_p, color="0.25", ls="--", lw=1.1, label=f"r_p = {px.r_p:g} m (no pull inside)")
    ax2.axhline(px.R_p, color="#b2182b", ls="--", lw=1.1, label=f"R_p = {px.R_p:g} m (never reached)")
    if any(t.supervisor.physical for t in sc.teams):   # a vehicle is an obstacle too (method §6)
        ax2.axhline(av.r_a, color="#b2182b", ls=":", lw=1.1, label=f"r_a = {av.r_a:g} m (physical supervisor)")
    if np.isfinite(sup).any():
        i, n = np.unravel_index(np.nanargmax(np.where(np.isfinite(sup), sup, -np.inf)), sup.shape)
        ax2.plot(t[i], sup[i, n], "o", mfc="none", mec="#b2182b", ms=8, mew=1.3,
                 label=f"maximum {sup[i, n]:.2f} m\n({labels[n]}, t = {t[i]:.1f} s)")
    ax2.set_ylim(0, px.R_p * 1.1)
    ax2.set_ylabel("distance to own supervisor (m)")
    ax2.set_xlabel("time t (s)")
    ax2.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8.5, frameon=False)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    ax2.set_xlim(0, _t_end(arr) or 1.0)
    fig.suptitle(f"{sc.name}: collision avoidance and supervisor proximity", fontsize=11)
    return _save(fig, path, dpi)


# ---------------------------------------------------------------------------
# 5. All four.

def write_figures(sc: Scenario, arr: RunArrays, a_final: np.ndarray, out_dir: str | Path, *,
                  dpi: int = DPI) -> list[Path]:
    """trajectories.png, error.png, gamma.png and distances.png in ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        plot_trajectories(sc, arr, a_final, out / "trajectories.png", dpi=dpi),
        plot_error(sc, arr, out / "error.png", dpi=dpi),
        plot_gamma(sc, arr, out / "gamma.png", dpi=dpi),
        plot_distances(sc, arr, out / "distances.png", dpi=dpi),
    ]


# ---------------------------------------------------------------------------
# 6. Animation.

class Frame(NamedTuple):
    """One animation frame (plain 4-tuples in this order work too)."""

    t: float              # s
    field: np.ndarray     # (ny, nx) accumulated sensing A (or Q: see write_animation's ``field``)
    p: np.ndarray         # (N, 2) agent control points, m; NaN rows = agent missing
    ps: np.ndarray        # (T, 2) supervisor positions, m


def accumulate(sc: Scenario, arr: RunArrays, ticks: Iterable[int] | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Rebuild A from the logged poses, yielding ``(tick index, A)`` after each requested index.

    A is the sum of every team's own sensing (:attr:`supcov.analysis.rebuild.Rebuild.total`),
    integrated as the supervisors do.  The yielded array is reused: copy it to keep it.
    Without ``ticks`` only the final A is yielded.
    """
    K = arr.p.shape[0]
    want = sorted({int(k) for k in ticks} if ticks is not None else {K - 1})
    want = [k for k in want if 0 <= k < K]
    rebuild = Rebuild(sc, arr)
    for k in want:
        while rebuild.i < k:
            rebuild.step()
        yield k, rebuild.total


def frames_from_arrays(sc: Scenario, arr: RunArrays, n_frames: int = 120) -> Iterator[Frame]:
    """``n_frames`` frames evenly spaced in time (the last at the final tick), A rebuilt from the poses."""
    K = len(arr.t)
    if K == 0:
        return
    targets = np.linspace(arr.t[0], arr.t[-1], max(1, n_frames))
    ticks = np.unique(np.minimum(np.searchsorted(arr.t, targets), K - 1))
    for k, a in accumulate(sc, arr, ticks):
        yield Frame(float(arr.t[k]), a.copy(), arr.p[k].copy(), arr.ps[k].copy())


def _thin(frames: Iterable, max_frames: int) -> Iterable:
    """A sized sequence is cut to ``max_frames`` evenly spaced frames (keeping the last); iterators pass."""
    if isinstance(frames, Sequence) and len(frames) > max_frames:
        idx = np.unique(np.linspace(0, len(frames) - 1, max_frames).round().astype(int))
        return [frames[i] for i in idx]
    return frames


class _AnimationCanvas:
    """One figure whose artists are updated in place for each frame (cheap per frame)."""

    def __init__(self, sc: Scenario, n_agents: int, n_teams: int, field: str, width: float,
                 dpi: int, trail: int):
        from matplotlib.collections import EllipseCollection

        self.sc, self.field, self.dpi, self.trail = sc, field, dpi, trail
        grid = make_grid(sc)
        self.phi = make_importance(sc, grid)
        view = _view(sc, *[np.asarray(t.supervisor.path) for t in sc.teams])
        layout = _map_figure(width, view)
        self.fig, self.ax = layout.fig, layout.ax
        self.fig.set_dpi(dpi)   # pixels per inch of the frames
        ax = self.ax
        self.im = _draw_q(layout, sc, np.zeros(grid.shape), self.phi)
        _outline(ax, sc)
        colours = _agent_colours(sc, n_agents)
        fixed = [np.asarray(sc.teams[i].supervisor.path[0], dtype=float)
                 for i in range(min(n_teams, len(sc.teams))) if _sup_fixed(sc, i)]
        if fixed:
            _proximity_circles(ax, sc, fixed, view)
        diam = 2 * sc.sensor.R
        self.disks = EllipseCollection(np.full(n_agents, diam), np.full(n_agents, diam), np.zeros(n_agents),
                                       units="xy", offsets=np.zeros((n_agents, 2)), offset_transform=ax.transData,
                                       facecolors="none", edgecolors=colours, linewidths=0.8, alpha=0.6,
                                       zorder=5)
        ax.add_collection(self.disks)
        self.trails = [ax.plot([], [], color=c, lw=1.0, alpha=0.9, zorder=6)[0] for c in colours]
        self.agents = ax.scatter(np.zeros(n_agents), np.zeros(n_agents), s=28, c=colours, edgecolors="k",
                                 linewidths=0.6, zorder=7)
        self.sups = ax.scatter(np.zeros(n_teams), np.zeros(n_teams), s=150, marker="*", c="gold",
                               edgecolors="k", linewidths=0.8, zorder=8)
        self.history: list[np.ndarray] = []
        ax.set_xlim(view[0], view[1])
        ax.set_ylim(view[2], view[3])
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        self.title = ax.set_title("", fontsize=10, family="monospace")
        # Blitting: ticks, labels and the colour bar are drawn once into a background; per frame only
        # the axes' content is redrawn on top of it, in z-order.
        self.dynamic = sorted([*ax.images, *ax.patches, *ax.collections, *ax.lines, self.title],
                              key=lambda a: a.get_zorder())
        for a in self.dynamic:
            a.set_animated(True)
        self.fig.canvas.draw()
        self.background = self.fig.canvas.copy_from_bbox(self.fig.bbox)

    def render(self, frame) -> np.ndarray:
        """Draw one frame; returns the RGBA pixels (h, w, 4) as uint8."""
        t, fld, p, ps = frame[0], frame[1], frame[2], frame[3]
        cp = self.sc.coverage
        q = q_of_a(np.asarray(fld, dtype=float), cp) if self.field == "A" else np.asarray(fld, dtype=float)
        self.im.set_data(np.ma.masked_where(self.phi <= 0, q))
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        # Missing agents are moved far away instead of removed so the colours stay aligned.
        shown = np.where(np.isfinite(p), p, -1e9)
        self.agents.set_offsets(shown)
        self.disks.set_offsets(shown)
        self.history = (self.history + [p])[-self.trail - 1:]
        hist = np.stack(self.history)
        for n, line in enumerate(self.trails):
            line.set_data(hist[:, n, 0], hist[:, n, 1])
        ps = np.asarray(ps, dtype=float).reshape(-1, 2)
        self.sups.set_offsets(np.where(np.isfinite(ps), ps, -1e9))
        frac = _covered_fraction(q, self.phi, cp.c_star)
        self.title.set_text(f"{self.sc.name}   t = {float(t):7.1f} s   covered {100 * frac:6.2f} %")
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for a in self.dynamic:
            self.ax.draw_artist(a)
        return np.asarray(canvas.buffer_rgba())


def write_animation(sc: Scenario, frames: Iterable, out_path: str | Path, fps: float = 12.0, *,
                    field: str = "A", max_frames: int = 150, dpi: int = 80, trail: int = 6,
                    width: float = 6.4) -> Path:
    """Animate agents over the evolving coverage map; returns the path written.

    ``frames``: iterable of ``(t, field, p (N, 2), ps (T, 2))`` (e.g. :func:`frames_from_arrays`),
    with ``field`` the accumulated sensing A (``field="A"``) or the coverage level Q
    (``field="Q"``).  A sized sequence longer than ``max_frames`` is thinned evenly;
    an iterator is drawn as given.  Writes an MP4 when the path ends in ``.mp4`` and
    ``ffmpeg`` is on PATH, otherwise an animated GIF (an ``.mp4`` path without ffmpeg
    becomes ``.gif``, with a warning).  ``trail``: frames of path drawn behind each agent;
    ``width``: frame width in inches (height follows the domain's aspect), at ``dpi``.
    """
    if field not in ("A", "Q"):
        raise ValueError(f"field must be 'A' or 'Q', got {field!r}")
    if fps <= 0:
        raise ValueError("fps must be > 0")
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    ffmpeg = shutil.which("ffmpeg") if out.suffix.lower() == ".mp4" else None
    if out.suffix.lower() == ".mp4" and ffmpeg is None:
        out = out.with_suffix(".gif")
        warnings.warn(f"ffmpeg is not on PATH; writing an animated GIF to {out} instead", RuntimeWarning,
                      stacklevel=2)
    it = iter(_thin(frames, max_frames))
    first = next(it, None)
    if first is None:
        raise ValueError("write_animation needs at least one frame")
    n_agents = len(np.asarray(first[2]).reshape(-1, 2))
    n_teams = len(np.asarray(first[3]).reshape(-1, 2))
    canvas = _AnimationCanvas(sc, n_agents, n_teams, field, width, dpi, trail)
    pixels = (canvas.render(f) for f in _chain(first, it))
    if ffmpeg is not None:
        _write_mp4(ffmpeg, pixels, out, fps)
    else:
        _write_gif(pixels, out, fps)
    return out


def _chain(first, rest: Iterator) -> Iterator:
    yield first
    yield from rest


def _write_gif(pixels: Iterator[np.ndarray], out: Path, fps: float) -> None:
    from PIL import Image

    # Quantise each frame as it comes (a handful of kB each) rather than holding RGB frames.
    images = [Image.fromarray(px[..., :3]).quantize(colors=255, method=Image.Quantize.FASTOCTREE,
                                                     dither=Image.Dither.NONE) for px in pixels]
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps),
                   loop=0)


def _write_mp4(ffmpeg: str, pixels: Iterator[np.ndarray], out: Path, fps: float) -> None:
    """Pipe raw RGBA frames to ffmpeg (H.264-compatible yuv420p needs even sizes: pad by a pixel)."""
    proc = None
    try:
        for px in pixels:
            if proc is None:
                h, w = px.shape[:2]
                proc = subprocess.Popen(
                    [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgba", "-s", f"{w}x{h}",
                     "-r", f"{fps:g}", "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p",
                     str(out)], stdin=subprocess.PIPE, stderr=subprocess.PIPE)
            proc.stdin.write(np.ascontiguousarray(px).tobytes())
    finally:
        if proc is not None:
            try:
                proc.stdin.close()
            except BrokenPipeError:   # ffmpeg died early: its own message below says why
                pass
            err = proc.stderr.read().decode(errors="replace")
            if proc.wait() != 0:
                raise RuntimeError(f"ffmpeg failed writing {out}: {err.strip()}")
