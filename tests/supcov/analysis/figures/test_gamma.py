"""The γ/mode figure (supcov.analysis.figures.gamma)."""

from __future__ import annotations

from matplotlib.colors import to_hex

from supcov.analysis import figures as F
from supcov.analysis.figures import style as FS
from supcov.transition import Mode

FAST_DPI = 50


def test_transition_bands_have_a_minimum_width_and_their_own_colour(single_sc, synthetic, drawn, tmp_path):
    """A transition band is outlined in its own colour (so a 1 s ramp in a long run is not a hairline)
    and is drawn over the steady fills."""
    arr = synthetic(single_sc, 2000)
    F.plot_gamma(single_sc, arr, tmp_path / "g.png", dpi=FAST_DPI)
    ax = drawn[-1].axes[0]
    bands = {c.get_label(): c for c in ax.collections}
    for m in FS.TRANSITION_MODES:
        band = bands[FS.MODE_LABELS[m]]
        assert band.get_linewidth()[0] >= FS.MIN_BAND_PT
        assert to_hex(band.get_edgecolor()[0]) == to_hex(band.get_facecolor()[0]) == FS.MODE_COLOURS[m]
    order = [c.get_label() for c in ax.collections]
    steady = [order.index(FS.MODE_LABELS[m]) for m in (Mode.COVERAGE, Mode.TRACKING) if FS.MODE_LABELS[m] in order]
    assert steady and min(order.index(FS.MODE_LABELS[m]) for m in FS.TRANSITION_MODES) > max(steady)
