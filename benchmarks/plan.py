"""Motion-planning benchmark: plan_coverage end to end, broken down by stage, vs patch count.

Cases: the default cell with the r = 50 mm sphere on cell.object_site, caps of half-angle
15-60 deg (target: the 60 deg cap, ~120 patches at the 10 mm field and 20 % overlap, in <= 3 s end to
end), and the freeform tissue phantom. Wall time and CPU time (process_time) are printed side by side:
on a machine shared with other work the wall time is inflated, the CPU time much less.
Baselines measured in the same run:

* end to end, 60 deg cap: ours vs the same plan with the probe's kinematics (Jacobian, position for the
  near-tissue test) evaluated per sample by Pinocchio, as the planner did before they were batched;
* overlap="auto" (a calibrated cell) vs 20 % on the 60 deg cap: patch count, cycle time, side by side;

* ordering: our tour cost vs greedy nearest neighbour over all IK candidates (target <= 0.85);
* collision checks: our world (numpy bounding-sphere / k-d tree broad phase, FCL only for close pairs,
  lazy transforms; one at a time and batched with vectorised FK) vs a naive loop calling FCL on every
  pair with fresh transforms, same verdicts;
* timing: TOPP-RA + dense check duration of each straight transition vs the analytic rest-to-rest
  optimum of that segment (the slowest joint's trapezoid) — ratio >= 1, closer is better.

* before / after (``--before REV``): the same 60 deg cap planned by the library at a git revision of this
  repository, in a fresh interpreter after the same warm-up: time per planned patch, CPU and wall.
* near tests (in ``--cap60``): the 60 deg cap plan's object broad phase and near-tissue tests, recorded and
  replayed on fresh distance cells (ours) and by a baseline (numpy bounding-sphere test, then the k-d tree at
  every 16th position and the others bounded from it), whole sequences alternately, best of 3 each, the same
  answers;
* long mesh edges (``--tissue-before REV``): the demo's tissue phantom (120 x 100 mm, 98,640 faces, slivers up
  to 78 mm long on its underside and walls), its whole visible surface planned in 6D by ours and by the
  library at REV, in fresh interpreters: CPU by stage, the same plan or not.

* spread (``--before REV --processes K``): the 60 deg cap planned in K fresh processes of this tree and K of the
  library at REV, alternately: CPU time min / median / max of each (one plan's CPU time varies between
  processes on a shared machine by up to ~40 %).

Usage: .venv/bin/python benchmarks/plan.py [--quick | --cap60] [--before REV [--processes K]] [--tissue-before REV]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
sys.path.insert(0, os.path.dirname(_here))

import fcl  # noqa: E402
import numpy as np  # noqa: E402

import robots  # noqa: E402
from planner import PlacementError, PoseSetSettings, plan_coverage, roi_sphere  # noqa: E402
from planner.motion.collision import CollisionWorld  # noqa: E402
from sim.phantoms import sphere_phantom, tissue_phantom  # noqa: E402

R = 0.05


def _naive_geometry(shape, inflate):
    d = shape.dims
    if shape.kind == "box":
        return fcl.Box(*(np.asarray(d, float) + 2 * inflate))
    if shape.kind == "cylinder":
        return fcl.Cylinder(d[0] + inflate, d[1] + 2 * inflate)
    return fcl.Sphere(d[0] + inflate)


def naive_in_collision(world: CollisionWorld, q) -> bool:
    """Baseline: FCL on every checked pair (all pairs but the world's excluded ones), fresh FCL objects and
    transforms for every shape, no broad phase; the same inflations as the world (public attributes only)."""
    H = world.shape_poses(np.asarray(q, float)[None])[0]
    tf = [fcl.Transform(h[:3, :3], h[:3, 3]) for h in H]
    res, excluded = world.resolution, {(a, b) for a, b, _ in world.excluded_pairs}

    def body(k, inflate):
        return fcl.CollisionObject(_naive_geometry(world.moving[k].shape, inflate), tf[k])

    req = fcl.CollisionRequest()

    def hit(a, b):
        return fcl.collide(a, b, req, fcl.CollisionResult()) > 0

    K = len(world.moving)
    out = False
    if world.object is not None:
        out |= any([hit(body(k, world.margin + res), world.object) for k in range(K)])
    for _, static, _ in world.static:
        mesh = static.getObjectType() == fcl.OBJECT_TYPE.OT_BVH  # mesh obstacles: the moving shape carries the margin
        out |= any([hit(body(k, res + (world.cell_margin if mesh else 0.0)), static) for k in range(K)])
    swept = [body(k, res) for k in range(K)]
    for i in range(K):
        for k in range(i + 1, K):
            if (world.moving[i].name, world.moving[k].name) not in excluded:
                out |= hit(swept[i], swept[k])
    return bool(out)


def analytic_straight(qa, qb, v, a) -> float:
    d = np.abs(np.asarray(qb) - qa)
    return max(2 * np.sqrt(di / ai) if di < vi * vi / ai else di / vi + vi / ai for di, vi, ai in zip(d, v, a))


def timed_plan(mesh, cell, roi, **kw):
    """(plan, wall s, CPU s) of one plan_coverage call."""
    t0, c0 = time.perf_counter(), time.process_time()
    plan = plan_coverage(mesh, cell=cell, roi=roi, **kw)
    return plan, time.perf_counter() - t0, time.process_time() - c0


class NaiveProbe:
    """Baseline probe kinematics: one Pinocchio Jacobian and FK call per sample (the planner's former path)."""

    def __init__(self, robot, H_og):
        self.robot, self.t_og, self.H_og = robot, np.asarray(H_og, float)[:3, 3], np.asarray(H_og, float)

    def __call__(self, q):
        Q = np.atleast_2d(q)
        out = []
        for qi in Q:
            J = self.robot.jacobian(qi, self.robot.flange_frame)
            r = self.robot.fk(qi, self.robot.flange_frame)[:3, :3] @ self.t_og
            rx = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
            out.append(J[:3] - rx @ J[3:])
        return out[0] if np.ndim(q) == 1 else np.array(out)

    def speeds(self, Q, dQ):
        return np.array([np.linalg.norm(self(q) @ dq) for q, dq in zip(np.atleast_2d(Q), np.atleast_2d(dQ))])

    def points(self, Q):
        return (self.robot.fk(np.atleast_2d(Q), self.robot.flange_frame) @ self.H_og)[:, :3, 3]


_CAP60 = """
import json, os, sys, time
import numpy as np
import robots
from planner import plan_coverage, roi_sphere
from sim.phantoms import sphere_phantom
cell, ph = robots.default_cell(), sphere_phantom({R}, subdivisions=5)
top = ph.sphere[0] + [0, 0, {R}]
plan_coverage(ph.mesh, cell=cell, roi=roi_sphere(ph.mesh, top, 0.006))
roi = roi_sphere(ph.mesh, top, 2 * {R} * np.sin(np.deg2rad(60) / 2))
t0, c0 = time.perf_counter(), time.process_time()
plan = plan_coverage(ph.mesh, cell=cell, roi=roi)
json.dump({{"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "planned": len(plan.order),
           "cycle": plan.cycle_time, "order": plan.order}}, sys.stdout)
"""


_TISSUE = """
import json, sys, time
import robots
from planner import plan_coverage, roi_sphere
from planner.coverage.roi import roi_visible_from_above
from sim.phantoms import sphere_phantom, tissue_phantom
cell = robots.default_cell()
ph = sphere_phantom(0.05, subdivisions=5)
plan_coverage(ph.mesh, cell=cell, roi=roi_sphere(ph.mesh, ph.sphere[0] + [0, 0, 0.05], 0.012))  # warm-up
tp = tissue_phantom(0, site=cell.object_site)
t0, c0 = time.perf_counter(), time.process_time()
plan = plan_coverage(tp.mesh, cell=cell, roi=roi_visible_from_above(tp.mesh))
json.dump({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "planned": len(plan.order),
           "cycle": plan.cycle_time, "valid": bool(plan.valid),
           "stages": {k: v for k, v in plan.stage_times.items() if k.endswith("_cpu_s")}}, sys.stdout)
"""


def _run_at(script: str, rev: str | None) -> dict:
    """The JSON printed by ``script`` run in a fresh interpreter on this tree (``rev`` None) or on the library at
    git revision ``rev`` of this repository (exported to a temporary folder)."""
    import json
    import subprocess
    import tempfile

    root = os.path.dirname(_here)
    with tempfile.TemporaryDirectory() as tmp:
        if rev is not None:
            tar = subprocess.run(["git", "-C", root, "archive", rev], check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=tar, check=True)
        src = root if rev is None else tmp
        out = subprocess.run([sys.executable, "-c", script], cwd=src, env={**os.environ, "PYTHONPATH": src},
                             check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def compare_tissue(rev: str) -> None:
    """The demo's tissue phantom, whole visible surface, 6D: ours against the library at ``rev``."""
    ours, base = _run_at(_TISSUE, None), _run_at(_TISSUE, rev)
    print("tissue phantom (slivers up to 78 mm), whole visible surface, 6D:")
    for name, d in (("ours", ours), (f"at {rev}", base)):
        st = ", ".join(f"{k[:-6]} {v:.2f}" for k, v in d["stages"].items() if k != "total_cpu_s")
        print(f"{'':>18s}  {name:>12s}: {d['wall']:7.2f} s wall, {d['cpu']:7.2f} s CPU, {d['planned']} planned, "
              f"cycle {d['cycle']:.1f} s, valid {d['valid']}; CPU by stage (s): {st}")
    print(f"{'':>18s}  ratio (at {rev} / ours): CPU {base['cpu'] / ours['cpu']:.2f}x, validation "
          f"{base['stages']['validate_cpu_s'] / ours['stages']['validate_cpu_s']:.1f}x; same patches planned "
          f"{base['planned'] == ours['planned']}")


def stride_within(tree, P, limit, stride=16):
    """Baseline near test: the k-d tree queried at every ``stride``-th point, the others bounded from it (the
    distance is 1-Lipschitz), the undecided rest queried."""
    ref = np.arange(len(P)) // stride * stride
    d_ref = np.zeros(len(P))
    d_ref[::stride] = tree.query(P[::stride])[0]
    gap = np.linalg.norm(P - P[ref], axis=1)
    d_ref = d_ref[ref]
    near = d_ref + gap <= limit - 1e-12
    open_ = ~near & (d_ref - gap <= limit + 1e-12)
    if open_.any():
        lim = limit[open_]
        d, _ = tree.query(P[open_], distance_upper_bound=float(lim.max()) * (1 + 1e-9) + 1e-12)
        near[open_] = d <= lim
    return near


def stride_sphere_within(tree, P, limit, centre, bound):
    """Baseline object broad phase and near-tissue test: the bounding-sphere test in numpy, then
    :func:`stride_within` on the positions inside the sphere."""
    P = np.asarray(P, float)
    lead = P.shape[:-1]
    P = P.reshape(-1, 3)
    limit, bound = (np.broadcast_to(np.asarray(x, float), lead).reshape(-1) for x in (limit, bound))
    out = np.sqrt(np.sum((P - centre) ** 2, axis=1)) <= bound
    if out.any():
        out[out] = stride_within(tree, P[out], limit[out])
    return out.reshape(lead)


def compare_near_tests(mesh, cell, roi, name):
    """The cap plan's near tests (every ``DistanceCells.within`` call, in order: the object broad phase of the
    collision checks and the near-tissue zone of the timing) replayed on fresh distance cells (ours) and by the
    baseline :func:`stride_sphere_within`, whole sequences alternately, best of 3 each; the same answers."""
    from planner.motion.distance_cells import DistanceCells

    calls = []
    original = DistanceCells.within

    def record(cells, P, limit, centre=(0.0, 0.0, 0.0), bound=np.inf):
        calls.append((cells.tree, *(np.array(x, float) for x in (P, limit, centre, bound))))
        return original(cells, P, limit, centre, bound)

    DistanceCells.within = record
    try:
        plan_coverage(mesh, cell=cell, roi=roi)
    finally:
        DistanceCells.within = original
    tree = calls[-1][0]
    calls = [c[1:] for c in calls if c[0] is tree]  # the plan's own world
    times: dict = {"cells": np.inf, "stride": np.inf}
    answers: dict = {}
    cells = DistanceCells(tree)
    for _ in range(3):
        for how in times:
            fresh = DistanceCells(tree)
            c0 = time.process_time()
            out = [fresh.within(*c) if how == "cells" else stride_sphere_within(tree, *c) for c in calls]
            times[how] = min(times[how], time.process_time() - c0)
            answers[how] = out
            cells = fresh if how == "cells" else cells
    same = all(np.array_equal(a, b) for a, b in zip(answers["cells"], answers["stride"]))
    n_points = sum(int(np.prod(P.shape[:-1])) for P, *_ in calls)
    print(f"{name}, near tests: {len(calls)} calls, {n_points} positions; distance cells {times['cells']:.3f} s CPU "
          f"({cells.filled} cells filled, {cells.queried} positions queried), stride k-d tree baseline "
          f"{times['stride']:.3f} s -> {times['stride'] / times['cells']:.2f}x; same answers {same}")


def plan_at_revision(rev):
    """(wall s, CPU s, planned patches, cycle s, order) of the 60 deg cap planned by the library at git revision
    ``rev`` of this repository (None: this tree), in a fresh interpreter after the same warm-up."""
    d = _run_at(_CAP60.format(R=R), rev)
    return d["wall"], d["cpu"], d["planned"], d["cycle"], d["order"]


def compare_processes(rev: str, k: int) -> None:
    """The 60 deg cap planned in 2 k fresh interpreters, this tree and the library at ``rev`` alternately (the
    machine's speed drifts over minutes): CPU time per plan, min / median / max of each, and how many of ours
    meet the 3 s target."""
    cpu: dict = {"ours": [], rev: []}
    for _ in range(k):
        for name, at in (("ours", None), (rev, rev)):
            cpu[name].append(plan_at_revision(at)[1])
    print(f"sphere cap 60 deg end to end in {k} fresh processes each, alternately (CPU s, min / median / max):")
    for name, c in cpu.items():
        print(f"{'':>18s}  {name:>10s}: {min(c):.2f} / {np.median(c):.2f} / {max(c):.2f}   ("
              + ", ".join(f"{x:.2f}" for x in c) + ")")
    print(f"{'':>18s}  median ratio {np.median(cpu[rev]) / np.median(cpu['ours']):.2f}x; ours <= 3 s in "
          f"{sum(x <= 3 for x in cpu['ours'])} of {k}")


def compare_revision(ours, w_o, c_o, rev):
    """Ours against the library at git revision ``rev``, on the same 60 deg cap, per planned patch."""
    w_b, c_b, n_b, cyc_b, order_b = plan_at_revision(rev)
    n_o = max(len(ours.order), 1)
    print(f"{'':>18s}  before (revision {rev}): {w_b:6.2f} s wall, {c_b:6.2f} s CPU, {n_b} planned "
          f"({1e3 * c_b / max(n_b, 1):.0f} ms CPU, {1e3 * w_b / max(n_b, 1):.0f} ms wall per patch)")
    print(f"{'':>18s}  after (this tree):       {w_o:6.2f} s wall, {c_o:6.2f} s CPU, {len(ours.order)} planned "
          f"({1e3 * c_o / n_o:.0f} ms CPU, {1e3 * w_o / n_o:.0f} ms wall per patch) -> CPU {c_b / c_o:.2f}x, "
          f"wall {w_b / w_o:.2f}x; same plan {order_b == ours.order and abs(cyc_b - ours.cycle_time) < 1e-6 * cyc_b}")


def compare_kinematics(mesh, cell, roi, name, before=None):
    """End to end: ours vs the per-sample probe kinematics baseline, same plan (same patches, same order)."""
    import planner.api as api

    ours, w_o, c_o = timed_plan(mesh, cell, roi)
    saved = api.ProbeKinematics, api.probe_jacobian
    api.ProbeKinematics, api.probe_jacobian = NaiveProbe, NaiveProbe
    try:
        base, w_b, c_b = timed_plan(mesh, cell, roi)
    finally:
        api.ProbeKinematics, api.probe_jacobian = saved
    n = max(len(ours.order), 1)
    same = base.order == ours.order and abs(base.cycle_time - ours.cycle_time) < 1e-6 * ours.cycle_time
    print(f"{name} end to end, {len(ours.patches)} patches ({len(ours.order)} planned):")
    print(f"{'':>18s}  ours     {w_o:6.2f} s wall, {c_o:6.2f} s CPU ({1e3 * c_o / n:.0f} ms CPU per patch)")
    print(f"{'':>18s}  baseline {w_b:6.2f} s wall, {c_b:6.2f} s CPU ({1e3 * c_b / n:.0f} ms CPU per patch)"
          f" -> CPU ratio {c_b / c_o:.2f}x, wall ratio {w_b / w_o:.2f}x; same plan {same}")
    print(f"{'':>18s}  target <= 3 s end to end: {'met' if c_o <= 3 else 'NOT met'} on CPU time ({c_o:.2f} s),"
          f" {'met' if w_o <= 3 else 'NOT met'} on wall time ({w_o:.2f} s) at load {os.getloadavg()[0]:.1f}")
    st = ours.stage_times
    print(f"{'':>18s}  ours by stage (s, wall / CPU): " + ", ".join(
        f"{k[:-2]} {v:.2f} / {st.get(k[:-2] + '_cpu_s', float('nan')):.2f}" for k, v in st.items()
        if not k.endswith("_cpu_s") and k != "total_s"))
    if before:
        compare_revision(ours, w_o, c_o, before)


def run_case(name, mesh, cell, roi, search="full", **kw):
    plan, wall, cpu = timed_plan(mesh, cell, roi, poses=PoseSetSettings(search=search), **kw)
    st = plan.stage_times
    n_ompl = sum(1 for t in plan.transitions if t.used and t.method == "ompl")
    print(f"{name:>18s}: {len(plan.patches):4d} patches, {len(plan.order):4d} planned, {len(plan.unreachable):3d} unreachable,"
          f" {n_ompl} OMPL | total {wall:6.2f} s = patches {st['patches_s']:.2f} + world {st['world_s']:.2f}"
          f" + IK {st['ik_s']:.2f} + order {st['ordering_s']:.2f} + transitions {st['transitions_s']:.2f}"
          f" + timing {st['timing_s']:.2f} + validate {st['validate_s']:.2f}"
          f" | cycle {plan.cycle_time:7.1f} s, valid {plan.valid}, checks {plan.validation.n_collision_checks}")
    print(f"{'':>18s}  ordering: tour {plan.ordering['tour_cost_s']:.3f} s vs nearest neighbour "
          f"{plan.ordering['nn_cost_s']:.3f} s -> ratio {plan.ordering['ratio']:.3f} (target <= 0.85)")
    print(f"{'':>18s}  pose set '{search}': planned coverage {100 * plan.coverage['planned_coverage']:.1f} %, "
          f"{1e3 * wall / max(len(plan.order), 1):.0f} ms wall / {1e3 * cpu / max(len(plan.order), 1):.0f} ms CPU "
          f"per planned patch, candidates stage {st['ik_s']:.2f} s")
    return plan, wall


def compare_pose_sets(mesh, cell, roi, name):
    """Time per patch and coverage: the single-normal pose set (before) vs the full search (after)."""
    before, tb = run_case(name + " (single-normal)", mesh, cell, roi, "single-normal")
    after, ta = run_case(name + " (full search)", mesh, cell, roi, "full")
    pb, pa = tb / max(len(before.order), 1), ta / max(len(after.order), 1)
    print(f"{'':>18s}  time per planned patch: before {1e3 * pb:.0f} ms, after {1e3 * pa:.0f} ms (ratio {pa / pb:.2f});"
          f" coverage {100 * before.coverage['planned_coverage']:.1f} % -> {100 * after.coverage['planned_coverage']:.1f} %")
    return after, ta


def compare_overlap(mesh, cell, roi, name):
    """Cycle time and patch count with overlap='auto' (a calibrated cell: H_og 30 um / 0.5 mrad, robot 30 um)
    against 20 %, side by side, with the area bound."""
    placement = PlacementError(tool_sigma=3e-5, tool_sigma_rot=5e-4, robot_sigma=3e-5)
    rows = []
    for label, ov in (("20 %", 0.2), ("auto", "auto")):
        plan, wall, cpu = timed_plan(mesh, cell, roi, overlap=ov, placement=placement)
        c = plan.coverage
        rows.append((label, f"{100 * c['overlap_used']:.1f} %", str(len(plan.order)), f"{c['area_bound_patches']:.1f}",
                     f"{c['patches_per_bound']:.2f}", f"{plan.cycle_time:.1f} s", f"{100 * c['planned_coverage']:.1f} %",
                     f"{cpu:.2f} s"))
    print(f"{name}, overlap 20 % vs auto:")
    heads = ("overlap", "used", "patches", "area bound", "x bound", "cycle", "coverage", "planning CPU")
    for k, h in enumerate(heads):
        print(f"{'':>18s}  {h:>12s}: {rows[0][k]:>10s} | {rows[1][k]:>10s}")
    print(f"{'':>18s}  auto / 20 %: patches {int(rows[1][2]) / int(rows[0][2]):.2f}x, cycle "
          f"{float(rows[1][5][:-2]) / float(rows[0][5][:-2]):.2f}x")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="two sphere caps only")
    ap.add_argument("--cap60", action="store_true", help="only the 60 deg cap: end to end vs baseline, overlap")
    ap.add_argument("--before", metavar="REV", help="also plan the 60 deg cap with the library at this git revision "
                    "(before / after per patch)")
    ap.add_argument("--processes", type=int, default=0, metavar="K", help="with --before: plan the 60 deg cap in K "
                    "fresh processes for this tree and K for REV, alternately, and print both distributions")
    ap.add_argument("--tissue-before", metavar="REV", help="only the demo's tissue phantom, planned by ours and by "
                    "the library at this git revision")
    args = ap.parse_args()
    if args.tissue_before:
        compare_tissue(args.tissue_before)
        return
    if args.processes:
        if not args.before:
            ap.error("--processes K compares against --before REV: give both")
        compare_processes(args.before, args.processes)
        return
    print(f"load average {', '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs "
          "(wall timings under load are pessimistic; CPU time is printed beside them)")
    cell = robots.default_cell()
    ph = sphere_phantom(R, subdivisions=5)
    top = ph.sphere[0] + [0, 0, R]
    # warm-up: imports, numba JIT of the IK and the timing, OMPL first calls
    plan_coverage(ph.mesh, cell=cell, roi=roi_sphere(ph.mesh, top, 0.006))
    cap60 = roi_sphere(ph.mesh, top, 2 * R * np.sin(np.deg2rad(60) / 2))
    compare_kinematics(ph.mesh, cell, cap60, "sphere cap 60 deg", args.before)
    compare_overlap(ph.mesh, cell, cap60, "sphere cap 60 deg")
    compare_near_tests(ph.mesh, cell, cap60, "sphere cap 60 deg")
    if args.cap60:
        return

    angles = (15, 30) if args.quick else (15, 30, 45, 60)
    rows = []
    ref = None
    for a in angles:
        roi = roi_sphere(ph.mesh, top, 2 * R * np.sin(np.deg2rad(a) / 2))
        plan, wall = compare_pose_sets(ph.mesh, cell, roi, f"sphere cap {a} deg")
        rows.append((len(plan.order), wall))
        if a == 30:
            ref = plan
    if not args.quick:
        tp = tissue_phantom(0, size=(0.08, 0.06), resolution=0.001)
        plan, wall = run_case("freeform phantom", tp.mesh, cell, None)
        rows.append((len(plan.order), wall))
    n, w = np.array(rows, float).T
    if len(n) >= 2 and np.all(n > 0):
        k = np.polyfit(np.log(n), np.log(w), 1)[0]
        print(f"time vs planned patches: exponent {k:.2f} (1 = linear)")

    # baseline: naive all-pairs FCL vs our broad phase, on configurations along the 30 deg plan
    plan = ref
    world = CollisionWorld(cell.robot, cell.tool, object_mesh=ph.mesh, table_z=cell.table_z,
                           obstacles=cell.obstacles)
    t = np.linspace(0, plan.cycle_time, 2000)
    Q = plan.trajectory(t)  # all collision-free: no early exit favours anyone
    t0 = time.perf_counter()
    ours = [world.in_collision(q) for q in Q]
    t_ours = (time.perf_counter() - t0) / len(Q)
    t0 = time.perf_counter()
    k = world.configs_free(Q)
    t_batch = (time.perf_counter() - t0) / len(Q)
    t0 = time.perf_counter()
    base = [naive_in_collision(world, q) for q in Q]
    t_base = (time.perf_counter() - t0) / len(Q)
    rng = np.random.default_rng(0)
    Qr = rng.uniform(cell.robot.q_min, cell.robot.q_max, (400, 6))
    agree = np.mean([world.in_collision(q) == naive_in_collision(world, q) for q in Qr])
    print(f"collision check per configuration: naive all-pairs FCL {t_base * 1e6:.0f} us; ours one at a time "
          f"{t_ours * 1e6:.0f} us ({t_base / t_ours:.1f}x); ours batched (path certification) {t_batch * 1e6:.0f} us "
          f"({t_base / t_batch:.1f}x); free along the plan: ours {not any(ours)} / batched {k == -1} / naive "
          f"{not any(base)}; verdicts agree on {agree * 100:.1f} % of 400 random configurations")

    # baseline: analytic optimum of straight rest-to-rest segments vs our TOPP-RA timing
    from planner.motion.timing import make_limits

    lim = make_limits(cell.robot.v_max, cell.robot.a_max)
    ratios = []
    for tr in plan.transitions:
        if tr.used and tr.method == "straight" and min(tr.from_id, tr.to_id) >= 0:  # patch to patch (-1: home)
            T = analytic_straight(plan.patch(tr.from_id).q, plan.patch(tr.to_id).q, lim.v, lim.a)
            ratios.append(tr.duration / T)
    if ratios:
        print(f"timing: TOPP-RA duration / analytic optimum over {len(ratios)} straight segments: "
              f"median {np.median(ratios):.3f}, max {np.max(ratios):.3f}")


if __name__ == "__main__":
    main()
