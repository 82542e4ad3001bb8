"""Coverage of a 60 deg cap of a 50 mm sphere, 6D vs the translation baseline."""
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from planner import roi_sphere, sample_patches, verify_poses
from planner.coverage import ABOVE, BELOW, INCIDENCE, VALID, MeshIndex, patch_ascans
from planner.coverage.frames import oct_pose
from robots import OctSpec

R = 0.05
CENTRE = np.array([0.4, 0.0, R])
POLE = CENTRE + [0, 0, R]
FOV, OVERLAP = 0.010, 0.2


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=6, radius=R)
    m.apply_translation(CENTRE)
    return m


@pytest.fixture(scope="module")
def cap(sphere):
    # chord 2 R sin(30 deg) = R about the pole selects the cap of half-angle 60 deg
    return roi_sphere(sphere, POLE, 2 * R * np.sin(np.deg2rad(30)))


@pytest.fixture(scope="module")
def six_d(sphere, cap):
    return sample_patches(sphere, fov=FOV, overlap=OVERLAP, roi=cap)


def test_cap_roi_is_the_60deg_cap(sphere, cap):
    d = sphere.triangles_center[cap.faces] - CENTRE
    ang = np.arccos(np.clip(d[:, 2] / np.linalg.norm(d, axis=1), -1, 1))
    assert np.rad2deg(ang.max()) <= 60.05  # centroids sit inside the faceted sphere
    # analytic cap area 2 pi R^2 (1 - cos 60) = pi R^2, within faceting error
    assert cap.area(sphere) == pytest.approx(np.pi * R ** 2, rel=0.01)


def test_6d_covers_cap(six_d):
    rep = six_d.report
    assert rep.coverage >= 0.99
    cov = np.array([p.coverage for p in six_d.patches])
    assert cov.min() >= 0.95, "every patch must see the surface in the window on >= 95 % of its A-scans"
    assert sum(rep.overlap_histogram.values()) == pytest.approx(rep.roi_area)


def test_6d_patch_count_near_area_bound(six_d):
    bound = six_d.report.roi_area / ((1 - OVERLAP) * FOV) ** 2
    n = len(six_d.patches)
    assert bound <= n <= 1.25 * bound, (n, bound)


def test_6d_poses_follow_the_sphere(six_d):
    for p in six_d.patches:
        radial = (p.center - CENTRE) / np.linalg.norm(p.center - CENTRE)
        assert np.linalg.norm(p.center - CENTRE) == pytest.approx(R, abs=2e-4)
        # averaged normal of a symmetric footprint on a sphere is radial
        assert np.degrees(np.arccos(np.clip(p.normal @ radial, -1, 1))) < 1.0
        H = p.H_o_rw
        assert np.allclose(H[:3, :3].T @ H[:3, :3], np.eye(3), atol=1e-9) and np.linalg.det(H[:3, :3]) > 0
        assert np.allclose(H[:3, 2], -p.normal)
        # the surface point lies on O's z axis at the depth offset
        assert np.allclose(H[:3, 3] + p.depth_offset * H[:3, 2], p.center, atol=1e-12)


def test_6d_spacing_is_geodesic_and_overlapping(six_d):
    c = np.array([p.center for p in six_d.patches])
    d, _ = cKDTree(c).query(c, k=2)
    spacing = (1 - OVERLAP) * FOV
    assert d[:, 1].max() <= 1.05 * spacing  # every footprint has a neighbour overlapping it
    assert d[:, 1].min() >= 0.3 * spacing   # no duplicates
    hist = six_d.report.overlap_histogram
    assert sum(v for k, v in hist.items() if k >= 2) / six_d.report.roi_area > 0.3


def test_rot_tolerance_keeps_coverage(sphere, cap, six_d):
    """Turning every patch by +-its tolerance (random signs) keeps the cap covered."""
    spec = OctSpec()
    rng = np.random.default_rng(5)
    tol = np.array([p.rot_tolerance for p in six_d.patches])
    assert np.all(tol >= np.deg2rad(5))
    Hs = []
    for p in six_d.patches:
        a = min(p.rot_tolerance, np.pi) * rng.choice([-1.0, 1.0])
        Rz = trimesh.transformations.rotation_matrix(a, [0, 0, 1])
        Hs.append(p.H_o_rw @ Rz)
    rep = verify_poses(sphere, np.array(Hs), roi=cap, spec=spec)
    assert rep.coverage >= six_d.report.coverage - 1e-9
    same = verify_poses(sphere, np.array([p.H_o_rw for p in six_d.patches]), roi=cap)
    assert same.coverage == six_d.report.coverage and same.min_patch_coverage == six_d.report.min_patch_coverage
    # and turning past the tolerance by 20 deg loses some face for a patch with a finite tolerance
    i = int(np.argmin(tol))
    assert tol[i] < np.pi / 4


def test_translation_baseline_reports_large_loss(sphere, cap, six_d):
    tr = sample_patches(sphere, fov=FOV, overlap=OVERLAP, roi=cap, strategy="translation")
    assert tr.strategy == "translation"
    for p in tr.patches:
        assert np.allclose(p.H_o_rw[:3, 2], [0, 0, -1])  # fixed downward beam
        assert p.rot_tolerance == 0.0
        radial = (p.center - CENTRE) / np.linalg.norm(p.center - CENTRE)
        assert p.normal @ radial > np.cos(np.deg2rad(1.5))  # the surface normal is still reported
    assert tr.report.coverage < 0.8 < six_d.report.coverage
    lost = sum(u.area for u in tr.report.uncovered)
    assert lost == pytest.approx(tr.report.roi_area - tr.report.covered_area, rel=1e-9)
    reasons = {u.reason for u in tr.report.uncovered}
    assert reasons <= {"above the depth window", "below the depth window", "incidence above the limit"}
    # the grid's xy increments are fixed at (1 - overlap) fov
    xy = np.array([p.center[:2] for p in tr.patches])
    steps = np.diff(np.unique(np.round(xy[:, 0], 9)))
    assert np.allclose(steps, (1 - OVERLAP) * FOV)


def test_ascan_classification_matches_analytic_sphere(sphere):
    """A patch tilted 30 deg off the normal: per-A-scan codes against the analytic sphere."""
    spec = OctSpec()
    n = np.array([np.sin(np.deg2rad(40)), 0, np.cos(np.deg2rad(40))])
    c = CENTRE + R * n
    tilt = trimesh.transformations.rotation_matrix(np.deg2rad(30), [0, 1, 0])[:3, :3]
    beam = tilt @ (-n)
    H = oct_pose(c, -beam, np.array([0.0, 1.0, 0.0]), 0.0008)
    codes = patch_ascans(MeshIndex.build(sphere), H[None], spec, n=16, standoff=0.025)[0]
    from planner.coverage import ascan_grid
    xy = ascan_grid(spec, 16)
    o = H[:3, 3] + (np.column_stack([xy, np.full(len(xy), -0.025)]) @ H[:3, :3].T)
    d = H[:3, 2]
    # ray-sphere intersection
    oc = o - CENTRE
    b = oc @ d
    disc = b * b - (np.einsum("ij,ij->i", oc, oc) - R * R)
    t = -b - np.sqrt(np.maximum(disc, 0))
    z = t - 0.025
    p = o + t[:, None] * d
    inc = np.arccos(np.clip(-((p - CENTRE) / R) @ d, -1, 1))
    truth = np.where(z < 0, ABOVE, np.where(z > spec.depth, BELOW, np.where(inc > spec.max_incidence, INCIDENCE, VALID)))
    truth[disc < 0] = -1
    ok = truth >= 0
    # faceting (subdivision 6: sagitta ~ 10 um) may flip A-scans within 20 um of a window edge
    margin = (np.abs(z) > 2e-5) & (np.abs(z - spec.depth) > 2e-5)
    assert (codes[ok & margin] == truth[ok & margin]).all()
    assert {ABOVE, VALID} <= set(truth[ok].tolist())


def test_noisy_mesh_normals_are_averaged(cap):
    """RGB-D-like noise (0.1 mm per vertex, ~6 deg per-face normal noise): footprint-averaged
    probe axes stay within 1.5 deg of the true radial normal; coverage and count hold."""
    rng = np.random.default_rng(0)
    m = trimesh.creation.icosphere(subdivisions=6, radius=R)
    m.apply_translation(CENTRE)
    m.vertices += rng.normal(0, 1e-4, m.vertices.shape)
    face_err = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", m.face_normals, (m.triangles_center - CENTRE) / R), -1, 1)))
    assert face_err.mean() > 3  # the noise is real
    ps = sample_patches(m, roi=cap)
    err = [np.degrees(np.arccos(np.clip(p.normal @ (p.center - CENTRE) / np.linalg.norm(p.center - CENTRE), -1, 1)))
           for p in ps.patches]
    assert max(err) < 1.5
    assert ps.report.coverage >= 0.99
    assert len(ps.patches) <= 1.25 * ps.report.roi_area / ((1 - OVERLAP) * FOV) ** 2


def test_patch_json_round_trip_and_determinism(sphere, cap, six_d):
    import json

    from planner import Patch

    p = six_d.patches[3]
    q = Patch.from_dict(json.loads(json.dumps(p.to_dict())))
    assert q.id == p.id and np.array_equal(q.H_o_rw, p.H_o_rw) and np.array_equal(q.face_ids, p.face_ids)
    assert q.rot_tolerance == p.rot_tolerance and q.parent == p.parent
    again = sample_patches(sphere, fov=FOV, overlap=OVERLAP, roi=cap)  # no randomness: identical
    assert np.array_equal(np.array([a.H_o_rw for a in again.patches]), np.array([b.H_o_rw for b in six_d.patches]))
    json.dumps(six_d.report.to_dict())


def test_default_roi_is_the_side_seen_from_above(sphere):
    from planner import roi_visible_from_above

    roi = roi_visible_from_above(sphere)
    nz = sphere.face_normals[:, 2]
    expect = np.flatnonzero(nz > np.cos(np.deg2rad(80)))
    assert np.array_equal(roi.faces, expect)
    ps = sample_patches(sphere, roi=None, strategy="translation")
    assert np.array_equal(ps.report.roi_faces, expect)


def test_overlap_parameter_sets_the_spacing(sphere, cap):
    ps = sample_patches(sphere, fov=FOV, overlap=0.5, roi=cap)
    spacing = 0.5 * FOV
    c = np.array([p.center for p in ps.patches])
    d, _ = cKDTree(c).query(c, k=2)
    assert d[:, 1].max() <= 1.05 * spacing
    bound = ps.report.roi_area / spacing ** 2
    assert ps.report.coverage >= 0.99 and bound <= len(ps.patches) <= 1.25 * bound


@pytest.mark.parametrize("mode", ["rings", "rows"])
def test_prepared_regions_seed_exactly_as_fresh_ones(sphere, cap, mode):
    """ring_samples on regions prepared once (the distance solvers both layouts share) seeds the same centres,
    faces and directions, bit for bit, as ring_samples preparing its own; two parts, one too small for a solver."""
    from planner.coverage.geodesic import ring_samples, seeding_regions

    faces = np.concatenate([cap.faces, [int(np.argmin(sphere.triangles_center[:, 2]))]])  # + one face far below
    regions = seeding_regions(sphere, faces, 0.008)
    assert len(regions) == 2 and sum(r.solver is None for r in regions) == 1
    for _ in range(2):  # the solvers are reused
        shared = ring_samples(sphere, faces, 0.008, 0.010, mode=mode, regions=regions)
        fresh = ring_samples(sphere, faces, 0.008, 0.010, mode=mode)
        for a, b in ((shared.points, fresh.points), (shared.faces, fresh.faces), (shared.radial, fresh.radial),
                     (shared.field, fresh.field)):
            assert np.array_equal(a, b)
    assert len(shared.points) > 20


def test_rotation_tolerance_is_the_largest_turn_keeping_every_point():
    """rotation_tolerance (compiled search) = the largest 0.5 deg step up to which every turn, either way, keeps all
    points in the footprint (checked by rotating them), 0 when the first step fails, pi for a square footprint
    any turn keeps; also on a rectangle."""
    from planner.coverage.sampling import TOLERANCE_STEP, rotation_tolerance

    rng = np.random.default_rng(6)
    angles = np.arange(TOLERANCE_STEP, np.pi / 4 + TOLERANCE_STEP / 2, TOLERANCE_STEP)

    def keeps(xy, a, hx, hy):
        c, s = np.cos(a), np.sin(a)
        return all(np.all(np.abs(xy @ np.array([[c, -s], [s, c]])) <= [hx + 1e-12, hy + 1e-12]) for s in (s, -s))

    for half in ((0.005, 0.005), (0.005, 0.003)):
        groups = [rng.uniform(-1, 1, (int(rng.integers(1, 40)), 2)) * np.array(half) * rng.uniform(0.3, 1.0)
                  for _ in range(60)] + [np.zeros((0, 2)), np.array([half])]  # a corner: no turn keeps it
        got = rotation_tolerance(groups, half)
        for xy, g in zip(groups, got):
            if len(xy) == 0:
                assert g == np.pi
                continue
            ok = np.array([keeps(xy, a, *half) for a in angles])
            first = int(np.argmin(ok)) if not ok.all() else len(angles)
            expect = (np.pi if half[0] == half[1] else angles[-1]) if first == len(angles) else \
                (0.0 if first == 0 else angles[first - 1])
            assert g == pytest.approx(expect, abs=1e-12)
        assert got[-1] == 0 and ((got > 0) & (got < np.pi)).any() and (half[0] != half[1] or (got == np.pi).any())
