"""Coverage planning benchmark: sampling + verification time vs ROI area.

Runs planner.sample_patches on sphere caps (r = 50 mm, half-angles 15-75 deg) and freeform
bumpy sheets up to 200 x 200 mm, reports time per patch and the log-log growth exponent of
time vs ROI area, and compares in the same run against two baselines:

* verification: the same A-scan grid cast one ray at a time in a Python loop (on a subset of
  patches, scaled per patch) vs our batched embree cast;
* layout: a naive flat-grid sampler (xy grid at (1 - overlap) fov, probe along the local
  normal, no geodesic spacing, no gap filling) vs ours: patch count and coverage; and the
  paper's translation baseline (strategy="translation"): its coverage.

Usage: .venv/bin/python benchmarks/coverage.py [--quick]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

# this file's name shadows the ``coverage`` package (numba imports it): drop benchmarks/ from the path
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
sys.path.insert(0, os.path.dirname(_here))

from planner import roi_sphere, sample_patches  # noqa: E402
from planner.coverage import MeshIndex, ascan_grid, classify, coverage_report, face_visibility, patch_ascans  # noqa: E402
from planner.coverage.sampling import patch_poses  # noqa: E402
from robots import OctSpec  # noqa: E402

R = 0.05
CENTRE = np.array([0.4, 0.0, R])


def sphere_case(half_angle_deg: float):
    m = trimesh.creation.icosphere(subdivisions=6, radius=R)
    m.apply_translation(CENTRE)
    roi = roi_sphere(m, CENTRE + [0, 0, R], 2 * R * np.sin(np.deg2rad(half_angle_deg) / 2))
    return f"cap {half_angle_deg:.0f} deg", m, roi


def sheet_case(size: float, h: float = 0.001, seed: int = 0):
    """Bumpy height field z = sum of Gaussian bumps (sigma 10-25 mm, slopes up to ~35 deg)."""
    rng = np.random.default_rng(seed)
    n = int(round(size / h)) + 1
    x = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(x, x)
    nb = max(2, int(round(9 * (size / 0.1) ** 2)))
    Z = np.zeros_like(X)
    for _ in range(nb):
        cx, cy = rng.uniform(-size / 2, size / 2, 2)
        s = rng.uniform(0.010, 0.025)
        Z += rng.uniform(0.002, 0.008) * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * s * s))
    V = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]) + [0.4, 0.0, 0.05]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    m = trimesh.Trimesh(V, np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])]), process=False)
    return f"sheet {size * 1e3:.0f} mm", m, None


def flat_grid_baseline(mesh, roi, fov=0.010, overlap=0.2, spec=OctSpec()):
    """Naive layout: xy grid over the ROI, centre = top surface under the grid point, probe along
    the local footprint normal. Same verification as ours."""
    from planner.coverage.roi import resolve_roi

    roi = resolve_roi(mesh, roi)
    idx = MeshIndex.build(mesh)
    step = (1 - overlap) * fov
    c = idx.centers[roi.faces]
    lo, hi = c[:, :2].min(0), c[:, :2].max(0)
    gx = np.arange(lo[0], hi[0] + step, step)
    gy = np.arange(lo[1], hi[1] + step, step)
    X, Y = np.meshgrid(gx, gy)
    o = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, mesh.bounds[1, 2] + 0.01)])
    tri, ray, loc = mesh.ray.intersects_id(o, np.tile([0, 0, -1.0], (len(o), 1)), multiple_hits=False,
                                           return_locations=True)
    inroi = roi.mask(len(mesh.faces))[tri]
    tri, loc = tri[inroi], loc[inroi]
    _, H = patch_poses(idx, loc, tri, np.zeros((len(tri), 3)), fov, 0.0008, spec)
    hits = face_visibility(idx, H, spec, roi.faces)
    return len(H), coverage_report(idx, roi.faces, hits, np.ones(len(H))).coverage


def per_ray_loop(index, H, spec, n=32, standoff=0.025):
    """Baseline verification: one ray per A-scan through trimesh, in a Python loop."""
    xy = ascan_grid(spec, n)
    codes = []
    for Hp in H:
        for x, y in xy:
            o = Hp[:3, :3] @ np.array([x, y, -standoff]) + Hp[:3, 3]
            d = Hp[:3, 2]
            tri, _, loc = index.mesh.ray.intersects_id(o[None], d[None], multiple_hits=False, return_locations=True)
            f = np.array([tri[0] if len(tri) else -1])
            t = np.array([(loc[0] - o) @ d if len(tri) else np.nan])
            codes.append(classify(f, t - standoff, d[None], index.normals, spec)[0])
    return np.array(codes).reshape(len(H), -1)


def public_cases():
    """The surfaces labs scan, at the default object site (name, mesh, roi None = visible from above)."""
    import planner
    from sim.phantoms import sphere_phantom, tissue_phantom
    from sim.surfaces import bumpy_sheet, bunny_on_site, forearm

    root = Path(__file__).resolve().parents[1]
    shared = next((c for c in (root / ".." / "shared" / "data", root / ".." / ".." / "shared" / "data")
                   if c.is_dir()), root / ".." / "shared" / "data")  # beside the repository or its worktree folder
    bunny = planner.load_mesh(bunny_on_site(shared / "bunny.ply", 0.10), repair=True)
    return [("README sphere", sphere_phantom(0.05).mesh, None),
            ("forearm r35 x 120", forearm(), None),
            ("bunny 100 mm", bunny, None),
            ("bunny upright 100 mm", planner.load_mesh(bunny_on_site(shared / "bunny.ply", 0.10, upright=True), repair=True),
             None),
            ("tissue phantom", tissue_phantom(0, resolution=0.001).mesh, None),
            ("sheet, 8 mm bumps", bumpy_sheet(), None)]


def plan_public_cases(only: str | None = None):
    """Planned coverage of the public surfaces: single-normal pose set (before) vs the full search (after),
    their ratio, and the proof over what the full search still loses (area proven, by reason)."""
    import planner
    import robots

    cell = robots.default_cell()
    print(f"{'surface':20s} {'faces':>7s} | {'before: cover':>13s} {'lost':>5s} | {'after: cover':>12s} {'lost':>5s} "
          f"{'valid':>5s} {'t (s)':>6s} | lost area after (mm^2) by reason")
    for name, mesh, roi in public_cases():
        if only and only not in name:
            continue
        row = []
        for search in ("single-normal", "full"):
            t0 = time.perf_counter()
            try:
                plan = planner.plan_coverage(mesh, fov=0.010, overlap=0.2, cell=cell, roi=roi,
                                             poses=planner.PoseSetSettings(search=search))
            except planner.PlanInvalidError as e:
                plan = e.plan
            row.append((plan, time.perf_counter() - t0))
        (b, _), (a, ta) = row
        lost = (a.coverage.get("pose_search") or {}).get("lost_area_m2_by_reason", {})
        print(f"{name:20s} {len(mesh.faces):7d} | {100 * b.coverage['planned_coverage']:12.1f}% {len(b.losses):5d} | "
              f"{100 * a.coverage['planned_coverage']:11.1f}% {len(a.losses):5d} {str(a.valid):>5s} {ta:6.1f} | "
              + ", ".join(f"{k}: {1e6 * v:.0f}" for k, v in lost.items()))
        print(f"{'':20s} losses after: {a.coverage['losses_by_reason']}; before: {b.coverage['losses_by_reason']}")
        cb, ca = b.coverage["planned_coverage"], a.coverage["planned_coverage"]
        proof = (a.coverage.get("pose_search") or {}).get("loss_proof")
        print(f"{'':20s} coverage after / before = {ca / max(cb, 1e-12):.2f}; lost after {1e6 * (1 - ca) * a.coverage['roi_area_m2']:.0f}"
              f" mm^2; " + ("proof: none (pose-first rounds ran out)" if proof is None else
                            f"proven {1e6 * proof['proven_area_m2']:.0f} of {1e6 * proof['area_m2']:.0f} mm^2 over "
                            f"{proof['poses_checked']} poses ({proof['free_poses']} free): "
                            + ", ".join(f"{k}: {1e6 * v:.0f} mm^2" for k, v in proof["proven_area_m2_by_reason"].items())))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer, smaller cases")
    ap.add_argument("--public", action="store_true", help="only the planned coverage of the public surfaces")
    ap.add_argument("--only", default=None, help="with --public: the surfaces whose name contains this, e.g. bunny")
    args = ap.parse_args()
    print(f"load: {os.getloadavg()}")
    if args.public:
        plan_public_cases(args.only)
        return
    cases = [sphere_case(a) for a in ((20, 40, 60) if args.quick else (15, 30, 45, 60, 75))]
    cases += [sheet_case(s) for s in ((0.05, 0.1) if args.quick else (0.05, 0.1, 0.15, 0.2))]
    rows = []
    print(f"{'case':14s} {'faces':>7s} {'ROI cm2':>8s} {'patches':>7s} {'bound':>6s} {'cover':>7s} {'t (s)':>6s} "
          f"{'ms/patch':>8s} | {'flat n':>6s} {'flat cov':>8s} | {'transl n':>8s} {'transl cov':>10s}")
    for name, mesh, roi in cases:
        sample_patches(mesh, roi=roi) if not rows else None  # warm-up (imports, embree BVH)
        t0 = time.perf_counter()
        ps = sample_patches(mesh, roi=roi)
        dt = time.perf_counter() - t0
        area = ps.report.roi_area
        n = len(ps.patches)
        fn, fc = flat_grid_baseline(mesh, roi)
        tr = sample_patches(mesh, roi=roi, strategy="translation")
        rows.append((area, dt, n))
        print(f"{name:14s} {len(mesh.faces):7d} {area * 1e4:8.1f} {n:7d} {area / 0.008 ** 2:6.0f} {ps.report.coverage:7.4f} "
              f"{dt:6.2f} {1e3 * dt / n:8.2f} | {fn:6d} {fc:8.4f} | {len(tr.patches):8d} {tr.report.coverage:10.4f}")
        last = (mesh, ps)
    a, t, n = map(np.array, zip(*rows))
    k_area = np.polyfit(np.log(a), np.log(t), 1)[0]
    k_patch = np.polyfit(np.log(n), np.log(t), 1)[0]
    print(f"growth exponent: time ~ area^{k_area:.2f}, time ~ patches^{k_patch:.2f} (1 = linear)")

    # verification: batched vs per-ray loop on the same patches
    mesh, ps = last
    idx = MeshIndex.build(mesh)
    spec = OctSpec()
    H = np.array([p.H_o_rw for p in ps.patches])
    sub = H[:: max(1, len(H) // 8)][:8]
    t0 = time.perf_counter()
    patch_ascans(idx, H, spec)
    t_ours = (time.perf_counter() - t0) / len(H)
    t0 = time.perf_counter()
    loop = per_ray_loop(idx, sub, spec)
    t_loop = (time.perf_counter() - t0) / len(sub)
    agree = (loop == patch_ascans(idx, sub, spec)).mean()
    print(f"verification (32x32 A-scans/patch): batched {1e3 * t_ours:.2f} ms/patch, per-ray loop "
          f"{1e3 * t_loop:.1f} ms/patch -> {t_loop / t_ours:.0f}x faster; codes agree on {100 * agree:.2f} %")
    print(f"load: {os.getloadavg()}")


if __name__ == "__main__":
    main()
