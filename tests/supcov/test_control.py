"""Tracking, avoidance and proximity laws and the blend (method §4–7)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supcov.control import (avoidance_gradient, avoidance_value, blend, proximity_gradient, proximity_value,
                            tracking)
from supcov.reference import MinJerk

R_A_PAIRS = [(0.9, 2.5), (0.5, 0.6), (2.0, 10.0)]
R_P_PAIRS = [(26.5, 30.0), (14.0, 18.0), (1.0, 1.2)]


def total_avoidance(p, others, r_a, big_r_a):
    d2 = ((others - p) ** 2).sum(axis=1)
    return float(avoidance_value(d2, r_a, big_r_a).sum())


def fd_grad(f, p, h):
    g = np.zeros(2)
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        g[k] = (f(p + e) - f(p - e)) / (2 * h)
    return g


def point_at(rng, centre, d):
    ang = rng.uniform(0, 2 * math.pi)
    return np.asarray(centre) + d * np.array([math.cos(ang), math.sin(ang)])


# --- avoidance (method §6) -------------------------------------------------------------

@pytest.mark.parametrize("r_a, big_r_a", R_A_PAIRS)
@settings(max_examples=30, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), n=st.integers(1, 5))
def test_avoidance_gradient_matches_finite_difference(r_a, big_r_a, seed, n):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-5, 5, 2)
    # Neighbours inside the active band r_a < d < R_a (not too close to either edge for the FD step),
    # plus some beyond R_a that must not contribute.
    band = [point_at(rng, p, rng.uniform(r_a + 0.05 * (big_r_a - r_a), big_r_a - 0.02 * (big_r_a - r_a)))
            for _ in range(n)]
    far = [point_at(rng, p, rng.uniform(big_r_a * 1.01, big_r_a * 3)) for _ in range(2)]
    others = np.array(band + far)
    grad = avoidance_gradient(p, others, r_a, big_r_a)
    h = 1e-6 * big_r_a
    fd = fd_grad(lambda q: total_avoidance(q, others, r_a, big_r_a), p, h)
    assert np.allclose(grad, fd, rtol=1e-5, atol=1e-7 * max(1.0, np.abs(fd).max()))
    # Far neighbours contribute nothing.
    assert np.array_equal(avoidance_gradient(p, np.array(far), r_a, big_r_a), np.zeros(2))
    assert np.allclose(grad, avoidance_gradient(p, np.array(band), r_a, big_r_a), rtol=1e-14, atol=0)


@pytest.mark.parametrize("r_a, big_r_a", R_A_PAIRS)
def test_avoidance_is_repulsive_and_a_barrier(r_a, big_r_a):
    rng = np.random.default_rng(1)
    p = np.array([1.0, -2.0])
    ds = np.linspace(r_a * 1.0001, big_r_a * 0.9999, 200)
    values = []
    for d in ds:
        q = point_at(rng, p, d)
        g = avoidance_gradient(p, q[None], r_a, big_r_a)
        u = -g  # u_avoid = −k_a ∂v/∂p_i with k_a > 0
        # Repulsive: pushes p_i straight away from p_j.
        assert float(u @ (p - q)) > 0
        assert abs(u[0] * (p - q)[1] - u[1] * (p - q)[0]) <= 1e-9 * np.linalg.norm(u) * d
        values.append(float(avoidance_value(np.array(d * d), r_a, big_r_a)))
    values = np.array(values)
    assert (np.diff(values) <= 0).all()             # non-increasing with distance in the band
    assert values[-1] < 1e-6                        # → 0 at R_a
    # → ∞ as d → r_a⁺: v ≈ ((R_a² − r_a²)/(2 r_a² δ))² at d = r_a (1 + δ), ×100 per decade of δ
    # (down to the module's numerical floor at d² = r_a² (1 + 10⁻³)).
    v = [float(avoidance_value(np.array((r_a * (1 + dl)) ** 2), r_a, big_r_a)) for dl in (1e-2, 1e-3)]
    exact = [((((r_a * (1 + dl)) ** 2 - big_r_a ** 2) / ((r_a * (1 + dl)) ** 2 - r_a ** 2)) ** 2) for dl in (1e-2, 1e-3)]
    assert v == pytest.approx(exact, rel=1e-9)
    assert v[1] > 50 * v[0]
    # Zero at and beyond R_a, value and gradient.
    for d in (big_r_a, big_r_a * 1.5, 100 * big_r_a):
        q = p + np.array([d, 0.0])
        assert float(avoidance_value(np.array(d * d), r_a, big_r_a)) == 0.0
        assert not avoidance_gradient(p, q[None], r_a, big_r_a).any()
    assert not avoidance_gradient(p, np.zeros((0, 2)), r_a, big_r_a).any()


@pytest.mark.parametrize("r_a, big_r_a", R_A_PAIRS)
def test_avoidance_gradient_continuous_at_detection_radius(r_a, big_r_a):
    """∂v/∂p ∝ (d² − R_a²) → 0 at R_a: switching a neighbour in or out of range does not jump u."""
    p = np.zeros(2)
    g_in = avoidance_gradient(p, np.array([[big_r_a * (1 - 1e-9), 0.0]]), r_a, big_r_a)
    assert np.linalg.norm(g_in) < 1e-7 * big_r_a / (big_r_a ** 2 - r_a ** 2)


def test_avoidance_formula_matches_spec():
    r_a, big_r_a = 0.9, 2.5
    p, q = np.array([0.3, 0.1]), np.array([1.5, 1.0])
    d2 = float(((p - q) ** 2).sum())
    spec = 4 * (big_r_a ** 2 - r_a ** 2) * (d2 - big_r_a ** 2) / (d2 - r_a ** 2) ** 3 * (p - q)
    assert np.allclose(avoidance_gradient(p, q[None], r_a, big_r_a), spec, rtol=1e-13)
    assert float(avoidance_value(np.array(d2), r_a, big_r_a)) == pytest.approx(
        ((d2 - big_r_a ** 2) / (d2 - r_a ** 2)) ** 2, rel=1e-13)


def test_avoidance_inside_r_a_stays_finite_and_repulsive():
    """A start that broke d > r_a gets a huge but finite push straight out."""
    p = np.zeros(2)
    for d in (0.5, 0.89, 0.9):
        q = np.array([d, 0.0])
        g = avoidance_gradient(p, q[None], 0.9, 2.5)
        assert np.isfinite(g).all() and -g[0] < 0 and g[1] == 0.0  # u = −g points to −x, away from q
        assert np.isfinite(avoidance_value(np.array(d * d), 0.9, 2.5))


# --- proximity (method §7) ------------------------------------------------------------

@pytest.mark.parametrize("r_p, big_r_p", R_P_PAIRS)
@settings(max_examples=40, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), f=st.floats(0.02, 0.97))
def test_proximity_gradient_matches_finite_difference(r_p, big_r_p, seed, f):
    rng = np.random.default_rng(seed)
    ps = rng.uniform(-10, 10, 2)
    p = point_at(rng, ps, r_p + f * (big_r_p - r_p))
    grad = proximity_gradient(p, ps, r_p, big_r_p)
    h = 1e-6 * big_r_p
    fd = fd_grad(lambda q: proximity_value(float(((q - ps) ** 2).sum()), r_p, big_r_p), p, h)
    assert np.allclose(grad, fd, rtol=1e-5, atol=1e-7 * max(1.0, np.abs(fd).max()))


@pytest.mark.parametrize("r_p, big_r_p", R_P_PAIRS)
def test_proximity_is_attractive_and_a_barrier(r_p, big_r_p):
    rng = np.random.default_rng(2)
    ps = np.array([5.0, -3.0])
    values = []
    for d in np.linspace(r_p * 1.0001, big_r_p * 0.9999, 200):
        p = point_at(rng, ps, d)
        u = -proximity_gradient(p, ps, r_p, big_r_p)  # u_prox = −k_p ∂w/∂p_i with k_p > 0
        assert float(u @ (ps - p)) > 0               # pulls toward the supervisor
        values.append(proximity_value(d * d, r_p, big_r_p))
    assert (np.diff(values) >= 0).all()
    assert values[0] < 1e-6                          # 0 at r_p
    # → ∞ as d → R_p⁻ (×100 per decade of the gap, down to the numerical floor at d² = R_p² (1 − 10⁻³)).
    v = [proximity_value((big_r_p * (1 - dl)) ** 2, r_p, big_r_p) for dl in (1e-2, 1e-3)]
    assert v[1] > 50 * v[0]
    for d in (0.0, 0.5 * r_p, r_p):
        p = ps + np.array([0.0, d])
        assert proximity_value(d * d, r_p, big_r_p) == 0.0
        assert not proximity_gradient(p, ps, r_p, big_r_p).any()
    # Beyond R_p (a broken precondition) the pull stays finite and points home.
    p = ps + np.array([big_r_p * 1.2, 0.0])
    g = proximity_gradient(p, ps, r_p, big_r_p)
    assert np.isfinite(g).all() and -g[0] < 0


def test_proximity_gradient_continuous_at_r_p():
    g = proximity_gradient(np.array([26.5 * (1 + 1e-9), 0.0]), np.zeros(2), 26.5, 30.0)
    assert np.linalg.norm(g) < 1e-6


# --- tracking and blend (method §4, §5) ----------------------------------------------------

@pytest.mark.parametrize("k_t", [0.5, 1.0, 3.0])
def test_tracking_error_decays_exponentially(k_t):
    """With ṗ = u^track = ṗᵈ − k_t (p − pᵈ) the error obeys ė = −k_t e exactly."""
    ref = MinJerk(p0=(0.0, 0.0), p1=(8.0, -6.0), t0=1.0, duration=12.0)
    p = np.array([1.5, 2.0])
    e0 = p - ref.at(0.0)[0]
    dt = 1e-3

    def f(t, p):
        pd, vd = ref.at(t)
        return tracking(p, pd, vd, k_t)

    for k in range(int(15.0 / dt)):  # RK4
        t = k * dt
        k1 = f(t, p)
        k2 = f(t + dt / 2, p + dt / 2 * k1)
        k3 = f(t + dt / 2, p + dt / 2 * k2)
        k4 = f(t + dt, p + dt * k3)
        p = p + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    err = p - ref.at(15.0)[0]
    assert np.allclose(err, e0 * math.exp(-k_t * 15.0), atol=1e-7)


def test_tracking_on_the_reference_is_feedforward():
    ref = MinJerk(p0=(0.0, 0.0), p1=(4.0, 2.0), t0=0.0, duration=5.0)
    pd, vd = ref.at(2.0)
    assert np.allclose(tracking(pd, pd, vd, 1.7), vd)


@settings(max_examples=40, deadline=None, database=None)
@given(g=st.floats(0, 1), vals=st.lists(st.floats(-5, 5), min_size=8, max_size=8))
def test_blend_is_affine_in_gamma(g, vals):
    uc, ut, ua, up = (np.array(vals[i:i + 2]) for i in range(0, 8, 2))
    u = blend(g, uc, ut, ua, up)
    assert np.allclose(u, g * uc + (1 - g) * ut + ua + up, atol=1e-12)
    assert np.allclose(blend(1.0, uc, ut, ua, up), uc + ua + up)
    assert np.allclose(blend(0.0, uc, ut, ua, up), ut + ua + up)
    # |u(γ₁) − u(γ₂)| = |γ₁ − γ₂| · |ū − u^track|: a small change of γ can only move u a little.
    assert np.linalg.norm(blend(g, uc, ut, ua, up) - blend(0.5, uc, ut, ua, up)) == pytest.approx(
        abs(g - 0.5) * np.linalg.norm(uc - ut), abs=1e-9)
