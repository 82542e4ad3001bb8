"""``oct6d demo`` in its quick mode: every reported figure checked against the simulated ground truth.

The demo runs once (module fixture, ~3-4 min on 2 cores). Bounds:

* calibration, arm with calibrated kinematics (~0.02 mm absolute, docs/calib.md): H_cg and H_og
  within the paper's repeatability (0.4 mm, 0.24 deg) of the truth; repeatability and cross-modal
  error at or below the paper's;
* calibration, uncalibrated arm (0.3-0.5 mm absolute error, as the paper's): within 0.4 mm / 0.24 deg,
  cross-modal <= 0.36 mm, held-out markers <= 0.53 mm (the paper's figures);
* sphere: the reported deviation and radius error are recomputed from the stitched PLY and checked
  against the TRUE sphere; 6D within the paper (0.13 mm mean deviation, 0.35 mm radius error); the
  3D-translation scan loses coverage and, with the paper's detector, accuracy;
* tissue: 6D recovers >= 95 % of the region, translation less;
* the arm identified from the calibration data: the scan stages plan (IK), export (compensated
  robtargets) and stitch on it; before/after figures recomputed from the stitched files and the truth;
* outputs: summary.json, results.txt, RAPID that passes the syntax check, the HTML pages.
"""
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

import robots
from oct6d.cli import main
from robots.transforms import pose_error


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out), "--quiet"]) == 0
    return out, json.loads((out / "summary.json").read_text())


def _calib_ok(c, t_max, r_max_deg):
    for name in ("H_cg", "H_og"):
        t, r = pose_error(np.asarray(c[f"{name}_true"]), np.asarray(c[name]))  # recomputed, not read
        assert np.isclose(t, c["error"][name]["translation_m"]) and t <= t_max, (name, t)
        assert np.rad2deg(r) <= r_max_deg, (name, np.rad2deg(r))


def test_calibration_recovers_the_true_tool(demo):
    _, s = demo
    cal, alt = s["calibration"], s["calibration_calibrated_arm"]
    # the true tool is not the nominal one: returning the defaults would fail these bounds
    t0, _ = pose_error(robots.H_OG_PAPER, np.asarray(cal["H_og_true"]))
    assert t0 > 0.2e-3
    _calib_ok(alt, 0.4e-3, 0.24)
    _calib_ok(cal, 0.4e-3, 0.24)
    for c in (cal, alt):
        for name in ("H_cg", "H_og"):
            rep = c["repeatability"][name]
            assert rep["n"] == 3 and max(rep["sd_xyz_m"]) <= 0.4e-3 and np.rad2deg(rep["rot_sd_rad"]) <= 0.24
    assert alt["cross_modal"]["mean_m"] <= 0.36e-3 and cal["cross_modal"]["mean_m"] <= 0.36e-3
    assert alt["cross_modal"]["mean_m"] < cal["cross_modal"]["mean_m"]  # the arm's accuracy shows
    assert cal["held_out"]["max_mean_m"] <= 0.53e-3
    curve = cal["curve"]
    assert curve["counts"][0] == 3 and cal["plateau_volumes"] is not None and cal["plateau_volumes"] <= 30
    assert curve["mean_m"][-1] <= curve["mean_m"][0]  # more volumes do not make it worse
    # the file robots.Tool reads holds the estimate
    tool = robots.Tool.from_calibration(cal["files"]["calibration_json"], require=("H_og", "H_cg"))
    assert np.allclose(tool.H_og, cal["H_og"]) and np.allclose(tool.H_cg, cal["H_cg"])


def _sphere_truth(s):
    c = np.asarray(robots.default_cell().object_site, float) + [0, 0, s["sphere"]["radius_m"]]
    return c, s["sphere"]["radius_m"]


def test_sphere_figures_against_the_true_sphere(demo):
    _, s = demo
    c, r = _sphere_truth(s)
    six, tra = s["sphere"]["6d"], s["sphere"]["translation"]
    for k in (six, tra):
        fit = k["stitch"]["sphere"]
        assert np.isclose(fit["radius_error_m"], abs(fit["radius_m"] - r))
        pts = np.asarray(trimesh.load(k["stitch"]["files"]["surface_ply"]).vertices)
        d = np.linalg.norm(pts - c, axis=1) - r  # distance to the TRUE sphere
        # absolute placement: the uncalibrated arm's error at most (kinematic 0.3-0.5 mm plus compliance and backlash)
        assert np.median(np.abs(d)) < 0.6e-3
        # the reported deviation is the spread about the fitted sphere
        dev = np.abs(np.linalg.norm(pts - np.asarray(fit["center_m"]), axis=1) - fit["radius_m"])
        assert abs(np.mean(dev) - fit["deviation_mean_m"]) < 0.02e-3
    assert six["stitch"]["sphere"]["deviation_mean_m"] <= 0.13e-3
    assert six["stitch"]["sphere"]["radius_error_m"] <= 0.35e-3
    assert six["valid"] and six["feasible"] and six["roi_coverage"] >= 0.99
    # the translation baseline loses the steep part and, with the paper's detector, surface accuracy
    # (the radius error of the paper's literal protocol is checked in the paper-protocol test)
    assert tra["roi_coverage"] < six["roi_coverage"] - 0.05
    assert tra["plain_max"]["deviation_mean_m"] > 3 * six["plain_max"]["deviation_mean_m"]


def test_paper_protocol_reproduces_the_paper_and_oct6d_fixes_it(demo):
    from stitch.evaluate import fit_sphere

    _, s = demo
    _, r = _sphere_truth(s)
    pp = s["paper_protocol"]
    assert set(pp) == {"sixd", "translation_line", "translation_plus"}
    assert (pp["sixd"]["volumes"], pp["translation_line"]["volumes"], pp["translation_plus"]["volumes"]) == (35, 5, 5)
    for name, p in pp.items():
        for method, loss in (("paper_method", "linear"), ("oct6d", "soft_l1")):
            m = p[method]
            assert set(m) >= {"ply", "radius_error_mm", "deviation_mean_mm", "deviation_sd_mm", "valid_fraction"}
            pts = np.asarray(trimesh.load(m["ply"]).vertices)
            fit = fit_sphere(pts, loss=loss)  # recomputed from the PLY, against the TRUE radius
            # the PLY holds float32 coordinates (~20 nm at 0.35 m): agree to 0.1 um
            assert np.isclose(1e3 * abs(fit.radius - r), m["radius_error_mm"], atol=1e-4), (name, method)
            assert 0 < m["valid_fraction"] <= 1
    line = pp["translation_line"]
    assert line["paper_method"]["radius_error_mm"] >= 3.0  # the paper's 8.26 mm, by its own protocol
    assert line["oct6d"]["radius_error_mm"] <= 0.05  # the same volumes, validity test + robust fit
    assert pp["sixd"]["paper_method"]["radius_error_mm"] <= 0.35
    # the decomposition: the paper's method keeps A-scans whose surface left the window, the strip fit amplifies
    d = line["decomposition"]
    assert d["off_surface_fraction"] > 0.02 and d["radius_per_shift"] > 2.0
    assert line["oct6d"]["valid_fraction"] < line["paper_method"]["valid_fraction"]
    # a real styrofoam ball (relief) through the spectral-domain simulator: the paper's 0.13 +- 0.12 mm emerges
    real = s["paper_protocol_realistic"]["sixd"]["paper_method"]
    pts = np.asarray(trimesh.load(real["ply"]).vertices)
    fit = fit_sphere(pts, loss="linear")
    assert np.isclose(1e3 * fit.mean_abs, real["deviation_mean_mm"], atol=1e-6)
    assert 0.08 <= real["deviation_mean_mm"] <= 0.2 and real["deviation_sd_mm"] >= 0.05
    assert real["radius_error_mm"] <= 0.35
    counts = s["tissue"]["paper_counts"]
    assert counts["6d"]["volumes"] == 65 and counts["translation"]["volumes"] == 32
    assert counts["6d"]["completeness"] > counts["translation"]["completeness"]


def test_tissue_completeness_6d_vs_translation(demo):
    _, s = demo
    six, tra = s["tissue"]["6d"]["completeness"], s["tissue"]["translation"]["completeness"]
    assert six["completeness"] >= 0.95 and six["error_mean_m"] <= 0.1e-3
    assert tra["completeness"] < six["completeness"] - 0.05


def test_outputs_exist_and_parse(demo):
    from planner import check_program, load_plan

    out, s = demo
    for key in ("sphere_6d_surface_ply", "sphere_3d_surface_ply", "tissue_6d_surface_ply", "report_6d",
                "summary_html", "results_txt", "calibration_json"):
        assert Path(s["outputs"][key]).is_file(), key
    check_program(s["outputs"]["rapid_6d"][0])  # raises on a syntax error
    plan = load_plan(s["sphere"]["6d"]["files"]["plan"])
    assert plan.valid and len(plan.order) == s["sphere"]["6d"]["patches_planned"]
    text = (out / "results.txt").read_text()
    for row in s["table"]:
        assert len(row) == 5 and all(str(cell) in text for cell in row)
    assert s["times"]["total_s"] > 0 and s["mode"] == "quick"


def _identified(s):
    ia = s["calibration"]["identified_arm"]
    return robots.load_robot("irb120", calibration=ia["calibration_json"]), ia


def test_identified_arm_plans_exports_and_stitches(demo):
    from planner import load_plan
    from planner.rapid.reader import read_rapid
    from robots.identified import IdentifiedRobot
    from robots.transforms import invert

    _, s = demo
    robot, ia = _identified(s)
    nominal = robots.load_robot("irb120")
    assert isinstance(robot, IdentifiedRobot)
    tool = robots.Tool.from_calibration(ia["calibration_json"], require=("H_og", "H_cg"))
    assert np.allclose(tool.H_og, ia["H_og"]) and np.allclose(tool.H_cg, ia["H_cg"])
    # the camera -> OCT transform is what board data determine: recomputed against the truth
    c = s["calibration"]
    for sec in (c, ia):
        t, r = pose_error(invert(np.asarray(c["H_cg_true"])) @ np.asarray(c["H_og_true"]),
                          invert(np.asarray(sec["H_cg"])) @ np.asarray(sec["H_og"]))
        assert np.isclose(t, sec["error"]["camera_to_oct"]["translation_m"], atol=1e-9)
    six = s["sphere"]["6d"]
    plan = load_plan(six["files"]["plan"])
    prog = read_rapid(six["files"]["rapid"][0])
    W = next(iter(prog.wobjs.values()))
    off_nominal = []
    for pid in plan.order:
        pose = plan.patch(pid).pose
        # IK on the identified model: its FK of the planned joints is the planned OCT pose
        t, _ = pose_error(pose.H_o_rw, robot.fk(pose.joints, "flange") @ tool.H_og)
        assert t < 1e-6, (pid, t)
        off_nominal.append(pose_error(pose.H_o_rw, nominal.fk(pose.joints, "flange") @ tool.H_og)[0])
        # the robtarget is compensated: the controller's nominal FK of the identified joints
        H = W @ prog.robtargets[f"pPatch_{pid}"].H_tcp_wobj
        assert pose_error(H, nominal.fk(pose.joints, "flange") @ tool.H_og)[0] < 1e-6, pid
    assert np.median(off_nominal) > 0.05e-3  # the two models differ where the plan goes
    assert six["stitch"]["placement_source"] == "joints"


def test_before_and_after_identification(demo):
    _, s = demo
    c, ia, k = s["calibration"], s["calibration"]["identified_arm"], s["calibration"]["kinematics"]
    # held-out OCT poses relative to the board: the identification removes most of the arm's error
    assert k["held_out_after_m"] < 0.5 * k["held_out_before_m"] and k["held_out_after_m"] <= 0.1e-3
    assert ia["error"]["camera_to_oct"]["translation_m"] <= c["error"]["camera_to_oct"]["translation_m"] + 0.02e-3
    # 6D sphere: the identified arm's radius error (recomputed from the stitched PLY) beside the nominal arm's
    from stitch.evaluate import fit_sphere

    _, r = _sphere_truth(s)
    six = s["sphere"]["6d"]
    fit = fit_sphere(np.asarray(trimesh.load(six["stitch"]["files"]["surface_ply"]).vertices))
    assert np.isclose(abs(fit.radius - r), six["stitch"]["sphere"]["radius_error_m"], atol=1e-7)
    # the pose-dependent error is gone: the surface agrees with itself far better than on the nominal arm
    assert six["stitch"]["sphere"]["deviation_mean_m"] < 0.3 * six["nominal_arm"]["deviation_mean_m"]
    # the radius follows H_og's offset along the beam, which the joint solve fixes to tens of micrometres only
    # (docs/calib.md); bounded, not better than the nominal arm's
    assert six["stitch"]["sphere"]["radius_error_m"] <= 0.1e-3 and six["nominal_arm"]["radius_error_m"] <= 0.1e-3
    # tissue: placement relative to the board, recomputed from the stitched PLY through the estimated board pose
    from robots.transforms import invert, transform_points
    from sim.phantoms import tissue_phantom
    from stitch.completeness import surface_completeness

    mesh = tissue_phantom(7, site=robots.default_cell().object_site).mesh
    B = np.asarray(c["H_board_rw_true"]) @ invert(np.asarray(ia["H_board_rw"]))
    for key in ("6d", "translation"):
        t = s["tissue"][key]
        pts = transform_points(B, np.asarray(trimesh.load(t["stitch"]["files"]["surface_ply"]).vertices))
        err = surface_completeness(pts, mesh, n_error=5000).absolute_error_mean_m
        pl = t["placement"]
        assert abs(err - pl["identified_arm"]["board_frame_m"]) < 0.005e-3, (key, err)
        assert pl["identified_arm"]["board_frame_m"] < pl["nominal_arm"]["board_frame_m"]
    assert s["tissue"]["6d"]["placement"]["identified_arm"]["board_frame_m"] <= 0.10e-3


def test_demo_refuses_a_foreign_output_folder(tmp_path):
    (tmp_path / "precious.txt").write_text("keep me")
    assert main(["demo", "--out", str(tmp_path), "--quiet"]) == 2
    assert (tmp_path / "precious.txt").read_text() == "keep me"
