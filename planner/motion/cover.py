"""Points that cover a triangle mesh: the broad phase of the object clearance and near-tissue tests.

The object tests bound the distance to the surface by the distance to the nearest of a set of points minus a
cover radius: every point of the surface lies within that radius of a point of the set on the same face. With
the mesh's vertices alone, the radius is the longest edge, and one long edge (a flat underside or a side wall
made of slivers: 78 mm on the demo's tissue phantom) makes every bound loose by its length.

Every point of a triangle lies within its inradius of its boundary, so points along its edges at spacing s
cover it to inradius + s / 2: edges longer than the wanted spacing get points (per face), which covers a long
sliver at the cost of its length. A face still too wide for that (inradius + s / 2 above the spacing) is split
by longest-edge bisection, for the points only (the mesh is unchanged), until every piece is shorter than the
spacing, and the pieces' corners cover it: its cost grows with its area over the spacing squared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Most bisection rounds (each halves the longest edge of every piece it splits).
MAX_ROUNDS = 40


@dataclass(frozen=True)
class SurfaceCover:
    """Points on a mesh's surface and, per point, the faces it lies on.

    points : (n, 3) m; the mesh's vertices first (in order), then points on its long edges and wide faces.
    indptr, face_index : the faces of point i are ``face_index[indptr[i]:indptr[i + 1]]`` (a vertex: the faces
        through it; any other point: the face it was made for).
    radius : every point of the surface lies within this distance (m) of a point on the same face.
    """

    points: np.ndarray
    indptr: np.ndarray
    face_index: np.ndarray
    radius: float

    def faces_of(self, idx: np.ndarray) -> np.ndarray:
        """Sorted unique faces of the points ``idx``."""
        idx = np.asarray(idx, np.int64)
        start, count = self.indptr[idx], np.diff(self.indptr)[idx]
        pos = np.repeat(start - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
        return np.unique(self.face_index[pos])


def _longest_edge(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(index 0..2 of the longest edge (edge i runs from corner i to corner i+1), its length (m)) per triangle."""
    e = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)
    i = np.argmax(e, axis=1)
    return i, e[np.arange(len(tri)), i]


def _bisect(tri: np.ndarray) -> np.ndarray:
    """(2 m, 3, 3): each triangle split at the midpoint of its longest edge."""
    i, _ = _longest_edge(tri)
    n = np.arange(len(tri))
    a, b, c = tri[n, i], tri[n, (i + 1) % 3], tri[n, (i + 2) % 3]
    mid = 0.5 * (a + b)
    return np.concatenate([np.stack([a, mid, c], axis=1), np.stack([mid, b, c], axis=1)])


def _edge_points(tri: np.ndarray, face: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """(points (p, 3) inside the edges of ``tri`` (m, 3, 3) longer than ``spacing``, each edge cut into equal
    pieces <= spacing; their faces (p,))."""
    a, b = tri.reshape(-1, 3), tri[:, [1, 2, 0]].reshape(-1, 3)
    n = np.ceil(np.linalg.norm(b - a, axis=1) / spacing).astype(np.int64)  # pieces per edge
    owner = np.repeat(face, 3)
    k = np.maximum(n - 1, 0)  # points inside each edge
    e = np.repeat(np.arange(len(a)), k)
    j = np.arange(len(e)) - np.repeat(np.cumsum(k) - k, k) + 1  # 1 .. n-1 along each edge
    u = (j / n[e])[:, None]
    return a[e] + u * (b[e] - a[e]), owner[e]


def _corner_points(tri: np.ndarray, face: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(corners (p, 3) of the pieces of ``tri`` (m, 3, 3) bisected until every edge is <= ``spacing``, their faces
    (p,), the longest piece edge (m))."""
    points: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    longest = 0.0
    for _ in range(MAX_ROUNDS):
        if not len(tri):
            return (np.concatenate(points) if points else np.zeros((0, 3)),
                    np.concatenate(faces) if faces else np.zeros(0, np.int64), longest)
        _, e = _longest_edge(tri)
        done = e <= spacing
        if done.any():
            longest = max(longest, float(e[done].max()))
            points.append(tri[done].reshape(-1, 3))
            faces.append(np.repeat(face[done], 3))
        tri, face = _bisect(tri[~done]), np.tile(face[~done], 2)
    raise ValueError(f"surface_cover: faces still longer than {spacing} m after {MAX_ROUNDS} bisections")


def surface_cover(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> SurfaceCover:
    """The mesh's vertices (m) plus points on its long edges and inside its wide faces, to a cover radius <=
    ``spacing`` (m) (or the face's own, when smaller than the spacing: then only its vertices)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    if spacing <= 0 or not np.isfinite(spacing):
        raise ValueError(f"spacing must be a finite distance > 0 m, got {spacing!r}")
    tri = v[f]
    edges = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)  # (m, 3)
    twice_area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    perimeter = edges.sum(axis=1)
    inradius = np.divide(twice_area, perimeter, out=np.zeros(len(f)), where=perimeter > 0)  # a point face: 0
    gap = np.max(edges / np.ceil(np.maximum(edges, 1e-300) / spacing), axis=1)  # longest piece of an edge
    radius_f = np.minimum(edges.max(axis=1), inradius + gap / 2)  # covered by the vertices, or by edge points
    wide = radius_f > spacing
    slim = np.flatnonzero(~wide & (edges.max(axis=1) > spacing))
    P1, F1 = _edge_points(tri[slim], slim, spacing)
    P2, F2, longest = _corner_points(tri[wide], np.flatnonzero(wide), spacing)
    radius = max(float(np.max(radius_f, where=~wide, initial=0.0)), longest)
    P, F = np.concatenate([P1, P2]), np.concatenate([F1, F2])
    if len(P2):  # one point per corner position and face (neighbouring pieces share corners)
        key = np.unique(np.column_stack([F, np.round(P / (spacing * 1e-6))]), axis=0, return_index=True)[1]
        P, F = P[np.sort(key)], F[np.sort(key)]
    order = np.argsort(f.ravel(), kind="stable")  # vertex -> its faces, in face order
    counts = np.concatenate([np.bincount(f.ravel(), minlength=len(v)), np.ones(len(F), np.int64)])
    indptr = np.concatenate([[0], np.cumsum(counts)])
    return SurfaceCover(np.vstack([v, P]), indptr, np.concatenate([order // 3, F]), radius)
