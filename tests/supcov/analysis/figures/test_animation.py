"""The animation (supcov.analysis.figures.animation): frames, thinning, GIF and MP4 output."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from supcov.analysis import figures as F
from supcov.analysis.figures import animation as FA
from supcov.analysis.figures import style as FS
from supcov.transition import Mode

FAST_DPI = 50  # the drawing code is the same at any resolution; keeps the suite fast


def test_rebuilt_field_matches_the_supervisor(short_run):
    sc, arr, a = short_run
    frames = list(F.frames_from_arrays(sc, arr, n_frames=7))
    assert len(frames) == 7
    assert frames[-1].t == pytest.approx(arr.t[-1])
    np.testing.assert_allclose(frames[-1].field, a, rtol=1e-9, atol=1e-12)
    # A only grows, frame by frame
    for f0, f1 in zip(frames, frames[1:]):
        assert f1.t > f0.t and (f1.field >= f0.field - 1e-12).all()


def test_animation_gif_from_sequence_is_thinned(short_run, tmp_path, gif_frames):
    sc, arr, _ = short_run
    frames = list(F.frames_from_arrays(sc, arr, n_frames=30))
    out = F.write_animation(sc, frames, tmp_path / "anim.gif", fps=10, max_frames=12, dpi=40)
    assert out == tmp_path / "anim.gif"
    assert gif_frames(out) == 12


def test_animation_from_iterator_of_plain_tuples_with_q(short_run, tmp_path, gif_frames):
    sc, arr, _ = short_run
    from supcov.field import q_of_a

    gen = ((f.t, q_of_a(f.field, sc.coverage), f.p, f.ps) for f in F.frames_from_arrays(sc, arr, n_frames=5))
    out = F.write_animation(sc, gen, tmp_path / "q.gif", field="Q", dpi=40)
    assert gif_frames(out) == 5


def test_mp4_without_ffmpeg_falls_back_to_gif(short_run, tmp_path, monkeypatch, gif_frames):
    sc, arr, _ = short_run
    monkeypatch.setattr(FA.shutil, "which", lambda name: None)
    with pytest.warns(RuntimeWarning, match="ffmpeg"):
        out = F.write_animation(sc, F.frames_from_arrays(sc, arr, n_frames=3), tmp_path / "a.mp4", dpi=40)
    assert out.suffix == ".gif" and gif_frames(out) == 3


def test_mp4_is_piped_to_ffmpeg(short_run, tmp_path, monkeypatch):
    sc, arr, _ = short_run
    fake = tmp_path / "ffmpeg"   # records what it was sent instead of encoding
    fake.write_text(textwrap.dedent(f"""\
        #!{sys.executable}
        import sys
        args = sys.argv[1:]
        w, h = map(int, args[args.index("-s") + 1].split("x"))
        n = len(sys.stdin.buffer.read())
        open(args[-1], "w").write(f"{{w}} {{h}} {{n}}")
    """))
    fake.chmod(0o755)
    monkeypatch.setattr(FA.shutil, "which", lambda name: str(fake))
    out = F.write_animation(sc, F.frames_from_arrays(sc, arr, n_frames=4), tmp_path / "a.mp4", dpi=40)
    assert out == tmp_path / "a.mp4"
    w, h, n = map(int, out.read_text().split())
    assert n == 4 * w * h * 4


def test_animation_argument_errors(short_run, tmp_path):
    sc, _, _ = short_run
    with pytest.raises(ValueError, match="at least one frame"):
        F.write_animation(sc, [], tmp_path / "none.gif")
    with pytest.raises(ValueError, match="field"):
        F.write_animation(sc, [], tmp_path / "x.gif", field="B")




def test_frames_carry_time_modes_and_a_legend(irregular, synthetic):
    """Each frame's title gives its time and the mode counts; each agent sits in the scatter of its
    mode; the legend names every mode, the teams and the supervisors."""
    sc = irregular
    arr = synthetic(sc, 400, lost=(2, 300))
    frames = list(F.frames_from_arrays(sc, arr, n_frames=4))
    canvas = FA._AnimationCanvas(sc, 3, 2, "A", 6.4, 40, 6)
    labels = [t.get_text() for t in canvas.legend.get_texts()]
    assert all(FS.MODE_LABELS[m] in labels for m in Mode)
    assert "supervisors" in labels and any("team a" in s for s in labels) and any("team b" in s for s in labels)
    for f in frames:
        px = canvas.render(f)
        assert px.ndim == 3 and px.shape[2] == 4
        title = canvas.title.get_text()
        assert f"t = {f.t:7.1f} s" in title
        present = np.isfinite(f.p).all(axis=1)
        for m in Mode:
            n = int(np.sum((f.mode == m) & present))
            assert f"{FS.MODE_LABELS[m].split(' ', 1)[1]} {n}" in title
            assert len(canvas.by_mode[m].get_offsets()) == n
    assert "to tracking" in title and not present.all()   # the lost agent is counted nowhere


def test_frames_without_modes_say_so(short_run):
    sc, arr, _ = short_run
    f = next(iter(F.frames_from_arrays(sc, arr, n_frames=1)))
    canvas = FA._AnimationCanvas(sc, arr.p.shape[1], 1, "A", 6.4, 40, 6)
    canvas.render(tuple(f)[:4])
    assert "modes not recorded" in canvas.title.get_text()
    assert len(canvas.unknown.get_offsets()) == arr.p.shape[1]
