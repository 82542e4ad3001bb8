"""Coverage patches: where the OCT looks, and how it is oriented.

A *patch* is one OCT volume of the coverage scan. Its pose ``H_o_rw`` maps the
OCT frame O (origin at the centre of the field of view at zero depth, z along
the beam into tissue, x fast axis, y slow axis) to the robot world RW:

* O's z is the **inward** surface normal averaged over the footprint (robust to
  RGB-D noise), so the beam meets the tissue head-on;
* the surface point ``center`` lies on O's z axis at optical depth
  ``depth_offset`` below the top of the depth window (default
  :data:`DEFAULT_DEPTH_OFFSET` = 0.8 mm of the 2.66 mm window, leaving
  0.8 mm above for surface rising towards the probe and 1.86 mm below for
  surface falling away and for the tissue itself);
* O's x comes from a smooth frame field on the surface: tangent to the geodesic
  ring the patch sits on (O's y points away from the region's centre, along the
  gradient of geodesic distance), so neighbouring footprints on a ring and across
  rings tile consistently; where the field is undefined (the centre patch) RW x
  projected on the tangent plane is used. ``rot_tolerance`` is the rotation about
  O's z that IK may use freely without losing coverage (see :func:`sample_patches`;
  measured at 20 % overlap: median ~20 deg, 10th percentile ~13 deg, a few patches
  near 0 (they alone see faces at a corner of their footprint); pi when any turn keeps
  coverage).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from robots.scanhead import OctSpec

from ..errors import PlanInputError, bad_input
from .frames import footprint_normals, oct_pose, x_hints
from .geodesic import Region, ring_samples, seeding_regions
from .mesh import check_mesh
from .patch import DEFAULT_DEPTH_OFFSET, Patch, PatchSet
from .roi import resolve_roi
from .ties import argmin_stable
from .translation import translation_layout
from .visibility import (
    OCT_STANDOFF,
    OUTSIDE,
    VALID,
    FaceHits,
    MeshIndex,
    coverage_report,
    face_visibility,
    patch_ascan_coverage,
    uncovered_regions,
)

if TYPE_CHECKING:
    import trimesh

    from planner.coverage.roi import RoiLike

STRATEGIES = ("6d", "translation")
LAYOUTS = ("rings", "rows", "auto")
#: The 6D layout seeds rings with at least this overlap: square footprints on curved rings cannot
#: tile without overlap, and the slivers zero overlap leaves cost more gap-filling patches than the
#: overlap saves (measured, flat 100 mm sheet: 223 patches at 0, 170 at 0.1; 60 deg sphere cap:
#: 168 vs 134). The translation grid uses the requested overlap exactly.
MIN_SEED_OVERLAP = 0.1
#: Rotation grid step (rad) used to measure each patch's rot_tolerance.
TOLERANCE_STEP = float(np.deg2rad(0.5))


@njit(cache=True)
def _first_turn_out(xy: np.ndarray, cos: np.ndarray, sin: np.ndarray, hx: float, hy: float) -> int:  # pragma: no cover
    """Index of the first turn (cos[i], sin[i] of +angle i; -angle i too) that moves a point of ``xy`` (k, 2) out of
    [-hx, hx] x [-hy, hy], len(cos) when none does."""
    for i in range(cos.shape[0]):
        for sgn in (1.0, -1.0):
            c, s_ = cos[i], sgn * sin[i]
            for k in range(xy.shape[0]):
                x, y = xy[k, 0], xy[k, 1]
                if not (abs(x * c + y * s_) <= hx + 1e-12 and abs(-x * s_ + y * c) <= hy + 1e-12):
                    return i
    return cos.shape[0]


def rotation_tolerance(xy_by_patch: list, half: tuple, step: float = TOLERANCE_STEP) -> np.ndarray:
    """Largest angle (rad) each patch may turn about its z axis (either way) keeping all its
    assigned points ``xy`` (k, 2) inside the footprint [-hx, hx] x [-hy, hy]; pi when any turn
    keeps them (a square turned by up to 45 deg either way covers every turn by symmetry)."""
    hx, hy = float(half[0]), float(half[1])
    angles = np.arange(step, np.pi / 4 + step / 2, step)
    cos, sin = np.cos(angles), np.sin(angles)  # sin(-a) = -sin(a) exactly
    out = np.zeros(len(xy_by_patch))
    square = abs(hx - hy) < 1e-12
    for i, xy in enumerate(xy_by_patch):
        if len(xy) == 0:
            out[i] = np.pi
            continue
        first = _first_turn_out(np.ascontiguousarray(xy, float), cos, sin, hx, hy)
        if first == len(angles):
            out[i] = np.pi if square else angles[-1]
        else:
            out[i] = 0.0 if first == 0 else angles[first - 1]
    return out


def _check_args(mesh, fov, overlap, depth_offset, strategy, spec, n_ascan, layout="auto"):

    check_mesh(mesh, "mesh")
    if not isinstance(spec, OctSpec):
        raise bad_input(PlanInputError, "spec", type(spec).__name__, "give a robots.OctSpec")
    if not (np.isfinite(fov) and 0 < fov <= min(spec.fov_x, spec.fov_y) + 1e-12):
        raise bad_input(PlanInputError, "fov", fov, f"give a footprint side in metres in (0, {min(spec.fov_x, spec.fov_y)}] "
                        "(the scanner's field of view)")
    if not (np.isfinite(overlap) and 0 <= overlap <= 0.9):
        raise bad_input(PlanInputError, "overlap", overlap, "give an overlap fraction in [0, 0.9]")
    if not (np.isfinite(depth_offset) and 0 < depth_offset < spec.depth):
        raise bad_input(PlanInputError, "depth_offset", depth_offset,
                        f"give the surface depth in metres inside the window (0, {spec.depth})")
    if strategy not in STRATEGIES:
        raise bad_input(PlanInputError, "strategy", strategy, f"use one of {STRATEGIES}")
    if layout not in LAYOUTS:
        raise bad_input(PlanInputError, "layout", layout, f"use one of {LAYOUTS}")
    if int(n_ascan) != n_ascan or n_ascan < 2:
        raise bad_input(PlanInputError, "n_ascan", n_ascan, "give an integer >= 2 (A-scans per side)")


#: Largest median ROI edge length, as a fraction of fov: coverage counts faces by their centroid.
MAX_EDGE_FRACTION = 0.25


def _check_resolution(mesh, faces, fov) -> None:
    """Refuse an ROI whose faces are too coarse for face-level coverage and footprint normals."""
    tri = mesh.triangles[faces]
    edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    med = float(np.median(edge))
    if med > MAX_EDGE_FRACTION * fov:
        raise bad_input(PlanInputError, "mesh edge length in the ROI (median, m)", round(med, 6),
                        f"faces must be much smaller than the footprint (<= {MAX_EDGE_FRACTION} fov = "
                        f"{MAX_EDGE_FRACTION * fov:.4f} m); subdivide first, e.g. "
                        f"trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(m.vertices, m.faces, {fov / 8:.4g}))")


def patch_poses(index: MeshIndex, centers: np.ndarray, faces: np.ndarray, radial: np.ndarray, fov: float,
                depth_offset: float, spec: OctSpec) -> tuple[np.ndarray, np.ndarray]:
    """Probe normals (k, 3) and OCT poses H_o_rw (k, 4, 4) of patches centred at ``centers`` (k, 3) m on
    ``faces`` (k,): the normal averaged over the ``fov`` (m) footprint, x along ``radial`` (k, 3), the
    frame's origin ``depth_offset`` (m) above the surface. What :func:`sample_patches` places."""
    n0 = index.normals[faces]
    n = footprint_normals(index, centers, n0, fov, spec.depth)
    H = oct_pose(centers, n, x_hints(n, radial), depth_offset)
    return n, H


def sample_patches(mesh: trimesh.Trimesh, fov: float = 0.010, overlap: float = 0.2, depth_offset: float = DEFAULT_DEPTH_OFFSET,
                   roi: RoiLike = None, strategy: str = "6d", spec: OctSpec = OctSpec(), n_ascan: int = 32, max_repair_rounds: int = 12,
                   standoff: float | None = None, layout: str = "auto") -> PatchSet:
    """Overlapping OCT patches over a region of a surface, verified by ray casting.

    Parameters
    ----------
    mesh     : trimesh.Trimesh in RW metres, normals out of the tissue (see :func:`planner.load_mesh`).
    fov      : footprint side used for spacing (m, <= the scanner's field of view).
    overlap  : fraction of ``fov`` by which neighbouring footprints overlap, in [0, 0.9];
               neighbouring centres are (1 - overlap) * fov apart along the surface (the 6D
               layout uses at least :data:`MIN_SEED_OVERLAP`).
    depth_offset : optical depth (m) of the surface below the window top (default 0.8 mm).
    roi      : None (visible from above), :class:`planner.coverage.roi.Roi`, a boolean face mask or face ids.
    strategy : "6d": centres on geodesic rings (:mod:`planner.coverage.geodesic`), probe along the inward
               normal averaged over the footprint, footprint x tangent to the ring; gaps left by
               curvature are filled by added patches centred on them (up to ``max_repair_rounds``),
               patches that no face needs are dropped. "translation": the paper's baseline
               (:mod:`planner.coverage.translation`), fixed downward probe on an xy grid, no repair.
    spec     : robots.OctSpec (field of view, depth window, incidence limit).
    n_ascan  : A-scans per side of each patch's verification grid.
    standoff : how far above the window the beam is traced for occlusion (m), default 25 mm.
    layout   : 6D seeding (:mod:`planner.coverage.geodesic`): "rings" (geodesic circles about the region's
               centre; best on domes: 126 vs 142 patches on a 60 deg sphere cap), "rows" (geodesic
               parallels to one side; best on flattish sheets: 680 vs 700 on a 200 mm freeform
               sheet), or "auto": both, keeping the higher coverage (to 0.1 %) then fewer patches.

    Returns
    -------
    PatchSet. Each patch's ``rot_tolerance`` is the turn about its axis (either way) that keeps every
    face assigned to it (the faces for which it is the most central valid patch) in its footprint,
    so each patch may use its own tolerance independently without losing coverage (pi: any turn).
    Faces no patch sees are listed in ``report.uncovered`` with the reason; a face is declared
    uncoverable when a gap-filling patch centred on it (or within fov / 4 of it) cannot see it.
    Deterministic: no randomness is involved.
    """
    standoff = OCT_STANDOFF if standoff is None else standoff
    _check_args(mesh, fov, overlap, depth_offset, strategy, spec, n_ascan, layout)
    roi = resolve_roi(mesh, roi)
    _check_resolution(mesh, roi.faces, fov)
    index = MeshIndex.build(mesh)
    spacing = (1.0 - max(overlap, MIN_SEED_OVERLAP)) * fov

    if strategy == "translation":
        centers, normals, H = translation_layout(index, roi.faces, fov, overlap, depth_offset, spec.depth)
        lay = _Layout(centers, normals, H, face_visibility(index, H, spec, roi.faces, standoff), [None] * len(H))
        tol = np.zeros(len(H))
        used = "grid"
    else:
        tried = []
        regions = seeding_regions(mesh, roi.faces, spacing)  # the distance solvers, shared by the layouts
        for mode in (LAYOUTS[:2] if layout == "auto" else (layout,)):
            lay = _layout_6d(index, roi.faces, spacing, fov, depth_offset, spec, standoff, max_repair_rounds, mode,
                             regions)
            lay, tol = _prune_and_tolerance(lay, index.areas, spacing, spec)
            rep = coverage_report(index, roi.faces, lay.hits, np.zeros(0), failed=lay.failed)
            tried.append(((-round(rep.coverage, 3), len(lay.H)), lay, tol, mode))
        _, lay, tol, used = min(tried, key=lambda t: t[0])  # best coverage, then fewest patches; first on ties

    cov = patch_ascan_coverage(index, lay.H, spec, n_ascan, standoff)
    report = coverage_report(index, roi.faces, lay.hits, cov, failed=lay.failed)
    seen = _group(lay.hits.patch[lay.hits.code == VALID], lay.hits.face[lay.hits.code == VALID], len(lay.H))
    patches = [Patch(id=i, center=lay.centers[i].copy(), normal=lay.normals[i].copy(), H_o_rw=lay.H[i].copy(),
                     rot_tolerance=float(tol[i]), coverage=float(cov[i]), face_ids=np.unique(seen[i]),
                     depth_offset=float(depth_offset), parent=lay.parents[i], fov=float(min(spec.fov_x, spec.fov_y)))
               for i in range(len(lay.H))]
    return PatchSet(patches=patches, report=report, strategy=strategy, fov=float(fov), overlap=float(overlap),
                    depth_offset=float(depth_offset), layout=used)


@dataclass
class _Layout:
    """Patch poses under construction and their face visibility (internal)."""

    centers: np.ndarray
    normals: np.ndarray
    H: np.ndarray
    hits: FaceHits
    parents: list[int | None]
    failed: np.ndarray | None = None  # per face: reason code of a failed gap-filling patch, -1 none


def _group(keys: np.ndarray, values: np.ndarray, n: int) -> list:
    """values grouped by integer key in [0, n): list of n arrays."""
    order = np.argsort(keys, kind="stable")
    return np.split(values[order], np.cumsum(np.bincount(keys, minlength=n))[:-1])


def _layout_6d(index, roi_faces, spacing, fov, depth_offset, spec, standoff, max_repair_rounds,
               mode: str = "rings", regions: list[Region] | None = None) -> _Layout:
    """Ring-seeded normal-aligned patches, then gap-filling patches until the ROI is seen or the
    remaining faces are found uncoverable (``regions``: the ROI's :func:`seeding_regions`, if prepared)."""
    mesh = index.mesh
    nf = len(mesh.faces)
    roi_mask = np.zeros(nf, bool)
    roi_mask[roi_faces] = True
    seeds = ring_samples(mesh, roi_faces, spacing, fov, mode=mode, regions=regions)
    normals, H = patch_poses(index, seeds.points, seeds.faces, seeds.radial, fov, depth_offset, spec)
    lay = _Layout(seeds.points, normals, H, face_visibility(index, H, spec, roi_faces, standoff), [None] * len(H))
    hopeless = np.full(nf, -1, np.int8)  # reason code once a centred patch failed on the face
    for _ in range(max_repair_rounds):
        hits = lay.hits
        seen = np.zeros(nf, bool)
        seen[hits.face[hits.code == VALID]] = True
        todo = np.flatnonzero(roi_mask & ~seen & (hopeless < 0))
        if todo.size == 0:
            break
        targets = _gap_targets(mesh, index, todo)
        c_new = index.centers[targets]
        n_new, H_new = patch_poses(index, c_new, targets, seeds.field[targets], fov, depth_offset, spec)
        h_new = face_visibility(index, H_new, spec, roi_faces, standoff)
        acc = np.asarray(_accept_candidates(index, h_new, targets, seen, hopeless), np.int64)
        if acc.size == 0:
            continue
        remap = np.full(len(H_new), -1)
        remap[acc] = len(lay.H) + np.arange(acc.size)
        k = remap[h_new.patch] >= 0
        lay = _Layout(np.vstack([lay.centers, c_new[acc]]), np.vstack([lay.normals, n_new[acc]]),
                      np.vstack([lay.H, H_new[acc]]),
                      FaceHits(np.r_[hits.patch, remap[h_new.patch[k]]], np.r_[hits.face, h_new.face[k]],
                               np.r_[hits.code, h_new.code[k]], np.r_[hits.cheb, h_new.cheb[k]],
                               np.vstack([hits.xy, h_new.xy[k]])),
                      lay.parents + [int(j) for j in index_nearest(lay.centers, c_new[acc])])
    lay.failed = hopeless
    return lay


def _prune_and_tolerance(lay: _Layout, areas, spacing, spec) -> tuple[_Layout, np.ndarray]:
    """Drop redundant patches, then give each its rotation tolerance from the faces it owns."""
    hits, n = lay.hits, len(lay.H)
    keep = _drop_redundant(hits, n, areas, 0.25 * spacing ** 2)
    # each seen face belongs to its most central valid kept patch
    vi = np.flatnonzero((hits.code == VALID) & keep[hits.patch])
    order = np.lexsort((hits.cheb[vi], hits.face[vi]))
    f_sorted = hits.face[vi][order]
    owner = vi[order][np.r_[True, f_sorted[1:] != f_sorted[:-1]]]
    tol = rotation_tolerance(_group(hits.patch[owner], hits.xy[owner], n), (spec.fov_x / 2, spec.fov_y / 2))
    new_id = np.cumsum(keep) - 1
    k = keep[hits.patch]
    hits = FaceHits(new_id[hits.patch[k]], hits.face[k], hits.code[k], hits.cheb[k], hits.xy[k])
    parents = [None if lay.parents[i] is None or not keep[lay.parents[i]] else int(new_id[lay.parents[i]])
               for i in np.flatnonzero(keep)]
    return _Layout(lay.centers[keep], lay.normals[keep], lay.H[keep], hits, parents, lay.failed), tol[keep]


def index_nearest(points: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Index of the nearest of ``points`` (N, 3) to each of ``queries`` (M, 3)."""
    return cKDTree(points).query(queries)[1]


def _owned_area(hits, n_patches: int, areas: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Area (m^2) each kept patch owns: faces for which it is the most central valid patch."""
    vi = np.flatnonzero((hits.code == VALID) & keep[hits.patch])
    order = np.lexsort((hits.cheb[vi], hits.face[vi]))
    f = hits.face[vi][order]
    first = vi[order][np.r_[True, f[1:] != f[:-1]]]
    return np.bincount(hits.patch[first], weights=areas[hits.face[first]], minlength=n_patches)


def _drop_redundant(hits, n_patches: int, areas: np.ndarray, min_owned: float) -> np.ndarray:
    """Keep mask (n_patches,): patches owning less than ``min_owned`` (m^2), smallest first, are
    dropped when every face they see stays seen by another kept patch. Coverage is unchanged."""
    keep = np.ones(n_patches, bool)
    owned = _owned_area(hits, n_patches, areas, keep)
    v = hits.code == VALID
    pv, fv = hits.patch[v], hits.face[v]
    nf = np.int64(len(areas))
    key = np.unique(pv.astype(np.int64) * nf + fv)  # the distinct (patch, face) pairs, in row order
    pair = np.column_stack([key // nf, key % nf])
    count = np.bincount(pair[:, 1], minlength=len(areas))
    starts = np.searchsorted(pair[:, 0], np.arange(n_patches + 1))
    for p in np.argsort(owned, kind="stable"):
        if owned[p] >= min_owned:
            break
        faces = pair[starts[p]:starts[p + 1], 1]
        if np.all(count[faces] >= 2):
            keep[p] = False
            count[faces] -= 1
    return keep


def _gap_targets(mesh, index, todo: np.ndarray) -> np.ndarray:
    """One face per connected gap region (in face index order): the one nearest the region's area-weighted
    centroid (ties, e.g. two mirror-image faces, to the lower face index: see :mod:`planner.coverage.ties`)."""
    reason = np.zeros(len(mesh.faces), np.int8)
    regions = uncovered_regions(mesh, todo, reason, index.areas)
    out = []
    for r in regions:
        d = np.linalg.norm(index.centers[r.face_ids] - r.center, axis=1)
        out.append(r.face_ids[argmin_stable(d)])
    return np.sort(np.asarray(out, np.int64))  # in face order: noise must not reorder mirror-image regions


def _accept_candidates(index, h_new, targets, seen, hopeless) -> list:
    """Greedy choice among gap-filling candidates by new area (returned in target order); records in
    ``hopeless`` (reason code) the targets their own centred patch cannot see."""
    v = h_new.code == VALID
    new = v & ~seen[h_new.face]
    gain = np.bincount(h_new.patch[new], weights=index.areas[h_new.face[new]], minlength=len(targets))
    own = np.zeros(len(targets), bool)
    own[h_new.patch[v & (h_new.face == targets[h_new.patch])]] = True
    # a target its own centred patch cannot see is uncoverable, and so is every unseen face that
    # this patch fails on within the central half of its footprint
    bad = ~own
    if bad.any():
        t_rows = bad[h_new.patch] & (h_new.face == targets[h_new.patch])
        hopeless[h_new.face[t_rows]] = h_new.code[t_rows]
        missing = targets[bad][hopeless[targets[bad]] < 0]
        hopeless[missing] = OUTSIDE
        central = bad[h_new.patch] & ~v & (h_new.cheb <= 0.5) & ~seen[h_new.face] & (hopeless[h_new.face] < 0)
        hopeless[h_new.face[central]] = h_new.code[central]
    covered = seen.copy()
    accept = []
    for i in np.argsort(-gain):
        if gain[i] <= 0:
            break
        m = new & (h_new.patch == i)
        fresh = m & ~covered[h_new.face]
        g = index.areas[h_new.face[fresh]].sum()
        if g >= 0.3 * gain[i]:
            accept.append(int(i))
            covered[h_new.face[fresh]] = True
    return sorted(accept)  # in target order: mirror-image gaps gain alike, and noise must not swap their ids
