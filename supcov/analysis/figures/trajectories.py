"""Figure 1: every agent's path over the final coverage map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from supcov.analysis.figures import maps as M
from supcov.analysis.figures import style as S
from supcov.analysis.log import RunArrays
from supcov.field import q_of_a
from supcov.scenario import Scenario, make_grid, make_importance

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
        idx = S.keep_idx(K, valid=valid)
        ax.plot(pn[idx, 0], pn[idx, 1], color=colours[n], lw=1.1, alpha=0.95, zorder=S.Z_PATHS, label=labels[n])
        first, last = np.flatnonzero(valid)[[0, -1]]
        style = {"mfc": colours[n], "mec": "k", "mew": 0.8, "zorder": S.Z_AGENT_MARKERS}
        ax.plot(*pn[first], "o", ms=6, gid="start", **style)
        if last < K - 1:
            any_lost = True
            ax.plot(*pn[last], "X", ms=8, gid="lost", **style)
        else:
            th = float(arr.theta[last, n]) if np.isfinite(arr.theta[last, n]) else math.pi / 2
            ax.plot(*pn[last], marker=MarkerStyle(">", transform=Affine2D().rotate(th)), ms=9, gid="end", **style)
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
            idx = S.keep_idx(len(track))
            ax.plot(track[idx, 0], track[idx, 1], ":", color="k", lw=1.6, zorder=S.Z_SUPERVISOR_PATH)
            ax.plot(*track[0], "*", ms=9, mfc="white", mec="k", mew=0.8, zorder=S.Z_SUPERVISOR, gid="supervisor")
        if M.sup_fixed(sc, ti):
            fixed.append(track[-1])
        ax.plot(*track[-1], "*", ms=15, mfc="gold", mec="k", mew=0.9, zorder=S.Z_SUPERVISOR, gid="supervisor")
    return fixed, moved


def plot_trajectories(sc: Scenario, arr: RunArrays, a_final: np.ndarray, path: str | Path, *,
                      dpi: int = S.DPI) -> Path:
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
    sup_tracks = [M.sup_track(sc, arr, ti) for ti in range(max(T, len(sc.teams)))]
    view = M.map_view(sc, arr.p, *sup_tracks)

    layout = M.map_figure(7.0, view, top=0.6)
    fig, ax = layout.fig, layout.ax
    M.draw_q(layout, sc, a_final, phi)
    contour = M.draw_c_star_contour(ax, sc, q, phi)
    M.outline(ax, sc)
    lost = _draw_paths(ax, arr, S.agent_colours(sc, N), S.agent_labels(sc, N))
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
        handles += M.proximity_circles(ax, sc, fixed, view)

    ax.set_xlim(view[0], view[1])
    ax.set_ylim(view[2], view[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    frac = S.covered_fraction(q, phi, sc.coverage.c_star)
    ax.set_title(f"{sc.name}: paths over the final coverage map\n"
                 f"t = {S.t_end(arr):.1f} s, covered {100 * frac:.2f} % of the domain", fontsize=11)
    # Under everything, centred on the map; the tight crop grows the saved image to include it.
    x_mid = float(np.mean(ax.get_position().intervalx))
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(x_mid, 0.0), ncols=min(4, len(handles)),
               fontsize=8.5, frameon=False, columnspacing=1.4)
    return S.save(fig, path, dpi, tight=True)

