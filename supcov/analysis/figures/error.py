"""Figure 2: coverage error e(t) and covered fraction per team."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from supcov.analysis.figures import style as S
from supcov.analysis.log import RunArrays
from supcov.field import lower_bound_time
from supcov.scenario import Scenario, make_grid, make_importance, sensing_masses

def team_line_widths(n_teams: int) -> list[float]:
    """Line widths (pt), widest first: each later team is drawn narrower and on top, so where two
    teams' curves coincide (teams that share coverage have nearly equal e) both stay visible."""
    return [max(3.4 - 1.1 * i, 1.0) for i in range(n_teams)] if n_teams > 1 else [1.6]


def _coincide(arr: RunArrays, rel: float = 0.02) -> bool:
    """Do all teams' covered fractions agree within ``rel`` (absolute) at every common sample time?"""
    ts = [np.asarray(x, dtype=float) for x in arr.status_t]
    if len(ts) < 2 or any(len(x) == 0 for x in ts):
        return False
    n = min(len(x) for x in ts)
    if not all(np.array_equal(ts[0][:n], x[:n]) for x in ts):
        return False
    cov = np.stack([np.asarray(c, dtype=float)[:n] for c in arr.covered])
    return bool(np.nanmax(np.ptp(cov, axis=0)) <= rel)


def plot_error(sc: Scenario, arr: RunArrays, path: str | Path, *, dpi: int = S.DPI) -> Path:
    """e(t) (m², log axis, top) and the covered fraction (%, bottom) per team, each team in its own
    colour, with the goal, the lower bound T_LB and the time each team reported done.  Writes a PNG;
    returns its path."""
    from matplotlib.lines import Line2D

    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    t_lb = lower_bound_time(grid, phi, sc.coverage, sensing_masses(sc))
    names = S.team_names(sc, len(arr.status_t))
    multi = len(names) > 1
    colours = S.team_colours(len(names))
    widths = team_line_widths(len(names))

    fig = S.figure(8.0, 5.6)
    ax, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    handles, any_pos = [], False
    zero_times = []
    for ti, name in enumerate(names):
        ts = np.asarray(arr.status_t[ti], dtype=float)
        if len(ts) == 0:
            continue
        style = {"color": colours[ti], "lw": widths[ti], "ls": S.TEAM_STYLES[ti % len(S.TEAM_STYLES)],
                 "zorder": 3 + ti, "gid": f"team {name}"}
        e = np.asarray(arr.error[ti], dtype=float)
        idx = S.keep_idx(len(ts))
        pos = e > 0
        any_pos |= bool(pos.any())
        # e = 0 cannot sit on a log axis: leave it out of the line and mark when it was reached.
        ax.plot(ts[idx], np.where(pos, e, np.nan)[idx], **style)
        if (e <= 0).any():
            zero_times.append((float(ts[np.argmax(e <= 0)]), colours[ti]))
        cov = np.asarray(arr.covered[ti], dtype=float)
        ax2.plot(ts[idx], 100 * cov[idx], **style)
        handles.append(Line2D([], [], **{k: v for k, v in style.items() if k != "gid"},
                              label=f"team {name}" if multi else "e (top), covered (bottom)"))

    if any_pos:
        ax.set_yscale("log")
    goal = 100 * sc.run.goal
    ax2.axhline(goal, color="#b2182b", ls="--", lw=0.9, alpha=0.8)
    handles.append(Line2D([], [], color="#b2182b", ls="--", lw=0.9, label=f"goal {goal:g} %"))
    ax2.set_ylim(0, 102)
    for a in (ax, ax2):
        a.axvline(t_lb, color="0.4", ls=":", lw=1.2)
    handles.append(Line2D([], [], color="0.4", ls=":", lw=1.2, label=f"T_LB = {t_lb:.1f} s"))
    done = [(name, d) for name, d in zip(names, arr.done_t) if d is not None]
    for _, d in done:
        for a in (ax, ax2):
            a.axvline(d, color="#1b7837", ls="--", lw=1.0)
    if done:
        label = ("done " + ", ".join(f"{n} {d:.1f} s" for n, d in done) if multi
                 else f"done t = {done[0][1]:.1f} s ({done[0][1] / t_lb:.2f} T_LB)")
        handles.append(Line2D([], [], color="#1b7837", ls="--", lw=1.0, label=label))
    for tz, c in zero_times:
        ax.plot(tz, 0, "v", color=c, ms=8, transform=ax.get_xaxis_transform(), clip_on=False, zorder=6)
    if zero_times:
        handles.append(Line2D([], [], ls="", marker="v", color="k", label="e = 0 reached"))

    ax2.set_xlabel("time t (s)")
    ax.set_ylabel("coverage error e (m²)")
    ax2.set_ylabel("covered fraction (%)")
    t_max = max(S.t_end(arr), max((d for _, d in done), default=0.0)) or 1.0
    ax.set_xlim(0, 1.02 * t_max)   # room to see a done line at the very end
    for a in (ax, ax2):
        a.grid(True, which="major", alpha=0.3)
    note = "\n(the teams share coverage: their curves nearly coincide)" if multi and _coincide(arr) else ""
    ax.set_title(f"{sc.name}: coverage error and covered fraction{note}", fontsize=11)
    fig.legend(handles=handles, loc="outside lower center", ncols=min(4, len(handles)), fontsize=8.5,
               frameon=False)
    return S.save(fig, path, dpi)
