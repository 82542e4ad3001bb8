"""``oct6d stitch``: a small simulated sphere scan -> PLY, fused Zarr, figures, summary; bad input -> exit 2."""
import json
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from oct6d.cli import main
from robots import CALIBRATION_SCHEMA, OctSpec, load_robot
from sim.datasets import true_tool, write_scan_dataset
from sim.robot_noise import RobotNoise
from stitch.fusion import open_fused

SPEC = replace(OctSpec().scaled(32), n_z=64)
SITE = np.array([0.30, 0.0, 0.05])
CENTRE = SITE + [0, 0, 0.05]


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    from scipy.spatial.transform import Rotation

    from sim.camera import d405

    from ..stitch import test_sphere as ts  # the same pose construction as the sphere stitching test

    root = tmp_path_factory.mktemp("cli")
    tool = true_tool(seed=1)
    dirs = [np.array([0, 0, 1.0])] + [Rotation.from_euler("yz", [np.deg2rad(10), np.pi / 2 * k]).apply([0, 0, 1.0])
                                      for k in range(4)]
    poses = [ts.look_down_the_normal(d) for d in dirs]
    plan = ts.plan_dict(poses, tool.H_og, load_robot("irb120"))
    ds = write_scan_dataset(root / "scan", "sphere", plan, spec=SPEC, site=ts.SITE, tool=tool,
                            noise=RobotNoise(seed=2), rgbd=True, camera=d405(212, 120), seed=4)
    calib = root / "calib.json"
    calib.write_text(json.dumps({"schema": CALIBRATION_SCHEMA, "H_og": tool.H_og.tolist(), "H_cg": tool.H_cg.tolist()}))
    return ds, calib


def test_stitch_command_writes_everything(scan, tmp_path, capsys):
    ds, calib = scan
    out = tmp_path / "out"
    rc = main(["stitch", str(ds), "--calib", str(calib), "--out", str(out), "--voxel", "100um", "--chunk", "32",
               "--sphere", "--radius", "50mm"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["volumes"] == 5
    assert summary["sphere"]["deviation_mean_m"] < 0.13e-3
    assert summary["sphere"]["radius_error_m"] < 1e-3  # a 5-volume cap: the radius is poorly conditioned
    assert summary["seams"]["pairs"] >= 4 and summary["seams"]["mean_abs_m"] < 0.1e-3
    cloud = trimesh.load(out / "surface.ply")
    assert len(cloud.vertices) == summary["surface_points"]
    assert np.abs(np.linalg.norm(np.asarray(cloud.vertices) - CENTRE, axis=1) - 0.05).mean() < 0.2e-3
    merged = trimesh.load(out / "surface_rgbd.ply")
    assert len(merged.vertices) == summary["surface_points"] + summary["rgbd_points"]
    rgbd = np.asarray(merged.vertices)[summary["surface_points"]:]
    d = np.linalg.norm(rgbd - CENTRE, axis=1)
    on_sphere = rgbd[(d < 0.06) & (rgbd[:, 2] > CENTRE[2])]  # the upper half, not the table
    assert len(on_sphere) > 100  # the camera frames land on the phantom in RW (H_cg + depth back-projection)
    assert np.median(np.abs(np.linalg.norm(on_sphere - CENTRE, axis=1) - 0.05)) < 2e-3
    fused = open_fused(out)
    assert fused.shape == tuple(summary["fusion"]["grid"]["shape"])[::-1] and fused[:].max() > 100  # z, y, x
    for f in ("profile.png", "deviation.png", "fused_mip.png"):
        assert (out / f).stat().st_size > 1000
    assert "sphere: r =" in capsys.readouterr().out
    # rerunning resumes every chunk and leaves the same result
    before = fused[:]
    assert main(["stitch", str(ds), "--calib", str(calib), "--out", str(out), "--voxel", "100um", "--chunk", "32"]) == 0
    again = json.loads((out / "summary.json").read_text())
    assert again["fusion"]["chunks_resumed"] == again["fusion"]["chunks_touched"]
    assert np.array_equal(open_fused(out)[:], before)
    # a rerun with other inputs is refused before anything is written: no folder with files from two runs
    files = {f: (out / f).read_bytes() for f in ("surface.ply", "summary.json", "profile.png")}
    assert main(["stitch", str(ds), "--calib", str(calib), "--out", str(out), "--voxel", "200um", "--chunk", "32",
                 "--min-ratio", "8"]) == 2
    assert {f: (out / f).read_bytes() for f in files} == files
    assert np.array_equal(open_fused(out)[:], before)
    # user bounds: a 4 x 4 x 2 mm box around the top of the sphere at 100 um
    top = CENTRE + [0, 0, 0.05]
    b = ",".join(f"{v * 1e3:.3f}mm" for v in (*(top - [2e-3, 2e-3, 1e-3]), *(top + [2e-3, 2e-3, 1e-3])))
    assert main(["stitch", str(ds), "--calib", str(calib), "--out", str(tmp_path / "b"), "--voxel", "100um",
                 "--bounds", b, "--no-rgbd"]) == 0
    fb = json.loads((tmp_path / "b" / "summary.json").read_text())["fusion"]["grid"]
    assert fb["shape"] == [41, 41, 21] and np.allclose(fb["origin"], top - [2e-3, 2e-3, 1e-3])
    # optional ICP refinement: reports per-volume shifts, small for an already calibrated scan
    assert main(["stitch", str(ds), "--calib", str(calib), "--out", str(tmp_path / "r"), "--no-fuse", "--refine",
                 "--no-rgbd"]) == 0
    ref = json.loads((tmp_path / "r" / "summary.json").read_text())["refinement"]
    assert ref["edges"] >= 4 and len(ref["per_volume_shift_m"]) == 5 and ref["max_shift_m"] < 0.2e-3


def test_stitch_command_places_with_the_identified_arm(scan, tmp_path):
    from robots.identified import KinematicCorrection
    from stitch.io import extract_surfaces, placed_volumes

    ds, calib = scan
    rng = np.random.default_rng(5)
    kc = KinematicCorrection("irb120", np.c_[rng.normal(0, 2e-4, (6, 3)), rng.normal(0, 3e-4, (6, 3))],
                             np.full((6, 6), np.nan), np.ones((6, 6), bool))
    doc = {**json.loads(calib.read_text()), "kinematics": kc.to_dict()}
    cal = tmp_path / "calib_arm.json"
    cal.write_text(json.dumps(doc))
    out = tmp_path / "out"
    assert main(["stitch", str(ds), "--calib", str(cal), "--out", str(out), "--no-fuse", "--no-rgbd"]) == 0
    got = np.asarray(trimesh.load(out / "surface.ply").vertices)
    H_og = np.asarray(doc["H_og"])
    for robot, same in ((load_robot("irb120", calibration=kc), True), (load_robot("irb120"), False)):
        pts, _ = extract_surfaces(placed_volumes(ds, H_og, robot=robot), SPEC.shape)
        assert (np.abs(pts.points - got).max() < 1e-6) == same  # the PLY holds float32 coordinates


def test_stitch_command_bad_input(scan, tmp_path, capsys):
    ds, calib = scan
    assert main(["stitch", str(ds), "--calib", str(tmp_path / "nope.json"), "--out", str(tmp_path / "o")]) == 2
    assert "--calib" in capsys.readouterr().err
    no_og = tmp_path / "no_og.json"
    no_og.write_text(json.dumps({"schema": CALIBRATION_SCHEMA, "H_og": None, "H_cg": None}))
    assert main(["stitch", str(ds), "--calib", str(no_og), "--out", str(tmp_path / "o")]) == 2
    assert "H_og" in capsys.readouterr().err
    assert main(["stitch", str(ds), "--calib", str(calib), "--out", str(tmp_path / "o"), "--voxel", "50"]) == 2
    assert "unit" in capsys.readouterr().err
    assert main(["stitch", str(tmp_path), "--calib", str(calib), "--out", str(tmp_path / "o")]) == 2
    assert main(["stitch", str(ds), "--calib", str(calib), "--out", str(tmp_path / "o"), "--voxel", "0.01um",
                 "--no-rgbd"]) == 2
    assert "max_grid_bytes" in capsys.readouterr().err
    assert main(["stitch", str(ds), "--calib", str(calib), "--out", str(tmp_path / "o"), "--bounds", "1mm,2mm"]) == 2
    assert "--bounds" in capsys.readouterr().err
