"""Threshold tests on the distance to a point set: "is the nearest point of the set within limit[i] of P[i]?".

The planner asks this for every sample of every certified motion (the shapes' centres against the object's
covering points, :mod:`planner.motion.cover`) and of every timed segment (the probe against the tissue), about
half a million points for a 120-patch plan, mostly in calls of a few hundred points. A k-d tree query costs
~10 us per point at tens of millimetres from a curved surface (the search visits many leaves) and ~40 us per call.

:class:`DistanceCells` answers most points without a query: a grid of cubic cells over the set's bounding box
widened by ``reach`` holds, per cell, the exact distance from the cell's centre to the nearest point of the set,
computed (by the k-d tree, all missing cells of a call at once) the first time a point falls in it. The distance
to the nearest point is 1-Lipschitz, so for P in a cell with centre c, d(P) lies within |P - c| of d(c): P is
within the limit when d(c) + |P - c| <= limit, beyond it when d(c) - |P - c| > limit. A point outside the grid is
more than ``reach`` from every point of the set. Only the rest (within |P - c| of the limit, or outside the grid
with a limit >= reach) are queried exactly; a position that is not finite is refused. The answers are those of
the exact query, point for point (both sides of each test keep 1e-12 m of slack, as the exact comparison's
rounding).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

if TYPE_CHECKING:
    from robots.typing import ArrayLike

#: cell edge (m): a point within half a cell diagonal (3.5 mm) of its limit is queried exactly
CELL = 0.004
#: the grid reaches this far (m) beyond the point set's bounding box
REACH = 0.1
#: most cells (each 8 bytes, allocated at once, filled on first use): a larger box gets larger cells
MAX_CELLS = 2_000_000

_FAR, _NEAR, _OPEN, _MISSING = 0, 1, 2, 3


@njit(cache=True)
def _classify(P, limit, centre, bound, origin, h, shape, dist, reach, state, missing):  # pragma: no cover - compiled
    """state[i] = _NEAR / _FAR / _OPEN / _MISSING (its cell not yet computed: listed in ``missing``) for P[i]
    against limit[i]; _FAR at once where |P[i] - centre| > bound[i] (the caller's bounding-sphere test).
    Returns the number of missing entries written."""
    n_missing = 0
    for i in range(P.shape[0]):
        x, y, z = P[i, 0], P[i, 1], P[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            state[i] = _OPEN
            continue
        dx, dy, dz = x - centre[0], y - centre[1], z - centre[2]
        if not np.sqrt(dx * dx + dy * dy + dz * dz) <= bound[i]:
            state[i] = _FAR
            continue
        fx, fy, fz = (x - origin[0]) / h, (y - origin[1]) / h, (z - origin[2]) / h
        if fx < 0 or fy < 0 or fz < 0 or fx >= shape[0] or fy >= shape[1] or fz >= shape[2]:
            state[i] = _FAR if limit[i] < reach else _OPEN
            continue
        ix, iy, iz = int(fx), int(fy), int(fz)
        c = (ix * shape[1] + iy) * shape[2] + iz
        d = dist[c]
        if np.isnan(d):
            state[i] = _MISSING
            missing[n_missing] = c
            n_missing += 1
            continue
        gx = x - (origin[0] + (ix + 0.5) * h)
        gy = y - (origin[1] + (iy + 0.5) * h)
        gz = z - (origin[2] + (iz + 0.5) * h)
        gap = np.sqrt(gx * gx + gy * gy + gz * gz)
        if d + gap <= limit[i] - 1e-12:
            state[i] = _NEAR
        elif d - gap > limit[i] + 1e-12:
            state[i] = _FAR
        else:
            state[i] = _OPEN
    return n_missing


class DistanceCells:
    """Exact threshold tests on the distance to the points of ``tree`` (a scipy cKDTree), see the module docstring.

    cell, reach : cell edge and the grid's reach beyond the points' bounding box (m); the cell grows when the box
    would need more than ``max_cells`` cells.
    """

    def __init__(self, tree: Any, cell: float = CELL, reach: float = REACH, max_cells: int = MAX_CELLS):
        pts = np.asarray(tree.data, float)
        lo, hi = pts.min(axis=0) - reach, pts.max(axis=0) + reach
        h = max(float(cell), float(np.prod(hi - lo) / max_cells) ** (1 / 3))
        shape = np.ceil((hi - lo) / h).astype(np.int64)
        while int(np.prod(shape)) > max_cells:  # the rounding up of every side
            h *= 1.01
            shape = np.ceil((hi - lo) / h).astype(np.int64)
        self.tree, self.origin, self.cell, self.reach, self.shape = tree, lo, h, float(reach), shape
        self._dist = np.full(int(np.prod(shape)), np.nan)
        self.filled = 0  # cells computed so far
        self.queried = 0  # points decided by an exact query

    def within(self, P: np.ndarray, limit: ArrayLike, centre: ArrayLike = (0.0, 0.0, 0.0),
               bound: ArrayLike = np.inf) -> np.ndarray:
        """Bool array of P's leading shape: the nearest point of the set lies within ``limit`` (m; broadcast to
        that shape) of the positions P (..., 3) m. Positions farther than ``bound`` (broadcast likewise) from
        ``centre`` (3,) are False at once (a bounding-sphere test the caller would make first)."""
        P = np.asarray(P, float)
        lead = P.shape[:-1]
        P = np.ascontiguousarray(P.reshape(-1, 3))
        limit = np.ascontiguousarray(np.broadcast_to(np.asarray(limit, float), lead).reshape(-1))
        bound = np.ascontiguousarray(np.broadcast_to(np.asarray(bound, float), lead).reshape(-1))
        centre = np.asarray(centre, float)
        state, missing = np.empty(len(P), np.int8), np.empty(len(P), np.int64)
        args = (self.origin, self.cell, self.shape, self._dist, self.reach, state, missing)
        n_missing = _classify(P, limit, centre, bound, *args)
        if n_missing:
            new = np.unique(missing[:n_missing])
            centres = (np.column_stack(np.unravel_index(new, tuple(self.shape))) + 0.5) * self.cell + self.origin
            self._dist[new] = self.tree.query(centres)[0]
            self.filled += len(new)
            _classify(P, limit, centre, bound, *args)
        near = state == _NEAR
        open_ = np.flatnonzero(state == _OPEN)
        if open_.size:
            bad = open_[~np.all(np.isfinite(P[open_]), axis=1)]
            if bad.size:
                raise ValueError(f"DistanceCells.within: position {int(bad[0])} = {P[bad[0]].tolist()} is not "
                                 f"finite ({bad.size} such); give finite positions in metres")
            lim = limit[open_]
            d, _ = self.tree.query(P[open_], distance_upper_bound=float(np.max(lim, initial=0.0)) * (1 + 1e-9) + 1e-12)
            near[open_] = d <= lim  # beyond the bound: inf
            self.queried += open_.size
        return near.reshape(lead)
