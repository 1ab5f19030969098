"""Reference trajectories sent as parameters (method §5): minimum-jerk deployment and polylines."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from supcov.reference import MINJERK_PEAK, MinJerk, Polyline, minjerk_duration

coord = st.floats(-50, 50)


@settings(max_examples=60, deadline=None, database=None)
@given(x0=coord, y0=coord, x1=coord, y1=coord, t0=st.floats(-10, 1000),
       v_ref=st.floats(0.1, 3.0), t_min=st.floats(0.1, 10.0))
def test_minjerk_endpoints_speed_and_hold(x0, y0, x1, y1, t0, v_ref, t_min):
    dist = math.hypot(x1 - x0, y1 - y0)
    T = minjerk_duration(dist, v_ref, t_min)
    assert T >= t_min and T >= MINJERK_PEAK * dist / v_ref * (1 - 1e-12)
    ref = MinJerk(p0=(x0, y0), p1=(x1, y1), t0=t0, duration=T)
    assert ref.t_end == pytest.approx(t0 + T)
    assert ref.target == (x1, y1)
    # Held at p0 before t0 (the γ ramp) and at p1 after the end, with zero velocity.
    for t in (t0 - 100.0, t0 - 1e-3, t0):
        p, v = ref.at(t)
        assert np.allclose(p, (x0, y0), atol=1e-9) and np.allclose(v, 0.0, atol=1e-12)
    for t in (ref.t_end, ref.t_end + 1e-3, ref.t_end + 100.0):
        p, v = ref.at(t)
        assert np.allclose(p, (x1, y1), atol=1e-9) and np.allclose(v, 0.0, atol=1e-12)
    # Zero velocity at both ends from inside, too (the profile is C¹ with its holds).
    eps = 1e-6 * T
    assert np.linalg.norm(ref.at(t0 + eps)[1]) <= 1e-9 * (1 + dist / T)
    assert np.linalg.norm(ref.at(ref.t_end - eps)[1]) <= 1e-9 * (1 + dist / T)
    # Peak speed ≤ v_ref, reached at mid-time when the distance sets the duration.
    ts = t0 + np.linspace(0, T, 1001)
    speeds = np.array([np.linalg.norm(ref.at(t)[1]) for t in ts])
    assert speeds.max() <= v_ref * (1 + 1e-9)
    if T > t_min * (1 + 1e-9):
        assert np.linalg.norm(ref.at(t0 + T / 2)[1]) == pytest.approx(v_ref, rel=1e-9)


@settings(max_examples=40, deadline=None, database=None)
@given(x0=coord, y0=coord, x1=coord, y1=coord, t0=st.floats(0, 100), T=st.floats(0.5, 60))
def test_minjerk_velocity_is_derivative_of_position(x0, y0, x1, y1, t0, T):
    ref = MinJerk(p0=(x0, y0), p1=(x1, y1), t0=t0, duration=T)
    dist = math.hypot(x1 - x0, y1 - y0)
    h = 1e-5 * T
    for f in np.linspace(0.02, 0.98, 13):
        t = t0 + f * T
        fd = (ref.at(t + h)[0] - ref.at(t - h)[0]) / (2 * h)
        assert np.allclose(ref.at(t)[1], fd, rtol=1e-6, atol=1e-6 * (1 + dist / T) + 1e-8 / T)


@settings(max_examples=40, deadline=None, database=None)
@given(x0=coord, y0=coord, x1=coord, y1=coord, T=st.floats(0.5, 60))
def test_minjerk_moves_monotonically_along_the_segment(x0, y0, x1, y1, T):
    assume(math.hypot(x1 - x0, y1 - y0) > 1e-3)
    ref = MinJerk(p0=(x0, y0), p1=(x1, y1), t0=0.0, duration=T)
    d = np.array([x1 - x0, y1 - y0])
    prog = []
    for t in np.linspace(-1, T + 1, 301):
        p, v = ref.at(t)
        rel = p - (x0, y0)
        # On the straight segment p0 → p1 ...
        assert abs(rel[0] * d[1] - rel[1] * d[0]) <= 1e-9 * (1 + float(d @ d))
        # ... and the velocity never points backwards.
        assert float(v @ d) >= -1e-12
        prog.append(float(rel @ d) / float(d @ d))
    assert np.all(np.diff(prog) >= -1e-12)
    assert prog[0] == pytest.approx(0.0, abs=1e-12) and prog[-1] == pytest.approx(1.0, abs=1e-12)


def test_minjerk_zero_duration_is_a_step():
    ref = MinJerk(p0=(0.0, 0.0), p1=(3.0, 4.0), t0=2.0, duration=0.0)
    assert np.allclose(ref.at(1.999)[0], (0, 0))
    p, v = ref.at(2.0)
    assert np.allclose(p, (3, 4)) and not v.any()


def test_minjerk_short_move_uses_t_min():
    assert minjerk_duration(0.1, 0.8, 2.0) == 2.0
    assert minjerk_duration(10.0, 0.8, 2.0) == pytest.approx(1.875 * 10.0 / 0.8)


def test_minjerk_parameters_are_plain_floats():
    ref = MinJerk(p0=np.array([1, 2]), p1=[3, 4], t0=0.0, duration=1.0)
    assert ref.p0 == (1.0, 2.0) and ref.p1 == (3.0, 4.0)
    assert all(type(x) is float for x in ref.p0 + ref.p1)


@settings(max_examples=40, deadline=None, database=None)
@given(seed=st.integers(0, 10_000), k=st.integers(2, 6), speed=st.floats(0.1, 3.0), t0=st.floats(-5, 50))
def test_polyline_constant_speed_along_waypoints(seed, k, speed, t0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-20, 20, (k, 2))
    ref = Polyline(points=tuple(map(tuple, pts)), t0=t0, speed=speed)
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    assert ref.length == pytest.approx(length)
    assert ref.t_end == pytest.approx(t0 + length / speed)
    assert np.allclose(ref.target, pts[-1])
    p, v = ref.at(t0 - 1.0)
    assert np.allclose(p, pts[0]) and not v.any()
    p, v = ref.at(ref.t_end + 1.0)
    assert np.allclose(p, pts[-1]) and not v.any()
    ts = np.linspace(t0, ref.t_end, 400)[1:-1]
    ps = np.array([ref.at(t)[0] for t in ts])
    vs = np.array([ref.at(t)[1] for t in ts])
    speeds = np.linalg.norm(vs, axis=1)
    assert np.allclose(speeds[speeds > 0], speed)
    # Arc length travelled grows at `speed`: distance between samples never exceeds speed·Δt.
    step = np.linalg.norm(np.diff(ps, axis=0), axis=1)
    assert (step <= speed * (ts[1] - ts[0]) * (1 + 1e-9) + 1e-9).all()


def test_polyline_single_point_and_repeated_point():
    ref = Polyline(points=((1.0, 2.0),), t0=0.0, speed=1.0)
    assert ref.length == 0.0 and np.allclose(ref.at(5.0)[0], (1, 2))
    ref = Polyline(points=((0.0, 0.0), (0.0, 0.0), (3.0, 0.0)), t0=0.0, speed=1.0)
    p, v = ref.at(1.5)
    assert np.allclose(p, (1.5, 0.0)) and np.allclose(v, (1.0, 0.0))
