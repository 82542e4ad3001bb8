"""Shared types in robots/: poses, OctSpec, Volume, CharucoBoard, Tool."""
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import robots
from robots import transforms as tf


def test_pose_roundtrip_and_inverse(rng):
    for _ in range(50):
        R = Rotation.random(random_state=int(rng.integers(1 << 30)))
        t = rng.normal(size=3)
        H = tf.make_pose(R, t)
        assert np.allclose(tf.invert(H) @ H, np.eye(4), atol=1e-12)
        xyz, rpy = tf.pose_to_xyz_rpy(H)
        assert np.allclose(tf.pose_from_xyz_rpy(xyz, rpy), H, atol=1e-12)


@pytest.mark.parametrize("bad, field", [
    (np.eye(3), "shape"),
    (np.full((4, 4), np.nan), "NaN"),
    (np.diag([2.0, 1, 1, 1]), "orthonormal"),
    (np.diag([-1.0, 1, 1, 1]), "orthonormal"),
    (np.diag([1e200, 1, 1, 1]), "orthonormal"),  # R^T R overflows: refused, without a numpy warning
])
@pytest.mark.filterwarnings("error")
def test_check_pose_rejects(bad, field):
    with pytest.raises(robots.Oct6dInputError, match=field):
        tf.check_pose(bad, "H_test")


def test_octspec_defaults_and_errors():
    s = robots.OctSpec()
    assert s.shape == (512, 512, 512)
    assert np.isclose(s.spacing[2] * 512, 0.00266)
    x, y = s.lateral_grid()
    assert np.isclose(x.mean(), 0) and np.isclose(x[-1] - x[0], 0.010 * 511 / 512)
    for kw in ({"fov_x": 0}, {"depth": -1.0}, {"n_z": 0}, {"fov_y": float("nan")}):
        with pytest.raises(robots.Oct6dInputError, match=list(kw)[0]):
            robots.OctSpec(**kw)


def test_volume_validation():
    with pytest.raises(robots.Oct6dInputError, match="shape"):
        robots.Volume(np.zeros((4, 4), np.uint8), (1e-5, 1e-5, 1e-5))
    with pytest.raises(robots.Oct6dInputError, match="spacing"):
        robots.Volume(np.zeros((4, 4, 4), np.uint8), (1e-5, 0, 1e-5))
    v = robots.Volume(np.zeros((4, 6, 8), np.uint8), (1e-5, 2e-5, 3e-6), H_o_rw=np.eye(4))
    p = v.voxel_to_oct([[0, 0, 0], [3, 5, 7]])
    assert np.allclose(p[0], [-2.5 * 2e-5, -1.5 * 1e-5, 0])
    assert np.allclose(p[1], [2.5 * 2e-5, 1.5 * 1e-5, 7 * 3e-6])


def test_board_geometry():
    b = robots.CharucoBoard()
    assert b.corners.shape == (9 * 6, 3)
    assert len(b.marker_corners) == 35
    c = b.marker_corners[17]
    side = np.linalg.norm(np.diff(np.vstack([c, c[:1]]), axis=0), axis=1)
    assert np.allclose(side, 0.005)
    # marker centres sit at white-square centres
    assert np.allclose((b.marker_center(17)[:2] / 0.010) % 1, 0.5)
    # a white square's corner region is paper, the black neighbour is ink
    white_center = b.marker_center(17)[:2]
    assert np.isclose(b.reflectivity(white_center + [0.0045, 0.0045]), 1.0)
    assert np.isclose(b.reflectivity(white_center + [0.010, 0.0]), 0.15)
    with pytest.raises(robots.Oct6dInputError, match="dictionary"):
        robots.CharucoBoard(dictionary="DICT_NOPE")


def test_tool_defaults_match_paper_and_calibration_file(tmp_path):
    t = robots.Tool()
    xyz, rpy = tf.pose_to_xyz_rpy(t.H_og, degrees=True)
    assert np.allclose(xyz * 1000, [140.28, -9.40, 92.15])
    # pitch > 90 deg has an equivalent rpy triple; compare rotations, not angles
    R_paper = Rotation.from_euler("xyz", [0.27, 91.55, -0.42], degrees=True)
    assert (Rotation.from_euler("xyz", rpy, degrees=True) * R_paper.inv()).magnitude() < 1e-9
    # OCT beam points (almost) along flange x, as the scan head sits on axis 6
    assert t.H_og[0, 2] > 0.99
    H = tf.pose_from_xyz_rpy([0.1, 0.0, 0.05], [0, np.pi / 2, 0])
    p = tmp_path / "calib.json"
    p.write_text(json.dumps({"schema": robots.CALIBRATION_SCHEMA, "H_og": H.tolist(), "H_cg": None}))
    t2 = robots.Tool.from_calibration(p)
    assert np.allclose(t2.H_og, H) and np.allclose(t2.H_cg, t.H_cg)
    assert "H_cg from paper" in t2.source  # the kept default is said, not silent
    with pytest.raises(robots.Oct6dInputError, match="holds no H_cg"):
        robots.Tool.from_calibration(p, require=("H_cg",))
    p.write_text(json.dumps({"schema": "other"}))
    with pytest.raises(robots.Oct6dInputError, match="schema"):
        robots.Tool.from_calibration(p)
