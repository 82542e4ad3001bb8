"""Reported 1-sigma (covariance, bootstrap) against the spread of the true errors over seeds.

One simulated set-up (:class:`sim.arm_views.ArmWorld`: one physical arm with its kinematic error,
one tool, one board); every seed draws new views and new noise, solves with the calibration's
code path and records, per quantity, the error against the simulator's truth and both sigmas.
Used by tests/calib/test_uncertainty.py (small) and benchmarks/calib.py (full size).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from calib.handeye import hand_eye
from calib.kinematics import ArmViews, identify_arm, parameter_name
from robots import invert, make_pose
from sim.arm_views import ArmWorld, observe_camera, observe_oct, oct_joints, wide_camera_joints
from sim.robot_noise import RobotNoise

AXES = ("translation x", "translation y", "translation z", "rotation x", "rotation y", "rotation z")
CORNERS = slice(None, None, 3)


@dataclass
class SigmaRuns:
    """Per seed (rows) and quantity (columns): error vs truth, covariance sigma, bootstrap sigma."""

    names: list
    errors: np.ndarray
    cov: np.ndarray
    boot: np.ndarray

    @property
    def spread(self) -> np.ndarray:
        """Standard deviation of the errors over the seeds (NaN with one seed)."""
        return self.errors.std(axis=0, ddof=1) if len(self.errors) > 1 else np.full(self.errors.shape[1], np.nan)

    @property
    def rms(self) -> np.ndarray:
        """RMS of the errors over the seeds (the spread and any bias together)."""
        return np.sqrt(np.mean(self.errors ** 2, axis=0))

    @property
    def cov_sigma(self) -> np.ndarray:
        """RMS over the seeds of the covariance sigma (the size it reports on average)."""
        return np.sqrt(np.mean(self.cov ** 2, axis=0))

    @property
    def booted(self) -> np.ndarray:
        """Rows (seeds) with a bootstrap."""
        return np.all(np.isfinite(self.boot), axis=1)

    @property
    def boot_sigma(self) -> np.ndarray:
        """RMS over the seeds with a bootstrap of its sigma (NaN without any)."""
        b = self.boot[self.booted]
        return np.sqrt(np.mean(b ** 2, axis=0)) if len(b) else np.full(self.boot.shape[1], np.nan)

    def ratios(self) -> np.ndarray:
        """(Q, 3): cov / spread, bootstrap / spread, cov / bootstrap (on the seeds with a bootstrap)."""
        cov_b = np.sqrt(np.mean(self.cov[self.booted] ** 2, axis=0)) if self.booted.any() else np.nan
        return np.c_[self.cov_sigma / self.spread, self.boot_sigma / self.spread, cov_b / self.boot_sigma]

    def table(self, unit: np.ndarray, unit_name: list) -> list[str]:
        """Rows: quantity, cov sigma, bootstrap sigma, spread, RMS error (in ``unit`` per quantity), ratios."""
        rows = [f"{'quantity':38s} {'cov sigma':>10s} {'boot sigma':>10s} {'spread':>10s} {'RMS err':>10s} "
                f"{'unit':>5s} {'cov/spr':>7s} {'boot/spr':>8s} {'cov/boot':>8s}"]
        for k, name in enumerate(self.names):
            vals = unit[k] * np.array([self.cov_sigma[k], self.boot_sigma[k], self.spread[k], self.rms[k]])
            rows.append(f"{name:38s} " + " ".join(f"{v:10.4f}" for v in vals) + f" {unit_name[k]:>5s} "
                        + " ".join(f"{v:7.2f} " for v in self.ratios()[k]))
        return rows


def local_error(H: np.ndarray, H_true: np.ndarray) -> np.ndarray:
    """(6,) translation error (m) and rotation error about H's own axes (rad): H = H_true Exp(e)."""
    return np.r_[H[:3, 3] - H_true[:3, 3], Rotation.from_matrix(H_true[:3, :3].T @ H[:3, :3]).as_rotvec()]


#: Simulated arms: 'calibrated' (its kinematics known: the recorded poses are off by the
#: repeatability only, independently per move), 'rigid' (the uncalibrated arm's kinematic error too,
#: the same at every seed: a bias of the hand-eye solves, no spread), 'full' (compliance and backlash too).
ARMS = {"calibrated": {"placement_sigma_xyz": 0.0, "placement_sigma_rot": 0.0, "joint_offset_sigma": 0.0},
        "rigid": {}, "full": None}


def world(noise: str = "rigid") -> ArmWorld:
    """The simulated set-up with the arm ``noise`` (a key of :data:`ARMS`)."""
    kw = ARMS[noise]
    return ArmWorld.make(2024, RobotNoise(seed=2024) if kw is None else RobotNoise.rigid(seed=2024, **kw))


def _pnp(obj, uv, K, dist):
    _, rv, tv = cv2.solvePnP(obj, uv, K, dist)
    return make_pose(cv2.Rodrigues(rv)[0], tv.ravel())


#: 1-sigma (rad) of the OCT's measured board orientation about the board's x, y, z: the dense plane
#: fit's tilt and the in-plane rotation of the dense corner fit (calib.oct_target), as calibrate_oct weights it.
OCT_ORIENTATION_SIGMA = np.array([2e-5, 2e-5, 1e-3])


def _oct_board_pose(obj, o, H_true, rng):
    """The OCT's board pose as the target pipeline measures it: the orientation from the dense fit
    (the truth with OCT_ORIENTATION_SIGMA noise), the position from the corners."""
    R = Rotation.from_matrix(H_true[:3, :3]) * Rotation.from_rotvec(rng.normal(0, OCT_ORIENTATION_SIGMA))
    return make_pose(R, o.mean(0) - R.apply(obj.mean(0)))


def hand_eye_runs(w: ArmWorld, sensor: str, seeds: int, views: int, bootstrap: int, boot_seeds: int | None = None,
                  **options) -> SigmaRuns:
    """H_cg (``sensor='camera'``) or H_og ('oct') as calib.calibrate_camera / calibrate_oct solve it
    (their robot-pose priors) over ``seeds`` datasets of ``views`` views, ``bootstrap`` re-solves on
    the first ``boot_seeds`` (default all); ``options`` override."""
    rob = w.noise.nominal
    err, cov, boot = [], [], []
    for s in range(seeds):
        rng = np.random.default_rng(1000 + s)
        if sensor == "camera":
            q, obj, uv, _ = observe_camera(w, wide_camera_joints(w, views, rng), rng, corners=CORNERS)
            H_bs = np.array([_pnp(o, u, w.camera.K, w.camera.dist) for o, u in zip(obj, uv)])
            kw = {"K": w.camera.K, "dist": w.camera.dist, "robot_sigma": (3e-4, 5e-4), **options}
            truth = w.tool.H_cg
        else:
            q, obj, uv, H_true = observe_oct(w, oct_joints(w, 17, views, rng), 17, rng)
            seen = invert(H_true @ w.tool.H_og) @ w.H_board_rw  # board -> OCT, truly
            H_bs = np.array([_oct_board_pose(o, p, H, rng) for o, p, H in zip(obj, uv, seen)])
            kw = {"point_sigma": 5e-6, "rotation_sigma": OCT_ORIENTATION_SIGMA, "robot_sigma": (1e-4, 5e-5), **options}
            truth = w.tool.H_og
        b = bootstrap if boot_seeds is None or s < boot_seeds else 0
        res = hand_eye(rob.fk(q, "flange"), H_bs, obj, uv, bootstrap=b, seed=s, **kw)
        err.append(local_error(res.H, truth))
        cov.append(res.sigma_covariance)
        boot.append(res.sigma_bootstrap)
    name = "H_cg" if sensor == "camera" else "H_og"
    return SigmaRuns([f"{name} {a}" for a in AXES], np.array(err), np.array(cov), np.array(boot))


def arm_runs(w: ArmWorld, seeds: int, camera_views: int, oct_views: int, bootstrap: int,
             boot_seeds: int | None = None, **options) -> SigmaRuns:
    """The joint identification (every structurally identifiable parameter, H_cg, H_og), started
    at the true tool and board, over ``seeds`` datasets (``bootstrap`` re-solves on the first
    ``boot_seeds``, default all). The parameters' column holds their
    estimate (the spread, a standard deviation over seeds, needs no truth; their truth in the
    model's gauge is not a simulator quantity); H_cg's and H_og's the error against the simulator."""
    err, cov, boot, free = [], [], [], None
    for s in range(seeds):
        rng = np.random.default_rng(2000 + s)
        qc, oc, uc, _ = observe_camera(w, wide_camera_joints(w, camera_views, rng), rng, corners=CORNERS)
        qo, oo, po, _ = observe_oct(w, oct_joints(w, 17, oct_views, rng), 17, rng)
        v = ArmViews(qc, oc, uc, w.camera.K, w.camera.dist, qo, oo, po)
        cal = identify_arm(w.noise.nominal, v, w.tool.H_cg, w.tool.H_og, w.H_board_rw, allow_unidentified=True,
                           fit_weak=True, bootstrap=bootstrap if boot_seeds is None or s < boot_seeds else 0,
                           seed=s, **options)
        free = cal.correction.identified
        err.append(np.r_[cal.correction.delta[free], local_error(cal.H_cg, w.tool.H_cg),
                         local_error(cal.H_og, w.tool.H_og)])
        cov.append(np.r_[cal.correction.sigma[free], cal.sigma_H_cg, cal.sigma_H_og])
        b = cal.bootstrap
        boot.append(np.r_[b.sigma_delta[free], b.sigma_H_cg, b.sigma_H_og] if b else np.full(len(err[-1]), np.nan))
    assert free is not None
    names = [parameter_name(j, c) for j, c in zip(*np.nonzero(free))]
    names += [f"{h} {a} (joint solve)" for h in ("H_cg", "H_og") for a in AXES]
    return SigmaRuns(names, np.array(err), np.array(cov), np.array(boot))


def units(names: list) -> tuple[np.ndarray, list]:
    """Display units: mm for translations, mdeg for rotations."""
    rot = np.array(["rotation" in n for n in names])
    return np.where(rot, 1e3 * np.rad2deg(1.0), 1e3), ["mdeg" if r else "mm" for r in rot]
