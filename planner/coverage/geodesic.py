"""Geodesic seeding of patch centres on a surface region.

Patch centres are placed on level sets of a geodesic distance, ``spacing`` apart
along the surface, and ``spacing`` apart along each level set, so neighbouring
square footprints of side ``fov`` overlap by about ``fov - spacing``:

* ``mode="rings"``: distance from the region's centre (the point farthest from its
  boundary): concentric rings, a centre patch;
* ``mode="rows"``: distance from one side of the region (its boundary vertices
  within spacing / 2 of the extreme along the region's principal axis, see :func:`principal_axis`): parallel
  rows, the first spacing / 2 from that side (a lawnmower grid on a flat sheet).

Geodesic distance is computed with the heat method (potpourri3d). Its gradient is
the smooth frame field that orients each footprint.

On curved or cut rings small gaps can open at the outer edge of a ring's band
(flat discs, saddles, where the region's boundary cuts a ring); they are filled by
:func:`planner.coverage.sampling.sample_patches`'s repair step, which costs fewer patches than
spacing every ring conservatively (measured: 126 instead of 143 patches on a 60 deg
cap of a 50 mm sphere, both with full coverage).
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from .ties import argmax_stable

#: Fraction of a ring spacing the outermost ring may fall short of the region's far edge.
RING_SLACK = 0.15


@dataclass
class RingSamples:
    """Seed patch centres on a region.

    points : (N, 3) surface points (m, RW).
    faces  : (N,) mesh face index of each point.
    radial : (N, 3) unit tangent direction of increasing geodesic distance (zeros at a ring centre).
    field  : (n_faces, 3) per-face unit radial direction for the region's faces (zeros elsewhere).
    """

    points: np.ndarray
    faces: np.ndarray
    radial: np.ndarray
    field: np.ndarray


def _face_gradient(V: np.ndarray, F: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Gradient (nf, 3) of the piecewise-linear vertex function ``phi`` on each face."""
    p0, p1, p2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(p1 - p0, p2 - p0)
    a2 = np.linalg.norm(n, axis=1)
    nh = n / np.maximum(a2, 1e-300)[:, None]
    g = (phi[F[:, 0], None] * np.cross(nh, p2 - p1) + phi[F[:, 1], None] * np.cross(nh, p0 - p2)
         + phi[F[:, 2], None] * np.cross(nh, p1 - p0))
    return g / np.maximum(a2, 1e-300)[:, None]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-12, v / np.maximum(n, 1e-300), 0.0)


def isolines(V: np.ndarray, F: np.ndarray, phi: np.ndarray, level: float, V_out: np.ndarray | None = None) -> list:
    """Polylines of ``phi == level`` on the mesh (V, F); points placed on ``V_out`` (same
    topology, default V) at the same edge parameters.

    Returns a list of (points (m, 3) on V_out, points (m, 3) on V, faces (m - 1,), closed: bool);
    ``faces[i]`` is the face holding segment i.
    """
    above = phi[F] >= level
    cnt = above.sum(axis=1)
    sel = np.flatnonzero((cnt == 1) | (cnt == 2))
    if sel.size == 0:
        return []
    slots = ((0, 1), (1, 2), (2, 0))
    ends = []
    for a, b in slots:
        ends.append(above[sel, a] != above[sel, b])
    cross = np.column_stack(ends)  # exactly two True per row
    va = np.stack([F[sel, a] for a, _ in slots], axis=1)
    vb = np.stack([F[sel, b] for _, b in slots], axis=1)
    ka = np.where(cross, np.minimum(va, vb), -1)
    kb = np.where(cross, np.maximum(va, vb), -1)
    order = np.argsort(~cross, axis=1, kind="stable")[:, :2]
    r = np.arange(sel.size)[:, None]
    e0 = ka[r, order], kb[r, order]  # (k, 2) vertex pairs of the two crossing edges
    keys = e0[0].astype(np.int64) * (len(V) + 1) + e0[1]
    uk, inv = np.unique(keys.ravel(), return_inverse=True)
    inv = inv.reshape(-1, 2)
    ua, ub = uk // (len(V) + 1), uk % (len(V) + 1)
    t = (level - phi[ua]) / (phi[ub] - phi[ua])
    Vo = V if V_out is None else V_out
    tc = np.clip(t, 0, 1)[:, None]
    pts = Vo[ua] + tc * (Vo[ub] - Vo[ua])
    pts_v = V[ua] + tc * (V[ub] - V[ua])
    nbrs = defaultdict(list)
    for k, (a, b) in enumerate(inv):
        nbrs[a].append((b, k))
        nbrs[b].append((a, k))
    used = np.zeros(sel.size, bool)
    out = []
    starts = [n for n, lst in nbrs.items() if len(lst) == 1] + list(nbrs)
    for s in starts:
        if all(used[k] for _, k in nbrs[s]):
            continue
        nodes, segs, cur = [s], [], s
        while True:
            nxt = next(((m, k) for m, k in nbrs[cur] if not used[k]), None)
            if nxt is None:
                break
            used[nxt[1]] = True
            segs.append(nxt[1])
            cur = nxt[0]
            nodes.append(cur)
        closed = len(nodes) > 2 and nodes[-1] == nodes[0]
        out.append((pts[nodes], pts_v[nodes], sel[segs], closed))
    return out


def _sample_polyline(P: np.ndarray, Pm: np.ndarray, segf: np.ndarray, closed: bool, step: float):
    """Points every ~``step`` of arc length measured on ``Pm``, placed on ``P`` (same parameters)."""
    seg = np.linalg.norm(np.diff(Pm, axis=0), axis=1)
    cum = np.r_[0.0, np.cumsum(seg)]
    L = cum[-1]
    if L <= 0:
        return P[:1], segf[:1]
    n = max(1, int(np.ceil(L / step - 1e-9)))
    s = np.arange(n) * (L / n) if closed else (np.arange(n) + 0.5) * (L / n)
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    u = (s - cum[i]) / np.maximum(seg[i], 1e-300)
    return P[i] + u[:, None] * (P[i + 1] - P[i]), segf[i]


def _smoothed(V: np.ndarray, F: np.ndarray, iterations: int) -> np.ndarray:
    """Vertices after Taubin smoothing (shape-preserving low-pass; removes sub-mm noise)."""
    if iterations <= 0:
        return V
    m = trimesh.Trimesh(V.copy(), F, process=False)
    trimesh.smoothing.filter_taubin(m, lamb=0.5, nu=0.53, iterations=iterations)
    return np.asarray(m.vertices, float)


#: Regions whose two largest spreads are within this fraction of each other count as round (see principal_axis).
ROUND_TOLERANCE = 0.05
#: A generic fixed direction that orients an axis (its sign), so that the orientation does not depend on noise.
_ORIENT = np.array([1.0, 0.5, 0.25]) / np.linalg.norm([1.0, 0.5, 0.25])


def principal_axis(X: np.ndarray) -> np.ndarray:
    """Unit direction of largest spread of the centred points ``X`` (n, 3), chosen so that noise far below the
    mesh's resolution cannot turn or flip it: its sign makes it point along a fixed generic direction, and
    for a round region (the two largest spreads within ROUND_TOLERANCE, where the direction of largest
    spread is ill-defined and sub-micrometre noise turns it anywhere) it is the RW x axis (else y)
    projected into the region's plane of largest spread, which noise does not turn."""
    _, sv, vt = np.linalg.svd(X, full_matrices=False)
    a = vt[0]
    if len(sv) > 1 and sv[1] >= (1.0 - ROUND_TOLERANCE) * sv[0]:
        for e in np.eye(3)[:2]:
            p = vt[0] * (e @ vt[0]) + vt[1] * (e @ vt[1])
            if np.linalg.norm(p) > 0.5:
                a = p / np.linalg.norm(p)
                break
    return a if a @ _ORIENT >= 0 else -a


@dataclass
class Region:
    """One connected part of a seeding region, prepared for geodesic distances.

    faces : (m,) its mesh faces; V (n, 3), F (m, 3): its vertices (m) and triangles; Vg: V Taubin-smoothed;
    solver : the heat-method distance solver on (Vg, F), None for a part too small to seed more than one centre
    (its largest face's centre); boundary : its boundary vertices (indices into V).
    """

    faces: np.ndarray
    V: np.ndarray
    F: np.ndarray
    Vg: np.ndarray
    solver: Any | None
    boundary: np.ndarray


def seeding_regions(mesh: trimesh.Trimesh, faces: np.ndarray, spacing: float, smooth_iterations: int = 10
                    ) -> list[Region]:
    """The connected parts of the faces ``faces`` of ``mesh`` with their distance solvers (the costly step of
    :func:`ring_samples`, shared by its modes); a part under 4 faces or (spacing / 2)^2 of area gets none."""
    import potpourri3d as pp3d

    faces = np.asarray(faces, np.int64)
    sub = mesh.faces[faces]
    adj_sub = trimesh.graph.face_adjacency(sub)
    labels = trimesh.graph.connected_component_labels(adj_sub, node_count=len(faces))
    out = []
    for lab in np.unique(labels):
        fl = faces[labels == lab]
        uv, inv = np.unique(mesh.faces[fl], return_inverse=True)
        V = np.asarray(mesh.vertices[uv], float)
        F = inv.reshape(-1, 3)
        if len(F) < 4 or float(mesh.area_faces[fl].sum()) < (spacing / 2) ** 2:
            out.append(Region(fl, V, F, V, None, np.zeros(0, np.int64)))
            continue
        # distances on a Taubin-smoothed copy: RGB-D noise would lengthen geodesics and rings
        Vg = _smoothed(V, F, smooth_iterations)
        edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1).astype(np.int64)
        uk, cnt = np.unique(edges[:, 0] * len(V) + edges[:, 1], return_counts=True)
        once = uk[cnt == 1]
        boundary = np.unique(np.r_[once // len(V), once % len(V)])
        out.append(Region(fl, V, F, Vg, pp3d.MeshHeatMethodDistanceSolver(Vg, F), boundary))
    return out


def ring_samples(mesh: trimesh.Trimesh, faces: np.ndarray, spacing: float, fov: float,
                 smooth_iterations: int = 10, mode: str = "rings", regions: list[Region] | None = None) -> RingSamples:
    """Seed patch centres on the faces ``faces`` of ``mesh`` (see the module docstring).

    spacing : distance between neighbouring centres along the surface (m), (1 - overlap) * fov.
    fov     : footprint side (m); the outermost ring lies within fov / 2 of the region's edge.
    smooth_iterations : Taubin smoothing passes applied before measuring distances (0: none).
    mode    : "rings" or "rows" (see the module docstring); a closed region always uses rings.
    regions : :func:`seeding_regions` of the same mesh, faces, spacing and smoothing, when already prepared.
    """
    field = np.zeros((len(mesh.faces), 3))
    pts, fcs, rad = [], [], []
    if regions is None:
        regions = seeding_regions(mesh, faces, spacing, smooth_iterations)
    for region in regions:
        fl, V, F, Vg, solver, boundary = region.faces, region.V, region.F, region.Vg, region.solver, region.boundary
        if solver is None:
            k = int(np.argmax(mesh.area_faces[fl]))
            pts.append(mesh.triangles_center[fl[k]][None])
            fcs.append(fl[k:k + 1])
            rad.append(np.zeros((1, 3)))
            continue
        if mode == "rows" and boundary.size:
            c0 = V.mean(0)
            u = (V[boundary] - c0) @ principal_axis(V - c0)
            src = boundary[u <= u.min() + 0.5 * spacing]
            phi = np.asarray(solver.compute_distance_multisource(src.tolist()), float)
            grad = _unit(_face_gradient(Vg, F, phi))
            field[fl] = grad
            rmax = float(phi.max())
            n_rows = int(np.ceil((rmax - fov / 2 - spacing / 2) / spacing - RING_SLACK)) + 1
            for k in range(n_rows):
                level = min(spacing / 2 + k * spacing, rmax - fov / 4)
                for P, Pg, segf, closed in isolines(Vg, F, phi, level, V_out=V):
                    p, f = _sample_polyline(P, Pg, segf, closed, spacing)
                    pts.append(p)
                    fcs.append(fl[f])
                    rad.append(grad[f])
            continue
        if boundary.size:
            seed = argmax_stable(solver.compute_distance_multisource(boundary.tolist()))
        else:
            seed = argmax_stable(V[:, 2])
        phi = np.asarray(solver.compute_distance(seed), float)
        grad = _unit(_face_gradient(Vg, F, phi))
        field[fl] = grad
        seed_face = int(np.flatnonzero(np.any(F == seed, axis=1))[0])
        pts.append(V[seed][None])
        fcs.append(fl[seed_face:seed_face + 1])
        rad.append(np.zeros((1, 3)))
        rmax = float(phi.max())
        # a shortfall of up to RING_SLACK * spacing at the far edge is left to the repair step
        # (a ragged boundary would otherwise cost a whole extra ring)
        n_rings = int(np.ceil((rmax - fov / 2) / spacing - RING_SLACK))
        for k in range(1, max(n_rings, 0) + 1):
            level = min(k * spacing, rmax - fov / 4)
            if level <= 0:
                continue
            for P, Pg, segf, closed in isolines(Vg, F, phi, level, V_out=V):
                p, f = _sample_polyline(P, Pg, segf, closed, spacing)
                pts.append(p)
                fcs.append(fl[f])
                rad.append(grad[f])
    return RingSamples(np.vstack(pts), np.concatenate(fcs).astype(np.int64), np.vstack(rad), field)
