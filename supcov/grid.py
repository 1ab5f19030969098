"""Discretisation of the domain D (method §10).

Array convention, used by every field array in the project: a field is a
float64 array of shape ``(ny, nx)``; row ``i`` is the y index and column ``j``
the x index.  Cell ``(i, j)`` has centre ``(x0 + (j + 0.5) h, y0 + (i + 0.5) h)``
in metres.  Positions are ``(..., 2)`` arrays of ``(x, y)`` in metres.

Integrals over D are cell sums times ``h**2``.  The importance density φ is a
field that is zero outside the domain polygon and inside holes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Window(NamedTuple):
    """A rectangular block of cells: rows ``i0:i1``, columns ``j0:j1`` (a tuple: cheap on hot paths)."""

    i0: int
    i1: int
    j0: int
    j1: int

    @property
    def rows(self) -> slice:
        return slice(self.i0, self.i1)

    @property
    def cols(self) -> slice:
        return slice(self.j0, self.j1)

    @property
    def index(self) -> tuple[slice, slice]:
        return (slice(self.i0, self.i1), slice(self.j0, self.j1))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.i1 - self.i0, self.j1 - self.j0)

    @property
    def empty(self) -> bool:
        return self.i1 <= self.i0 or self.j1 <= self.j0

    def intersect(self, other: "Window") -> "Window":
        return Window(max(self.i0, other.i0), min(self.i1, other.i1),
                      max(self.j0, other.j0), min(self.j1, other.j1))


class Grid:
    """Square cells of side ``h`` (m) over the box ``[x0, x1] × [y0, y1]`` (m)."""

    def __init__(self, x0: float, y0: float, x1: float, y1: float, h: float):
        if not (h > 0 and x1 > x0 and y1 > y0):
            raise ValueError("grid needs h > 0 and a box with positive size")
        nx = (x1 - x0) / h
        ny = (y1 - y0) / h
        if abs(nx - round(nx)) > 1e-6 or abs(ny - round(ny)) > 1e-6:
            raise ValueError(f"box {x1 - x0} m × {y1 - y0} m is not a whole number of {h} m cells")
        self.x0, self.y0, self.x1, self.y1, self.h = float(x0), float(y0), float(x1), float(y1), float(h)
        self.nx, self.ny = int(round(nx)), int(round(ny))
        self.xc = self.x0 + (np.arange(self.nx) + 0.5) * self.h  # (nx,) cell centre x, m
        self.yc = self.y0 + (np.arange(self.ny) + 0.5) * self.h  # (ny,) cell centre y, m
        self.cell_area = self.h * self.h  # m²
        self._inv_h = 1.0 / self.h

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def full(self) -> Window:
        return Window(0, self.ny, 0, self.nx)

    def centres(self) -> np.ndarray:
        """All cell centres as an ``(ny, nx, 2)`` array, m."""
        xx, yy = np.meshgrid(self.xc, self.yc)
        return np.stack([xx, yy], axis=-1)

    def window(self, xmin: float, ymin: float, xmax: float, ymax: float) -> Window:
        """Cells whose centres lie in the box ``[xmin, xmax] × [ymin, ymax]`` (m), clipped to the grid."""
        inv, x0, y0 = self._inv_h, self.x0, self.y0
        j0 = max(0, math.ceil((xmin - x0) * inv - 0.5))
        j1 = min(self.nx, math.floor((xmax - x0) * inv - 0.5) + 1)
        i0 = max(0, math.ceil((ymin - y0) * inv - 0.5))
        i1 = min(self.ny, math.floor((ymax - y0) * inv - 0.5) + 1)
        return Window(i0, i1 if i1 > i0 else i0, j0, j1 if j1 > j0 else j0)

    def disk_window(self, x: float, y: float, r: float) -> Window:
        """Bounding window of the disk of radius ``r`` (m) around ``(x, y)``."""
        return self.window(x - r, y - r, x + r, y + r)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """Index ``(i, j)`` of the cell containing ``(x, y)``, clipped to the grid."""
        j = min(self.nx - 1, max(0, int((x - self.x0) / self.h)))
        i = min(self.ny - 1, max(0, int((y - self.y0) / self.h)))
        return i, j


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: which of ``points`` (..., 2) lie inside ``polygon`` (K, 2)."""
    px = points[..., 0]
    py = points[..., 1]
    inside = np.zeros(px.shape, dtype=bool)
    xs, ys = polygon[:, 0], polygon[:, 1]
    xe, ye = np.roll(xs, -1), np.roll(ys, -1)
    for ax, ay, bx, by in zip(xs, ys, xe, ye):
        if ay == by:
            continue
        crosses = (ay > py) != (by > py)
        x_at = ax + (py - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (px < x_at)
    return inside


def distance_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Euclidean distance (m) from each of ``points`` (..., 2) to the polyline ``path`` (K, 2)."""
    best = np.full(points.shape[:-1], np.inf)
    if len(path) == 1:
        return np.linalg.norm(points - path[0], axis=-1)
    for a, b in zip(path[:-1], path[1:]):
        ab = b - a
        denom = float(ab @ ab)
        if denom == 0.0:
            d = np.linalg.norm(points - a, axis=-1)
        else:
            t = np.clip(((points - a) @ ab) / denom, 0.0, 1.0)
            d = np.linalg.norm(points - (a + t[..., None] * ab), axis=-1)
        best = np.minimum(best, d)
    return best
