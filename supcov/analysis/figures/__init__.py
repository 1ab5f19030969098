"""Paper-style figures of a run and an animation of the coverage map.

Inputs are a :class:`~supcov.analysis.log.RunArrays` (K ticks, N agents, T teams),
the scenario and the final accumulated sensing A, shape ``(ny, nx)``.  Figures are
PNG files; the animation is an animated GIF (Pillow) or an MP4 when ``ffmpeg`` is
on PATH.

One module per figure (:mod:`.trajectories`, :mod:`.error`, :mod:`.gamma`,
:mod:`.distances`, :mod:`.animation`), the coverage map they share in :mod:`.maps`
and every colour and mode style in :mod:`.style`.

Everything is drawn on fresh :class:`matplotlib.figure.Figure` objects with the
Agg canvas: pyplot is never imported, so the caller's backend, open figures and
rcParams are untouched and no figure leaks.  matplotlib is imported inside the
functions so that importing this package costs nothing.

Long runs are drawn from at most :data:`MAX_LINE_POINTS` samples per line; the
samples keep the ends of NaN gaps (lost agents: lines break there) and, where the
extreme matters (distances), each bin's minimum and maximum.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from supcov.analysis.figures.animation import Frame, accumulate, frames_from_arrays, write_animation
from supcov.analysis.figures.distances import plot_distances
from supcov.analysis.figures.error import plot_error
from supcov.analysis.figures.gamma import plot_gamma
from supcov.analysis.figures.style import DPI, MAX_LINE_POINTS, MODE_COLOURS, MODE_LABELS
from supcov.analysis.figures.trajectories import plot_trajectories
from supcov.analysis.log import RunArrays
from supcov.scenario import Scenario

__all__ = ["DPI", "MAX_LINE_POINTS", "MODE_COLOURS", "MODE_LABELS", "Frame", "accumulate", "frames_from_arrays",
           "plot_distances", "plot_error", "plot_gamma", "plot_trajectories", "write_animation", "write_figures"]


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
