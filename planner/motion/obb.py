"""Cheap geometry of collision primitives for the broad phases: bounding boxes, separating axes, point distances.

A primitive (box, cylinder along its z axis, sphere) inflated by a distance lies inside the box with its
frame and the half extents :func:`half_extents` gives. Two boxes are disjoint exactly when one of 15 axes
(the 3 + 3 face normals and the 9 edge cross products) separates them (Gottschalk et al., "OBBTree", 1996;
Ericson, "Real-Time Collision Detection", 4.4.1), so :func:`separated` True proves that the primitives
inside do not touch and the exact (FCL) test can be skipped. The test errs towards "not separated": the
projections are widened by ``SLACK``, which also keeps near-parallel edge axes from separating by rounding.
:func:`point_distance` gives the exact distance from a primitive to many points (mesh vertices), which bounds
its distance to the mesh from above.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit

if TYPE_CHECKING:
    from robots.tool import Shape

#: widening (m) of every projected extent, and of the rotation terms (the test's rounding allowance)
SLACK = 1e-9


def half_extents(shape: Shape, inflate: float) -> np.ndarray:
    """(3,) half extents (m) in the shape's frame of a box holding ``shape`` inflated by ``inflate`` (m)."""
    d = np.asarray(shape.dims, float)
    if shape.kind == "box":
        return d / 2 + inflate
    if shape.kind == "cylinder":  # radius d[0], length d[1] along z
        r = d[0] + inflate
        return np.array([r, r, d[1] / 2 + inflate])
    return np.full(3, d[0] + inflate)


def separated(Ha: np.ndarray, a: np.ndarray, Hb: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M,) True where box a (pose Ha (M, 4, 4) in RW, half extents a (M, 3) m) and box b are disjoint."""
    R = np.einsum("mji,mjk->mik", Ha[:, :3, :3], Hb[:, :3, :3])  # b's axes in a's frame
    t = np.einsum("mji,mj->mi", Ha[:, :3, :3], Hb[:, :3, 3] - Ha[:, :3, 3])  # b's centre in a's frame
    A = np.abs(R) + SLACK
    out = np.any(np.abs(t) > a + np.einsum("mij,mj->mi", A, b) + SLACK, axis=1)  # a's face normals
    out |= np.any(np.abs(np.einsum("mi,mij->mj", t, R)) > np.einsum("mi,mij->mj", a, A) + b + SLACK, axis=1)
    for i in range(3):  # edge axes a_i x b_j
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = a[:, i1] * A[:, i2, j] + a[:, i2] * A[:, i1, j]
            rb = b[:, j1] * A[:, i, j2] + b[:, j2] * A[:, i, j1]
            out |= np.abs(t[:, i2] * R[:, i1, j] - t[:, i1] * R[:, i2, j]) > ra + rb + SLACK
    return out


def point_distance(shape: Shape, H: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(n,) distance (m) from ``shape`` (true size) at pose H (4, 4) in RW to the points P (n, 3) in RW; 0 inside."""
    p = (np.asarray(P, float) - H[:3, 3]) @ H[:3, :3]  # the points in the shape's frame
    d = np.asarray(shape.dims, float)
    if shape.kind == "box":
        return np.linalg.norm(np.maximum(np.abs(p) - d / 2, 0.0), axis=1)
    if shape.kind == "cylinder":
        radial = np.maximum(np.hypot(p[:, 0], p[:, 1]) - d[0], 0.0)
        return np.hypot(radial, np.maximum(np.abs(p[:, 2]) - d[1] / 2, 0.0))
    return np.maximum(np.linalg.norm(p, axis=1) - d[0], 0.0)


@njit(cache=True)
def _apart(Ha, a, Hb, b):  # pragma: no cover - compiled
    """:func:`separated` for one pair (poses (4, 4), half extents (3,))."""
    R = np.empty((3, 3))
    A = np.empty((3, 3))
    t = np.empty(3)
    for i in range(3):
        t[i] = Ha[0, i] * (Hb[0, 3] - Ha[0, 3]) + Ha[1, i] * (Hb[1, 3] - Ha[1, 3]) + Ha[2, i] * (Hb[2, 3] - Ha[2, 3])
        for j in range(3):
            R[i, j] = Ha[0, i] * Hb[0, j] + Ha[1, i] * Hb[1, j] + Ha[2, i] * Hb[2, j]
            A[i, j] = abs(R[i, j]) + SLACK
    for i in range(3):
        if abs(t[i]) > a[i] + A[i, 0] * b[0] + A[i, 1] * b[1] + A[i, 2] * b[2] + SLACK:
            return True
    for j in range(3):
        if abs(t[0] * R[0, j] + t[1] * R[1, j] + t[2] * R[2, j]) > \
                a[0] * A[0, j] + a[1] * A[1, j] + a[2] * A[2, j] + b[j] + SLACK:
            return True
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = a[i1] * A[i2, j] + a[i2] * A[i1, j]
            rb = b[j1] * A[i, j2] + b[j2] * A[i, j1]
            if abs(t[i2] * R[i1, j] - t[i1] * R[i2, j]) > ra + rb + SLACK:
                return True
    return False


@njit(cache=True)
def pairs_close(H: np.ndarray, first: np.ndarray, second: np.ndarray, radii: np.ndarray, half: np.ndarray,
                gap: float) -> np.ndarray:  # pragma: no cover - compiled
    """(N, P) True where pair p (shapes first[p], second[p]) at configuration n may be within ``gap`` (m): their
    bounding spheres (radii (K,)) come within it and their boxes (half extents (K, 3), already inflated) are not
    separated. H (N, K, 4, 4) are the shapes' poses in RW."""
    N, P = H.shape[0], first.shape[0]
    out = np.zeros((N, P), np.bool_)
    for n in range(N):
        for p in range(P):
            i, k = first[p], second[p]
            dx = H[n, i, 0, 3] - H[n, k, 0, 3]
            dy = H[n, i, 1, 3] - H[n, k, 1, 3]
            dz = H[n, i, 2, 3] - H[n, k, 2, 3]
            if np.sqrt(dx * dx + dy * dy + dz * dz) <= radii[i] + radii[k] + gap:
                out[n, p] = not _apart(H[n, i], half[i], H[n, k], half[k])
    return out


@njit(cache=True)
def axis_reach(oMi: np.ndarray, H: np.ndarray, axes: np.ndarray, radii: np.ndarray, moved_by: np.ndarray,
               pad: float) -> np.ndarray:  # pragma: no cover - compiled
    """(N, n) r_j (m): the largest distance from joint j's axis to a point of a shape it moves (the shape's centre's
    distance to the axis line plus its bounding radius), plus ``pad``; ``pad`` alone where it moves none. oMi (N, n,
    4, 4) joint poses and H (N, K, 4, 4) shape poses in RW, axes (n, 3) each joint's axis in its own frame, radii
    (K,), moved_by (K, n) bool."""
    N, nj, K = oMi.shape[0], oMi.shape[1], H.shape[1]
    out = np.empty((N, nj))
    for n in range(N):
        for j in range(nj):
            J = oMi[n, j]
            ax = J[0, 0] * axes[j, 0] + J[0, 1] * axes[j, 1] + J[0, 2] * axes[j, 2]
            ay = J[1, 0] * axes[j, 0] + J[1, 1] * axes[j, 1] + J[1, 2] * axes[j, 2]
            az = J[2, 0] * axes[j, 0] + J[2, 1] * axes[j, 1] + J[2, 2] * axes[j, 2]
            best = 0.0
            for k in range(K):
                if not moved_by[k, j]:
                    continue
                vx, vy, vz = H[n, k, 0, 3] - J[0, 3], H[n, k, 1, 3] - J[1, 3], H[n, k, 2, 3] - J[2, 3]
                along = vx * ax + vy * ay + vz * az
                d = np.sqrt(max(vx * vx + vy * vy + vz * vz - along * along, 0.0)) + radii[k]
                best = max(best, d)
            out[n, j] = best + pad
    return out


@njit(cache=True)
def static_close(C: np.ndarray, shape: np.ndarray, radii: np.ndarray, is_table: np.ndarray, top: np.ndarray,
                 centre: np.ndarray, radius: np.ndarray, gap: float) -> np.ndarray:  # pragma: no cover - compiled
    """(N, P) True where moving shape ``shape[p]`` (bounding radius radii[shape[p]], centre C[n, shape[p]] (N, K, 3)
    m) may come within ``gap`` of static body p: a table (``is_table[p]``, top at z = top[p]) or a sphere (centre[p],
    radius[p]) — the numpy expressions of the vectorised broad phase, bit for bit."""
    N, P = C.shape[0], shape.shape[0]
    out = np.empty((N, P), np.bool_)
    for n in range(N):
        for p in range(P):
            i = shape[p]
            if is_table[p]:
                out[n, p] = C[n, i, 2] - radii[i] - gap - top[p] <= 0
            else:
                dx = C[n, i, 0] - centre[p, 0]
                dy = C[n, i, 1] - centre[p, 1]
                dz = C[n, i, 2] - centre[p, 2]
                out[n, p] = np.sqrt(dx * dx + dy * dy + dz * dz) - radii[i] - gap - radius[p] <= 0
    return out
