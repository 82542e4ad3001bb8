"""Plans are stable under input noise far below the OCT's resolution: a sphere cap whose vertices move by at
most 15 nm (float32 rounding of a mesh file does this) gives the same patches and coverage; configurations
moved by microradians (what IK does on such a mesh) give the same OMPL transition and the same timing."""
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from planner import roi_sphere, sample_patches
from sim.phantoms import sphere_phantom

R = 0.05


@pytest.fixture(scope="module")
def sphere():
    return sphere_phantom(R, subdivisions=5)


def _jittered(mesh, seed: int, amplitude: float = 15e-9):
    """The mesh with every vertex moved by at most ``amplitude`` (m) in a random direction."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=mesh.vertices.shape)
    d *= rng.uniform(0, amplitude, (len(d), 1)) / np.linalg.norm(d, axis=1, keepdims=True)
    return trimesh.Trimesh(mesh.vertices + d, mesh.faces, process=False)


def _roi(mesh, sphere, half_angle):
    """The cap of ``half_angle`` (deg) about the sphere's top, or None (the side seen from above)."""
    if half_angle is None:
        return None
    return roi_sphere(mesh, sphere.sphere[0] + [0, 0, R], 2 * R * np.sin(np.deg2rad(half_angle) / 2))


@pytest.mark.parametrize("layout, half_angle, seeds", [("rows", None, 1), ("rings", 25, 3)])
def test_patches_survive_15nm_vertex_noise(sphere, layout, half_angle, seeds):
    """Rows on a round region (the upper half sphere): the rows' side must not flip with the noise; rings on a
    cap: gap-filling patches between mirror-image faces must not jump from one to the other, nor swap ids."""
    ref = sample_patches(sphere.mesh, roi=_roi(sphere.mesh, sphere, half_angle), layout=layout)
    c_ref = np.array([p.center for p in ref.patches])
    for seed in range(seeds):
        m = _jittered(sphere.mesh, seed)
        assert np.abs(m.vertices - sphere.mesh.vertices).max() <= 15e-9
        ps = sample_patches(m, roi=_roi(m, sphere, half_angle), layout=layout)
        assert len(ps.patches) == len(ref.patches)
        assert abs(ps.report.coverage - ref.report.coverage) <= 1e-3
        d, _ = cKDTree(c_ref).query(np.array([p.center for p in ps.patches]))
        assert d.max() < 1e-6, f"patch centres moved by up to {d.max() * 1e3:.3f} mm"
        same_id = np.linalg.norm(np.array([p.center for p in ps.patches]) - c_ref, axis=1)
        assert same_id.max() < 1e-6, f"patches {np.flatnonzero(same_id >= 1e-6).tolist()} swapped places"


def _approach_beside(sphere_obj, robot, tool, polar=0.5236, height=0.02):
    """Joints (rad) of the beam pointing at the sphere's centre from ``height`` (m) above its surface, ``polar``
    (rad) from its top towards +x."""
    from robots.transforms import make_pose

    n = np.array([np.sin(polar), 0.0, np.cos(polar)])
    x = np.cross([0.0, 1.0, 0.0], -n)
    x /= np.linalg.norm(x)
    H = make_pose(np.column_stack([x, np.cross(-n, x), -n]), sphere_obj.sphere[0] + (R + height) * n)
    res = robot.ik(H, tool=tool, seed=np.array([0.0, 0.3, 0.2, 0.0, 0.9, 0.0]))
    assert res.ok
    return res.solutions[0]


def test_near_tissue_timing_is_continuous_under_microradian_noise():
    """A move from above the tissue out of the near-tissue zone, its start moved by up to 0.5 urad (what IK on
    a mesh moved by 15 nm does): the timed duration moves by no more than 1e-5 of itself (the speed limit
    zone's edge falling between two toppra grid points or between two check samples made it jump by ~1 %)."""
    import robots
    from planner import api
    from planner.motion.timing import time_path
    from planner.settings import CollisionSettings, MotionLimits, TimingSettings
    from robots.cell import DEFAULT_HOME

    obj = sphere_phantom(R, subdivisions=3)
    s = api.setup(obj.mesh, "6d", robots.default_cell(), None, MotionLimits(), TimingSettings())
    world = api.build_world(obj.mesh, s, CollisionSettings(), 0)
    near = api.near_tissue(world, s.robot, s.tool.H_og, 0.03)
    lim = api.timing_limits(s.lim)
    q0, home = _approach_beside(obj, s.robot, s.tool), np.asarray(DEFAULT_HOME, float)
    assert near(np.array([q0]))[0] and not near(np.array([home]))[0]  # the move leaves the zone
    rng = np.random.default_rng(0)
    T = [time_path([q0 + rng.uniform(-5e-7, 5e-7, 6) * (k > 0), home], lim, s.jac, near=near)[0].duration
         for k in range(6)]
    assert np.ptp(T) <= 1e-5 * T[0], f"durations {np.round(T, 6)} s"


def test_ompl_transition_is_the_same_under_microradian_noise():
    """A transition that needs OMPL, its ends moved by up to 3 urad: the same path through the same waypoints."""
    from planner.motion.transitions import plan_transition

    from .test_transition_determinism import QA, QB, post_world

    world = post_world()
    ref = plan_transition(world, np.array(QA), np.array(QB), seed=3)
    assert ref.ok and ref.method == "ompl" and len(ref.waypoints) > 2
    rng = np.random.default_rng(1)
    for _ in range(3):
        qa, qb = (np.array(q) + rng.uniform(-3e-6, 3e-6, 6) for q in (QA, QB))
        tr = plan_transition(world, qa, qb, seed=3)
        assert tr.ok and np.array_equal(tr.waypoints[0], qa) and np.array_equal(tr.waypoints[-1], qb)
        assert len(tr.waypoints) == len(ref.waypoints)
        assert np.abs(tr.waypoints[1:-1] - ref.waypoints[1:-1]).max() <= 1e-5



def test_cap_plan_is_the_same_under_15nm_vertex_noise(sphere):
    """A whole plan of a 25 deg cap and of the same cap with its vertices moved by up to 15 nm: the same patches
    planned in the same order through the same kind of transitions, and cycle times within 1e-6 of each other."""
    import planner

    plans = []
    for m in (sphere.mesh, _jittered(sphere.mesh, 0)):
        plans.append(planner.plan_coverage(m, fov=0.010, overlap=0.2, roi=_roi(m, sphere, 25)))
    a, b = plans
    assert a.valid and b.valid and len(a.order) > 5
    assert a.order == b.order
    assert [(t.from_id, t.to_id, t.method, t.used) for t in a.transitions] == \
        [(t.from_id, t.to_id, t.method, t.used) for t in b.transitions]
    assert abs(a.cycle_time - b.cycle_time) <= 1e-6 * a.cycle_time, (a.cycle_time, b.cycle_time)


def test_probe_speeds_near_equal_the_separate_passes():
    """Positions and speeds from one kinematics pass give the near mask and speeds of the separate ones."""
    import robots
    from planner import api
    from planner.motion.timing import probe_speeds, probe_speeds_near
    from planner.settings import CollisionSettings, MotionLimits, TimingSettings

    obj = sphere_phantom(R, subdivisions=3)
    s = api.setup(obj.mesh, "6d", robots.default_cell(), None, MotionLimits(), TimingSettings())
    world = api.build_world(obj.mesh, s, CollisionSettings(), 0)
    fused = api.near_tissue(world, s.robot, s.tool.H_og, 0.03, s.jac)
    alone = api.near_tissue(world, s.robot, s.tool.H_og, 0.03)  # its own kinematics: the separate passes
    q0 = _approach_beside(obj, s.robot, s.tool)
    rng = np.random.default_rng(3)
    Q = q0 + np.cumsum(rng.normal(scale=0.01, size=(400, 6)), axis=0)
    dQ = rng.normal(size=(400, 6))
    keep = alone(Q)
    assert 0 < keep.sum() < len(Q)
    ref = probe_speeds(s.jac, Q[keep], dQ[keep])
    for near in (fused, alone):
        got_keep, got = probe_speeds_near(s.jac, near, Q, dQ)
        assert np.array_equal(got_keep, keep) and np.array_equal(got, ref)
    assert np.array_equal(probe_speeds_near(s.jac, None, Q, dQ)[1], probe_speeds(s.jac, Q, dQ))
    assert probe_speeds_near(s.jac, fused, Q[:0], dQ[:0])[1].size == 0

    class Other:  # other kinematics with the mask's probe (not a ProbeKinematics): the separate passes
        points, speeds = s.jac.points, s.jac.speeds

    other = Other()
    got_keep, got = probe_speeds_near(other, api.near_tissue(world, s.robot, s.tool.H_og, 0.03, other), Q, dQ)
    assert np.array_equal(got_keep, keep) and np.array_equal(got, ref)
