"""planner motion pieces against ground truth: FCL world, IK candidates, ordering, timing, transitions."""
import itertools

import numpy as np
import pinocchio as pin
import pytest
import trimesh

import robots
from planner.coverage import Patch
from planner.errors import PlanInputError
from planner.losses import LossReason
from planner.motion.collision import CollisionWorld
from planner.motion.ordering import (
    choose_along_order,
    nearest_neighbour_tour,
    order_patches,
    path_cost,
    solve_open_tsp,
)
from planner.motion.reach import inverse_condition, patch_candidates, rotation_samples
from planner.motion.timing import make_limits, probe_jacobian, time_path
from planner.motion.trajectory import peak_abs
from planner.motion.transitions import plan_transition
from robots.tool import Shape
from robots.transforms import make_pose


@pytest.fixture(scope="module")
def cell():
    return robots.default_cell()


@pytest.fixture(scope="module")
def sphere(cell):
    m = trimesh.creation.icosphere(3, 0.05)
    m.apply_translation(np.asarray(cell.object_site) + [0, 0, 0.05])
    return m


@pytest.fixture(scope="module")
def world(cell, sphere):
    return CollisionWorld(cell.robot, cell.tool, object_mesh=sphere, table_z=cell.table_z)


def _pose_above(cell, sphere, tilt=0.0):
    """OCT pose looking at the sphere top (tilted about RW y by ``tilt``), surface 0.8 mm below the window top."""
    from scipy.spatial.transform import Rotation

    c = sphere.bounds.mean(axis=0)
    n = Rotation.from_rotvec([0, tilt, 0]).apply([0, 0, 1.0])
    R = Rotation.from_rotvec([0, tilt, 0]) * Rotation.from_euler("x", 180, degrees=True)
    ctr = c + 0.05 * n
    return Patch(0, ctr, n, make_pose(R, ctr + 0.0008 * n), rot_tolerance=0.5, coverage=1.0)


def test_world_detects_table_obstacle_and_object_margin(cell, sphere, world):
    q_home = np.zeros(6)
    assert not world.in_collision(q_home)
    # flange driven down into the table
    q_down = np.array([0.0, 1.5, 0.6, 0.0, 1.0, 0.0])
    assert any("table" in b for _, b in world.collisions(q_down))
    # a box placed around the flange at home collides
    H_fl = cell.robot.fk(q_home, cell.robot.flange_frame)
    box = Shape("box", "box", (0.05, 0.05, 0.05), make_pose(None, H_fl[:3, 3]))
    w2 = CollisionWorld(cell.robot, cell.tool, table_z=cell.table_z, obstacles=(box,))
    assert w2.in_collision(q_home)
    # scan pose over the sphere top: valid, true clearance between the margin and the designed standoff
    p = _pose_above(cell, sphere)
    ik = cell.robot.ik(p.H_o_rw, tool=cell.tool)
    q = next(q for q in ik.solutions if not world.in_collision(q))
    d = world.object_clearance(q)
    assert world.margin <= d < 0.025
    # a world whose object margin exceeds that clearance rejects the same pose
    w3 = CollisionWorld(cell.robot, cell.tool, object_mesh=sphere, table_z=cell.table_z, margin=d + 0.001)
    assert w3.in_collision(q)


def test_segment_certification_keeps_true_clearance(cell, sphere, world):
    """A certified straight segment keeps the margin at every one of 400 dense samples (FCL distance)."""
    ps = [_pose_above(cell, sphere, t) for t in (-0.35, 0.35)]
    qs = []
    for p in ps:
        ik = cell.robot.ik(p.H_o_rw, tool=cell.tool, seed=np.array([0, 0.5, 0.3, 0, 0.8, 0]))
        qs.append(next(q for q in ik.solutions if not world.in_collision(q)))
    ok, _ = world.segment_free(qs[0], qs[1])
    s = np.linspace(0, 1, 400)
    d = np.array([world.object_clearance(qs[0] + si * (qs[1] - qs[0])) for si in s])
    cl = np.array([min(world.clearance(qs[0] + si * (qs[1] - qs[0]))["cell"], 1) for si in s[::20]])
    assert ok  # a wide swing over the sphere top, 40 deg of tilt, is free in this cell
    assert d.min() >= world.margin and cl.min() >= world.cell_margin
    # the certification is not vacuous: the swing passes within 3 cm of the sphere
    assert d.min() < 0.03


def test_ik_candidates_reasons(cell, sphere, world):
    p_ok = _pose_above(cell, sphere)
    far = Patch(1, np.array([1.5, 0, 0.1]), np.array([0, 0, 1.0]), make_pose(np.diag([1, -1, -1]), [1.5, 0, 0.1]),
                0.3, 1.0)
    # looking down with the depth window 30 mm below the table top: the scan head would be in the table
    into = Patch(2, np.array([0.35, 0.0, -0.03]), np.array([0, 0, 1.0]), make_pose(np.diag([1, -1, -1]), [0.35, 0.0, -0.03]),
                 0.3, 1.0)
    c = patch_candidates([p_ok, far, into], cell.robot, cell.tool, world)
    assert len(c[0]) > 0 and c[0].loss is None
    assert c[1].loss.reason is LossReason.OUT_OF_REACH and len(c[1]) == 0
    assert c[2].loss.reason is LossReason.COLLISION and len(c[2]) == 0 and c[2].counts["ik"] > 0
    assert c[2].loss.pair[1] in ("table", "object") and " vs " in c[2].loss.detail  # the head is in the table
    # every candidate reproduces its pose (rotation about the beam included) and is collision free
    for q, H, a in zip(c[0].q, c[0].H_o_rw, c[0].angles):
        Hq = cell.robot.fk(q, cell.robot.flange_frame) @ cell.tool.H_og
        np.testing.assert_allclose(Hq, H, atol=1e-6)
        assert abs(a) <= p_ok.rot_tolerance + 1e-12 and not world.in_collision(q)
    # near the wrist singularity: a pose reached with q5 = 0.01 rad is rejected as singular
    q_sing = np.array([0.1, 0.4, 0.1, 0.3, 0.01, 0.2])
    H = cell.robot.fk(q_sing, cell.robot.flange_frame) @ cell.tool.H_og
    ps = Patch(3, H[:3, 3], -H[:3, 2], H, 0.0, 1.0)
    w_empty = CollisionWorld(cell.robot, cell.tool)
    cs = patch_candidates([ps], cell.robot, cell.tool, w_empty)
    assert cs[0].loss.reason is LossReason.SINGULAR
    assert inverse_condition(cell.robot, q_sing) < 0.01 < inverse_condition(cell.robot, np.array([0.1, 0.4, 0.1, 0.3, 0.5, 0.2]))


def test_rotation_samples():
    a = rotation_samples(0.3, 7)
    assert a[0] == 0 and np.all(np.abs(a) <= 0.3) and len(np.unique(a)) == 7 and np.isclose(np.abs(a).max(), 0.3)
    full = rotation_samples(np.pi, 8)
    assert len(np.unique(np.round(np.remainder(full, 2 * np.pi), 9))) == 8
    with pytest.raises(PlanInputError):
        rotation_samples(0.3, 0)


def test_viterbi_is_exact_and_ordering_beats_nn():
    rng = np.random.default_rng(3)
    v = np.array([4.4, 4.4, 4.4, 5.6, 5.6, 7.3])
    cands = [rng.uniform(-1, 1, (rng.integers(1, 4), 6)) for _ in range(6)]
    order = list(range(6))
    choice, cost = choose_along_order(cands, order, v)
    brute = min(path_cost(np.array([cands[i][k] for i, k in zip(order, ks)]), v)
                for ks in itertools.product(*[range(len(c)) for c in cands]))
    assert cost == pytest.approx(brute)
    assert path_cost(np.array([cands[i][k] for i, k in zip(order, choice)]), v) == pytest.approx(cost)
    # grid of 120 configurations visited in random order: the tour is near the grid optimum, well below NN
    g = np.array([[x, y, 0, 0, 0, 0] for x in np.linspace(0, 1, 12) for y in np.linspace(0, 0.9, 10)])
    cands = [p[None] for p in rng.permutation(g)]
    o = order_patches(cands, v)
    optimum = 119 * 0.1 / 4.4  # every move of a grid Hamiltonian path costs 0.1 rad on joint 1 or 2
    assert o.cost <= 1.05 * optimum and o.cost <= 0.95 * o.nn_cost
    assert sorted(o.order) == list(range(len(cands)))
    _, _, nn = nearest_neighbour_tour(cands, v)
    assert nn == pytest.approx(o.nn_cost)
    with pytest.raises(PlanInputError):
        order_patches([np.zeros((0, 6))], v)
    with pytest.raises(PlanInputError, match="max_rounds = 0"):
        order_patches(cands[:3], v, max_rounds=0)


def test_open_tsp_refuses_non_finite_costs_and_returns_a_permutation():
    D = np.abs(np.subtract.outer(np.arange(6.0), np.arange(6.0)))
    assert sorted(solve_open_tsp(D)) == list(range(6))
    D[3, :] = D[:, 3] = np.inf  # a node no path reaches at finite cost
    with pytest.raises(PlanInputError, match="D = 'non-finite'"):
        solve_open_tsp(D)
    with pytest.raises(PlanInputError, match="starts = 0"):
        solve_open_tsp(np.ones((4, 4)), starts=0)


def test_timing_straight_segment_is_near_time_optimal(cell):
    r = cell.robot
    lim = make_limits(r.v_max, r.a_max, speed_scale=0.5)
    qa = np.array([0.0, 0.3, 0.2, 0.0, 0.8, 0.0])
    for dq in (np.array([0.6, -0.2, 0.1, 0.4, 0.1, 0.9]), np.array([0.02, 0.0, 0.01, 0.0, 0.0, 0.03])):
        traj, info = time_path([qa, qa + dq], lim)
        # analytic rest-to-rest optimum of a straight joint segment: the slowest joint's trapezoid / triangle
        d = np.abs(dq)
        T = max(2 * np.sqrt(di / ai) if di < vi * vi / ai else di / vi + vi / ai for di, vi, ai in zip(d, lim.v, lim.a))
        assert T - 1e-9 <= traj.duration <= 1.12 * T
        np.testing.assert_allclose(traj(0.0), qa, atol=1e-12)
        np.testing.assert_allclose(traj(traj.duration), qa + dq, atol=1e-12)
        t = np.arange(0, traj.duration, 0.001)
        assert np.max(np.abs(traj(t, 1)) / lim.v) <= 1 + 1e-9
        assert np.max(np.abs(traj(t, 2)) / lim.a) <= 1 + 1e-9
        assert np.all(peak_abs(traj, 2) <= lim.a * (1 + 1e-9))
        # the path stays on the segment: every sample is qa + s dq with 0 <= s <= 1
        q = traj(t)
        s = (q - qa) @ dq / (dq @ dq)
        np.testing.assert_allclose(q, qa + s[:, None] * dq, atol=1e-9)
        assert s.min() >= -1e-9 and s.max() <= 1 + 1e-9


def test_timing_cartesian_speed_limit(cell):
    r = cell.robot
    jac = probe_jacobian(r, cell.tool.H_og)
    qa = np.array([0.0, 0.3, 0.2, 0.0, 0.8, 0.0])
    qb = qa + np.array([0.2, -0.1, 0.05, 0.2, 0.1, 0.3])
    lim = make_limits(r.v_max, r.a_max, 1.0, cartesian_speed=0.05)
    traj, _ = time_path([qa, qb], lim, jac)
    t = np.arange(0, traj.duration, 0.001)
    # probe speed by finite differences of FK (independent of the Jacobian used for planning)
    p = np.array([(r.fk(q, r.flange_frame) @ cell.tool.H_og)[:3, 3] for q in traj(t)])
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / 0.001
    assert speed.max() <= 0.05 * 1.005
    fast, _ = time_path([qa, qb], make_limits(r.v_max, r.a_max, 1.0), jac)
    assert traj.duration > 1.5 * fast.duration


def test_timing_bad_inputs(cell):
    r = cell.robot
    with pytest.raises(PlanInputError, match="speed_scale"):
        make_limits(r.v_max, r.a_max, 0.0)
    with pytest.raises(PlanInputError, match="a_max"):
        make_limits(r.v_max, -r.a_max)
    with pytest.raises(PlanInputError, match="two distinct"):
        time_path([np.zeros(6), np.zeros(6)], make_limits(r.v_max, r.a_max))


def test_transition_around_obstacle_uses_ompl_and_is_certified(cell):
    r = cell.robot
    qa = np.array([-0.6, 0.5, 0.2, 0.0, 0.9, 0.0])
    qb = np.array([0.6, 0.5, 0.2, 0.0, 0.9, 0.0])
    mid = r.fk(np.array([0.0, 0.5, 0.2, 0.0, 0.9, 0.0]), r.flange_frame)[:3, 3]
    post = Shape("post", "box", (0.08, 0.08, 0.08), make_pose(None, mid))
    w = CollisionWorld(r, cell.tool, table_z=cell.table_z, obstacles=(post,))
    assert w.is_valid(qa) and w.is_valid(qb) and not w.segment_free(qa, qb)[0]
    tr = plan_transition(w, qa, qb, seed=1)
    assert tr.ok and tr.method == "ompl" and len(tr.waypoints) >= 3
    np.testing.assert_allclose(tr.waypoints[0], qa)
    np.testing.assert_allclose(tr.waypoints[-1], qb)
    for a, b in zip(tr.waypoints[:-1], tr.waypoints[1:]):
        for s in np.linspace(0, 1, 60):
            assert w.is_valid(a + s * (b - a))
    # an unreachable goal (inside the post) is reported, not hidden
    q_in = np.array([0.0, 0.5, 0.2, 0.0, 0.9, 0.0])
    bad = plan_transition(w, qa, q_in)
    assert not bad.ok and "collision" in bad.reason
    with pytest.raises(PlanInputError, match="max_checks"):
        plan_transition(w, qa, qb, max_checks=0)
    with pytest.raises(PlanInputError, match="time_cap"):
        plan_transition(w, qa, qb, time_cap=0.0)


def test_ordering_on_freeform_phantom_beats_nearest_neighbour(cell):
    """Tour cost <= 0.85 x the nearest-neighbour baseline on the freeform phantom."""
    from planner.coverage import sample_patches
    from sim.phantoms import tissue_phantom

    ph = tissue_phantom(0, size=(0.08, 0.06), resolution=0.001)
    ps = sample_patches(ph.mesh, spec=cell.tool.oct)
    w = CollisionWorld(cell.robot, cell.tool, object_mesh=ph.mesh, table_z=cell.table_z)
    c = [x for x in patch_candidates(ps.patches, cell.robot, cell.tool, w) if len(x)]
    assert len(c) >= 60
    o = order_patches([x.q for x in c], cell.robot.v_max, [x.configs for x in c], [x.angles for x in c])
    assert sorted(o.order) == list(range(len(c)))
    # the reported cost is the cost of the chosen configurations in the chosen order
    Q = np.array([c[i].q[k] for i, k in zip(o.order, o.choice)])
    assert path_cost(Q, cell.robot.v_max) == pytest.approx(o.cost)
    assert o.ratio <= 0.85, o.to_dict()


def test_mesh_obstacles_are_checked_with_the_cell_margin(cell):
    r = cell.robot
    q = np.zeros(6)
    p = r.fk(q, r.flange_frame)[:3, 3]
    block = trimesh.creation.box((0.04, 0.04, 0.04))
    block.apply_translation(p + [0, 0, 0.0])
    w = CollisionWorld(r, cell.tool, table_z=cell.table_z, obstacle_meshes=[("block", block)])
    assert any("block" in b for _, b in w.collisions(q))
    # the same block 30 cm higher is clear of the arm
    far = block.copy()
    far.apply_translation([0, 0, 0.30])
    assert not CollisionWorld(r, cell.tool, table_z=cell.table_z, obstacle_meshes=[("far", far)]).in_collision(q)


def test_ik_candidates_for_an_arm_without_closed_form_ik(cell, sphere):
    from robots.loading import DATA_DIR, load_robot

    arm = load_robot(DATA_DIR / "irb120.urdf")  # loaded from a file: numerical IK only
    assert arm.opw is None
    w = CollisionWorld(arm, cell.tool, object_mesh=sphere, table_z=cell.table_z)
    p = _pose_above(cell, sphere)
    c = patch_candidates([p], arm, cell.tool, w, n_angles=3)[0]
    assert len(c) >= 1 and c.loss is None
    for q, H in zip(c.q, c.H_o_rw):
        np.testing.assert_allclose(arm.fk(q, arm.flange_frame) @ cell.tool.H_og, H, atol=1e-6)


def test_batched_checks_agree_with_single_checks(cell, sphere, world):
    """Vectorised FK and broad phase (used to certify paths) give the same answers as one-at-a-time checks."""
    r = cell.robot
    rng = np.random.default_rng(7)
    # configurations around scan poses over the sphere (close to the object) and random ones
    p = _pose_above(cell, sphere)
    q0 = next(q for q in r.ik(p.H_o_rw, tool=cell.tool).solutions if not world.in_collision(q))
    Q = np.vstack([q0 + rng.normal(0, 0.08, (150, 6)), rng.uniform(r.q_min, r.q_max, (150, 6))])
    Q = np.clip(Q, r.q_min, r.q_max)
    H, R = world.shape_poses(Q), world.reach_radii(Q)
    data = r.model.createData()
    for n in range(0, len(Q), 37):  # against Pinocchio's forward kinematics
        for k, mv in enumerate(world.moving):
            np.testing.assert_allclose(H[n, k], r.fk(Q[n], mv.link) @ mv.shape.H_shape_parent, atol=1e-12)
        pin.forwardKinematics(r.model, data, Q[n])
        for j in range(len(r.q_min)):  # r_j: farthest shape point moved by joint j from joint j's axis
            M = data.oMi[j + 1].homogeneous
            axis = M[:3, "XYZ".index(r.model.joints[j + 1].shortname()[-1])]
            moved = [k for k, mv in enumerate(world.moving) if mv.joint >= j]
            v = H[n, moved, :3, 3] - M[:3, 3]
            dist = np.linalg.norm(v - np.outer(v @ axis, axis), axis=1) + [world.moving[k].radius for k in moved]
            assert R[n, j] == pytest.approx(dist.max() + 2 * world.resolution, abs=1e-12)
    single = np.array([world.in_collision(q) for q in Q])
    assert single.any() and not single.all()
    for n in range(len(Q)):  # the first failing index of every suffix matches the single checks
        if n % 10:
            continue
        k = world.configs_free(Q[n:])
        expect = np.flatnonzero(single[n:])
        assert k == (int(expect[0]) if expect.size else -1)



def test_a_configuration_that_is_not_finite_is_never_free(cell, world):
    """NaN or inf joints are invalid in every check (a NaN compares false with both limits: it must not pass them)."""
    q = np.asarray(cell.robot.q_min) * 0.1
    assert world.is_valid(q) and world.configs_free(np.array([q, q])) == -1
    for bad in (np.nan, np.inf):
        qb = q.copy()
        qb[2] = bad
        assert not world.is_valid(qb)
        assert world.configs_free(np.array([q, qb, q])) == 1
        assert world.segment_free(q, qb)[0] is False

@pytest.mark.parametrize("fraction", [0.05, 0.0, 1.0])
def test_object_clearance_equals_full_mesh_distance(cell, sphere, world, fraction, monkeypatch):
    """The local-patch distance query returns exactly FCL's distance to the whole mesh (``clearance``), with the
    candidate triangles' own BVH (fraction 1: always) or the whole mesh's (fraction 0: always)."""
    import planner.motion.collision as collision

    monkeypatch.setattr(collision, "COMPACT_FRACTION", fraction)
    r = cell.robot
    p = _pose_above(cell, sphere, 0.2)
    q0 = next(q for q in r.ik(p.H_o_rw, tool=cell.tool).solutions if not world.in_collision(q))
    rng = np.random.default_rng(2)
    for q in np.clip(q0 + rng.normal(0, 0.05, (8, 6)), r.q_min, r.q_max):
        assert world.object_clearance(q) == pytest.approx(world.clearance(q)["object"], abs=1e-12)


def test_validation_reports_the_first_colliding_rest_configuration(cell, sphere, world):
    """Rest configurations are checked in one batch: one outside the joint limits (the samples' check) is passed
    over, the first colliding one is reported, and the check count is the configurations up to it."""
    from planner.motion.trajectory import dwell
    from planner.motion.validate import validate_trajectory

    r = cell.robot
    p = _pose_above(cell, sphere)
    q0 = next(q for q in r.ik(p.H_o_rw, tool=cell.tool).solutions if not world.in_collision(q))
    rng = np.random.default_rng(3)
    bad = next(q for q in np.clip(q0 + rng.normal(0, 0.15, (200, 6)), r.q_min, r.q_max) if world.in_collision(q))
    outside = q0.copy()
    outside[0] = r.q_max[0] + 0.1
    lim = make_limits(r.v_max, r.a_max)
    free = validate_trajectory(dwell(q0, 1.0), world, lim, [0.0], [q0], 1.0, extra_rest=np.vstack([outside, q0]))
    assert free.valid and free.n_collision_checks >= 3
    rep = validate_trajectory(dwell(q0, 1.0), world, lim, [0.0], [q0], 1.0, extra_rest=np.vstack([outside, bad, q0]))
    assert [f for f in rep.failures if "at a rest configuration" in f]
    assert rep.n_collision_checks == free.n_collision_checks  # q0, outside, bad: as many as q0, outside, q0


def test_peak_abs_is_the_exact_extremum_of_each_cubic_piece():
    """peak_abs (compiled) = the vectorised closed form (piece ends, and the velocity's vertex inside a piece), and
    bounds a dense sampling of the trajectory, which comes within 1e-4 of it (the pieces are not continuous here)."""
    from planner.motion.trajectory import JointTrajectory

    rng = np.random.default_rng(21)
    x = np.concatenate([[0.0], np.cumsum(rng.uniform(0.01, 0.3, 40))])
    c = rng.normal(size=(4, 40, 6))
    c[0, 3, 2] = 0.0  # a piece whose velocity is linear
    traj = JointTrajectory(x, c)
    h = np.diff(x)[:, None]
    c0, c1, c2 = c[0], c[1], c[2]
    acc = np.maximum(np.abs(2 * c1), np.abs(6 * c0 * h + 2 * c1)).max(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(c0 != 0, -c1 / (3 * c0), -1.0)
        vert = np.where((tau > 0) & (tau < h), np.abs(c2 - c1 * c1 / (3 * c0)), 0.0)
    vel = np.maximum(np.maximum(np.abs(c2), np.abs(3 * c0 * h * h + 2 * c1 * h + c2)), np.nan_to_num(vert)).max(axis=0)
    assert np.array_equal(peak_abs(traj, 1), vel) and np.array_equal(peak_abs(traj, 2), acc)
    t = np.linspace(0, traj.duration, 400_001)
    for order, peak in ((1, vel), (2, acc)):
        sampled = np.abs(traj(t, order)).max(axis=0)
        assert np.all(sampled <= peak * (1 + 1e-12)) and np.allclose(sampled, peak, rtol=1e-4)
    with pytest.raises(PlanInputError, match="order"):
        peak_abs(traj, 3)
