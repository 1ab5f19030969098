"""Figure 3: transition signals γ_i(t) over each agent's mode."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from supcov.analysis.figures import style as S
from supcov.analysis.log import RunArrays
from supcov.scenario import Scenario
from supcov.transition import Mode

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

    handles = [Patch(fc=S.MODE_COLOURS[m], ec="0.6", label=S.MODE_LABELS[m]) for m in Mode]
    if hatched:
        handles.append(Patch(fc="white", ec="0.5", hatch="xxx", label="no sample"))
    handles.append(Line2D([], [], color="k", lw=1.2, label="γ_i"))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False,
               handlelength=1.5, columnspacing=1.2)


def plot_gamma(sc: Scenario, arr: RunArrays, path: str | Path, *, dpi: int = S.DPI, max_panels: int = 16) -> Path:
    """γ_i(t) of every agent over its mode (shaded), one panel per agent sharing the time axis.

    With more than ``max_panels`` agents, two rasters instead (γ and mode, agent × time).
    Writes a PNG; returns its path.
    """
    K, N = arr.gamma.shape
    if N > max_panels:
        return _plot_gamma_raster(sc, arr, path, dpi)
    t = np.asarray(arr.t, dtype=float)
    dt = sc.run.dt
    labels = S.agent_labels(sc, N)
    fig = S.figure(8.0, 1.3 + 0.62 * max(N, 1))
    axes = fig.subplots(max(N, 1), 1, sharex=True, squeeze=False)[:, 0]
    hatched = False
    for n, ax in enumerate(axes):
        if n < N:
            runs = _mode_runs(t, arr.mode[:, n], dt)
            # Transitions last, so their outline (a minimum visible width) lies over the steady fills.
            for m in sorted(runs, key=lambda m: m in S.TRANSITION_MODES):
                segs = runs[m]
                if m == 0:
                    hatched = True
                    ax.broken_barh(segs, (-0.1, 1.2), facecolors="white", edgecolors="0.6", hatch="xxx", lw=0)
                elif m in S.TRANSITION_MODES:
                    c = S.MODE_COLOURS[Mode(m)]
                    ax.broken_barh(segs, (-0.1, 1.2), facecolors=c, edgecolors=c, lw=S.MIN_BAND_PT,
                                   label=S.MODE_LABELS[Mode(m)])
                elif m in S.MODE_COLOURS.keys():
                    ax.broken_barh(segs, (-0.1, 1.2), facecolors=S.MODE_COLOURS[Mode(m)], lw=0,
                                   label=S.MODE_LABELS[Mode(m)])
            g = arr.gamma[:, n]
            idx = S.keep_idx(K, valid=np.isfinite(g), y=g)
            ax.plot(t[idx], g[idx], color="k", lw=1.1)
            ax.set_ylabel(labels[n], rotation=0, ha="right", va="center", fontsize=9)
        ax.set_ylim(-0.1, 1.1)
        ax.set_yticks([0, 1])
        ax.tick_params(axis="y", labelsize=8)
        ax.margins(x=0)
    axes[-1].set_xlabel("time t (s)")
    axes[-1].set_xlim(0, max(S.t_end(arr) + (dt if K else 0), dt))
    fig.suptitle(f"{sc.name}: transition signals γ_i(t) and modes"
                 f" (transitions drawn at least {S.MIN_BAND_PT:g} pt wide)", fontsize=11)
    _mode_legend(fig, hatched)
    return S.save(fig, path, dpi)


def _plot_gamma_raster(sc: Scenario, arr: RunArrays, path: str | Path, dpi: int) -> Path:
    """Many agents: γ and mode as agent × time images (columns thinned to ≤ 2000)."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    K, N = arr.gamma.shape
    t = np.asarray(arr.t, dtype=float)
    idx = S.keep_idx(K, 2000) if K else np.zeros(0, dtype=int)
    edges = np.append(t[idx], (t[idx[-1]] + sc.run.dt) if K else 0.0)
    rows = np.arange(N + 1) - 0.5
    fig = S.figure(8.0, 2.0 + 0.12 * N)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    im = ax1.pcolormesh(edges, rows, arr.gamma[idx].T, cmap="Greys", vmin=0, vmax=1, shading="flat")
    fig.colorbar(im, ax=ax1, label="γ", pad=0.01)
    cols = ["white"] + [S.MODE_COLOURS[m] for m in Mode]
    mcmap = ListedColormap(cols)
    im2 = ax2.pcolormesh(edges, rows, arr.mode[idx].T.astype(float), cmap=mcmap,
                         norm=BoundaryNorm(np.arange(-0.5, len(cols)), len(cols)), shading="flat")
    cb = fig.colorbar(im2, ax=ax2, pad=0.01, ticks=range(len(cols)))
    cb.set_ticklabels(["no sample"] + [S.MODE_LABELS[m] for m in Mode])
    for ax in (ax1, ax2):
        ax.set_ylabel("agent (global index)")
        ax.invert_yaxis()
    ax2.set_xlabel("time t (s)")
    fig.suptitle(f"{sc.name}: transition signals γ_i(t) (top) and modes (bottom), {N} agents", fontsize=11)
    return S.save(fig, path, dpi)

