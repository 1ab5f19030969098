"""Figure 4: distances for collision avoidance and supervisor proximity."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from supcov.analysis.figures import style as S
from supcov.analysis.log import RunArrays
from supcov.analysis.summary import min_pair_distance_per_tick, supervisor_distance
from supcov.scenario import Scenario

def plot_distances(sc: Scenario, arr: RunArrays, path: str | Path, *, dpi: int = S.DPI) -> Path:
    """Top: minimum pairwise control-point distance (m) with r_a, R_a.  Bottom: each agent's
    distance to its own supervisor (m) with r_p, R_p.  Extremes are annotated.  Writes a PNG."""
    K, N = arr.p.shape[:2]
    t = np.asarray(arr.t, dtype=float)
    colours, labels = S.agent_colours(sc, N), S.agent_labels(sc, N)
    av, px = sc.avoidance, sc.proximity

    fig = S.figure(8.0, 6.4)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    pair = min_pair_distance_per_tick(arr.p) if K else np.zeros(0)
    pair = np.where(np.isfinite(pair), pair, np.nan)   # inf = fewer than two agents present
    if np.isfinite(pair).any():
        idx = S.keep_idx(K, valid=np.isfinite(pair), y=pair)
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
        idx = S.keep_idx(K, valid=np.isfinite(d), y=d)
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
    ax2.set_xlim(0, S.t_end(arr) or 1.0)
    fig.suptitle(f"{sc.name}: collision avoidance and supervisor proximity", fontsize=11)
    return S.save(fig, path, dpi)

