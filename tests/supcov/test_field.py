"""Coverage field properties (method §2–4, §10, §11): Q, W, ℓ, ū, e and sampling independence."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supcov.field import (CoverageField, CoverageParams, coverage_gradient, error_density, lower_bound_time,
                          normalised_potential, q_of_a, segment_increment, sensing_mass, sensor_profile,
                          uncovered_mask, w_of_a)
from supcov.grid import Grid
from supcov.transition import ramp

CP = CoverageParams()  # method §12: C* = 1, C** = 1.05, k* = 1


def smooth_random_field(grid: Grid, rng: np.random.Generator, n_bumps: int, scale: float, width=(1.0, 5.0)):
    """Σ of random Gaussian bumps on the grid: a smooth, non-trivial, non-negative field."""
    c = grid.centres()
    out = np.zeros(grid.shape)
    for _ in range(n_bumps):
        centre = rng.uniform([grid.x0, grid.y0], [grid.x1, grid.y1])
        sigma = rng.uniform(*width)
        out += rng.uniform(0.2, 1.0) * np.exp(-((c - centre) ** 2).sum(-1) / (2 * sigma ** 2))
    return scale * out / max(out.max(), 1e-300)


def ell_brute(grid: Grid, a, phi, p, m, r, cp):
    """ℓ = Σ W S̃ φ h² over the whole grid, written from method §3–4 without the module's windowing."""
    c = grid.centres()
    q = cp.c_max * (1.0 - np.exp(-cp.k_star * a))
    w = 3.0 * np.maximum(0.0, cp.c_star - q) ** 2 * cp.k_star * (cp.c_max - q)
    d2 = ((c - np.asarray(p)) ** 2).sum(-1)
    s = (m / r ** 4) * np.maximum(0.0, r * r - d2) ** 2
    return float((w * s * phi).sum()) * grid.cell_area


# --- Q, A*, W ------------------------------------------------------------------

@pytest.mark.parametrize("c_star, c_max, k_star", [(1.0, 1.05, 1.0), (0.5, 2.0, 0.3), (0.9, 1.0, 4.0)])
def test_a_star_is_where_q_reaches_c_star(c_star, c_max, k_star):
    cp = CoverageParams(c_star=c_star, c_max=c_max, k_star=k_star)
    assert float(q_of_a(np.array(cp.a_star), cp)) == pytest.approx(c_star, rel=1e-12)
    a = np.linspace(0, 5 * cp.a_star, 201)
    q = q_of_a(a, cp)
    assert q[0] == 0.0 and (np.diff(q) > 0).all() and (q < c_max).all()
    # Covered ⇔ A ≥ A*; e density vanishes exactly there.
    assert (error_density(a[a >= cp.a_star], cp) == 0).all()
    assert (error_density(a[a < cp.a_star * (1 - 1e-9)], cp) > 0).all()


def test_default_a_star_is_ln21():
    assert CP.a_star == pytest.approx(math.log(21.0), rel=1e-12)


@pytest.mark.parametrize("cp", [CP, CoverageParams(0.5, 2.0, 0.3)])
def test_w_is_minus_derivative_of_error_density(cp):
    """ė = −∫ W S φ (method §3) means W = −∂h(C* − Q(A))/∂A: check against a central difference."""
    a = np.linspace(0.0, 1.3 * cp.a_star, 400)
    eps = 1e-6
    fd = -(error_density(a + eps, cp) - error_density(a - eps, cp)) / (2 * eps)
    w = w_of_a(a, cp)
    assert np.allclose(w, fd, rtol=1e-6, atol=1e-8)
    assert (w >= 0).all()
    assert (w[a >= cp.a_star] == 0).all()
    assert w[0] == pytest.approx(cp.w_uncovered, rel=1e-12)
    assert cp.w_uncovered == pytest.approx(3 * cp.c_star ** 2 * cp.k_star * cp.c_max)


# --- ℓ and ū --------------------------------------------------------------------

GRID = Grid(0.0, 0.0, 20.0, 20.0, 0.25)


@settings(max_examples=20, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), fx=st.floats(0.0, 1.0), fy=st.floats(0.0, 1.0),
       m=st.sampled_from([0.5, 1.0, 2.0]), r=st.sampled_from([2.0, 3.3, 4.0]))
def test_coverage_gradient_is_gradient_of_ell(seed, fx, fy, m, r):
    """ū = k_c ∇ℓ: `coverage_gradient`'s grad matches a central difference of the ℓ it returns."""
    rng = np.random.default_rng(seed)
    a = smooth_random_field(GRID, rng, 6, 1.4 * CP.a_star)       # covered, partly covered and bare ground
    phi = 0.2 + 0.8 * smooth_random_field(GRID, rng, 3, 1.0)     # non-uniform importance ≤ 1
    p = np.array([1.0 + 18.0 * fx, 1.0 + 18.0 * fy])             # anywhere, incl. near the boundary
    grad, ell = coverage_gradient(GRID, a, phi, p, m, r, CP)
    eps = 1e-5
    fd = np.zeros(2)
    for k in range(2):
        e = np.zeros(2)
        e[k] = eps
        fd[k] = (coverage_gradient(GRID, a, phi, p + e, m, r, CP)[1]
                 - coverage_gradient(GRID, a, phi, p - e, m, r, CP)[1]) / (2 * eps)
    scale = max(np.linalg.norm(fd), 1e-6 * ell / r, 1e-12)
    assert np.linalg.norm(grad - fd) <= 1e-5 * scale
    # ℓ itself is the integral of method §4 (checked against an independent whole-grid sum).
    assert ell == pytest.approx(ell_brute(GRID, a, phi, p, m, r, CP), rel=1e-10, abs=1e-14)


def test_coverage_gradient_points_to_uncovered_ground():
    """On a half-covered plane the coverage law pushes the agent toward the uncovered half."""
    a = np.where(GRID.centres()[..., 0] < 10.0, 2 * CP.a_star, 0.0)
    phi = np.ones(GRID.shape)
    for x in (8.0, 10.0, 12.0):
        grad, _ = coverage_gradient(GRID, a, phi, np.array([x, 10.0]), 1.0, 4.0, CP)
        assert grad[0] > 0
        assert abs(grad[1]) <= 1e-9 * abs(grad[0])


def test_coverage_gradient_vanishes_when_all_covered():
    a = np.full(GRID.shape, CP.a_star * (1 + 1e-9))
    grad, ell = coverage_gradient(GRID, a, np.ones(GRID.shape), np.array([7.3, 11.1]), 1.0, 4.0, CP)
    assert ell == 0.0 and not grad.any()


@settings(max_examples=25, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), fx=st.floats(-0.2, 1.2), fy=st.floats(-0.2, 1.2))
def test_normalised_potential_in_unit_interval(seed, fx, fy):
    """ℓ̂ ∈ [0, 1] for φ ≤ 1 (method §4), up to the grid's O((h/R)²) quadrature error of π M R²/3."""
    rng = np.random.default_rng(seed)
    a = smooth_random_field(GRID, rng, 4, 1.2 * CP.a_star) * rng.integers(0, 2)  # sometimes bare ground
    phi = smooth_random_field(GRID, rng, 3, 1.0)
    p = np.array([20.0 * fx, 20.0 * fy])
    _, ell = coverage_gradient(GRID, a, phi, p, 1.0, 4.0, CP)
    lhat = normalised_potential(ell, 1.0, 4.0, CP)
    assert 0.0 <= lhat <= 1.0 + 0.5 * (GRID.h / 4.0) ** 2


@pytest.mark.parametrize("r", [2.0, 4.0])
def test_normalised_potential_is_one_on_bare_ground(r):
    """ℓ̂ = 1 on uncovered ground (Q = 0) with φ = 1 away from the boundary, any offset to the cells."""
    a, phi = np.zeros(GRID.shape), np.ones(GRID.shape)
    rng = np.random.default_rng(0)
    for p in rng.uniform(r + 0.5, 20.0 - r - 0.5, (10, 2)):
        grad, ell = coverage_gradient(GRID, a, phi, p, 1.0, r, CP)
        assert normalised_potential(ell, 1.0, r, CP) == pytest.approx(1.0, abs=0.5 * (GRID.h / r) ** 2)
        # By symmetry the gradient is tiny compared with what one covered side would give.
        assert np.linalg.norm(grad) <= 0.02 * ell / r
    # At a corner only a quarter of the disk is in D.
    _, ell = coverage_gradient(GRID, a, phi, np.array([0.0, 0.0]), 1.0, r, CP)
    assert normalised_potential(ell, 1.0, r, CP) == pytest.approx(0.25, abs=0.02)


@pytest.mark.parametrize("p", [(10.0, 10.0), (3.1, 15.7), (12.4, 9.9)])
def test_ell_is_the_rate_of_error_decrease(p):
    """ℓ = what a still agent at full power removes from e per second: Δe ≈ −ℓ Δt for small Δt."""
    rng = np.random.default_rng(7)
    a0 = smooth_random_field(GRID, rng, 6, 1.1 * CP.a_star)
    phi = 0.3 + 0.7 * smooth_random_field(GRID, rng, 3, 1.0)
    m, r = 1.0, 4.0
    _, ell = coverage_gradient(GRID, a0, phi, np.array(p), m, r, CP)
    for dt in (1e-2, 1e-3):
        f = CoverageField(GRID, phi, CP)
        f.load(a0)
        e0 = f.e
        win, inc = segment_increment(GRID, np.array(p), np.array(p), 1.0, 1.0, dt, m, r)
        f.add(win, inc)
        # First-order accurate: the relative mismatch is O(Δt).
        assert (e0 - f.e) / dt == pytest.approx(ell, rel=5 * dt)


# --- e and the covered fraction ---------------------------------------------------

def test_incremental_statistics_match_recompute_after_many_segments():
    grid = Grid(0.0, 0.0, 30.0, 20.0, 0.25)
    c = grid.centres()
    phi = np.where(((c - (20.0, 12.0)) ** 2).sum(-1) < 9.0, 0.0, 1.0)        # a hole
    phi *= 0.4 + 0.6 * (c[..., 0] / 30.0)                                     # and non-uniform φ
    f = CoverageField(grid, phi, CP)
    e_full = f.e
    assert e_full == pytest.approx(CP.c_star ** 3 * phi.sum() * grid.cell_area, rel=1e-12)
    assert f.covered_fraction == 0.0
    rng = np.random.default_rng(11)
    p = np.array([15.0, 10.0])
    prev_e, prev_cov = f.e, f.covered_fraction
    for _ in range(1500):
        q = np.clip(p + rng.normal(0, 1.5, 2), -2, 32)
        s0, s1 = rng.uniform(0, 1, 2)
        win, inc = segment_increment(grid, p, q, s0, s1, rng.uniform(0.05, 2.0), 1.0, 3.0)
        if inc is not None:
            f.add(win, inc)
        assert f.e <= prev_e                       # e never increases, to the last bit
        assert f.covered_fraction >= prev_cov
        prev_e, prev_cov = f.e, f.covered_fraction
        p = q
    e, cov = f.recompute()
    assert 0.05 < cov < 0.99                        # the check is not vacuous
    assert f.e == pytest.approx(e, rel=1e-9, abs=1e-9 * e_full)
    assert f.covered_fraction == pytest.approx(cov, abs=1e-12)
    assert f.uncovered_cells == int(uncovered_mask(f.a, phi, CP).sum())
    # Cells with φ = 0 never count, however much they were sensed.
    assert not uncovered_mask(f.a, phi, CP)[phi == 0].any()


def test_load_rebuilds_statistics_and_set_is_refused_when_tracked():
    grid = Grid(0.0, 0.0, 10.0, 10.0, 0.5)
    phi = np.ones(grid.shape)
    f = CoverageField(grid, phi, CP)
    a = np.zeros(grid.shape)
    a[:, :10] = CP.a_star
    f.load(a)
    assert f.covered_fraction == pytest.approx(0.5)
    assert f.e == pytest.approx(0.5 * 100.0 * CP.c_star ** 3)
    with pytest.raises(RuntimeError):
        f.set(grid.full, a)
    with pytest.raises(ValueError):
        f.load(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        CoverageField(grid, np.ones((3, 3)), CP)


def test_lower_bound_time_default_is_about_73_s():
    """method §12: A* = ln 21 and 4 agents with M = 1, R = 4 on 40 m × 40 m give T_LB ≈ 73 s."""
    grid = Grid(0.0, 0.0, 40.0, 40.0, 0.25)
    t = lower_bound_time(grid, np.ones(grid.shape), CP, [sensing_mass(1.0, 4.0)] * 4)
    assert t == pytest.approx(math.log(21) * 1600 / (4 * math.pi * 16 / 3), rel=1e-12)
    assert 72 < t < 74


def test_error_non_increasing_over_an_engine_run():
    from supcov.app.engine import Engine
    from supcov.scenario import load_scenario

    sc = load_scenario("default")
    result = Engine(sc).run(max_ticks=1200)
    arr = result.log.arrays()
    e, cov = arr.error[0], arr.covered[0]
    assert len(e) > 1000
    e0 = sc.coverage.c_star ** 3 * 40.0 * 40.0
    assert e[0] <= e0
    assert (np.diff(e) <= 0).all()
    assert (np.diff(cov) >= 0).all()
    assert e[-1] < 0.8 * e0 and cov[-1] > 0.1          # the run did cover something
    f = result.supervisors[0].field
    e_chk, cov_chk = f.recompute()
    assert f.e == pytest.approx(e_chk, rel=1e-9)
    assert f.covered_fraction == pytest.approx(cov_chk, abs=1e-12)


# --- sampling independence (method §10) -----------------------------------------------

SGRID = Grid(0.0, 0.0, 40.0, 40.0, 0.25)


def accumulate(path, t_end: float, rate: float, intensity=lambda t: 1.0, m=1.0, r=4.0) -> np.ndarray:
    """A from sampling ``path(t)`` at ``rate`` Hz and integrating segment by segment."""
    n = int(round(t_end * rate))
    ts = np.linspace(0.0, t_end, n + 1)
    a = np.zeros(SGRID.shape)
    prev_t, prev_p, prev_s = ts[0], path(ts[0]), intensity(ts[0])
    for t in ts[1:]:
        p, s = path(t), intensity(t)
        win, inc = segment_increment(SGRID, prev_p, p, prev_s, s, t - prev_t, m, r)
        if inc is not None:
            a[win.index] += inc
        prev_t, prev_p, prev_s = t, p, s
    return a


def arc(t):  # a circle of radius 8 m about the centre at 1 m/s
    return np.array([20.0 + 8.0 * math.cos(t / 8.0), 20.0 + 8.0 * math.sin(t / 8.0)])


def line(t):  # a straight pass at 1 m/s
    return np.array([5.0 + t, 14.0 + 0.3 * t])


def fading(t):  # the sensing intensity falls 1 → 0 along the path (a γ ramp over 20 s)
    return 1.0 - ramp((t - 5.0) / 20.0)


def rel_err(a, ref, floor=1e-2):
    sel = ref > floor * ref.max()
    return float(np.max(np.abs(a[sel] - ref[sel]) / ref[sel]))


@pytest.mark.parametrize("path, t_end, intensity", [(arc, 30.0, lambda t: 1.0), (line, 30.0, lambda t: 1.0),
                                                     (arc, 30.0, fading)], ids=["arc", "line", "arc-fading"])
def test_accumulation_independent_of_sampling_rate(path, t_end, intensity):
    a100 = accumulate(path, t_end, 100.0, intensity)
    a10 = accumulate(path, t_end, 10.0, intensity)
    # 10 Hz vs 100 Hz: within 1 % on every cell that got at least 1 % of the peak.
    assert rel_err(a10, a100, floor=1e-2) < 0.01
    # 1 Hz at 1 m/s: 1 m segments, longer than R/8 = 0.5 m, so they are sub-sampled.  Between
    # samples the path is a chord; on the 8 m arc the chord runs up to 1.6 cm inside the arc,
    # which moves A by ~3 % where A varies fastest (5y/(R² − y²) per m at lateral offset y), and
    # more on the rim where A is tiny.  So: within 5 % wherever A ≥ 10 % of the peak, and within
    # 1 % of the peak everywhere.
    a1 = accumulate(path, t_end, 1.0, intensity)
    assert rel_err(a1, a100, floor=0.1) < 0.05
    assert np.abs(a1 - a100).max() < 0.01 * a100.max()
    # The total is the sensing mass × ∫ intensity dt, whatever the rate.
    ts = np.linspace(0, t_end, 30001)
    total = sensing_mass(1.0, 4.0) * np.trapezoid([intensity(t) for t in ts], ts)
    for a in (a100, a10, a1):
        assert float(a.sum()) * SGRID.cell_area == pytest.approx(total, rel=0.01)


def test_sparse_samples_need_the_subsampling():
    """On a straight path chords are exact: 4 m segments (8 sub-steps each) match 100 Hz closely,
    whereas sensing each 4 m segment from its midpoint only (what method §10 forbids) does not."""
    a100 = accumulate(line, 28.0, 100.0)
    a_sparse = accumulate(line, 28.0, 0.25)
    assert rel_err(a_sparse, a100, floor=0.1) < 0.02
    assert np.abs(a_sparse - a100).max() < 0.005 * a100.max()
    naive = np.zeros(SGRID.shape)
    c = SGRID.centres()
    for k in range(7):
        mid = line(4.0 * k + 2.0)
        naive += sensor_profile(((c - mid) ** 2).sum(-1), 1.0, 4.0) * 4.0
    assert np.abs(naive - a100).max() > 0.05 * a100.max()


@settings(max_examples=40, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), x=st.floats(-2, 22), y=st.floats(-2, 22), radius=st.floats(0.1, 5))
def test_uncovered_within_brute_force(seed, x, y, radius):
    from supcov.field import uncovered_within

    rng = np.random.default_rng(seed)
    a = np.where(rng.random(GRID.shape) < 0.02, 0.0, 1.01 * CP.a_star)
    phi = np.where(rng.random(GRID.shape) < 0.3, 0.0, 1.0)
    c = GRID.centres()
    d2 = ((c - (x, y)) ** 2).sum(-1)
    expected = bool(((d2 < radius * radius) & (a < CP.a_star) & (phi > 0)).any())
    assert uncovered_within(a, phi, GRID, np.array([x, y]), radius, CP.a_star) == expected
