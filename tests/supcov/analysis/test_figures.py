"""Figures and animation (supcov.analysis.figures): files are valid images; edge cases draw."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from supcov.analysis import figures as F
from supcov.analysis.figures import animation as FA
from supcov.analysis.figures import style as FS
from supcov.analysis.log import RunArrays
from supcov.app.engine import Engine
from supcov.scenario import load_scenario, parse_scenario
from supcov.transition import Mode

FAST_DPI = 50  # the drawing code is the same at any resolution; keeps the suite fast

# An L-shaped domain with a hole, two teams, one supervisor fixed and one moving.
IRREGULAR = """
name = "irregular"
[domain]
bounds = [0.0, 0.0, 20.0, 20.0]
cell = 0.5
polygon = [[0.0, 0.0], [20.0, 0.0], [20.0, 10.0], [10.0, 10.0], [10.0, 20.0], [0.0, 20.0]]
holes = [[[2.0, 2.0], [6.0, 2.0], [6.0, 5.0], [2.0, 5.0]]]
[proximity]
r_p = 20.0
R_p = 25.0
[[teams]]
name = "a"
[teams.supervisor]
path = [[5.0, 8.0]]
[teams.start]
poses = [[4.0, 8.0, 0.0], [7.0, 8.0, 1.0]]
[[teams]]
name = "b"
[teams.supervisor]
path = [[8.0, 6.0], [16.0, 5.0]]
speed = 0.2
[teams.start]
poses = [[12.0, 4.0, 0.0]]
"""

SINGLE = """
name = "single"
[domain]
bounds = [0.0, 0.0, 16.0, 12.0]
cell = 0.5
[[teams]]
name = "solo"
[teams.supervisor]
path = [[8.0, 6.0]]
[teams.start]
poses = [[8.0, 6.0, 0.0]]
"""

MANY = """
name = "many"
[domain]
bounds = [0.0, 0.0, 30.0, 30.0]
cell = 0.5
[[teams]]
name = "m"
[teams.supervisor]
path = [[15.0, 15.0]]
[teams.start]
count = 20
center = [15.0, 15.0]
radius = 9.0
"""


def _png(path: Path) -> tuple[int, int]:
    assert path.is_file() and path.stat().st_size > 0
    with Image.open(path) as im:
        assert im.format == "PNG"
        im.verify()
        return im.size


def _gif_frames(path: Path) -> int:
    assert path.is_file() and path.stat().st_size > 0
    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames


def synthetic_arrays(sc, K: int, *, seed: int = 0, gap: tuple[int, int, int] | None = None,
                     lost: tuple[int, int] | None = None, e_zero: bool = False) -> RunArrays:
    """Plausible arrays without a run: agents circle the domain centre, γ oscillates.

    ``gap = (agent, k0, k1)`` blanks ticks k0:k1 of one agent; ``lost = (agent, k0)`` blanks it
    from k0 on; ``e_zero`` makes e reach exactly 0 (and the teams report done).
    """
    ids = sc.agent_ids()
    N, T = len(ids), len(sc.teams)
    rng = np.random.default_rng(seed)
    t = np.arange(K) * sc.run.dt
    x0, y0, x1, y1 = sc.domain.bounds
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    rad = 0.35 * min(x1 - x0, y1 - y0) * np.linspace(0.5, 1.0, N)
    phase = t[:, None] * rng.uniform(0.02, 0.06, N) + rng.uniform(0, 2 * np.pi, N)
    p = c + rad[None, :, None] * np.stack([np.cos(phase), np.sin(phase)], axis=-1)
    theta = phase + np.pi / 2
    gamma = np.clip(0.5 + 0.8 * np.cos(0.1 * t[:, None] + np.arange(N)), 0.0, 1.0)
    rising = np.gradient(gamma, axis=0) > 0 if K > 1 else np.zeros_like(gamma, dtype=bool)
    mode = np.where(gamma >= 1, Mode.COVERAGE, np.where(gamma <= 0, Mode.TRACKING,
                    np.where(rising, Mode.TO_COVERAGE, Mode.TO_TRACKING))).astype(np.int8)
    ps = np.empty((K, T, 2))
    for ti, team in enumerate(sc.teams):
        path = np.asarray(team.supervisor.path, dtype=float)
        f = np.linspace(0, 1, K)[:, None]
        ps[:, ti] = path[0] + f * (path[-1] - path[0])
    arrays = dict(p=p, theta=theta, gamma=gamma, sense=gamma.copy(), mode=mode)
    blanks = []
    if gap is not None:
        blanks.append((gap[0], slice(gap[1], gap[2])))
    if lost is not None:
        blanks.append((lost[0], slice(lost[1], None)))
    for n, sl in blanks:
        for key in ("p", "theta", "gamma", "sense"):
            arrays[key][sl, n] = np.nan
        arrays["mode"][sl, n] = 0
    e = 1000.0 * np.exp(-t / max(t[-1] if K else 1.0, 1e-9) * 8)
    if e_zero and K:
        e[int(0.9 * K):] = 0.0
    cov = 1.0 - e / 1000.0
    return RunArrays(
        k=np.arange(K), t=t, u=np.zeros((K, N, 2)), lhat=np.full((K, N), 0.5), cmd=np.zeros((K, N, 2)),
        ps=ps, status_t=[t.copy() for _ in range(T)], covered=[cov.copy() for _ in range(T)],
        error=[e.copy() for _ in range(T)], done_t=[(float(t[-1]) if e_zero and K else None)] * T,
        team_of=np.array([[tm.name for tm in sc.teams].index(team) for team, _ in ids]), **arrays)


@pytest.fixture(scope="module")
def short_run():
    sc = load_scenario("default")
    res = Engine(sc, seed=0).run(max_ticks=300)
    return sc, res.log.arrays(), res.final_field


@pytest.fixture(scope="module")
def irregular():
    return parse_scenario(IRREGULAR)


def test_write_figures_from_engine_run(short_run, tmp_path):
    sc, arr, a = short_run
    paths = F.write_figures(sc, arr, a, tmp_path / "figs")
    assert [p.name for p in paths] == ["trajectories.png", "error.png", "gamma.png", "distances.png"]
    for p in paths:
        w, h = _png(p)
        assert w >= 5 * F.DPI and h >= 3 * F.DPI   # print-size figures, not thumbnails


def test_rebuilt_field_matches_the_supervisor(short_run):
    sc, arr, a = short_run
    frames = list(F.frames_from_arrays(sc, arr, n_frames=7))
    assert len(frames) == 7
    assert frames[-1].t == pytest.approx(arr.t[-1])
    np.testing.assert_allclose(frames[-1].field, a, rtol=1e-9, atol=1e-12)
    # A only grows, frame by frame
    for f0, f1 in zip(frames, frames[1:]):
        assert f1.t > f0.t and (f1.field >= f0.field - 1e-12).all()


def test_animation_gif_from_sequence_is_thinned(short_run, tmp_path):
    sc, arr, _ = short_run
    frames = list(F.frames_from_arrays(sc, arr, n_frames=30))
    out = F.write_animation(sc, frames, tmp_path / "anim.gif", fps=10, max_frames=12, dpi=40)
    assert out == tmp_path / "anim.gif"
    assert _gif_frames(out) == 12


def test_animation_from_iterator_of_plain_tuples_with_q(short_run, tmp_path):
    sc, arr, _ = short_run
    from supcov.field import q_of_a

    gen = ((f.t, q_of_a(f.field, sc.coverage), f.p, f.ps) for f in F.frames_from_arrays(sc, arr, n_frames=5))
    out = F.write_animation(sc, gen, tmp_path / "q.gif", field="Q", dpi=40)
    assert _gif_frames(out) == 5


def test_mp4_without_ffmpeg_falls_back_to_gif(short_run, tmp_path, monkeypatch):
    sc, arr, _ = short_run
    monkeypatch.setattr(FA.shutil, "which", lambda name: None)
    with pytest.warns(RuntimeWarning, match="ffmpeg"):
        out = F.write_animation(sc, F.frames_from_arrays(sc, arr, n_frames=3), tmp_path / "a.mp4", dpi=40)
    assert out.suffix == ".gif" and _gif_frames(out) == 3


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


def test_irregular_domain_two_teams_with_gaps(irregular, tmp_path):
    sc = irregular
    arr = synthetic_arrays(sc, 900, gap=(0, 200, 350), lost=(2, 600), e_zero=True)
    a = np.full((40, 40), 4.0)
    a[:10, 25:] = 0.5   # an uncovered patch, so the C* contour has something to trace
    paths = F.write_figures(sc, arr, a, tmp_path, dpi=FAST_DPI)
    assert all(_png(p) for p in paths)
    frames = list(F.frames_from_arrays(sc, arr, n_frames=8))
    assert len(frames) == 8 and frames[-1].ps.shape == (2, 2)
    assert np.isnan(frames[-1].p[2]).all()   # the lost agent is missing, not invented
    assert _gif_frames(F.write_animation(sc, frames, tmp_path / "a.gif", dpi=40)) == 8


def test_engine_run_with_two_teams_and_moving_supervisor(irregular, tmp_path):
    res = Engine(irregular).run(max_ticks=200)
    arr = res.log.arrays()
    _png(F.plot_trajectories(irregular, arr, res.final_field, tmp_path / "t.png", dpi=FAST_DPI))
    _png(F.plot_error(irregular, arr, tmp_path / "e.png", dpi=FAST_DPI))


def test_single_agent(tmp_path):
    sc = parse_scenario(SINGLE)
    arr = synthetic_arrays(sc, 400)
    _png(F.plot_trajectories(sc, arr, np.ones((24, 32)), tmp_path / "t.png", dpi=FAST_DPI))
    _png(F.plot_distances(sc, arr, tmp_path / "d.png", dpi=FAST_DPI))   # no pairs to measure
    _png(F.plot_gamma(sc, arr, tmp_path / "g.png", dpi=FAST_DPI))


def test_many_agents_use_raster_gamma(tmp_path):
    sc = parse_scenario(MANY)
    arr = synthetic_arrays(sc, 300)
    _png(F.plot_gamma(sc, arr, tmp_path / "g.png", dpi=FAST_DPI))
    _png(F.plot_trajectories(sc, arr, np.full((60, 60), 2.0), tmp_path / "t.png", dpi=FAST_DPI))


@pytest.mark.parametrize("K", [0, 1])
def test_runs_that_ended_at_once(short_run, tmp_path, K):
    sc = short_run[0]
    arr = synthetic_arrays(sc, K)
    paths = F.write_figures(sc, arr, np.zeros((160, 160)), tmp_path, dpi=FAST_DPI)
    assert all(_png(p) for p in paths)


def test_all_nan_agent_and_no_status(short_run, tmp_path):
    sc = short_run[0]
    arr = synthetic_arrays(sc, 100, lost=(1, 0))
    arr.status_t = [np.zeros(0)]
    arr.error = [np.zeros(0)]
    arr.covered = [np.zeros(0)]
    arr.ps[:] = np.nan   # no supervisor poses recorded: the scenario's position is drawn
    paths = F.write_figures(sc, arr, np.zeros((160, 160)), tmp_path, dpi=FAST_DPI)
    assert all(_png(p) for p in paths)


def test_long_run_is_downsampled(short_run, tmp_path, monkeypatch):
    """A 60,000-tick run is drawn from thinned lines (no line carries more than MAX_LINE_POINTS + a few)."""
    sc = short_run[0]
    arr = synthetic_arrays(sc, 60_000, gap=(0, 30_000, 30_003))
    kept = []
    real = FS.keep_idx

    def spy(n, *args, **kwargs):
        idx = real(n, *args, **kwargs)
        kept.append((n, len(idx)))
        return idx

    monkeypatch.setattr(FS, "keep_idx", spy)
    paths = F.write_figures(sc, arr, np.zeros((160, 160)), tmp_path, dpi=FAST_DPI)
    assert all(_png(p) for p in paths)
    long_lines = [(n, k) for n, k in kept if n >= 60_000 - 1]
    assert long_lines, "the long series were not thinned at all"
    assert all(k <= F.MAX_LINE_POINTS + 16 for _, k in long_lines)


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


def test_does_not_touch_pyplot_or_the_backend(tmp_path):
    code = textwrap.dedent(f"""
        import sys
        import supcov.analysis.figures as F
        assert "matplotlib" not in sys.modules, "importing figures must not import matplotlib"
        from supcov.scenario import parse_scenario
        import numpy as np
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_figures import SINGLE, synthetic_arrays
        sc = parse_scenario(SINGLE)
        F.plot_error(sc, synthetic_arrays(sc, 50), {str(tmp_path / "e.png")!r}, dpi=30)
        assert "matplotlib.pyplot" not in sys.modules
    """)
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[3], timeout=60)
