"""Coverage of freeform surfaces (tissue phantom, a narrow ridge, the real bunny range scan)."""
import numpy as np
import pytest
import trimesh

from planner import load_mesh, sample_patches
from planner.coverage import OUTSIDE, REASONS, VALID, MeshIndex, face_visibility
from planner.coverage.sampling import patch_poses
from robots import OctSpec

from ..paths import SHARED_DATA

BUNNY = SHARED_DATA / "bunny.ply"


def height_mesh(f, size=0.06, h=0.0005, offset=(0.4, 0.0, 0.05)):
    """Open height-field sheet z = f(x, y) over a size x size square (m), normals up."""
    n = int(round(size / h)) + 1
    x = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(x, x)
    V = np.column_stack([X.ravel(), Y.ravel(), f(X, Y).ravel()]) + offset
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return trimesh.Trimesh(V, np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])]), process=False)


def check_uncovered_is_explained(mesh, ps):
    """The uncovered list accounts for the lost area, names a known reason, and a patch centred on
    each region (normal-aligned, as the sampler would place it) indeed cannot see it."""
    rep = ps.report
    lost = sum(u.area for u in rep.uncovered)
    assert lost == pytest.approx(rep.roi_area - rep.covered_area, rel=1e-6, abs=1e-12)
    idx = MeshIndex.build(mesh)
    for u in rep.uncovered:
        assert u.reason in REASONS.values()
        assert u.reason != REASONS[OUTSIDE], "every loss must have a physical reason"
        assert np.all(rep.face_count[u.face_ids] == 0)
        f = u.face_ids[np.argmin(np.linalg.norm(idx.centers[u.face_ids] - u.center, axis=1))]
        _, H = patch_poses(idx, idx.centers[[f]], np.array([f]), np.zeros((1, 3)), ps.fov, ps.depth_offset, OctSpec())
        hits = face_visibility(idx, H, OctSpec(), np.array([f]))
        assert not np.any(hits.code[hits.face == f] == VALID), u


@pytest.fixture(scope="module")
def tissue():
    from sim.phantoms import tissue_phantom

    return tissue_phantom(seed=0, resolution=0.001, site=[0.4, 0.0, 0.0]).mesh


def test_tissue_phantom_covered(tissue):
    ps = sample_patches(tissue)  # default ROI: the top, visible from above
    assert ps.report.coverage >= 0.98
    check_uncovered_is_explained(tissue, ps)
    # ROI is the top surface: no face of the vertical sides or the bottom
    n = tissue.face_normals[ps.report.roi_faces]
    assert n[:, 2].min() > np.cos(np.deg2rad(80))
    # every patch looks along the inward averaged normal, tilted where the tissue is
    tilts = np.degrees(np.arccos([-p.H_o_rw[2, 2] for p in ps.patches]))
    assert tilts.max() > 15


def test_ridge_needs_added_patches():
    """A 6 mm Gaussian ridge (sigma 4 mm): curvature takes ring patches out of the window; added
    patches fill the gaps."""
    m = height_mesh(lambda X, Y: 0.006 * np.exp(-X ** 2 / (2 * 0.004 ** 2)))
    ps = sample_patches(m)
    assert ps.report.coverage >= 0.98
    added = [p for p in ps.patches if p.parent is not None]
    assert added, "curvature should have forced added patches"
    ids = {p.id for p in ps.patches}
    assert all(p.parent in ids for p in added)
    check_uncovered_is_explained(m, ps)


@pytest.fixture(scope="module")
def bunny():
    """The bunny range scan standing on its feet, 100 mm, repaired, on the object site."""
    from sim.surfaces import bunny_on_site

    return load_mesh(bunny_on_site(BUNNY, 0.10, upright=True), repair=True)


def test_bunny_refused_without_repair():
    from planner import PlanInputError

    with pytest.raises(PlanInputError, match="non-manifold"):
        load_mesh(BUNNY)


def test_bunny_covered_with_explained_losses(bunny):
    assert max(bunny.extents) == pytest.approx(0.1)
    ps = sample_patches(bunny)
    rep = ps.report
    assert rep.coverage >= 0.98
    check_uncovered_is_explained(bunny, ps)
    assert rep.to_dict()["coverage"] == pytest.approx(rep.coverage)


def test_layouts_on_a_flat_sheet():
    """Rows tile a flat sheet like a lawnmower grid: footprints share one orientation and the
    count is near the area bound; "auto" keeps the better of rings and rows."""
    m = height_mesh(lambda X, Y: 0 * X, size=0.06, h=0.001)
    bound = 0.06 ** 2 / 0.008 ** 2
    rows = sample_patches(m, layout="rows")
    rings = sample_patches(m, layout="rings")
    auto = sample_patches(m)
    for ps in (rows, rings, auto):
        assert ps.report.coverage >= 0.99
    assert len(rows.patches) <= 1.25 * bound
    x = np.array([p.H_o_rw[:3, 0] for p in rows.patches if p.parent is None])
    # rows: seeded footprints share one x axis (up to sign; the distance field rounds off near
    # the ends of the source side, turning corner patches by up to ~30 deg); rings turn with the ring
    c = np.abs(x @ np.median(x, axis=0) / np.linalg.norm(np.median(x, axis=0)))
    assert (c > np.cos(np.deg2rad(5))).mean() >= 0.75 and c.min() > np.cos(np.deg2rad(35))
    xr = np.array([p.H_o_rw[:3, 0] for p in rings.patches if p.parent is None])
    assert np.abs(xr @ xr[0]).min() < 0.5
    assert len(auto.patches) == min(len(rows.patches), len(rings.patches))
    assert (rows.layout, rings.layout) == ("rows", "rings") and auto.layout in ("rows", "rings")
    with pytest.raises(Exception, match="layout"):
        sample_patches(m, layout="spiral")


#: the top of the upright bunny's head between its ears (RW, m), part of the area its plan loses
HEAD_TOP = np.array([0.3419, -0.0053, 0.0604])


def test_upright_bunny_lost_area_is_proven(bunny):
    """The upright bunny (100 mm, on the object site) plans to 92.9 % of its ROI, valid, and the 558 mm^2 it loses
    are proven lost by the planner (benchmarks/coverage.py --public --only "bunny upright"; the whole plan takes
    ~10 min, beyond a test's budget): 95 % is out of reach of the probe's pose set. Here a part of that area,
    51 mm^2 of the head's top between the ears: every pose of the planner's own pose set (turns, tilts, standoffs,
    fields) that sees one of its faces fails, the lens against the object, and so does the full robot wherever
    IK reaches those poses."""
    import robots
    from planner import api
    from planner.coverage import DEFAULT_DEPTH_OFFSET
    from planner.coverage.poseset import face_poses
    from planner.motion.reach import CollisionCache
    from planner.search import Searcher, explain_loss
    from planner.settings import CollisionSettings, MotionLimits, PoseSetSettings, TimingSettings

    s = api.setup(bunny, "6d", robots.default_cell(), None, MotionLimits(), TimingSettings())
    world = api.build_world(bunny, s, CollisionSettings(), 0)
    poses = PoseSetSettings()  # the set plan_coverage searches
    searcher = Searcher(MeshIndex.build(bunny), s.tool.oct, s.robot, s.tool, CollisionCache(world), poses, 0.010)
    faces = np.flatnonzero(np.linalg.norm(bunny.triangles_center - HEAD_TOP, axis=1) < 0.004)
    assert bunny.area_faces[faces].sum() > 40e-6 and bunny.face_normals[faces, 2].min() > 0.8  # an upward patch
    p = explain_loss(searcher, faces, DEFAULT_DEPTH_OFFSET)
    assert p.proven.all() and len(p.free) == 0 and (p.seen_by > 0).all() and p.poses > 1000
    assert set(p.reason) == {"collision: tool/scanhead_lens vs object"}
    assert list(p.pairs) == ["tool/scanhead_lens vs object"]
    checked = 0
    for f in faces[np.argsort(-p.seen_by)[:2]]:
        P = face_poses(searcher.index, f, poses.face_tilts, 8, 4, [(0.0, 0.0)], (0.0022,), DEFAULT_DEPTH_OFFSET)
        hits = face_visibility(searcher.index, P.H, s.tool.oct, np.array([f]))
        seen = hits.patch[(hits.code == VALID) & (hits.face == f)]
        ik = s.robot.ik_batch(P.H[seen], tool=s.tool)
        for i in range(len(seen)):
            for q in ik.q[i, :int(ik.count[i])]:
                assert ("tool/scanhead_lens", "object") in world.collisions(q)
                checked += 1
    assert checked > 0
