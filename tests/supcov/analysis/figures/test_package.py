"""The figures package as callers use it: write_figures on real and synthetic runs, edge cases, long runs."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from supcov.analysis import figures as F
from supcov.analysis.figures import style as FS
from supcov.app.engine import Engine

FAST_DPI = 50  # the drawing code is the same at any resolution; keeps the suite fast


def test_write_figures_from_engine_run(short_run, tmp_path, png):
    sc, arr, a = short_run
    paths = F.write_figures(sc, arr, a, tmp_path / "figs")
    assert [p.name for p in paths] == ["trajectories.png", "error.png", "gamma.png", "distances.png"]
    for p in paths:
        w, h = png(p)
        assert w >= 5 * F.DPI and h >= 3 * F.DPI   # print-size figures, not thumbnails


def test_irregular_domain_two_teams_with_gaps(irregular, tmp_path, png, gif_frames, synthetic):
    sc = irregular
    arr = synthetic(sc, 900, gap=(0, 200, 350), lost=(2, 600), e_zero=True)
    a = np.full((40, 40), 4.0)
    a[:10, 25:] = 0.5   # an uncovered patch, so the C* contour has something to trace
    paths = F.write_figures(sc, arr, a, tmp_path, dpi=FAST_DPI)
    assert all(png(p) for p in paths)
    frames = list(F.frames_from_arrays(sc, arr, n_frames=8))
    assert len(frames) == 8 and frames[-1].ps.shape == (2, 2)
    assert np.isnan(frames[-1].p[2]).all()   # the lost agent is missing, not invented
    assert gif_frames(F.write_animation(sc, frames, tmp_path / "a.gif", dpi=40)) == 8


def test_engine_run_with_two_teams_and_moving_supervisor(irregular, tmp_path, png):
    res = Engine(irregular).run(max_ticks=200)
    arr = res.log.arrays()
    png(F.plot_trajectories(irregular, arr, res.final_field, tmp_path / "t.png", dpi=FAST_DPI))
    png(F.plot_error(irregular, arr, tmp_path / "e.png", dpi=FAST_DPI))


def test_single_agent(tmp_path, png, synthetic, single_sc):
    sc = single_sc
    arr = synthetic(sc, 400)
    png(F.plot_trajectories(sc, arr, np.ones((24, 32)), tmp_path / "t.png", dpi=FAST_DPI))
    png(F.plot_distances(sc, arr, tmp_path / "d.png", dpi=FAST_DPI))   # no pairs to measure
    png(F.plot_gamma(sc, arr, tmp_path / "g.png", dpi=FAST_DPI))


def test_many_agents_use_raster_gamma(tmp_path, png, synthetic, many_sc):
    sc = many_sc
    arr = synthetic(sc, 300)
    png(F.plot_gamma(sc, arr, tmp_path / "g.png", dpi=FAST_DPI))
    png(F.plot_trajectories(sc, arr, np.full((60, 60), 2.0), tmp_path / "t.png", dpi=FAST_DPI))


@pytest.mark.parametrize("K", [0, 1])
def test_runs_that_ended_at_once(short_run, tmp_path, K, png, synthetic):
    sc = short_run[0]
    arr = synthetic(sc, K)
    paths = F.write_figures(sc, arr, np.zeros((160, 160)), tmp_path, dpi=FAST_DPI)
    assert all(png(p) for p in paths)


def test_all_nan_agent_and_no_status(short_run, tmp_path, png, synthetic):
    sc = short_run[0]
    arr = synthetic(sc, 100, lost=(1, 0))
    arr.status_t = [np.zeros(0)]
    arr.error = [np.zeros(0)]
    arr.covered = [np.zeros(0)]
    arr.ps[:] = np.nan   # no supervisor poses recorded: the scenario's position is drawn
    paths = F.write_figures(sc, arr, np.zeros((160, 160)), tmp_path, dpi=FAST_DPI)
    assert all(png(p) for p in paths)


def test_long_run_is_downsampled(short_run, tmp_path, monkeypatch, png, synthetic):
    """A 60,000-tick run is drawn from thinned lines (no line carries more than MAX_LINE_POINTS + a few)."""
    sc = short_run[0]
    arr = synthetic(sc, 60_000, gap=(0, 30_000, 30_003))
    kept = []
    real = FS.keep_idx

    def spy(n, *args, **kwargs):
        idx = real(n, *args, **kwargs)
        kept.append((n, len(idx)))
        return idx

    monkeypatch.setattr(FS, "keep_idx", spy)
    paths = F.write_figures(sc, arr, np.zeros((160, 160)), tmp_path, dpi=FAST_DPI)
    assert all(png(p) for p in paths)
    long_lines = [(n, k) for n, k in kept if n >= 60_000 - 1]
    assert long_lines, "the long series were not thinned at all"
    assert all(k <= F.MAX_LINE_POINTS + 16 for _, k in long_lines)


def test_does_not_touch_pyplot_or_the_backend(tmp_path):
    code = textwrap.dedent(f"""
        import sys
        import supcov.analysis.figures as F
        assert "matplotlib" not in sys.modules, "importing figures must not import matplotlib"
        from supcov.scenario import parse_scenario
        import numpy as np
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from conftest import SINGLE, synthetic_arrays
        sc = parse_scenario(SINGLE)
        F.plot_error(sc, synthetic_arrays(sc, 50), {str(tmp_path / "e.png")!r}, dpi=30)
        assert "matplotlib.pyplot" not in sys.modules
    """)
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[4], timeout=60)
