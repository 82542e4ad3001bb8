"""Dataset -> calibration: detect the board in every frame, reject with reasons, solve AX = XB.

A dataset (``robots.dataset`` layout) holds recorded flange poses with RGB images and/or
OCT volumes of the ChArUco board. :func:`calibrate_camera` gives H_cg, :func:`calibrate_oct`
gives H_og; frames whose detection fails are listed in ``rejected`` with their reason, and the
solve runs on the rest (it raises only when too few usable frames remain).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from robots.board import CharucoBoard
from robots.dataset import Dataset, read_dataset
from robots.typing import PathLike, SeedLike

from .detect import board_pose, detect_board
from .errors import CalibInputError, bad_input
from .handeye import HandEyeResult, hand_eye
from .intrinsics import Intrinsics, calibrate_intrinsics
from .oct_target import oct_board_pose

if TYPE_CHECKING:
    from .kinematics import ArmCalibration


@dataclass
class CameraCalibration:
    """H_cg from a dataset.

    result : the hand-eye solution (``result.H`` = H_cg).
    intrinsics : the K, dist used (from the file or calibrated here).
    poses : entry index -> BoardPose (accepted and rejected).
    used : entry indices in the solve. rejected : [(entry index, reason)].
    H_g_rw : (N, 4, 4) recorded flange poses of ``used``.
    residuals_m : per used frame, RMS reprojection residual scaled to metres at the board (px * z / f).
    """

    result: HandEyeResult
    intrinsics: Intrinsics
    poses: dict
    used: list
    rejected: list
    H_g_rw: np.ndarray
    residuals_m: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass
class OctCalibration:
    """H_og from a dataset.

    result : the hand-eye solution (``result.H`` = H_og).
    targets : entry index -> OctTarget (accepted and rejected).
    used : entry indices in the solve. rejected : [(entry index, reason)].
    held_out : entry indices with a valid detection of markers other than ``marker_id``
        (kept out of the solve for the held-out evaluation), when ``marker_id`` is given.
    H_g_rw : (N, 4, 4) recorded flange poses of ``used``.
    """

    result: HandEyeResult
    targets: dict
    used: list
    rejected: list
    held_out: list
    H_g_rw: np.ndarray


def _dataset(ds) -> Dataset:
    return ds if isinstance(ds, Dataset) else read_dataset(ds)


def _board(ds: Dataset, board):
    board = board or ds.board
    if board is None:
        raise bad_input(CalibInputError, "board", None,
                        f"dataset {ds.path} has no board description; pass board=calib.CharucoBoard(...)")
    return board


def _progress(it, enabled, desc, total=None):
    if not enabled:
        return it
    from tqdm import tqdm

    return tqdm(it, desc=desc, unit="frame", total=total)


def calibrate_camera(dataset: Dataset | PathLike, board: CharucoBoard | None = None,
                     intrinsics: Intrinsics | str = "file", *, robot_sigma: tuple[float, float] = (3e-4, 5e-4),
                     bootstrap: int = 0, seed: SeedLike = None, progress: bool = False,
                     **hand_eye_options: Any) -> CameraCalibration:
    """H_cg (camera -> flange) from the RGB frames of ``dataset`` (path or robots.dataset.Dataset).

    intrinsics : "file" (the dataset's camera.json: factory values), "calibrate" (OpenCV
        calibrateCamera on the same ChArUco detections), or an :class:`Intrinsics`.
    robot_sigma : prior of the recorded flange pose errors (m, rad), see hand_eye. (0.3 mm, 5e-4 rad):
        on simulated data the best of the values tried, both for an arm with calibrated kinematics
        (0.012 mm noise) and for one with the simulator's 0.3-0.5 mm pose-dependent error.
    bootstrap, seed : bootstrap uncertainty of H_cg (see :func:`calib.hand_eye`).
    """
    ds = _dataset(dataset)
    board = _board(ds, board)
    entries = ds.with_rgb()
    if not entries:
        raise bad_input(CalibInputError, "dataset", str(ds.path), "it has no RGB frames for a camera calibration")
    images = {}
    if isinstance(intrinsics, Intrinsics):
        intr = intrinsics
    elif intrinsics == "file":
        if ds.camera is None:
            raise bad_input(CalibInputError, "intrinsics", "file",
                            f"{ds.path} has no camera.json; use intrinsics='calibrate'")
        intr = Intrinsics(np.asarray(ds.camera.K, float), np.asarray(ds.camera.dist, float),
                          (ds.camera.width, ds.camera.height), source=f"{ds.path}/camera.json")
    elif intrinsics == "calibrate":
        dets = []
        for e in _progress(entries, progress, "intrinsics"):
            images[e.index] = e.load_rgb()
            dets.append(detect_board(images[e.index], board))
        h, w = next(iter(images.values())).shape[:2]
        intr = calibrate_intrinsics(dets, (w, h))
    else:
        raise bad_input(CalibInputError, "intrinsics", intrinsics, "use 'file', 'calibrate' or an Intrinsics")
    poses, used, rejected, H_g, H_bc, obj, obs = {}, [], [], [], [], [], []
    for e in _progress(entries, progress, "camera frames"):
        img = images.pop(e.index) if e.index in images else e.load_rgb()
        bp = board_pose(img, board, intr.K, intr.dist)
        poses[e.index] = bp
        if not bp.ok:
            rejected.append((e.index, bp.reason))
            continue
        assert bp.H is not None  # an accepted board pose has one
        used.append(e.index)
        H_g.append(e.H_g_rw)
        H_bc.append(bp.H)
        obj.append(bp.object_points)
        obs.append(bp.corners)
    _enough(used, rejected, "camera")
    res = hand_eye(np.array(H_g), np.array(H_bc), obj, obs, K=intr.K, dist=intr.dist, robot_sigma=robot_sigma,
                   bootstrap=bootstrap, seed=seed, **hand_eye_options)
    z = np.array([np.mean((H[:3, :3] @ o.T).T[:, 2] + H[2, 3]) for H, o in zip(H_bc, obj)])  # depths of the used frames
    res_m = np.asarray(res.residuals, float) * z / float(intr.K[0, 0])
    return CameraCalibration(res, intr, poses, used, rejected, np.array(H_g), res_m)


def _enough(used, rejected, what):
    if len(used) < 3:
        reasons = "; ".join(f"frame {i}: {r}" for i, r in rejected[:8])
        raise bad_input(CalibInputError, f"usable {what} frames", len(used),
                        f"a hand-eye calibration needs at least 3 ({len(rejected)} rejected: {reasons})")


def detect_oct_targets(dataset: Dataset | PathLike, board: CharucoBoard | None = None, progress: bool = False,
                       **target_options: Any) -> dict:
    """Entry index -> OctTarget for every OCT volume of ``dataset`` (volumes streamed one at a time)."""
    ds = _dataset(dataset)
    board = _board(ds, board)
    out = {}
    for e in _progress(ds.with_volume(), progress, "OCT volumes"):
        out[e.index] = oct_board_pose(e.load_volume(), board, **target_options)
    return out


def calibrate_oct(dataset: Dataset | PathLike, board: CharucoBoard | None = None, *, marker_id: int | None = None,
                  targets: dict | None = None, point_sigma: float = 5e-6,
                  rotation_sigma: float | tuple[float, float, float] = (2e-5, 2e-5, 1e-3),
                  robot_sigma: tuple[float, float] = (1e-4, 5e-5), bootstrap: int = 0, seed: SeedLike = None,
                  progress: bool = False, **hand_eye_options: Any) -> OctCalibration:
    """H_og (OCT -> flange) from the OCT volumes of ``dataset``.

    marker_id : use only volumes whose detection contains this marker (the paper: 17); volumes
        over other markers become ``held_out`` (for :func:`calib.accuracy.held_out_errors`).
        None: use every valid volume.
    targets : precomputed :func:`detect_oct_targets` output (else detected here).
    point_sigma : noise of the observed (dense-refined) corners, metres (~5 um).
    rotation_sigma : noise (rad) of each volume's board orientation about the board's x, y (tilt:
        dense plane ~0.001 deg) and z (in-plane: dense fit ~0.05 deg) axes; None fits the corners only.
    robot_sigma : prior of the recorded flange pose errors (m, rad), see hand_eye. (0.1 mm, 5e-5 rad)
        lets the robot's accurate rotations carry the rotation of X (best tried on sim data).
    """
    ds = _dataset(dataset)
    board = _board(ds, board)
    targets = targets if targets is not None else detect_oct_targets(ds, board, progress)
    entry = {e.index: e for e in ds.with_volume()}
    used, rejected, held, H_g, H_bo, obj, obs = [], [], [], [], [], [], []
    for i, t in sorted(targets.items()):
        if not t.ok:
            rejected.append((i, t.reason))
            continue
        if marker_id is not None and marker_id not in t.marker_ids:
            held.append(i)
            continue
        used.append(i)
        H_g.append(entry[i].H_g_rw)
        H_bo.append(t.H)
        obj.append(t.object_points)
        obs.append(t.observed_points)
    _enough(used, rejected, "OCT")
    res = hand_eye(np.array(H_g), np.array(H_bo), obj, obs, point_sigma=point_sigma,
                   rotation_sigma=rotation_sigma, robot_sigma=robot_sigma, bootstrap=bootstrap, seed=seed,
                   **hand_eye_options)
    return OctCalibration(res, targets, used, rejected, held, np.array(H_g))


def calibrate_arm(dataset: Dataset | PathLike, board: CharucoBoard | None = None, *, marker_id: int | None = None,
                  allow_unidentified: bool = False, progress: bool = False, bootstrap: int = 0,
                  seed: SeedLike = None) -> tuple[ArmCalibration, CameraCalibration, OctCalibration]:
    """The arm's kinematic errors with H_cg, H_og and the board in one solve (:mod:`calib.kinematics`).

    Starts from :func:`calibrate_camera` and :func:`calibrate_oct` on the same ``dataset`` (which
    must record the joints of every frame). Returns (ArmCalibration, CameraCalibration,
    OctCalibration). CalibInputError when the dataset's motion cannot identify a parameter that a
    wider motion would (the message names both), unless ``allow_unidentified``. ``bootstrap``,
    ``seed``: wild-bootstrap re-solves of the joint solve beside its covariance (0: none).
    """
    ds = _dataset(dataset)
    board = _board(ds, board)
    cam = calibrate_camera(ds, board, progress=progress)
    octc = calibrate_oct(ds, board, marker_id=marker_id, progress=progress)
    return arm_from_calibrations(ds, cam, octc, allow_unidentified=allow_unidentified, bootstrap=bootstrap,
                                 seed=seed), cam, octc


def arm_from_calibrations(ds: Dataset, cam: CameraCalibration, octc: OctCalibration, *,
                          allow_unidentified: bool = False, fit_weak: bool = False, bootstrap: int = 0,
                          seed: SeedLike = None) -> ArmCalibration:
    """The joint identification (:func:`calib.kinematics.identify_arm`) from a dataset's camera and
    OCT calibrations (their detections and hand-eye solves as the starting point)."""
    import robots

    from .kinematics import ArmViews, identify_arm

    entry = {e.index: e for e in ds.entries}
    missing = [i for i in [*cam.used, *octc.used] if entry[i].q is None]
    if missing:
        raise bad_input(CalibInputError, "dataset joints", f"frames {missing[:5]} have no recorded q",
                        "kinematic identification needs the recorded joint angles of every frame")
    views = ArmViews(np.array([entry[i].q for i in cam.used]), [cam.poses[i].object_points for i in cam.used],
                     [cam.poses[i].corners for i in cam.used], cam.intrinsics.K, cam.intrinsics.dist,
                     np.array([entry[i].q for i in octc.used]).reshape(-1, 6),
                     [octc.targets[i].object_points for i in octc.used],
                     [octc.targets[i].observed_points for i in octc.used])
    return identify_arm(robots.load_robot(ds.robot), views, cam.result.H, octc.result.H, cam.result.H_board_rw,
                        allow_unidentified=allow_unidentified, fit_weak=fit_weak, bootstrap=bootstrap, seed=seed)


def arm_calibration_dict(ds: Dataset, cam: CameraCalibration, octc: OctCalibration, arm: ArmCalibration) -> dict:
    """The calibration document of an identified arm: the joint solve's H_cg, H_og and board pose (with the
    hand-eye solves' uncertainty and residuals) and the ``kinematics`` section that
    ``robots.load_robot(name, calibration=...)`` applies."""
    from dataclasses import replace

    from .io import calibration_dict

    board = _board(ds, None)
    return calibration_dict(ds.id, board, H_cg=replace(cam.result, H=arm.H_cg, H_board_rw=arm.H_board_rw),
                            H_og=replace(octc.result, H=arm.H_og, H_board_rw=arm.H_board_rw),
                            extra={"kinematics": arm.to_dict()})
