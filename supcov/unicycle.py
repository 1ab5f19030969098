"""Unicycle kinematics and feedback linearisation (method §9).

State convention: ``(x, y, θ)`` in m, m, rad, stacked as ``(N, 3)``.  The
control point is the look-ahead point ``p = (x + L cos θ, y + L sin θ)``;
commands are ``(v, ω)`` in m/s and rad/s, stacked as ``(N, 2)``.
"""

from __future__ import annotations

import math

import numpy as np

def control_point(state: np.ndarray, look_ahead: float) -> np.ndarray:
    """Control points of ``state`` (..., 3) with look-ahead ``L`` (m), shape (..., 2)."""
    th = state[..., 2]
    out = np.empty(state.shape[:-1] + (2,))
    out[..., 0] = state[..., 0] + look_ahead * np.cos(th)
    out[..., 1] = state[..., 1] + look_ahead * np.sin(th)
    return out


def body_from_control(p: np.ndarray, theta: float, look_ahead: float) -> np.ndarray:
    """Body state (x, y, θ) whose control point is ``p``."""
    return np.array([p[0] - look_ahead * math.cos(theta), p[1] - look_ahead * math.sin(theta), theta])


def feedback_linearise(u: np.ndarray, theta: float, look_ahead: float) -> tuple[float, float]:
    """(v, ω) that make the control point move with velocity ``u`` (m/s).

    v = cos θ u_x + sin θ u_y,  ω = (−sin θ u_x + cos θ u_y)/L.
    """
    c, s = math.cos(theta), math.sin(theta)
    ux, uy = float(u[0]), float(u[1])
    return c * ux + s * uy, (-s * ux + c * uy) / look_ahead


def saturate(v: float, omega: float, v_max: float, omega_max: float) -> tuple[float, float]:
    """Scale (v, ω) by one factor ≤ 1 so |v| ≤ v_max and |ω| ≤ ω_max; the direction of u is kept."""
    scale = 1.0
    if abs(v) > v_max:
        scale = v_max / abs(v)
    if abs(omega) * scale > omega_max:
        scale = omega_max / abs(omega)
    return v * scale, omega * scale


_TWO_PI = 2.0 * math.pi


def integrate_arc(state: np.ndarray, cmd: np.ndarray, dt: float) -> np.ndarray:
    """Exact integration of ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω for constant (v, ω) over ``dt`` s.

    ``state`` (N, 3), ``cmd`` (N, 2); returns the new (N, 3) state (θ wrapped to [−π, π)).
    Along the arc the displacement is v·dt·sinc(ω dt/2) in the direction θ + ω dt/2,
    which is exact for every ω, including ω = 0.

    Robot by robot in Python floats: a team has a handful of robots, and two dozen numpy calls
    on (N,) arrays cost several times more than the arithmetic up to N ≈ 30; at N = 100 the
    loop costs ~0.1 ms a tick, a few per cent of the agents' own work.  The operations are
    the element-wise ones of the numpy form this replaced, in the same order; on the project's
    machines the two agree to the bit (random states, ω = 0 included: numpy's float64 sin and
    cos are libm's there).  Either way the world process runs this same function, so lockstep
    equals ``supcov sim``.
    """
    rows = []
    for (x, y, th), (v, w) in zip(state.tolist(), cmd.tolist()):
        half = 0.5 * dt * w
        # sin(x)/x, = 1 at x = 0.
        chord = v * dt * (math.sin(half) / half if half != 0.0 else 1.0)
        mid = th + half
        wrapped = (mid + half + math.pi) % _TWO_PI - math.pi
        if wrapped >= math.pi:  # rounding can land on +π
            wrapped -= _TWO_PI
        rows.append((x + chord * math.cos(mid), y + chord * math.sin(mid), wrapped))
    return np.array(rows, dtype=float).reshape(state.shape)
