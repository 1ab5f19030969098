"""The trajectories figure (supcov.analysis.figures.trajectories)."""

from __future__ import annotations

import numpy as np

from supcov.analysis import figures as F

FAST_DPI = 50


def test_start_and_end_markers_lie_above_the_supervisor(irregular, synthetic, drawn, tmp_path):
    """An agent that starts at its supervisor keeps a visible start marker: every start/end marker is
    drawn after (above) every supervisor star."""
    sc = irregular
    arr = synthetic(sc, 200)
    arr.p[0, 0] = sc.teams[0].supervisor.path[0]   # agent a/0 starts exactly under the star
    F.plot_trajectories(sc, arr, np.full((40, 40), 2.0), tmp_path / "t.png", dpi=FAST_DPI)
    ax = drawn[-1].axes[0]
    marks = {g: [ln.get_zorder() for ln in ax.get_lines() if ln.get_gid() == g] for g in ("start", "end", "supervisor")}
    assert len(marks["start"]) == 3 and len(marks["supervisor"]) >= 2
    assert min(marks["start"] + marks["end"]) > max(marks["supervisor"])
