"""The cheap geometry of the collision world (bounding boxes, point distances, near-tissue test, clearance
minimum) and the batched kinematics kernels, against FCL, the k-d tree and Pinocchio."""
import fcl
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import robots
from planner.motion.collision import COVER_SPACING, CollisionWorld
from planner.motion.kinematics import ProbeKinematics
from planner.motion.obb import half_extents, point_distance, separated
from robots.tool import Shape


def _poses(rng, m, spread=0.12):
    H = np.tile(np.eye(4), (m, 1, 1))
    H[:, :3, :3] = Rotation.random(m, random_state=int(rng.integers(1 << 30))).as_matrix()
    H[:, :3, 3] = rng.uniform(-spread, spread, (m, 3))
    return H


def _fcl(kind, dims, H):
    geom = {"box": lambda: fcl.Box(*dims), "cylinder": lambda: fcl.Cylinder(*dims), "sphere": lambda: fcl.Sphere(*dims)}
    return fcl.CollisionObject(geom[kind](), fcl.Transform(H[:3, :3], H[:3, 3]))


def test_separated_boxes_agree_with_fcl_exactly():
    """Two boxes: 'separated' exactly when FCL finds no contact (parallel and random orientations)."""
    rng = np.random.default_rng(3)
    m = 3000
    Ha, Hb = _poses(rng, m), _poses(rng, m)
    Hb[:500, :3, :3] = Ha[:500, :3, :3]  # parallel faces and edges: the degenerate edge axes
    a, b = rng.uniform(0.01, 0.08, (m, 3)), rng.uniform(0.01, 0.08, (m, 3))
    sep = separated(Ha, a, Hb, b)
    req = fcl.CollisionRequest()
    hit = np.array([fcl.collide(_fcl("box", 2 * a[i], Ha[i]), _fcl("box", 2 * b[i], Hb[i]), req,
                                fcl.CollisionResult()) > 0 for i in range(m)])
    assert 0.2 < sep.mean() < 0.8  # both verdicts occur
    np.testing.assert_array_equal(sep, ~hit)


@pytest.mark.parametrize("kinds", [("cylinder", "box"), ("cylinder", "cylinder"), ("sphere", "cylinder")])
def test_separated_primitives_never_touch(kinds):
    """Cylinders and spheres inflated by a distance lie in their boxes: 'separated' pairs never touch in FCL."""
    rng = np.random.default_rng(5)
    m, inflate = 1500, 0.002
    shapes = {"box": lambda: (rng.uniform(0.02, 0.1, 3),), "cylinder": lambda: (rng.uniform(0.01, 0.05, 2),),
              "sphere": lambda: (rng.uniform(0.01, 0.05, 1),)}
    Ha, Hb = _poses(rng, m, 0.05), _poses(rng, m, 0.05)
    n_sep = 0
    for i in range(m):
        sa, sb = (Shape(k, k, tuple(shapes[k]()[0]), np.eye(4)) for k in kinds)
        dims = [(np.asarray(s.dims) + ([2 * inflate] * 3 if s.kind == "box" else
                                       [inflate, 2 * inflate] if s.kind == "cylinder" else [inflate])) for s in (sa, sb)]
        sep = separated(Ha[i:i + 1], half_extents(sa, inflate)[None], Hb[i:i + 1], half_extents(sb, inflate)[None])[0]
        if sep:
            n_sep += 1
            assert fcl.collide(_fcl(sa.kind, dims[0], Ha[i]), _fcl(sb.kind, dims[1], Hb[i]), fcl.CollisionRequest(),
                               fcl.CollisionResult()) == 0
    assert 0.1 * m < n_sep < 0.9 * m


@pytest.fixture(scope="module")
def cell():
    return robots.default_cell()


def test_world_verdicts_equal_fcl_on_every_checked_pair(cell):
    """in_collision and configs_free (bounding spheres, boxes, then FCL) give the verdict of FCL on every checked
    self and table pair with fresh transforms, on configurations where the wrist folds onto the tool."""
    r = cell.robot
    world = CollisionWorld(r, cell.tool, table_z=cell.table_z)
    rng = np.random.default_rng(11)
    Q = rng.uniform(r.q_min, r.q_max, (300, 6))
    Q[:150, 4] = rng.uniform(r.q_min[4], r.q_max[4], 150)  # joint 5 anywhere: the tool folds onto the arm
    req = fcl.CollisionRequest()
    H = world.shape_poses(Q)

    def naive(n):
        def obj(k, kind):
            o = getattr(world.moving[k], kind)
            o.setTransform(fcl.Transform(H[n, k, :3, :3], H[n, k, :3, 3]))
            return o
        hit = any(fcl.collide(obj(i, "swept"), world.static[s][1], req, fcl.CollisionResult()) > 0
                  for i, s in world._pairs_static)
        return hit or any(fcl.collide(obj(i, "swept"), obj(k, "swept"), req, fcl.CollisionResult()) > 0
                          for i, k in world._pairs_self)

    expect = np.array([naive(n) for n in range(len(Q))])
    single = np.array([world.in_collision(q) for q in Q])
    assert 0.1 < expect.mean() < 0.9
    np.testing.assert_array_equal(single, expect)
    first = np.flatnonzero(expect)
    assert world.configs_free(Q) == first[0]
    assert world.configs_free(Q[~expect]) == -1


def test_probe_kernel_matches_pinocchio(cell):
    """Probe positions and speeds of the numba kernel equal Pinocchio's frame placement and Jacobian."""
    r, H_og = cell.robot, cell.tool.H_og
    rng = np.random.default_rng(1)
    Q, dQ = rng.uniform(r.q_min, r.q_max, (40, 6)), rng.normal(0, 1, (40, 6))
    kin = ProbeKinematics(r, H_og)
    P, S = kin.points_speeds(Q, dQ)
    for q, dq, p, s in zip(Q, dQ, P, S):
        Hf = r.fk(q, r.flange_frame)
        np.testing.assert_allclose(p, (Hf @ H_og)[:3, 3], atol=1e-12)
        J = r.jacobian(q, r.flange_frame)  # (6, 6) world-aligned at the flange origin: v, w
        v = J[:3] @ dq + np.cross(J[3:] @ dq, Hf[:3, :3] @ H_og[:3, 3])
        assert s == pytest.approx(np.linalg.norm(v), rel=1e-10)
        assert kin.angular_speeds(q[None], dq[None])[0] == pytest.approx(np.linalg.norm(J[3:] @ dq), rel=1e-10)
    np.testing.assert_allclose(kin.speeds(Q, dQ), S)
    np.testing.assert_allclose(kin.points(Q), P)


@pytest.mark.parametrize("kind,dims", [("box", (0.03, 0.05, 0.08)), ("cylinder", (0.02, 0.06)), ("sphere", (0.03,))])
def test_point_distance_equals_fcl(kind, dims):
    """Distance from a placed primitive to points: FCL's distance to a point-sized sphere, 0 inside."""
    rng = np.random.default_rng(2)
    H = _poses(rng, 1)[0]
    shape = Shape(kind, kind, dims, np.eye(4))
    P = H[:3, 3] + rng.uniform(-0.08, 0.08, (200, 3))
    d = point_distance(shape, H, P)
    body = _fcl(kind, dims, H)
    for p, di in zip(P, d):
        dot = fcl.CollisionObject(fcl.Sphere(1e-9), fcl.Transform(p))
        ref = fcl.distance(body, dot, fcl.DistanceRequest(), fcl.DistanceResult())
        assert di == pytest.approx(max(ref + 1e-9, 0.0), abs=2e-6)
    assert (d == 0).any() and (d > 0.01).any()


def test_min_object_clearance_equals_the_minimum_over_configurations(cell):
    """The pruned minimum over configurations is exactly the smallest single-configuration clearance."""
    import trimesh

    r = cell.robot
    m = trimesh.creation.icosphere(3, 0.05)
    m.apply_translation(np.asarray(cell.object_site) + [0, 0, 0.05])
    world = CollisionWorld(r, cell.tool, object_mesh=m, table_z=cell.table_z)
    rng = np.random.default_rng(4)
    q0 = np.array([0.0, 0.5, 0.3, 0.0, 0.8, 0.0])
    Q = np.clip(q0 + rng.normal(0, 0.15, (25, 6)), r.q_min, r.q_max)
    each = [world.object_clearance(q) for q in Q]
    assert world.min_object_clearance(Q) == min(each)
    assert world.min_object_clearance(Q[:0]) == np.inf


def test_object_clearance_on_a_mesh_with_long_edges_equals_fcl_on_the_whole_mesh(cell):
    """A slab of 12 triangles (edges up to 157 mm): the pruned clearance (broad phase on a split copy, exact query
    on candidate triangles) equals FCL's distance from every shape to the whole original mesh, to FCL's GJK
    accuracy (a few um; a missed triangle would cost millimetres)."""
    import trimesh

    m = trimesh.creation.box((0.12, 0.10, 0.02))
    m.apply_translation(np.asarray(cell.object_site) + [0, 0, 0.01])
    world = CollisionWorld(cell.robot, cell.tool, object_mesh=m, table_z=cell.table_z)
    assert world.object_cover <= COVER_SPACING < float(m.edges_unique_length.max())
    rng = np.random.default_rng(5)
    Q = np.clip(np.array([-0.21, 1.08, 0.54, 0.19, 0.4, 1.48]) + rng.normal(0, 0.1, (40, 6)),  # the lens near the slab
                cell.robot.q_min, cell.robot.q_max)
    pruned = np.array([world.object_clearance(q) for q in Q])
    whole = np.array([world.clearance(q)["object"] for q in Q])
    np.testing.assert_allclose(np.maximum(pruned, 0), np.maximum(whole, 0), rtol=0, atol=1e-5)  # FCL box-triangle GJK: ~4 um
    assert (whole < 0.02).sum() >= 5 and (whole > 0.05).any()


def test_near_object_is_exact_along_paths_and_scattered_points(cell):
    """The bounded near-tissue test equals the nearest-vertex rule at every point, dense paths and scattered ones."""
    import trimesh

    m = trimesh.creation.icosphere(3, 0.05)
    m.apply_translation(np.asarray(cell.object_site) + [0, 0, 0.05])
    world = CollisionWorld(cell.robot, cell.tool, object_mesh=m, table_z=cell.table_z)
    rng = np.random.default_rng(8)
    c = m.bounds.mean(axis=0)
    walk = c + np.cumsum(rng.normal(0, 0.0004, (4000, 3)), axis=0) + [0, 0, 0.07]  # 0.4 mm steps over the top
    P = np.vstack([walk, c + rng.uniform(-0.12, 0.12, (500, 3))])
    d, edge = world.cover_distance(P), world.object_cover
    assert 0 < edge <= min(COVER_SPACING, float(m.edges_unique_length.max()))
    for dist in (0.005, 0.03, 0.06):
        expect = d <= dist + edge
        assert 0 < expect.mean() < 1
        np.testing.assert_array_equal(world.near_object(P, dist), expect)


def test_compiled_pair_test_equals_the_vectorised_one():
    """pairs_close (compiled, per configuration and pair) = bounding spheres within the gap and boxes not separated."""
    from planner.motion.obb import pairs_close

    rng = np.random.default_rng(9)
    N, K = 300, 5
    H = _poses(rng, N * K, 0.1).reshape(N, K, 4, 4)
    radii, half = rng.uniform(0.02, 0.08, K), rng.uniform(0.01, 0.05, (K, 3))
    first, second = np.array([0, 0, 1, 2, 3]), np.array([1, 4, 3, 4, 4])
    got = pairs_close(H, first, second, radii, half, 0.004)
    d = np.linalg.norm(H[:, first][..., :3, 3] - H[:, second][..., :3, 3], axis=2)
    n, p = np.nonzero(d <= radii[first] + radii[second] + 0.004)
    expect = np.zeros((N, len(first)), bool)
    expect[n, p] = ~separated(H[n, first[p]], half[first[p]], H[n, second[p]], half[second[p]])
    assert 0.05 < expect.mean() < 0.95
    np.testing.assert_array_equal(got, expect)


def test_axis_reach_bounds_every_point_of_the_shapes_it_moves():
    """axis_reach (compiled): r_j - pad is the largest distance from joint j's axis line to a point of the bounding
    balls of the shapes j moves (reached by the ball point farthest from the axis), 0 where it moves none."""
    from planner.motion.obb import axis_reach

    rng = np.random.default_rng(12)
    N, nj, K = 40, 4, 6
    oMi = _poses(rng, N * nj, 0.3).reshape(N, nj, 4, 4)
    H = _poses(rng, N * K, 0.3).reshape(N, K, 4, 4)
    axes = np.eye(3)[rng.integers(0, 3, nj)]
    radii = rng.uniform(0.01, 0.1, K)
    moved_by = rng.random((K, nj)) < 0.6
    moved_by[:, 3] = False  # a joint that moves nothing
    got = axis_reach(oMi, H, axes, radii, moved_by, 0.002)
    dirs = rng.normal(size=(2000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for n in range(N):
        for j in range(nj):
            a = oMi[n, j, :3, :3] @ axes[j]
            far = 0.0
            for k in np.flatnonzero(moved_by[:, j]):
                v = H[n, k, :3, 3] - oMi[n, j, :3, 3]
                radial = v - (v @ a) * a
                ball = H[n, k, :3, 3] + radii[k] * dirs  # sampled ball points, and the farthest one exactly
                far = max(far, np.linalg.norm(np.cross(ball - oMi[n, j, :3, 3], a), axis=1).max(),
                          np.linalg.norm(radial) + radii[k])
            assert got[n, j] - 0.002 == pytest.approx(far, abs=1e-12)


def test_static_close_equals_the_numpy_expression():
    """static_close (compiled) = the vectorised table / sphere gap test, bit for bit, also exactly on the boundary."""
    from planner.motion.obb import static_close

    rng = np.random.default_rng(5)
    N, K, P = 200, 6, 7
    C = rng.normal(scale=0.3, size=(N, K, 4, 4))[:, :, :3, 3]  # strided, as the world passes it
    shape = rng.integers(0, K, P)
    radii = rng.uniform(0.02, 0.1, K)
    is_table = np.array([True, False, False, True, False, False, False])
    top, centre, radius = rng.normal(scale=0.1, size=P), rng.normal(scale=0.2, size=(P, 3)), rng.uniform(0, 0.2, P)
    Ci = C[:, shape]
    g = np.where(is_table, Ci[..., 2] - radii[shape] - 0.001 - top,
                 np.sqrt(np.sum((Ci - centre) ** 2, axis=2)) - radii[shape] - 0.001 - radius)
    got = static_close(C, shape, radii, is_table, top, centre, radius, 0.001)
    assert 0.05 < got.mean() < 0.95
    assert np.array_equal(got, g <= 0)
    radius = radius + g[0]  # configuration 0 exactly on every sphere's boundary
    top = top + g[0]
    g0 = np.where(is_table, Ci[0, :, 2] - radii[shape] - 0.001 - top,
                  np.sqrt(np.sum((Ci[0] - centre) ** 2, axis=1)) - radii[shape] - 0.001 - radius)
    assert np.array_equal(static_close(C, shape, radii, is_table, top, centre, radius, 0.001)[0], g0 <= 0)
