"""The coverage-error figure (supcov.analysis.figures.error)."""

from __future__ import annotations

from matplotlib.colors import to_hex

from supcov.analysis import figures as F

FAST_DPI = 50


def _team_lines(fig, name):
    return [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == f"team {name}"]


def test_teams_with_equal_curves_stay_distinguishable(irregular, synthetic, drawn, tmp_path):
    """Two teams with identical e and covered (synthetic: same arrays): each team has its own colour,
    the later one is narrower and on top, so the earlier one still shows around it; the title says
    the curves coincide."""
    arr = synthetic(irregular, 300)
    F.plot_error(irregular, arr, tmp_path / "e.png", dpi=FAST_DPI)
    fig = drawn[-1]
    a, b = _team_lines(fig, "a"), _team_lines(fig, "b")
    assert len(a) == len(b) == 2   # e and covered
    for la, lb in zip(a, b):
        assert to_hex(la.get_color()) != to_hex(lb.get_color())
        assert lb.get_linewidth() < la.get_linewidth() and lb.get_zorder() > la.get_zorder()
    assert "nearly coincide" in fig.axes[0].get_title()


def test_teams_with_different_curves_have_no_coincidence_note(irregular, synthetic, drawn, tmp_path):
    arr = synthetic(irregular, 300)
    arr.covered[1] = arr.covered[1] * 0.5
    F.plot_error(irregular, arr, tmp_path / "e.png", dpi=FAST_DPI)
    assert "coincide" not in drawn[-1].axes[0].get_title()
