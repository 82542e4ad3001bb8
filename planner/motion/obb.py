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
