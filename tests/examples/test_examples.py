"""examples/*.py run as a user runs them (subprocess, repo root as cwd) on small simulated data,
and their outputs are checked against the simulated ground truth or by reading them back."""
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import trimesh

import robots
from calib.io import read_calibration
from planner import check_program, load_plan, read_waypoints, round_trip

from ..paths import ROOT

SITE = np.asarray(robots.default_cell().object_site, float)
SPHERE_C, SPHERE_R = SITE + [0.0, 0.0, 0.05], 0.05  # the examples' default phantom


def run(script, *args, timeout=300):
    env = {**os.environ, "OCT6D_QUIET": "1", "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, str(ROOT / "examples" / script), *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def ok(r, code=0):
    assert r.returncode == code, f"exit {r.returncode}\n--- stdout\n{r.stdout}\n--- stderr\n{r.stderr}"
    assert "leaked" not in r.stderr and "Warning" not in r.stderr, r.stderr  # nothing but the results for the user
    return r.stdout


def _beam_errors(plan, centre):
    """Per planned patch: (|distance to centre| - r) (m), angle between the beam and the inward normal (rad)."""
    out = []
    for pid in plan.order:
        p = plan.patch(pid)
        n = (p.center - centre) / np.linalg.norm(p.center - centre)
        out.append((np.linalg.norm(p.center - centre) - SPHERE_R, np.arccos(np.clip(-p.H_o_rw[:3, 2] @ n, -1, 1))))
    return np.array(out)


# ------------------------------------------------------------------------------ plan_from_mesh
@pytest.fixture(scope="module")
def default_plan(tmp_path_factory):
    d = tmp_path_factory.mktemp("plan")
    return d, ok(run("plan_from_mesh.py", "--out", d))


def test_plan_from_mesh_default_sphere_exports_a_plan_that_reads_back(default_plan):
    tmp_path, out = default_plan
    plan = load_plan(tmp_path / "plan.json")
    assert plan.valid and len(plan.order) >= 6 and not plan.unreachable
    # the probe stands on the simulated sphere, beam along its inward normal, and the robot really puts it there
    err = _beam_errors(plan, SPHERE_C)
    assert np.abs(err[:, 0]).max() < 0.05e-3 and np.rad2deg(err[:, 1]).max() < 1.0
    robot, tool = robots.load_robot("irb120"), robots.Tool()
    for pid in plan.order:
        p = plan.patch(pid)
        assert robots.pose_error(robot.fk(p.q, robot.flange_frame) @ tool.H_og, p.H_o_rw)[0] < 1e-6
    # RAPID: grammar check and read-back against the plan
    check_program(tmp_path / "Oct6dScan.pgf")
    rt = round_trip(plan, tmp_path / "Oct6dScan.pgf")
    assert rt.ok() and set(rt.joint_errors) == set(plan.order)
    # joint waypoints: every scan pose in the plan's order, with the plan's joints
    scans = [w for w in read_waypoints(tmp_path / "waypoints.csv") if w.kind == "scan"]
    assert [w.patch_id for w in scans] == list(plan.order)
    for w in scans:
        np.testing.assert_allclose(w.q, plan.patch(w.patch_id).q, atol=1e-9)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["feasible"] and rep["coverage"] >= 0.95 and rep["patches_planned"] == len(plan.order)
    assert "FEASIBLE" in out and f"{plan.cycle_time:.1f} s" in out
    assert (tmp_path / "report.html").stat().st_size > 1000
    assert trimesh.load(tmp_path / "sphere_phantom.ply").extents.max() == pytest.approx(0.1, rel=1e-3)


def test_plan_from_mesh_millimetre_stl_needs_units(tmp_path):
    cap = trimesh.creation.icosphere(subdivisions=5, radius=50.0)  # mm
    cap.update_faces(cap.face_normals[:, 2] > np.cos(np.deg2rad(20)))
    cap.remove_unreferenced_vertices()
    cap.apply_translation(SPHERE_C * 1e3)
    cap.export(tmp_path / "cap_mm.stl")
    r = run("plan_from_mesh.py", tmp_path / "cap_mm.stl", "--out", tmp_path / "refused")
    ok(r, 2)
    assert "millimetres" in r.stderr and "Traceback" not in r.stderr
    ok(run("plan_from_mesh.py", tmp_path / "cap_mm.stl", "--units", "mm", "--roi-radius", "8mm",
           "--out", tmp_path / "mm"))
    plan = load_plan(tmp_path / "mm" / "plan.json")
    err = _beam_errors(plan, SPHERE_C)  # metres in the plan, the file was in mm
    assert len(err) >= 3 and np.abs(err[:, 0]).max() < 0.05e-3 and np.rad2deg(err[:, 1]).max() < 1.0
    check_program(tmp_path / "mm" / "Oct6dScan.pgf")


def test_plan_from_mesh_places_a_coarse_y_up_model_on_the_site(tmp_path):
    # a coarse y-up cap at the origin (faces ~4 mm: too coarse for 10 mm patches without --subdivide)
    cap = trimesh.creation.icosphere(subdivisions=4, radius=SPHERE_R)
    cap.update_faces(cap.face_normals[:, 1] > np.cos(np.deg2rad(25)))
    cap.remove_unreferenced_vertices()
    cap.export(tmp_path / "y_up.obj")
    r = run("plan_from_mesh.py", tmp_path / "y_up.obj", "--out", tmp_path / "unplaced")
    ok(r, 2)
    assert "below the table top" in r.stderr  # at the origin it lies in the table and the robot's base
    r = run("plan_from_mesh.py", tmp_path / "y_up.obj", "--rotate-x", "90deg", "--at-site", "--out", tmp_path / "coarse")
    ok(r, 2)
    assert "subdivide" in r.stderr
    ok(run("plan_from_mesh.py", tmp_path / "y_up.obj", "--subdivide", "1.25mm", "--rotate-x", "90deg", "--at-site",
           "--out", tmp_path / "placed"))
    # ground truth: the cap turned y -> z, its footprint centred on the site, its lowest point on the table
    v = robots.transform_points(robots.pose_from_xyz_rpy([0, 0, 0], [np.pi / 2, 0, 0]), cap.vertices)
    lo, hi = v.min(0), v.max(0)
    centre = SITE - np.r_[(lo[:2] + hi[:2]) / 2, lo[2]]
    placed = trimesh.load(tmp_path / "placed" / "mesh_in_rw.ply")
    np.testing.assert_allclose(placed.bounds[0, 2], SITE[2], atol=1e-9)
    np.testing.assert_allclose(placed.bounds.mean(0)[:2], SITE[:2], atol=1e-9)
    plan = load_plan(tmp_path / "placed" / "plan.json")
    err = _beam_errors(plan, centre)
    assert len(err) >= 5 and np.abs(err[:, 0]).max() < 0.1e-3 and np.rad2deg(err[:, 1]).max() < 1.0


# ------------------------------------------------------------------------------ calibrate_from_dataset
@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    d = tmp_path_factory.mktemp("calib")
    r = run("calibrate_from_dataset.py", "--out", d, "--seed", "0")
    return d, ok(r)


def test_calibrate_from_dataset_recovers_the_simulated_tool(calibration):
    d, out = calibration
    cal = read_calibration(d / "calibration.json")
    truth = json.loads((d / "dataset" / "truth.json").read_text())
    for key in ("H_og", "H_cg"):
        dt, dr = robots.pose_error(np.asarray(truth[key]), cal[key])
        assert dt < 0.5e-3 and np.rad2deg(dr) < 0.3, (key, dt, np.rad2deg(dr))
        # and it is not just the nominal tool the simulation started from
        assert robots.pose_error(np.asarray(truth["nominal_tool"][key]), cal[key])[0] > dt
        u = cal["uncertainty"][key]
        assert np.all(np.isfinite(u["sigma_xyz_m"])) and max(u["sigma_xyz_m"]) < 0.5e-3
        assert 0 < cal["residuals"][key]["mean_m"] < 0.1e-3
    tool = robots.Tool.from_calibration(d / "calibration.json")
    np.testing.assert_allclose(tool.H_og, cal["H_og"])
    np.testing.assert_allclose(tool.H_cg, cal["H_cg"])
    # the printed table holds the file's values (x, y, z in mm; roll, pitch, yaw in deg)
    row = next(line for line in out.splitlines() if line.strip().startswith("H_og"))
    vals = [float(v) for v in re.findall(r"(-?\d+\.\d+) \+- ", row)]
    xyz, rpy = robots.pose_to_xyz_rpy(cal["H_og"])
    np.testing.assert_allclose(vals[:3], xyz * 1e3, atol=1e-3)
    np.testing.assert_allclose(vals[3:6], np.rad2deg(rpy), atol=1e-3)
    assert "H_og error vs simulated truth" in out


# ------------------------------------------------------------------------------ stitch_scan
def test_stitch_scan_with_the_calibration_example_output(calibration, tmp_path):
    cal_dir, _ = calibration
    out = ok(run("stitch_scan.py", "--calib", cal_dir / "calibration.json", "--seed", "0", "--out", tmp_path))
    truth = json.loads((tmp_path / "dataset" / "truth.json").read_text())
    cal_truth = json.loads((cal_dir / "dataset" / "truth.json").read_text())
    np.testing.assert_allclose(truth["H_og"], cal_truth["H_og"])  # the same simulated world (seed 0)
    summary = json.loads((tmp_path / "summary.json").read_text())
    np.testing.assert_allclose(summary["H_og"], read_calibration(cal_dir / "calibration.json")["H_og"])
    pts = np.asarray(trimesh.load(tmp_path / "surface.ply").vertices)
    assert len(pts) == summary["surface_points"] > 10000
    c, r = np.asarray(truth["phantom"]["centre"]), truth["phantom"]["radius"]
    dev = np.abs(np.linalg.norm(pts - c, axis=1) - r)
    assert dev.max() < 0.18e-3, dev.max()  # the nominal (uncalibrated) H_og gives 0.22 mm here, the calibrated 0.16
    sp = summary["sphere"]
    assert abs(sp["radius_error_m"]) < 0.2e-3 and np.linalg.norm(np.asarray(sp["center_m"]) - c) < 0.3e-3
    assert f"radius {sp['radius_m'] * 1e3:.3f} mm" in out


def test_stitch_scan_along_the_plan_example_output_with_fusion(default_plan, tmp_path):
    plan_path = default_plan[0] / "plan.json"
    out = ok(run("stitch_scan.py", "--sim-plan", plan_path, "--fuse", "--voxel", "250um", "--out", tmp_path))
    truth = json.loads((tmp_path / "dataset" / "truth.json").read_text())
    cal = read_calibration(tmp_path / "calibration_truth.json")  # no --calib: the simulated truth stands in
    np.testing.assert_allclose(cal["H_og"], truth["H_og"])
    plan = load_plan(plan_path)  # one volume per planned patch, acquired at the plan's joints
    assert [e["plan_pose"] for e in truth["entries"]] == list(range(len(plan.order)))
    for e, pid in zip(truth["entries"], plan.order):
        np.testing.assert_allclose(e["q_command"], plan.patch(pid).q)
    pts = np.asarray(trimesh.load(tmp_path / "surface.ply").vertices)
    c, r = np.asarray(truth["phantom"]["centre"]), truth["phantom"]["radius"]
    assert np.abs(np.linalg.norm(pts - c, axis=1) - r).max() < 0.15e-3
    # the fused volume is bright where the stitched surface is
    from stitch.fusion import fused_as_dask

    summary = json.loads((tmp_path / "summary.json").read_text())
    grid = summary["fusion"]["grid"]
    vol = np.asarray(fused_as_dask(tmp_path).compute(), float).T  # stored z, y, x
    assert list(vol.shape) == grid["shape"]
    idx = np.floor((pts[::50] - np.asarray(grid["origin"])) / grid["voxel"]).astype(int)
    idx = np.clip(idx, 0, np.array(vol.shape) - 1)
    assert vol[tuple(idx.T)].mean() > 3 * vol.mean()
    assert "fused volume" in out


# ------------------------------------------------------------------------------ check_cell
def test_check_cell_default_cell_with_extra_box_is_feasible(tmp_path):
    out = ok(run("check_cell.py", "--out", tmp_path))
    cell = robots.load_cell(tmp_path / "cell.toml")
    (box,) = [s for s in cell.obstacles if s.name == "camera_post"]
    assert box.kind == "box" and np.allclose(box.dims, [0.05, 0.05, 0.8])
    np.testing.assert_allclose(box.H_shape_parent[:3, 3], [0.35, 0.3, 0.4])
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["feasible"] and rep["patches_planned"] == rep["patches_total"]
    assert rep["min_clearance_m"] >= 0.005  # the planner's object margin
    assert len(re.findall(r"planned, visit \d+", out)) == rep["patches_planned"]
    assert "FEASIBLE" in out and f"cycle time: {rep['cycle_time_s']:.1f} s" in out


def test_check_cell_plans_around_a_box_beside_the_object(tmp_path):
    """A box beside the cap blocks the normal-aligned poses on its side; the pose search turns and
    tilts the probe away from it, so every patch is planned and the scan poses keep clear of the box."""
    out = run("check_cell.py", "--box-center", "350mm,-100mm,150mm", "--box-size", "100mm,100mm,300mm",
              "--out", tmp_path)
    out = ok(out, 0)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["feasible"] and rep["coverage"] >= 0.95 and rep["patches_planned"] == rep["patches_total"]
    m = re.search(r"clearance to the table and obstacles at the scan poses: ([\d.]+) mm", out)
    assert m and float(m.group(1)) >= 2.0, out
    assert "the validated motion keeps >= 2 mm everywhere" in out


def test_check_cell_box_over_the_object_and_bad_input(tmp_path):
    out = ok(run("check_cell.py", "--box-center", "350mm,0mm,140mm", "--box-size", "200mm,200mm,10mm",
                 "--out", tmp_path / "lid"), 1)
    assert "NOT FEASIBLE" in out and "collision" in out
    r = run("check_cell.py", tmp_path / "missing.toml", "--out", tmp_path / "bad")
    ok(r, 2)
    assert "missing.toml" in r.stderr and "Traceback" not in r.stderr
