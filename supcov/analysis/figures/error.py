"""Figure 2: coverage error e(t) and covered fraction per team."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from supcov.analysis.figures import style as S
from supcov.analysis.log import RunArrays
from supcov.field import lower_bound_time
from supcov.scenario import Scenario, make_grid, make_importance, sensing_masses

def plot_error(sc: Scenario, arr: RunArrays, path: str | Path, *, dpi: int = S.DPI) -> Path:
    """e(t) (m², log axis) and the covered fraction (%, twin axis) per team, with the goal,
    the lower bound T_LB and the time each team reported done.  Writes a PNG; returns its path."""
    from matplotlib.lines import Line2D

    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    t_lb = lower_bound_time(grid, phi, sc.coverage, sensing_masses(sc))
    names = S.team_names(sc, len(arr.status_t))
    multi = len(names) > 1
    c_e, c_f = "#1f4e99", "#d95f02"

    fig = S.figure(8.0, 4.6)
    ax = fig.add_subplot()
    ax2 = ax.twinx()
    handles, any_pos = [], False
    zero_times = []
    for ti, name in enumerate(names):
        ts = np.asarray(arr.status_t[ti], dtype=float)
        if len(ts) == 0:
            continue
        ls = S.TEAM_STYLES[ti % len(S.TEAM_STYLES)]
        suffix = f" ({name})" if multi else ""
        e = np.asarray(arr.error[ti], dtype=float)
        idx = S.keep_idx(len(ts))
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
    t_max = max(S.t_end(arr), max((d for _, d in done), default=0.0)) or 1.0
    ax.set_xlim(0, 1.02 * t_max)   # room to see a done line at the very end
    ax.grid(True, which="major", alpha=0.3)
    ax.set_title(f"{sc.name}: coverage error and covered fraction", fontsize=11)
    fig.legend(handles=handles, loc="outside lower center", ncols=min(4, len(handles)), fontsize=8.5,
               frameon=False)
    return S.save(fig, path, dpi)

