"""Tracking, avoidance and proximity laws and the continuous blend (method §4–7).

All positions are control points in metres; every ``u`` is a velocity of the
control point in m/s.  Neighbour positions are stacked as ``(M, 2)`` arrays.
"""

from __future__ import annotations

import numpy as np

# At or within this fraction (of the squared radius) of a barrier's singular radius —
# reachable only from a start that broke the precondition, or in the last 0.05 % of the
# band — the barrier is evaluated there: huge but finite, so the saturated command
# points straight out of the violation instead of overflowing.
_BARRIER_FLOOR = 1e-3


def tracking(p: np.ndarray, pd: np.ndarray, vd: np.ndarray, k_t: float) -> np.ndarray:
    """u^track = ṗ^d − k_t (p − p^d)."""
    return np.array([vd[0] - k_t * (p[0] - pd[0]), vd[1] - k_t * (p[1] - pd[1])])


def avoidance_value(d2: np.ndarray, r_a: float, big_r_a: float) -> np.ndarray:
    """v_ij = (min{0, (d² − R_a²)/(d² − r_a²)})², zero beyond R_a (method §6)."""
    d2 = np.maximum(d2, r_a * r_a * (1.0 + _BARRIER_FLOOR))
    ratio = np.minimum(0.0, (d2 - big_r_a ** 2) / (d2 - r_a ** 2))
    return ratio * ratio


def avoidance_gradient(p: np.ndarray, others: np.ndarray, r_a: float, big_r_a: float) -> np.ndarray:
    """Σ_j ∂v_ij/∂p_i over ``others`` (M, 2): 4 (R_a² − r_a²)(d² − R_a²)/(d² − r_a²)³ (p_i − p_j)."""
    if len(others) == 0:
        return np.zeros(2)  # fresh: callers may scale it in place
    diff = p - others
    d2 = np.einsum("ij,ij->i", diff, diff)
    active = d2 < big_r_a * big_r_a
    if not active.any():
        return np.zeros(2)
    diff, d2 = diff[active], d2[active]
    d2c = np.maximum(d2, r_a * r_a * (1.0 + _BARRIER_FLOOR))
    coef = 4.0 * (big_r_a ** 2 - r_a ** 2) * (d2c - big_r_a ** 2) / (d2c - r_a ** 2) ** 3
    return coef @ diff


def proximity_value(d2: float, r_p: float, big_r_p: float) -> float:
    """w_i = (max{0, (d² − r_p²)/(R_p² − d²)})², zero inside r_p (method §7)."""
    d2 = min(d2, big_r_p * big_r_p * (1.0 - _BARRIER_FLOOR))
    ratio = max(0.0, (d2 - r_p * r_p) / (big_r_p * big_r_p - d2))
    return ratio * ratio


def proximity_gradient(p: np.ndarray, ps: np.ndarray, r_p: float, big_r_p: float) -> np.ndarray:
    """∂w_i/∂p_i = 4 (R_p² − r_p²)(d² − r_p²)/(R_p² − d²)³ (p_i − p_s) for r_p < d, else 0."""
    gx, gy = proximity_gradient_xy(float(p[0]), float(p[1]), float(ps[0]), float(ps[1]), r_p, big_r_p)
    return np.array([gx, gy])


def proximity_gradient_xy(px: float, py: float, psx: float, psy: float, r_p: float,
                          big_r_p: float) -> tuple[float, float]:
    """:func:`proximity_gradient` at p = (px, py), p_s = (psx, psy) (m), as two floats (the agent's hot path)."""
    dx, dy = px - psx, py - psy
    d2 = dx * dx + dy * dy
    if d2 <= r_p * r_p:
        return 0.0, 0.0
    d2c = min(d2, big_r_p * big_r_p * (1.0 - _BARRIER_FLOOR))
    coef = 4.0 * (big_r_p ** 2 - r_p ** 2) * (d2c - r_p ** 2) / (big_r_p ** 2 - d2c) ** 3
    return coef * dx, coef * dy


def blend(gamma: float, u_cov: np.ndarray, u_track: np.ndarray,
          u_avoid: np.ndarray, u_prox: np.ndarray) -> np.ndarray:
    """u = γ ū + (1 − γ) u^track + u^avoid + u^prox (method §4); a new (2,) array."""
    return np.array([gamma * u_cov[0] + (1.0 - gamma) * u_track[0] + u_avoid[0] + u_prox[0],
                     gamma * u_cov[1] + (1.0 - gamma) * u_track[1] + u_avoid[1] + u_prox[1]])
