"""plan_coverage end to end: default cell + sphere cap, an obstacle between two
groups of patches, partly reachable surfaces and bad input."""
import numpy as np
import pytest
import trimesh

import robots
from planner import CollisionSettings, MotionLimits, PoseSetSettings, TimingSettings
from planner.api import plan_coverage
from planner.coverage.roi import roi_sphere
from planner.errors import PlanInputError
from planner.motion.timing import make_limits
from planner.plan import REASONS, load_plan
from robots.tool import Shape
from robots.transforms import make_pose
from sim.phantoms import sphere_phantom


@pytest.fixture(scope="module")
def cell():
    return robots.default_cell()


@pytest.fixture(scope="module")
def cap_plan(cell):
    ph = sphere_phantom(0.05, subdivisions=5)
    top = ph.sphere[0] + [0, 0, 0.05]
    plan = plan_coverage(ph.mesh, cell=cell, roi=roi_sphere(ph.mesh, top, 0.018))
    return plan, ph


def _world(cell, mesh, plan):
    from planner.motion.collision import CollisionWorld

    s = plan.settings["collision"]
    return CollisionWorld(cell.robot, cell.tool, object_mesh=mesh, table_z=cell.table_z, obstacles=cell.obstacles,
                          margin=s["margin"], cell_margin=s["cell_margin"], resolution=s["resolution"])


def test_sphere_cap_plan_validates_with_limits_and_clearance(cap_plan, cell):
    plan, ph = cap_plan
    assert plan.valid and plan.validation.failures == []
    assert len(plan.order) >= 5 and plan.unreachable == []
    traj = plan.trajectory
    # independent re-check at 1 ms: joint limits, velocity and acceleration
    t = np.arange(0.0, traj.duration, 0.001)
    q, v, a = traj(t), traj(t, 1), traj(t, 2)
    r = cell.robot
    assert np.all(q >= r.q_min - 1e-9) and np.all(q <= r.q_max + 1e-9)
    assert np.max(np.abs(v) / r.v_max) <= 1 + 1e-6
    assert np.max(np.abs(a) / r.a_max) <= 1 + 1e-6
    # the robot rests at each scan pose for the whole dwell, at the IK solution of that pose
    for k, pid in enumerate(plan.order):
        p = plan.patch(pid)
        tt = np.linspace(plan.scan_times[k], plan.scan_times[k] + plan.dwell, 7)
        np.testing.assert_allclose(traj(tt), np.tile(p.q, (7, 1)), atol=1e-9)
        H = r.fk(p.q, r.flange_frame) @ cell.tool.H_og
        assert np.linalg.norm(H[:3, 3] - p.H_o_rw[:3, 3]) < 1e-6
    assert plan.dwell == pytest.approx(cell.tool.oct.acquisition_time)
    # true clearance to the sphere outside scan poses (FCL distance, uninflated shapes) >= margin
    world = _world(cell, ph.mesh, plan)
    moving = np.any(np.abs(v) > 1e-9, axis=1)
    idx = np.flatnonzero(moving)
    pick = idx[np.linspace(0, len(idx) - 1, 150).astype(int)]
    d = min(world.object_clearance(q[i]) for i in pick)
    assert d >= plan.settings["collision"]["margin"]
    # analytic cross-check of the clearance at a scan pose: the lens envelope sits ~18 mm above tissue
    assert 0.010 < plan.validation.min_object_clearance_scan < 0.025


def test_plan_json_round_trip_of_real_plan(cap_plan, tmp_path):
    plan, _ = cap_plan
    back = load_plan(plan.save(tmp_path / "plan.json"))
    t = np.linspace(0, plan.cycle_time, 777)
    np.testing.assert_array_equal(back.trajectory(t), plan.trajectory(t))
    assert back.order == plan.order and back.valid
    st = back.stage_times  # wall and CPU time per stage, with their totals
    stages = [k for k in st if k.endswith("_s") and not k.endswith("_cpu_s")]
    assert "timing_s" in stages and all(st[k[:-2] + "_cpu_s"] >= 0 for k in stages)


def test_obstacle_between_two_groups_goes_around(cell):
    # two small domes either side of a wall that a straight joint move between them would cross
    site = np.asarray(cell.object_site)
    domes = []
    for dy in (-0.075, 0.075):
        m = trimesh.creation.icosphere(5, 0.02)
        m.update_faces(np.all(m.vertices[m.faces][:, :, 2] >= -1e-9, axis=1))  # domes standing on the table
        m.remove_unreferenced_vertices()
        m.apply_translation(site + [0, dy, 0.0])
        domes.append(m)
    mesh = trimesh.util.concatenate(domes)
    wall = Shape("wall", "box", (0.12, 0.012, 0.16), make_pose(None, site + [0, 0, 0.08]))
    import dataclasses

    walled = dataclasses.replace(cell, obstacles=(wall,))
    tops = [site + [0, dy, 0.02] for dy in (-0.075, 0.075)]
    roi = np.flatnonzero(np.min([np.linalg.norm(mesh.triangles_center - t, axis=1) for t in tops], axis=0) < 0.008)
    plan = plan_coverage(mesh, cell=walled, roi=roi, limits=MotionLimits(transition_time_limit=3.0))
    assert plan.valid
    ys = [plan.patch(i).center[1] for i in plan.order]
    assert min(ys) < -0.05 and max(ys) > 0.05  # both groups are scanned
    crossings = [tr for tr in plan.transitions if tr.used and min(tr.from_id, tr.to_id) >= 0  # -1: home
                 and np.sign(plan.patch(tr.from_id).center[1]) != np.sign(plan.patch(tr.to_id).center[1])]
    assert crossings and all(tr.method == "ompl" for tr in crossings)
    # the wall was in the way: the straight joint segment of that crossing collides
    from planner.motion.collision import CollisionWorld

    w = CollisionWorld(cell.robot, cell.tool, object_mesh=mesh, table_z=cell.table_z, obstacles=(wall,))
    tr = crossings[0]
    app = {pid: q for pid, q in zip(plan.order, plan.approach.q)}  # transitions join the approach points
    ok, _ = w.segment_free(app[tr.from_id], app[tr.to_id])
    assert not ok


def test_partly_reachable_surface_plans_the_rest(cell):
    # a sphere standing far out: with the single-normal pose set its near side is reachable, its far
    # side is not (the full search reaches it all, see tests/planner/test_pose_set.py)
    site = np.asarray(cell.object_site) + [0.17, 0.0, 0.0]
    ph = sphere_phantom(0.05, site=site, subdivisions=5)
    top = ph.sphere[0] + [0, 0, 0.05]
    plan = plan_coverage(ph.mesh, cell=cell, roi=roi_sphere(ph.mesh, top, 0.035),
                         poses=PoseSetSettings(search="single-normal"))
    assert plan.valid
    assert len(plan.order) > 0 and len(plan.unreachable) > 0
    ids = {p.id for p in plan.patches}
    assert set(plan.order) | {i for i, _ in plan.unreachable} == ids
    assert not set(plan.order) & {i for i, _ in plan.unreachable}
    assert all(r in REASONS for _, r in plan.unreachable)
    for pid, reason in plan.unreachable:
        assert plan.patch(pid).q is None and plan.patch(pid).loss.reason.value == reason
    # the unreachable ones are the far ones
    far = np.mean([plan.patch(i).center[0] for i, _ in plan.unreachable])
    near = np.mean([plan.patch(i).center[0] for i in plan.order])
    assert far > near
    assert plan.coverage["planned_coverage"] < plan.coverage["coverage"]
    assert plan.coverage["patches_planned"] + len(plan.unreachable) == plan.coverage["patches_total"]


def test_nothing_reachable_is_a_clear_error(cell):
    ph = sphere_phantom(0.05, site=[1.5, 0.0, 0.0], subdivisions=5)
    with pytest.raises(PlanInputError, match="no patch is reachable"):
        plan_coverage(ph.mesh, cell=cell)


@pytest.mark.parametrize("group, kw, match", [
    ("limits", {"speed_scale": 0.0}, "speed_scale"),
    ("limits", {"speed_scale": 1.5}, "speed_scale"),
    ("limits", {"v_max": -np.ones(6)}, "v_max"),
    ("limits", {"a_max": np.zeros(6)}, "a_max"),
    ("limits", {"v_max": 10 * robots.default_cell().robot.v_max}, "contradict"),
    ("timing", {"cartesian_speed": 0.0}, "cartesian_speed"),
    ("collision", {"margin": -0.001}, "margin"),
    (None, {"strategy": "5d"}, "strategy"),
    ("timing", {"dwell": 0.0}, "dwell"),
])
def test_bad_inputs_raise_clear_errors(cell, group, kw, match):
    mesh = trimesh.creation.icosphere(5, 0.05)
    mesh.apply_translation(np.asarray(cell.object_site) + [0, 0, 0.05])
    groups = {"limits": MotionLimits, "timing": TimingSettings, "collision": CollisionSettings}
    with pytest.raises(PlanInputError, match=match):
        plan_coverage(mesh, cell=cell, **({group: groups[group](**kw)} if group else kw))


def test_mesh_in_millimetres_is_refused(cell):
    mesh = trimesh.creation.icosphere(2, 50.0)
    with pytest.raises(PlanInputError, match="mm"):
        plan_coverage(mesh, cell=cell)


def test_limits_helper_scales_velocity_and_acceleration():
    lim = make_limits(np.ones(6), 2 * np.ones(6), speed_scale=0.5)
    np.testing.assert_allclose(lim.v, 0.5)
    np.testing.assert_allclose(lim.a, 0.5)


def test_validation_rejects_faulty_trajectories(cap_plan, cell):
    """The final check is independent: a slower limit set, or an obstacle on the path, makes it fail."""
    from planner.motion.collision import CollisionWorld
    from planner.motion.validate import validate_trajectory

    plan, ph = cap_plan
    r = cell.robot
    scan_q = plan.scan_joints()
    world = _world(cell, ph.mesh, plan)
    ok = validate_trajectory(plan.trajectory, world, make_limits(r.v_max, r.a_max), plan.scan_times, scan_q, plan.dwell)
    assert ok.valid
    slow = validate_trajectory(plan.trajectory, world, make_limits(r.v_max, r.a_max, 0.5), plan.scan_times, scan_q,
                               plan.dwell)
    assert not slow.valid and any("velocity" in f or "acceleration" in f for f in slow.failures)
    # a timed move whose middle passes through a small box (its ends are free) is rejected
    from planner.motion.timing import time_path
    from planner.motion.trajectory import concatenate, dwell

    qa = np.array([-0.3, 0.4, 0.2, 0.0, 0.9, 0.0])
    qb = np.array([0.3, 0.4, 0.2, 0.0, 0.9, 0.0])
    move, _ = time_path([qa, qb], make_limits(r.v_max, r.a_max))
    traj = concatenate([dwell(qa, 1.0), move, dwell(qb, 1.0)])
    box = Shape("box", "box", (0.01, 0.01, 0.01), make_pose(None, r.fk(traj(1.0 + move.duration / 2),
                                                                          r.flange_frame)[:3, 3]))
    w2 = CollisionWorld(r, cell.tool, table_z=cell.table_z, obstacles=(box,))
    lim = make_limits(r.v_max, r.a_max)
    assert validate_trajectory(traj, CollisionWorld(r, cell.tool, table_z=cell.table_z), lim, [0.0, 1.0 + move.duration],
                               [qa, qb], 1.0).valid
    assert not w2.in_collision(qa) and not w2.in_collision(qb)
    bad = validate_trajectory(traj, w2, lim, [0.0, 1.0 + move.duration], [qa, qb], 1.0)
    assert not bad.valid and any("box" in f for f in bad.failures)
    # a scan pose moved off its configuration is caught
    wrong = scan_q.copy()
    wrong[0, 0] += 1e-3
    off = validate_trajectory(plan.trajectory, world, make_limits(r.v_max, r.a_max), plan.scan_times, wrong, plan.dwell)
    assert not off.valid and any("rest" in f for f in off.failures)


def test_thin_obstacle_between_checks_is_found(cell):
    """Continuous certification: a 1 mm plate crossed mid-segment is found though both ends are free."""
    from planner.motion.collision import CollisionWorld

    r = cell.robot
    qa = np.array([-0.3, 0.4, 0.2, 0.0, 0.9, 0.0])
    qb = np.array([0.3, 0.4, 0.2, 0.0, 0.9, 0.0])
    mid = r.fk((qa + qb) / 2, r.flange_frame)[:3, 3]
    plate = Shape("plate", "box", (0.06, 0.001, 0.06), make_pose(None, mid))
    w = CollisionWorld(r, cell.tool, table_z=cell.table_z, obstacles=(plate,), cell_margin=0.0)
    assert w.is_valid(qa) and w.is_valid(qb)
    ok, q_bad = w.segment_free(qa, qb)
    assert not ok and "plate" in str(w.collisions(q_bad))


def test_coverage_figures_of_planned_patches(cap_plan):
    plan, _ = cap_plan
    c = plan.coverage
    assert c["patches_planned"] == len(plan.order) == c["patches_total"]
    # every patch planned: the planned coverage equals the sampled coverage of the ROI
    assert c["planned_coverage"] == pytest.approx(c["coverage"], abs=1e-9)
    assert c["planned_coverage"] > 0.95


def test_margin_beyond_the_standoff_is_a_clear_error(cell, cap_plan):
    """A tissue margin larger than the scan head's standoff (~18.8 mm) contradicts scanning at all."""
    _, ph = cap_plan
    top = ph.sphere[0] + [0, 0, 0.05]
    with pytest.raises(PlanInputError, match="collision"):
        plan_coverage(ph.mesh, cell=cell, roi=roi_sphere(ph.mesh, top, 0.008),
                      collision=CollisionSettings(margin=0.025))


def test_plan_is_reproducible(cap_plan, cell):
    plan, ph = cap_plan
    top = ph.sphere[0] + [0, 0, 0.05]
    again = plan_coverage(ph.mesh, cell=cell, roi=roi_sphere(ph.mesh, top, 0.018))
    assert again.order == plan.order
    t = np.linspace(0, plan.cycle_time, 500)
    np.testing.assert_array_equal(again.trajectory(t), plan.trajectory(t))


def test_probe_speed_limit_near_tissue(cap_plan, cell):
    from scipy.spatial import cKDTree

    plan, ph = cap_plan
    top = ph.sphere[0] + [0, 0, 0.05]
    slow = plan_coverage(ph.mesh, cell=cell, roi=roi_sphere(ph.mesh, top, 0.018),
                         timing=TimingSettings(cartesian_speed=0.02))
    assert slow.valid and slow.order == plan.order
    assert slow.cycle_time > plan.cycle_time
    r = cell.robot
    t = np.arange(0.0, slow.cycle_time, 0.001)
    P = (r.fk(slow.trajectory(t), r.flange_frame) @ cell.tool.H_og)[:, :3, 3]
    speed = np.linalg.norm(np.diff(P, axis=0), axis=1) / 0.001        # finite differences of FK
    near = cKDTree(ph.mesh.vertices).query(P[:-1])[0] <= 0.03
    assert near.mean() > 0.5 and speed[near].max() <= 0.02 * 1.01
    assert speed.max() > 0  # it moves
