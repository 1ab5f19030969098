"""Shared styling (supcov.analysis.figures.style): line thinning, colours."""

from __future__ import annotations

import numpy as np
import pytest

from supcov.analysis.figures import style as FS
from supcov.scenario import load_scenario
from supcov.transition import Mode


def test_keep_idx_keeps_extremes_gaps_and_ends():
    n = 100_000
    y = np.sin(np.arange(n) / 500.0)
    y[12_345] = -5.0                       # a one-sample dip
    y[50_000:50_002] = np.nan              # a short gap
    valid = np.isfinite(y)
    idx = FS.keep_idx(n, 5000, valid=valid, y=y)
    assert len(idx) <= 5000 + 10
    assert idx[0] == 0 and idx[-1] == n - 1
    assert 12_345 in idx
    assert {49_999, 50_000, 50_001, 50_002} <= set(idx.tolist())   # both edges of the gap kept
    assert np.isnan(y[idx]).any()          # so the drawn line still breaks there
    assert np.array_equal(FS.keep_idx(10, 5000), np.arange(10))
    plain = FS.keep_idx(n, 5000)
    assert len(plain) <= 5002 and plain[-1] == n - 1




def _hsv(c):
    from matplotlib.colors import rgb_to_hsv, to_rgb

    return rgb_to_hsv(np.asarray(to_rgb(c)))


def _hue_gap(a, b):
    d = abs(_hsv(a)[0] - _hsv(b)[0]) * 360
    return min(d, 360 - d)


@pytest.mark.parametrize("name", ["two-teams", "default"])
def test_coverage_map_uses_no_agent_or_team_colour(name):
    """Every coloured (not grey) level of the Q map is ≥ 30° of hue from every agent colour (with two
    teams: the teams' colour families), and no agent colour is a grey the uncovered ramp could hide."""
    sc = load_scenario(name)
    n = len(sc.agent_ids())
    cmap, _ = FS.q_style(sc.coverage)
    levels = [c for c in cmap(np.linspace(0, 1, 64)) if _hsv(c[:3])[1] > 0.12]
    assert levels, "the covered tints should be coloured"
    for agent in FS.agent_colours(sc, n):   # what is drawn on the map
        assert _hsv(agent)[1] > 0.3, f"agent colour {agent} is too grey"
        gap = min(_hue_gap(agent, c[:3]) for c in levels)
        assert gap >= 30, f"agent colour {agent} is {gap:.0f}° from a Q level"


def test_transition_modes_stand_apart_from_the_steady_ones():
    """The two transitions are saturated and ≥ 30° of hue from each other and from both steady modes
    (to coverage used to be a lavender hardly different from tracking's pale blue)."""
    tr = [FS.MODE_COLOURS[m] for m in FS.TRANSITION_MODES]
    steady = [FS.MODE_COLOURS[Mode.COVERAGE], FS.MODE_COLOURS[Mode.TRACKING]]
    for c in tr:
        assert _hsv(c)[1] >= 0.6
        assert all(_hue_gap(c, s) >= 30 for s in steady)
    assert _hue_gap(*tr) >= 30
    assert FS.MIN_BAND_PT >= 1.0
