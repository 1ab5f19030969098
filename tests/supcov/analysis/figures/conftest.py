"""Shared data of the figure tests: small scenarios, synthetic run arrays, image checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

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


def png_size(path: Path) -> tuple[int, int]:
    assert path.is_file() and path.stat().st_size > 0
    with Image.open(path) as im:
        assert im.format == "PNG"
        im.verify()
        return im.size


def count_gif_frames(path: Path) -> int:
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



@pytest.fixture
def single_sc():
    return parse_scenario(SINGLE)


@pytest.fixture
def many_sc():
    return parse_scenario(MANY)


@pytest.fixture
def synthetic():
    """:func:`synthetic_arrays`, as a fixture (test modules are not importable from each other)."""
    return synthetic_arrays


@pytest.fixture
def png():
    """Check a PNG file and return its size (w, h)."""
    return png_size


@pytest.fixture
def gif_frames():
    """Check a GIF file and return its number of frames."""
    return count_gif_frames


@pytest.fixture
def drawn(monkeypatch):
    """The Figure objects the plot functions save (still written to disk), newest last."""
    from supcov.analysis.figures import style

    figs = []
    real = style.save

    def spy(fig, *args, **kwargs):
        figs.append(fig)
        return real(fig, *args, **kwargs)

    monkeypatch.setattr(style, "save", spy)
    return figs
