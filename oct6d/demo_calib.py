"""Demo stage 1: simulated calibration datasets -> H_cg, H_og, accuracy and repeatability.

Composition only: sim/ writes the datasets (the same layout a real acquisition writes), calib/
detects the board, solves AX = XB and evaluates. Each run is a fresh acquisition of the same
physical world (true tool, true robot) with fresh noise.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .demo_protocol import release_volumes

if TYPE_CHECKING:
    from calib.accuracy import CrossModalError, HeldOutErrors, VolumeCountCurve
    from calib.calibrate import CameraCalibration, OctCalibration
    from calib.kinematics import ArmCalibration
    from robots.dataset import Dataset
    from robots.robot import Robot
    from robots.tool import Tool
    from robots.typing import ArrayLike

    from .demo_world import World

#: Markers the held-out OCT volumes look at (not used for the solve), around the board.
HELD_OUT_MARKERS = (11, 16, 8, 13, 19, 14, 4, 2, 32)


@dataclass(frozen=True)
class CalibDemoConfig:
    """Sizes of the calibration stage.

    runs : calibration runs (the paper: 3). n_camera : RGB views per run. n_camera_arm : RGB views of run 1
    when the arm is identified from it (8 designed views fix H_og's offset along the beam relative to the
    identified chain to only ~0.05-0.09 mm, 20 to ~0.005-0.015 mm: docs/calib.md). n_oct : OCT volumes over
    marker 17 per run (the paper's plateau is at ~25). n_held_out : OCT volumes over other markers
    (run 0 only). oct_shape : (n_y, n_x, n_z) voxels of the calibration volumes (FOV unchanged).
    curve_counts : numbers of volumes for the error-vs-count curve. keep_volumes : keep each run's
    OCT volumes; False deletes them once the run's boards are detected (512^3 volumes of both
    arms' calibrations fill ~30 GB otherwise).
    """

    runs: int = 3
    n_camera: int = 8
    n_camera_arm: int = 20
    n_oct: int = 30
    n_held_out: int = 7
    oct_shape: tuple = (128, 128, 96)
    curve_counts: tuple = (3, 5, 8, 12, 16, 20, 25, 30)
    curve_repeats: int = 4
    marker_id: int = 17
    board_yaw: float = 0.3
    keep_volumes: bool = True

    @classmethod
    def full(cls) -> CalibDemoConfig:
        return cls(n_camera=20, n_oct=35, n_held_out=9, oct_shape=(512, 512, 512),
                   curve_counts=(3, 5, 8, 12, 16, 20, 25, 30, 35), curve_repeats=8, keep_volumes=False)

    def describe(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _spec(cfg: CalibDemoConfig):
    from robots import OctSpec

    ny, nx, nz = cfg.oct_shape
    return replace(OctSpec(), n_y=ny, n_x=nx, n_z=nz)


def board_pose(cfg: CalibDemoConfig) -> np.ndarray:
    """The calibration board's TRUE pose in RW (4x4, m): on the table at the cell's object site, turned by
    ``cfg.board_yaw``."""
    import robots
    from sim.phantoms import board_on_table

    return board_on_table(robots.CharucoBoard(), np.asarray(robots.default_cell().object_site, float), cfg.board_yaw)


def simulate_run(world: World, cfg: CalibDemoConfig, out: Path, seed: int, held_out: int,
                 n_camera: int | None = None) -> Path:
    """One calibration acquisition: ``n_camera`` (default ``cfg.n_camera``) camera views of the board, OCT
    volumes over marker 17 and ``held_out`` volumes over other markers."""
    import robots
    from sim.datasets import oct_calibration_poses, write_calibration_dataset

    board = robots.CharucoBoard()
    site = np.asarray(robots.default_cell().object_site, float)
    H_cw_rw = board_pose(cfg)
    nominal = robots.Tool()
    robot = world.noise.nominal
    rng = np.random.default_rng(seed)
    cam_q = designed_camera_views(robot, nominal, H_cw_rw, n_camera or cfg.n_camera, seed)
    oct_q = oct_calibration_poses(board, H_cw_rw, cfg.marker_id, cfg.n_oct, nominal, rng, robot)
    for k in range(held_out):
        m = HELD_OUT_MARKERS[k % len(HELD_OUT_MARKERS)]
        oct_q += oct_calibration_poses(board, H_cw_rw, m, 1, nominal, rng, robot)
    return write_calibration_dataset(out, np.array(cam_q), np.array(oct_q), spec=_spec(cfg), board=board,
                                     site=site, board_yaw=cfg.board_yaw, tool=world.tool, noise=world.noise,
                                     seed=seed, overwrite=True)


#: The demo's camera views: as close and as little tilted as the conventional views, the whole board
#: 40 px inside the image (rendered ChArUco corners near the image edge or at steep angles are lost).
DEMO_VIEW_DISTANCE = (0.11, 0.16)
DEMO_VIEW_TILT = float(np.deg2rad(35.0))
DEMO_VIEW_MARGIN_PX = 40.0


def designed_camera_views(robot: Robot, tool: Tool, H_cw_rw: ArrayLike, n: int, seed: int) -> np.ndarray:
    """(n, 6) camera views designed for the arm's identification (calib.pose_design), nominal tool."""
    from calib.pose_design import Camera, ViewLimits, design_poses
    from sim.camera import d405

    cam = d405()
    design = design_poses(robot, tool.H_cg, H_cw_rw, Camera(cam.K, cam.dist, (cam.width, cam.height)), n,
                          limits=ViewLimits(DEMO_VIEW_DISTANCE, DEMO_VIEW_TILT, DEMO_VIEW_MARGIN_PX),
                          candidates=150, seed=seed)
    return design.q


def kinematics_table(world: World, ds: Dataset, cam: CameraCalibration, octc: OctCalibration, arm: ArmCalibration,
                     cfg: CalibDemoConfig, n_held_out: int = 12) -> KinematicsComparison:
    """Compare the OCT position relative to the board at held-out poses (not in the fit): nominal arm with the
    hand-eye H_og vs the arm identified from run 0 (``arm``, calib.kinematics), m RMS."""
    import robots
    from robots import invert
    from sim.datasets import oct_calibration_poses

    ident = robots.load_robot(ds.robot, calibration=arm.correction)
    board = robots.CharucoBoard()
    B = board_pose(cfg)
    rng = np.random.default_rng(77)
    Q = [q for k in range(n_held_out) for q in oct_calibration_poses(
        board, B, HELD_OUT_MARKERS[k % len(HELD_OUT_MARKERS)], 1, robots.Tool(), rng, world.noise.nominal)]
    err_before, err_after = [], []
    for q in Q:
        st = world.noise.move(q, rng)
        truth = (invert(B) @ st.H_g_rw_true @ world.tool.H_og)[:3, 3]
        before = invert(cam.result.H_board_rw) @ world.noise.nominal.fk(st.q_recorded, "flange") @ octc.result.H
        after = invert(arm.H_board_rw) @ ident.fk(st.q_recorded, "flange") @ arm.H_og
        err_before.append(np.linalg.norm(before[:3, 3] - truth))
        err_after.append(np.linalg.norm(after[:3, 3] - truth))
    o = arm.observability
    return KinematicsComparison(float(np.sqrt(np.mean(np.square(err_before)))),
                                float(np.sqrt(np.mean(np.square(err_after)))), len(Q), int(o.identified.sum()),
                                int(o.structural.sum()), float(o.condition))


@dataclass(frozen=True)
class CalibrationFiles:
    """The calibration stage's files: the calibration JSON of run 0, the accuracy figures, every run's dataset."""

    calibration_json: str
    figures: list[str]
    datasets: list[str]


@dataclass(frozen=True)
class TransformError:
    """An estimated transform against the truth: translation (m) and rotation (degrees)."""

    translation_m: float
    rotation_deg: float

    @classmethod
    def of(cls, H_est: ArrayLike, H_true: ArrayLike) -> TransformError:
        from robots.transforms import pose_error

        t, a = pose_error(np.asarray(H_true, float), np.asarray(H_est, float))
        return cls(float(t), float(np.rad2deg(a)))


@dataclass(frozen=True)
class HandEyeErrors:
    """The errors of H_cg, H_og and of the camera -> OCT transform H_cg^-1 H_og against the truth. The last one
    is what board data determine whatever the arm model (a constant flange offset shifts H_cg and H_og alike)."""

    H_cg: TransformError
    H_og: TransformError
    camera_to_oct: TransformError

    @classmethod
    def of(cls, H_cg: ArrayLike, H_og: ArrayLike, tool_true: Tool) -> HandEyeErrors:
        from robots.transforms import invert

        return cls(TransformError.of(H_cg, tool_true.H_cg), TransformError.of(H_og, tool_true.H_og),
                   TransformError.of(invert(np.asarray(H_cg, float)) @ np.asarray(H_og, float),
                                     invert(tool_true.H_cg) @ tool_true.H_og))


@dataclass(frozen=True)
class Repeatability:
    """One transform over the runs (calib.accuracy.repeatability): n runs, mean and sd of x, y, z (m) and of
    roll, pitch, yaw (rad), and the rotation's sd about its mean (rad)."""

    n: int
    mean_xyz_m: np.ndarray
    sd_xyz_m: np.ndarray
    mean_rpy_rad: np.ndarray
    sd_rpy_rad: np.ndarray
    rot_sd_rad: float


@dataclass(frozen=True)
class HandEyeRepeatability:
    """Repeatability of H_cg and H_og over the runs."""

    H_cg: Repeatability
    H_og: Repeatability


@dataclass(frozen=True)
class CrossModal:
    """The cross-modal error (paper eq. 1): mean and sd (m) over ``pairs`` camera/OCT pose pairs."""

    mean_m: float
    sd_m: float
    pairs: int


@dataclass(frozen=True)
class ErrorCurve:
    """Cross-modal error (mean and sd over random subsets, m) against the number of OCT volumes in the solve."""

    counts: list[int]
    mean_m: np.ndarray
    sd_m: np.ndarray


@dataclass(frozen=True)
class HeldOut:
    """Held-out markers: their ids, distances from the calibration marker (m), mean and sd of the error (m),
    and the largest mean error with its sd (m). Every field None when no volume was held out."""

    marker: list[int] | None = None
    distance_m: np.ndarray | None = None
    mean_m: np.ndarray | None = None
    sd_m: np.ndarray | None = None
    max_mean_m: float | None = None
    sd_at_max_m: float | None = None


@dataclass(frozen=True)
class FrameCounts:
    """Frames of run 0: camera views used and rejected ([(entry index, reason)]), OCT volumes used, rejected
    and held out."""

    camera_used: int
    camera_rejected: list
    oct_used: int
    oct_rejected: list
    oct_held_out: int


@dataclass(frozen=True)
class KinematicsComparison:
    """The arm identified from run 0: OCT position in the board frame at ``n_held_out`` held-out poses, nominal
    arm with the hand-eye H_og vs the identified arm (m RMS); identified of identifiable placement parameters
    and the condition number of the identification."""

    held_out_before_m: float
    held_out_after_m: float
    n_held_out: int
    identified: int
    identifiable: int
    condition_number: float


@dataclass(frozen=True)
class IdentifiedArm:
    """The arm identified from run 0 (calib.kinematics, one joint camera + OCT solve): H_cg, H_og and the board
    pose in RW (4x4, m) of that solve, their errors against the truth, and the calibration file with its
    ``kinematics`` section. Board data fix the arm only up to a constant base and flange transform (docs/calib.md):
    H_cg and H_og are in the flange gauge of the solve, camera_to_oct is not."""

    H_cg: np.ndarray
    H_og: np.ndarray
    H_board_rw: np.ndarray
    error: HandEyeErrors
    calibration_json: str


@dataclass(frozen=True)
class CalibrationStageResult:
    """The calibration stage: run 0's H_cg and H_og (4x4, m) beside the simulated truth, their errors (run 0 and
    every run), the repeatability over the runs, run 0's accuracy (cross-modal error, error-vs-count curve and
    its plateau, held-out markers; m), the OpenCV methods' residuals against the refinement's (m), the frames
    used and rejected, the files, the board pose in RW (camera hand-eye estimate and truth) and the arm's
    identification from run 0."""

    H_cg: np.ndarray
    H_og: np.ndarray
    H_cg_true: np.ndarray
    H_og_true: np.ndarray
    error: HandEyeErrors
    error_per_run: list[HandEyeErrors]
    repeatability: HandEyeRepeatability
    cross_modal: CrossModal
    curve: ErrorCurve | None
    plateau_volumes: int | None
    held_out: HeldOut
    best_opencv_method: str | None
    best_opencv_residual_m: float | None
    refined_residual_m: float | None
    frames: FrameCounts
    files: CalibrationFiles
    H_board_rw: np.ndarray
    H_board_rw_true: np.ndarray
    identified_arm: IdentifiedArm | None = None
    kinematics: KinematicsComparison | None = None

    def to_dict(self) -> dict:
        """The stage's section of the demo's summary.json."""
        return asdict(self)


def calibration_stage(world: World, cfg: CalibDemoConfig, out: Path, log: Callable[[str], None] = print,
                      accuracy: bool = True, identify: bool = True) -> CalibrationStageResult:
    """Calibrate ``cfg.runs`` times; report errors vs truth, repeatability, the cross-modal error and,
    with ``accuracy``, error vs number of volumes and held-out markers (run 0); with ``identify``, identify the
    arm from run 0 (``cfg.n_camera_arm`` camera views) and compare it with the nominal arm."""
    import robots
    from calib.calibrate import arm_calibration_dict, arm_from_calibrations
    from calib.io import calibration_dict, write_calibration

    out.mkdir(parents=True, exist_ok=True)
    board = robots.CharucoBoard()
    runs = [_calibration_run(world, cfg, out, r, accuracy, board, log, identify) for r in range(cfg.runs)]
    ds, cam, octc = runs[0]
    doc = calibration_dict(ds.id, board, H_cg=cam.result, H_og=octc.result)
    cal_json = write_calibration(out / "calibration.json", doc, merge=False)
    acc = _run_accuracy(cfg, board, ds, cam, octc, out, accuracy)
    result = _calibration_summary(world, cfg, runs, acc, cal_json)
    if not identify:
        return result
    arm = arm_from_calibrations(ds, cam, octc, allow_unidentified=True, fit_weak=True)
    arm_json = write_calibration(out / "calibration_arm.json", arm_calibration_dict(ds, cam, octc, arm), merge=False)
    k = kinematics_table(world, ds, cam, octc, arm, cfg)
    log(f"    arm identified from run 1: OCT at {k.n_held_out} held-out poses, board frame, "
        f"{1e3 * k.held_out_before_m:.3f} mm RMS (nominal arm) -> {1e3 * k.held_out_after_m:.3f} mm (identified)")
    ident = IdentifiedArm(arm.H_cg, arm.H_og, arm.H_board_rw, HandEyeErrors.of(arm.H_cg, arm.H_og, world.tool),
                          str(arm_json))
    return replace(result, identified_arm=ident, kinematics=k)


def _calibration_run(world, cfg: CalibDemoConfig, out: Path, r: int, accuracy: bool, board, log,
                     identify: bool = False) -> tuple:
    """Run ``r``: simulate its dataset, then H_cg and H_og; returns (dataset, camera, OCT calibration)."""
    from calib.calibrate import calibrate_camera, calibrate_oct
    from robots.dataset import read_dataset

    held_out = cfg.n_held_out if (r == 0 and accuracy) else 0
    n_camera = cfg.n_camera_arm if (r == 0 and identify) else cfg.n_camera
    log(f"  calibration run {r + 1}/{cfg.runs}: simulating {n_camera} RGB views and "
        f"{cfg.n_oct + held_out} OCT volumes")
    path = simulate_run(world, cfg, out / f"run{r}" / "dataset", seed=1000 + r, held_out=held_out,
                        n_camera=n_camera)
    ds = read_dataset(path)
    cam = calibrate_camera(ds, board)
    octc = calibrate_oct(ds, board, marker_id=cfg.marker_id)
    release_volumes(path, cfg.keep_volumes)
    log(f"    H_cg from {len(cam.used)} views ({len(cam.rejected)} rejected), "
        f"H_og from {len(octc.used)} volumes ({len(octc.rejected)} rejected)")
    return ds, cam, octc


@dataclass
class _RunAccuracy:
    """Accuracy of run 0: cross-modal error, error-vs-count curve and its plateau, held-out markers, figures."""

    cross_modal: CrossModalError
    curve: VolumeCountCurve | None = None
    plateau: int | None = None
    held: HeldOutErrors | None = None
    figures: list = field(default_factory=list)


def _run_accuracy(cfg: CalibDemoConfig, board, ds, cam, octc, out: Path, accuracy: bool) -> _RunAccuracy:
    """Cross-modal error (eq. 1) of run 0; with ``accuracy`` also error vs number of volumes and held-out markers."""
    from calib.accuracy import (
        SensorViews,
        cross_modal_error,
        error_vs_volume_count,
        held_out_errors,
        plateau_count,
        plot_accuracy,
    )

    H_cg, H_og = cam.result.H, octc.result.H
    cv = SensorViews(cam.H_g_rw, np.array([cam.poses[i].H for i in cam.used]),
                     [[int(m) for m in board.marker_ids]] * len(cam.used))
    H_by = {i: H for i, H in zip(octc.used, octc.H_g_rw)}
    entries = {e.index: e for e in ds.with_volume()}

    def oct_views(idx, H_g):
        t = [octc.targets[i] for i in idx]
        return SensorViews(np.asarray(H_g), np.array([x.H for x in t]), [list(x.marker_ids) for x in t],
                           [x.object_points for x in t], [x.observed_points for x in t])

    used = oct_views(octc.used, [H_by[i] for i in octc.used])
    acc = _RunAccuracy(cross_modal_error(cv, used, H_cg, H_og, board, markers=[cfg.marker_id]))
    if accuracy:
        counts = [c for c in cfg.curve_counts if c <= len(used)]
        acc.curve = error_vs_volume_count(cv, used, H_cg, board, counts=counts, repeats=cfg.curve_repeats, seed=0)
        acc.plateau = plateau_count(acc.curve)
        if octc.held_out:
            hv = oct_views(octc.held_out, [entries[i].H_g_rw for i in octc.held_out])
            acc.held = held_out_errors(cv, hv, H_cg, H_og, board, calibration_marker=cfg.marker_id)
        acc.figures.append(out / "accuracy.png")
        plot_accuracy(acc.curve, acc.held, acc.figures[0])
    return acc


def _repeatability(runs: list) -> HandEyeRepeatability:
    """Repeatability of H_cg and H_og over the runs."""
    from calib.accuracy import repeatability

    def one(Hs) -> Repeatability:
        rp = repeatability(np.array(Hs))
        return Repeatability(int(rp.n), rp.mean_xyz, rp.sd_xyz, rp.mean_rpy, rp.sd_rpy, float(rp.rot_sd))

    return HandEyeRepeatability(one([c.result.H for _, c, _ in runs]), one([o.result.H for _, _, o in runs]))


def _held_out(held: HeldOutErrors | None) -> HeldOut:
    if held is None:
        return HeldOut()
    k = int(np.argmax(held.mean))
    return HeldOut([int(m) for m in held.marker], held.distance, held.mean, held.sd, float(held.mean[k]),
                   float(held.sd[k]))


def _calibration_summary(world, cfg: CalibDemoConfig, runs: list, acc: _RunAccuracy, cal_json) -> CalibrationStageResult:
    """The stage's result (run 0's estimates, errors vs truth, repeatability, accuracy, files)."""
    _, cam, octc = runs[0]
    H_cg, H_og = cam.result.H, octc.result.H
    res = octc.result
    best = min((m for m in res.method_errors if m != "refined"), key=lambda m: res.method_errors[m], default=None)
    curve, cm = acc.curve, acc.cross_modal
    return CalibrationStageResult(
        H_cg, H_og, world.tool.H_cg, world.tool.H_og, error=HandEyeErrors.of(H_cg, H_og, world.tool),
        error_per_run=[HandEyeErrors.of(c.result.H, o.result.H, world.tool) for _, c, o in runs],
        repeatability=_repeatability(runs),
        cross_modal=CrossModal(float(cm.mean), float(cm.sd), int(len(cm.errors))),
        curve=None if curve is None else ErrorCurve([int(c) for c in curve.counts], curve.mean, curve.sd),
        plateau_volumes=acc.plateau, held_out=_held_out(acc.held),
        best_opencv_method=best, best_opencv_residual_m=res.method_errors.get(best) if best else None,
        refined_residual_m=res.method_errors.get("refined"),
        frames=FrameCounts(len(cam.used), cam.rejected, len(octc.used), octc.rejected, len(octc.held_out)),
        files=CalibrationFiles(str(cal_json), [str(f) for f in acc.figures], [str(d.path) for d, _, _ in runs]),
        H_board_rw=cam.result.H_board_rw, H_board_rw_true=board_pose(cfg))
