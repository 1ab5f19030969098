"""Shared styling of every figure and the animation: one place for colours, mode styles, the Q colour
map, figure creation and saving, and the thinning of long lines.

matplotlib is imported inside the functions, so importing this module costs nothing.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from supcov.analysis.log import RunArrays
from supcov.scenario import Scenario
from supcov.transition import Mode

MAX_LINE_POINTS = 5000   # samples per drawn line
DPI = 150                # PNG resolution, dots per inch
# Outside the domain (φ = 0) and the margin around it: white, which no Q level uses (the uncovered ramp
# is grey and ends before white, the covered tints are blue).
OUTSIDE_COLOUR = "white"

# The steady modes are pale fills so the γ line on top stays readable; the two transitions are short
# and saturated, in hues of their own (orange, magenta), so they neither vanish nor pass for a steady
# mode.  0 = no sample is hatched instead.
MODE_COLOURS = {
    Mode.COVERAGE: "#c7e9c0",
    Mode.TO_TRACKING: "#f16913",
    Mode.TRACKING: "#c6dbef",
    Mode.TO_COVERAGE: "#c51b8a",
    Mode.DONE: "#bdbdbd",
}
MODE_LABELS = {
    Mode.COVERAGE: "1 coverage",
    Mode.TO_TRACKING: "2 to tracking",
    Mode.TRACKING: "3 tracking",
    Mode.TO_COVERAGE: "4 to coverage",
    Mode.DONE: "5 done",
}
# Drawing order on the maps: agents' start and end markers lie above the supervisor's star, so an agent
# that starts next to its supervisor (most do) still shows its start.
Z_PATHS = 5
Z_SUPERVISOR_PATH = 6
Z_SUPERVISOR = 7
Z_AGENT_MARKERS = 8
# In the animation an agent's marker shape is its mode (its colour stays the agent's).
MODE_MARKERS = {
    Mode.COVERAGE: "o",
    Mode.TO_TRACKING: "v",
    Mode.TRACKING: "s",
    Mode.TO_COVERAGE: "^",
    Mode.DONE: "P",
}
TRANSITION_MODES = (Mode.TO_TRACKING, Mode.TO_COVERAGE)
# Transition bands get an outline this wide (points) so a 1 s ramp in a long run stays visible.
MIN_BAND_PT = 1.6
TEAM_STYLES = ("-", "--", ":", "-.")


# ---------------------------------------------------------------------------
# Small helpers shared by the figures.

def figure(width: float, height: float, layout: str | None = "constrained"):
    """A new Figure (in inches) on its own Agg canvas (no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save(fig, path: str | Path, dpi: int = DPI, *, tight: bool = False) -> Path:
    """Write a PNG; ``tight`` crops to the drawn content (an extra draw: only for figures without a
    layout engine)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {"bbox_inches": "tight", "pad_inches": 0.08} if tight else {}
    fig.savefig(path, dpi=dpi, format="png", **extra)
    return path


def keep_idx(n: int, max_points: int = MAX_LINE_POINTS, valid: np.ndarray | None = None,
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


# Neither blue (the covered part of the map is pale blue) nor grey (its uncovered part is grey).
# Purple/orange first: colour-blind safe.
TEAM_MAPS = ("Purples", "Oranges", "Greens", "Reds", "YlOrBr", "RdPu")
# tab10 without its blue, grey and cyan, for the same reason.
_FEW = (1, 2, 3, 4, 5, 6, 8)
# Per-team line colours where a figure draws one line per team (the dark end of the team's family).
TEAM_LINE_SHADE = 0.85


def agent_colours(sc: Scenario, n: int) -> list:
    """One colour per agent, the same in every figure.  With several teams each team gets its own
    colour family (shades of one hue), so team membership reads at a glance."""
    from matplotlib import colormaps

    ids = sc.agent_ids()
    teams = [t.name for t in sc.teams]
    if 1 < len(teams) <= len(TEAM_MAPS) and len(ids) == n:
        out = []
        for ti, name in enumerate(teams):
            size = sum(1 for team, _ in ids if team == name)
            shades = np.linspace(0.95, 0.6, size) if size > 1 else [0.8]   # dark enough to read on the map
            out += [colormaps[TEAM_MAPS[ti]](x) for x in shades]
        return out
    if n <= len(_FEW):
        return [colormaps["tab10"](i) for i in _FEW[:n]]
    if n <= 20:
        return [colormaps["tab20"](i) for i in range(n)]
    return [colormaps["turbo"](x) for x in np.linspace(0.05, 0.95, n)]


def team_colours(n_teams: int) -> list:
    """One line colour per team: the dark end of its colour family (one dark blue for a lone team)."""
    from matplotlib import colormaps

    if n_teams <= 1:
        return ["#1f4e99"][:max(n_teams, 1)]
    return [colormaps[TEAM_MAPS[i % len(TEAM_MAPS)]](TEAM_LINE_SHADE) for i in range(n_teams)]


def agent_labels(sc: Scenario, n: int) -> list[str]:
    ids = sc.agent_ids()
    if len(ids) == n:
        return [f"{team}/{i}" for team, i in ids]
    return [f"agent {i}" for i in range(n)]


def team_names(sc: Scenario, n: int) -> list[str]:
    names = [t.name for t in sc.teams]
    return names if len(names) == n else [f"team {i}" for i in range(n)]


def t_end(arr: RunArrays) -> float:
    return float(arr.t[-1]) if len(arr.t) else 0.0


def covered_fraction(q: np.ndarray, phi: np.ndarray, c_star: float) -> float:
    """φ-weighted share of the domain with Q ≥ C* (a hair of tolerance: Q is rebuilt from A)."""
    tot = float(phi.sum())
    return float(phi[q >= c_star * (1.0 - 1e-12)].sum()) / tot if tot > 0 else 1.0



def q_style(cp):
    """(cmap, norm) for Q.

    The norm gives [0, C*] and [C*, C**] half of the colours each, so the thin band
    of covered levels (over-coverage) is visible too; the colours step from a dark
    grey ramp (not yet covered) to pale blue tints (covered) at C*, so the threshold
    reads at a glance and coloured paths stay visible.  Neither part uses a hue of
    the agents' or teams' colours (see :data:`TEAM_MAPS`), so a path never blends
    into the map.
    """
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap, TwoSlopeNorm

    low = colormaps["Greys"](np.linspace(0.9, 0.3, 128))
    high = colormaps["Blues"](np.linspace(0.12, 0.5, 128))
    # Outside the domain (φ = 0) is transparent: the axes' colour shows through.
    cmap = ListedColormap(np.vstack([low, high]), name="supcov_q").with_extremes(bad=(0.0, 0.0, 0.0, 0.0))
    return cmap, TwoSlopeNorm(vmin=0.0, vcenter=cp.c_star, vmax=cp.c_max)

