"""Unicycle kinematics, feedback linearisation and exact arc integration (method §9)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supcov.unicycle import body_from_control, control_point, feedback_linearise, integrate_arc, saturate

angle = st.floats(-math.pi, math.pi)
vel = st.floats(-3, 3)
look = st.floats(0.05, 1.0)


def control_point_velocity(theta, v, omega, L):
    """ṗ for p = (x + L cos θ, y + L sin θ) under ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω."""
    return np.array([v * math.cos(theta) - L * omega * math.sin(theta),
                     v * math.sin(theta) + L * omega * math.cos(theta)])


@settings(max_examples=60, deadline=None, database=None)
@given(x=st.floats(-50, 50), y=st.floats(-50, 50), th=angle, L=look)
def test_control_point_round_trip(x, y, th, L):
    s = np.array([x, y, th])
    p = control_point(s, L)
    assert math.hypot(p[0] - x, p[1] - y) == pytest.approx(L)
    assert np.allclose(body_from_control(p, th, L), s, atol=1e-12)
    stacked = control_point(np.array([s, s + (1.0, 0.0, 0.0)]), L)
    assert stacked.shape == (2, 2) and np.allclose(stacked[1] - stacked[0], (1.0, 0.0))


@settings(max_examples=80, deadline=None, database=None)
@given(th=angle, ux=vel, uy=vel, L=look)
def test_feedback_linearisation_identity(th, ux, uy, L):
    """The (v, ω) it returns make the control point move with velocity exactly u (instantaneously)."""
    v, omega = feedback_linearise(np.array([ux, uy]), th, L)
    assert np.allclose(control_point_velocity(th, v, omega, L), (ux, uy), atol=1e-12)


def drive(state, u, dt, T, L):
    """Re-linearise every dt for a constant control-point velocity u and integrate exactly."""
    s = np.array([state], dtype=float)
    for _ in range(int(round(T / dt))):
        v, w = feedback_linearise(u, s[0, 2], L)
        s = integrate_arc(s, np.array([[v, w]]), dt)
    return s[0]


@pytest.mark.parametrize("theta0, u", [(0.3, (0.6, -0.4)), (2.5, (-0.2, 0.9)), (-1.0, (0.5, 0.5)),
                                       (math.pi / 2, (1.0, 0.0))])
def test_control_point_velocity_converges_to_u_as_dt_shrinks(theta0, u):
    """One step: (p(t+dt) − p(t))/dt − u = O(dt); over a horizon: p(T) − (p₀ + uT) = O(dt)."""
    L = 0.3
    u = np.array(u)
    s0 = np.array([1.0, 2.0, theta0])
    p0 = control_point(s0, L)
    step_err, path_err = [], []
    for dt in (0.02, 0.002):
        v, w = feedback_linearise(u, theta0, L)
        s1 = integrate_arc(s0[None], np.array([[v, w]]), dt)[0]
        step_err.append(np.linalg.norm((control_point(s1, L) - p0) / dt - u))
        sT = drive(s0, u, dt, 1.0, L)
        path_err.append(np.linalg.norm(control_point(sT, L) - (p0 + u * 1.0)))
    for err in (step_err, path_err):
        assert err[1] < err[0]
        assert err[0] / err[1] == pytest.approx(10.0, rel=0.3)  # ∝ dt
    assert step_err[1] < 0.01 * np.linalg.norm(u) and path_err[1] < 0.01 * np.linalg.norm(u)


# --- saturation --------------------------------------------------------------------------

@settings(max_examples=150, deadline=None, database=None)
@given(th=angle, ux=st.floats(-20, 20), uy=st.floats(-20, 20), L=look,
       v_max=st.floats(0.1, 2.0), w_max=st.floats(0.5, 6.0))
def test_saturation_keeps_direction_and_respects_limits(th, ux, uy, L, v_max, w_max):
    u = np.array([ux, uy])
    v, w = feedback_linearise(u, th, L)
    vs, ws = saturate(v, w, v_max, w_max)
    assert abs(vs) <= v_max * (1 + 1e-12) and abs(ws) <= w_max * (1 + 1e-12)
    # One factor for both: (vs, ws) = c (v, ω) with 0 < c ≤ 1 ...
    if v or w:
        c = vs / v if abs(v) >= abs(w) else ws / w
        assert 0 < c <= 1 + 1e-12
        assert vs == pytest.approx(c * v, abs=1e-12) and ws == pytest.approx(c * w, abs=1e-12)
        # ... so the control point still moves along u, never against it ...
        pdot = control_point_velocity(th, vs, ws, L)
        assert np.allclose(pdot, c * u, atol=1e-9 * (1 + np.linalg.norm(u)))
        # ... and the factor is the largest allowed: unchanged inside the limits, else one limit is met.
        if abs(v) <= v_max and abs(w) <= w_max:
            assert (vs, ws) == (v, w)
        else:
            assert math.isclose(abs(vs), v_max, rel_tol=1e-12) or math.isclose(abs(ws), w_max, rel_tol=1e-12)
    else:
        assert (vs, ws) == (0.0, 0.0)


# --- exact arc integration ----------------------------------------------------------------

def circle(state, v, w, t):
    x, y, th = state
    if w == 0.0:
        return np.array([x + v * t * math.cos(th), y + v * t * math.sin(th), th])
    return np.array([x + v / w * (math.sin(th + w * t) - math.sin(th)),
                     y - v / w * (math.cos(th + w * t) - math.cos(th)), th + w * t])


def rk4(state, v, w, t, n=2000):
    s = np.array(state, dtype=float)
    f = lambda s: np.array([v * math.cos(s[2]), v * math.sin(s[2]), w])  # noqa: E731
    h = t / n
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + h / 2 * k1)
        k3 = f(s + h / 2 * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def wrap_diff(a, b):
    return (a - b + math.pi) % (2 * math.pi) - math.pi


@settings(max_examples=60, deadline=None, database=None)
@given(x=st.floats(-10, 10), y=st.floats(-10, 10), th=angle, v=vel,
       w=st.one_of(st.just(0.0), st.floats(1e-3, 6), st.floats(-6, -1e-3)), dt=st.floats(0.001, 2.0))
def test_integrate_arc_matches_the_analytic_circle(x, y, th, v, w, dt):
    # (|ω| < 10⁻³ is left to the tiny-ω test: the textbook v/ω form itself cancels badly there.)
    s0 = np.array([x, y, th])
    out = integrate_arc(s0[None], np.array([[v, w]]), dt)[0]
    ref = circle(s0, v, w, dt)
    assert np.allclose(out[:2], ref[:2], atol=1e-9)
    assert abs(wrap_diff(out[2], ref[2])) <= 1e-12


@pytest.mark.parametrize("v, w, dt", [(1.0, 4.0, 0.05), (0.7, -2.0, 1.5), (-0.5, 0.3, 3.0), (1.0, 0.0, 2.0)])
def test_integrate_arc_matches_fine_runge_kutta(v, w, dt):
    s0 = np.array([0.4, -1.2, 2.9])
    out = integrate_arc(s0[None], np.array([[v, w]]), dt)[0]
    ref = rk4(s0, v, w, dt)
    assert np.allclose(out[:2], ref[:2], atol=1e-10)
    assert abs(wrap_diff(out[2], ref[2])) <= 1e-12


def test_integrate_arc_straight_and_tiny_turn_rate():
    s0 = np.array([[1.0, 2.0, 0.7]])
    straight = integrate_arc(s0, np.array([[2.0, 0.0]]), 0.5)[0]
    assert np.allclose(straight, (1.0 + math.cos(0.7), 2.0 + math.sin(0.7), 0.7), atol=1e-15)
    # A tiny ω is continuous with ω = 0 (no 0/0 blow-up in v/ω).
    for w in (1e-300, 1e-12, -1e-9):
        tiny = integrate_arc(s0, np.array([[2.0, w]]), 0.5)[0]
        assert np.isfinite(tiny).all()
        assert np.allclose(tiny[:2], straight[:2], atol=2 * abs(w) + 1e-15)
    # Turning on the spot.
    spin = integrate_arc(s0, np.array([[0.0, 3.0]]), 0.5)[0]
    assert np.allclose(spin[:2], s0[0, :2]) and spin[2] == pytest.approx(0.7 + 1.5)


def test_integrate_arc_full_circle_and_composition():
    s0 = np.array([[3.0, -1.0, 0.2]])
    w = 2.0
    full = integrate_arc(s0, np.array([[1.5, w]]), 2 * math.pi / w)[0]
    assert np.allclose(full[:2], s0[0, :2], atol=1e-12)
    # Exactness ⇒ the flow composes: two half steps equal one full step.
    rng = np.random.default_rng(4)
    states = np.column_stack([rng.uniform(-5, 5, (50, 2)), rng.uniform(-math.pi, math.pi, 50)])
    cmds = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-5, 5, 50)])
    one = integrate_arc(states, cmds, 0.8)
    two = integrate_arc(integrate_arc(states, cmds, 0.4), cmds, 0.4)
    assert np.allclose(one[:, :2], two[:, :2], atol=1e-12)
    assert np.allclose(wrap_diff(one[:, 2], two[:, 2]), 0.0, atol=1e-12)
    # The input is not modified and every robot is integrated independently.
    assert states.shape == (50, 3)
    single = integrate_arc(states[7:8], cmds[7:8], 0.8)
    assert np.allclose(single, one[7:8])


@settings(max_examples=100, deadline=None, database=None)
@given(th=st.floats(-50, 50), w=st.floats(-20, 20), dt=st.floats(0.0, 3.0))
def test_integrate_arc_wraps_heading(th, w, dt):
    out = integrate_arc(np.array([[0.0, 0.0, th]]), np.array([[1.0, w]]), dt)[0, 2]
    assert -math.pi <= out <= math.pi
    assert abs(wrap_diff(out, th + w * dt)) <= 1e-9


def test_integrate_arc_heading_is_in_half_open_interval():
    """The docstring promises θ ∈ [−π, π).  Headings landing a few ulps below −π come out as +π."""
    # Start just below −π (what an upstream −π − ε would give), and from in-range headings with
    # turn rates that land within a few ulps of −π.
    rng = np.random.default_rng(5)
    dt = 0.05
    th0 = rng.uniform(-math.pi, math.pi, 20000)
    w = (-math.pi + rng.uniform(-2e-15, 2e-15, th0.size) - th0) / dt
    states = np.column_stack([np.zeros((th0.size, 2)), th0])
    states = np.vstack([states, [0.0, 0.0, np.nextafter(-math.pi, -4.0)]])
    cmds = np.column_stack([np.ones(len(states)), np.append(w, 0.0)])
    out = integrate_arc(states, cmds, dt)[:, 2]
    assert (out >= -math.pi).all() and (out < math.pi).all()
