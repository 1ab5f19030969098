"""Reference trajectories p^d(t) sent by a supervisor as parameters (method §5).

Every process evaluates p^d and ṗ^d itself from the same parameters, never from
samples.  Two kinds:

* :class:`MinJerk` — the deployment reference: held at ``p0`` until ``t0``, then
  the minimum-jerk quintic to ``p1`` over ``T`` s, then held at ``p1``.  ``T = 0``
  is a step to ``p1`` at ``t0`` (the discontinuous baseline's set-point).
* :class:`Polyline` — constant-speed motion along waypoints (lawnmower lanes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Peak speed of the minimum-jerk profile is 1.875 · distance / T.
MINJERK_PEAK = 1.875


@dataclass(frozen=True)
class MinJerk:
    p0: tuple[float, float]  # start, m
    p1: tuple[float, float]  # end (the target p̄), m
    t0: float                # start of motion, s
    duration: float          # T, s (≥ 0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "p0", (float(self.p0[0]), float(self.p0[1])))
        object.__setattr__(self, "p1", (float(self.p1[0]), float(self.p1[1])))

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    @property
    def target(self) -> tuple[float, float]:
        return self.p1

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(p^d(t), ṗ^d(t)) in m and m/s."""
        (x0, y0), (x1, y1) = self.p0, self.p1
        if t < self.t0:
            return np.array([x0, y0]), np.zeros(2)
        if t >= self.t0 + self.duration or self.duration <= 0.0:
            return np.array([x1, y1]), np.zeros(2)
        tau = (t - self.t0) / self.duration
        s = tau ** 3 * (10.0 + tau * (-15.0 + 6.0 * tau))
        ds = 30.0 * tau * tau * (1.0 - tau) ** 2 / self.duration
        return (np.array([x0 + s * (x1 - x0), y0 + s * (y1 - y0)]),
                np.array([ds * (x1 - x0), ds * (y1 - y0)]))


def minjerk_duration(distance: float, v_ref: float, t_min: float) -> float:
    """T = max(T_min, 1.875 · distance / v_ref): the peak speed stays ≤ v_ref (s)."""
    return max(t_min, MINJERK_PEAK * distance / v_ref)


@dataclass(frozen=True)
class Polyline:
    points: tuple[tuple[float, float], ...]  # waypoints, m (at least one)
    t0: float                                # time at the first waypoint, s
    speed: float                             # m/s, > 0

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float).reshape(-1, 2)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        object.__setattr__(self, "_pts", pts)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def length(self) -> float:
        return float(self._cum[-1])

    @property
    def t_end(self) -> float:
        return self.t0 + self.length / self.speed

    @property
    def target(self) -> tuple[float, float]:
        return tuple(self._pts[-1])

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        pts, cum = self._pts, self._cum
        s = (t - self.t0) * self.speed
        if s <= 0.0 or len(pts) == 1:
            return pts[0].copy(), np.zeros(2)
        if s >= cum[-1]:
            return pts[-1].copy(), np.zeros(2)
        k = int(np.searchsorted(cum, s, side="right")) - 1
        seg = pts[k + 1] - pts[k]
        length = cum[k + 1] - cum[k]
        direction = seg / length
        return pts[k] + direction * (s - cum[k]), direction * self.speed


Reference = MinJerk | Polyline


def distance(a, b) -> float:
    return math.hypot(float(a[0]) - float(b[0]), float(a[1]) - float(b[1]))
