"""Hand-eye calibration AX = XB with a robust joint refinement.

Eye-in-hand model (sensor S on the flange G, board CW fixed in the robot world RW)::

    H_board_rw = H_gi @ X @ H_board_sensor_i        for every pose i

with ``X = H_sg`` (sensor -> flange). :func:`hand_eye` checks the motion is rich
enough, takes OpenCV's five closed-form solutions (Tsai, Park, Horaud, Andreff,
Daniilidis) as initial guesses, scores them on the data, and refines the best
with one robust nonlinear least-squares problem over all observations that
estimates X and the board pose in RW together: 3-D point residuals (OCT) or image
reprojection residuals (camera); with poses only, the maximum-likelihood solve of
:mod:`calib.pose_ml`. The noise levels (points or pixels, orientations, robot poses) are
estimated from the residuals (variance components, :mod:`calib.noise`); the given sigmas only
start it. Uncertainty: Gauss-Newton covariance and, optionally, a bootstrap (wild, by pose, with
observations; over resampled poses with poses only).

Stages: :func:`_problem_from_inputs` (validated, typed) -> :func:`_initial_guesses`
(OpenCV) -> :func:`_refine` -> :func:`_uncertainty`.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from robots.transforms import check_poses, invert, make_pose
from robots.typing import ArrayLike, SeedLike

from .errors import CalibError, CalibInputError, bad_input
from .noise import dense, variance_factors
from .pose_ml import PoseNoise, perturb, pose_errors, solve_pose_only
from .threads import single_blas_thread

OPENCV_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}

@dataclass
class MotionReport:
    """Diversity of the robot motion (radians).

    max_rotation : largest relative rotation between two poses.
    second_axis : largest rotation component perpendicular to the dominant rotation axis.
    dominant_axis : unit vector (flange frame) of the dominant relative-rotation axis.
    max_translation : largest relative flange translation (m).
    """

    max_rotation: float
    second_axis: float
    dominant_axis: np.ndarray
    max_translation: float


@dataclass
class HandEyeResult:
    """Result of :func:`hand_eye`.

    H : sensor -> flange (4x4, metres): H_og or H_cg (eye-to-hand: sensor -> RW).
    H_board_rw : board CW -> robot world RW (eye-to-hand: board -> flange).
    residuals : per-pose RMS residual (metres for 3-D points, pixels for images).
    residual_unit : "m" or "px".
    covariance : 6x6 covariance of H in (x, y, z, roll, pitch, yaw) [m, rad] (Gauss-Newton).
    sigma_xyz, sigma_rpy : 1-sigma of H's translation (m) and roll/pitch/yaw (rad);
        from the bootstrap when ``bootstrap > 0``, else from ``covariance``.
    initial : OpenCV method name -> its H (only methods that returned a finite pose).
    method_errors : method name -> RMS residual (m or px) of that solution on the same data
        (with the board pose averaged for it); "refined" holds the final one.
    method_failures : method name -> reason the method gave no usable solution.
    best_initial : the OpenCV method the refinement started from.
    motion : the motion diversity report.
    bootstrap : (B, 4, 4) bootstrap solutions of H (empty when not requested).
    sigma_rot : 1-sigma of H's rotation angle (rad), free of the roll/yaw coupling that inflates
        sigma_rpy near pitch = +-90 deg (H_og's pitch is ~91.5 deg).
    pose_noise : poses-only solve: the noise estimated from the data (else None).
    sigma_covariance, sigma_bootstrap : (6,) 1-sigma of H's translation x, y, z (m) and of its rotation
        about the sensor's own x, y, z axes (rad, H = H_est @ Exp(error)), from the covariance and
        from the bootstrap (NaN without one): the same quantities, comparable axis by axis.
    noise_scale : observation group -> factor the given sigma was multiplied by (variance components
        estimated from the residuals: 1 = the given sigma was right).
    """

    H: np.ndarray
    H_board_rw: np.ndarray
    residuals: np.ndarray
    residual_unit: str
    covariance: np.ndarray
    sigma_xyz: np.ndarray
    sigma_rpy: np.ndarray
    initial: dict = field(default_factory=dict)
    method_errors: dict = field(default_factory=dict)
    method_failures: dict = field(default_factory=dict)
    best_initial: str = ""
    motion: MotionReport | None = None
    bootstrap: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    sigma_rot: float = float("nan")
    pose_noise: PoseNoise | None = None
    sigma_covariance: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))
    sigma_bootstrap: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))
    noise_scale: dict = field(default_factory=dict)


def motion_report(H_gi: np.ndarray) -> MotionReport:
    """Relative-rotation diversity of flange poses (N, 4, 4)."""
    R = Rotation.from_matrix(H_gi[:, :3, :3])
    n = len(R)
    i, j = np.triu_indices(n, 1)
    rel = (R[i].inv() * R[j]) if n > 1 else Rotation.identity(0)
    rv = rel.as_rotvec() if n > 1 else np.zeros((0, 3))
    ang = np.linalg.norm(rv, axis=1) if n > 1 else np.zeros(0)
    if n < 2 or ang.max() == 0:
        return MotionReport(0.0, 0.0, np.array([0.0, 0.0, 1.0]), 0.0)
    # the dominant axis is the top eigenvector of the (sign-free) scatter of rotation vectors
    w, v = np.linalg.eigh(rv.T @ rv)
    axis = v[:, -1]
    perp = rv - np.outer(rv @ axis, axis)
    trans = np.linalg.norm(H_gi[j, :3, 3] - H_gi[i, :3, 3], axis=1)
    return MotionReport(float(ang.max()), float(np.linalg.norm(perp, axis=1).max()), axis, float(trans.max()))


def check_motion(H_gi: np.ndarray, min_rotation: float, min_second_axis: float) -> MotionReport:
    """Raise :class:`CalibInputError` naming the missing motion when AX = XB is degenerate."""
    n = len(H_gi)
    if n < 3:
        raise bad_input(CalibInputError, "number of poses", n,
                        "hand-eye calibration needs at least 3 robot poses with valid board detections")
    m = motion_report(H_gi)
    if m.max_rotation < np.deg2rad(0.5):
        raise bad_input(CalibInputError, "robot motion", "pure translation",
                        f"the flange orientations differ by at most {np.rad2deg(m.max_rotation):.2f} deg: the "
                        "rotation of X is unobservable; add poses rotated by at least "
                        f"{np.rad2deg(min_rotation):.0f} deg")
    if m.max_rotation < min_rotation:
        raise bad_input(CalibInputError, "robot motion", f"max relative rotation {np.rad2deg(m.max_rotation):.1f} deg",
                        f"rotations below {np.rad2deg(min_rotation):.0f} deg cannot determine X reliably "
                        "(OpenCV's TSAI then silently returns identity); add poses rotated further apart")
    if m.second_axis < min_second_axis:
        ax = np.round(m.dominant_axis, 3).tolist()
        raise bad_input(CalibInputError, "robot motion",
                        f"all rotations about one axis {ax} (flange frame; off-axis at most "
                        f"{np.rad2deg(m.second_axis):.1f} deg)",
                        "the translation of X along that axis is unobservable; add poses rotated by at least "
                        f"{np.rad2deg(min_second_axis):.0f} deg about a second, non-parallel axis (e.g. tilts)")
    return m


def _opencv_solutions(H_gi, H_bs) -> tuple[dict, dict]:
    sols, fails = {}, {}
    Rg = [h[:3, :3] for h in H_gi]
    tg = [h[:3, 3].reshape(3, 1) for h in H_gi]
    Rb = [h[:3, :3] for h in H_bs]
    tb = [h[:3, 3].reshape(3, 1) for h in H_bs]
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # TSAI logs on weak motion subsets
    try:
        results = {}
        for name, flag in OPENCV_METHODS.items():
            try:
                results[name] = cv2.calibrateHandEye(Rg, tg, Rb, tb, method=flag)
            except cv2.error as e:
                fails[name] = f"OpenCV error: {str(e).strip().splitlines()[-1]}"
    finally:
        cv2.utils.logging.setLogLevel(level)
    for name, (R, t) in results.items():
        R = np.asarray(R, float)
        t = np.asarray(t, float).ravel()
        if R.shape != (3, 3) or not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            fails[name] = "returned a non-finite pose"
            continue
        # re-orthonormalise (some methods return slightly non-orthonormal matrices)
        sols[name] = make_pose(Rotation.from_matrix(R), t)
    return sols, fails


def _board_in_rw(H_gi, X, H_bs) -> np.ndarray:
    """Mean of H_gi X H_bs_i over poses (rotation mean, translation mean)."""
    B = H_gi @ X @ H_bs
    return make_pose(Rotation.from_matrix(B[:, :3, :3]).mean(), B[:, :3, 3].mean(axis=0))


class _Problem:
    """Residuals of all observations for X, the board pose B and (optionally) per-frame robot errors.

    With ``robot_sigma = (sigma_t, sigma_r)`` every recorded flange pose gets a 6-dof correction
    ``H_gi @ Exp(delta_i)`` with a Gaussian prior (errors in the robot poses are shared by all
    points of a frame; treating them as independent point noise overweights positions).
    """

    def __init__(self, H_gi, obj, obs, K, dist, weight, R_obs=None, rot_sigma=None, robot_sigma=None):
        self.R_obs = R_obs
        self.rot_sigma = rot_sigma
        self.robot_sigma = robot_sigma
        self.H_gi = H_gi
        self.obj = obj
        self.obs = obs
        self.K = K
        self.dist = dist
        self.weight = weight
        self.counts = np.array([len(o) for o in obj])
        self.pose_of = np.repeat(np.arange(len(obj)), self.counts)
        self.image = K is not None
        self.dim = 2 if self.image else 3
        self.n_params = 12 + (6 * len(obj) if robot_sigma is not None else 0)
        self._all_obj = None

    def _inv_gi(self, deltas):
        if deltas is None:
            return invert(self.H_gi)
        H = self.H_gi.copy()
        H[:, :3, :3] = self.H_gi[:, :3, :3] @ Rotation.from_rotvec(deltas[:, 3:]).as_matrix()
        H[:, :3, 3] += deltas[:, :3]
        return invert(H)

    def predict_sensor(self, X, B, deltas=None):
        """Board points in the sensor frame for every pose, concatenated (M, 3)."""
        M = invert(X) @ self._inv_gi(deltas) @ B  # (N, 4, 4) board -> sensor per frame
        if self._all_obj is None:
            self._all_obj = np.concatenate(self.obj)
        Mp = M[self.pose_of]
        return np.einsum("nij,nj->ni", Mp[:, :3, :3], self._all_obj) + Mp[:, :3, 3]

    def residual(self, X, B, deltas=None):
        """(M, dim) residuals in sigma units (pixels / pixel sigma for images)."""
        p = self.predict_sensor(X, B, deltas)
        o = np.concatenate(self.obs)
        if self.image:
            p[:, 2] = np.maximum(p[:, 2], 1e-6)  # points behind the camera: huge residual, no crash
            uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.dist)
            return (uv.reshape(-1, 2) - o) / self.weight
        return (p - o) / self.weight

    def rotation_residual(self, X, B, deltas=None):
        """(N, 3) rotation residuals rotvec(R_obs^T R_pred) / rot_sigma (board axes) of the board in the sensor."""
        M = invert(X) @ self._inv_gi(deltas) @ B
        D = np.swapaxes(self.R_obs, 1, 2) @ M[:, :3, :3]
        return Rotation.from_matrix(D).as_rotvec() / self.rot_sigma

    def unpack(self, X0, B0, p):
        X, B = perturb(X0, p[:6]), perturb(B0, p[6:12])
        deltas = p[12:].reshape(-1, 6) if self.robot_sigma is not None else None
        return X, B, deltas

    def full(self, X, B, deltas=None):
        """All residuals as one vector: points (or pixels), rotations, robot-error priors."""
        parts = [self.residual(X, B, deltas).ravel()]
        if self.rot_sigma is not None:
            parts.append(self.rotation_residual(X, B, deltas).ravel())
        if self.robot_sigma is not None:
            st, sr = self.robot_sigma
            d = np.zeros((len(self.obj), 6)) if deltas is None else deltas
            parts.append((d / np.array([st, st, st, sr, sr, sr])).ravel())
        return np.concatenate(parts)

    def groups(self) -> np.ndarray:
        """Group of every row of :meth:`full`: 0 points or pixels, 1 orientations, 2 and 3 the robot
        translation and rotation priors (absent groups are skipped in the numbering)."""
        n = len(self.obj)
        parts = [np.zeros(len(self.pose_of) * self.dim, int)]
        g = 1
        if self.rot_sigma is not None:
            parts.append(np.full(3 * n, g))
            g += 1
        if self.robot_sigma is not None:
            parts.append(np.tile(np.repeat([g, g + 1], 3), n))
        return np.concatenate(parts)

    def group_names(self) -> list[str]:
        names = ["pixels" if self.image else "points"]
        if self.rot_sigma is not None:
            names.append("orientations")
        if self.robot_sigma is not None:
            names += ["robot translation", "robot rotation"]
        return names

    def rescaled(self, factors: np.ndarray) -> _Problem:
        """The same problem with every group's sigma multiplied by sqrt(factor) (variance factors)."""
        s = iter(np.sqrt(factors))
        weight = self.weight * next(s)
        rot = self.rot_sigma * next(s) if self.rot_sigma is not None else None
        robot = (self.robot_sigma[0] * next(s), self.robot_sigma[1] * next(s)) if self.robot_sigma is not None else None
        return _Problem(self.H_gi, self.obj, self.obs, self.K, self.dist, weight, self.R_obs, rot, robot)

    def sparsity(self):
        """Jacobian sparsity: X and B touch every observation, delta_i only frame i's."""
        from scipy.sparse import lil_matrix

        n = len(self.obj)
        rows = [np.repeat(self.pose_of, self.dim)]
        if self.rot_sigma is not None:
            rows.append(np.repeat(np.arange(n), 3))
        m_obs = sum(len(r) for r in rows)
        frame_of_row = np.concatenate(rows)
        m = m_obs + (6 * n if self.robot_sigma is not None else 0)
        S = lil_matrix((m, self.n_params), dtype=np.int8)
        S[:m_obs, :12] = 1
        if self.robot_sigma is not None:
            for i in range(n):
                r = np.flatnonzero(frame_of_row == i)
                S[r[:, None], 12 + 6 * i + np.arange(6)] = 1
                S[m_obs + 6 * i + np.arange(6), 12 + 6 * i + np.arange(6)] = 1
        return S

    def subset(self, idx):
        return _Problem(self.H_gi[idx], [self.obj[i] for i in idx], [self.obs[i] for i in idx], self.K,
                        self.dist, self.weight, None if self.R_obs is None else self.R_obs[idx], self.rot_sigma,
                        self.robot_sigma)

    def per_pose_rms(self, r):
        sq = np.sum(r ** 2, axis=1) if r.ndim == 2 else r
        tot = np.bincount(self.pose_of, weights=sq, minlength=len(self.obj))
        return np.sqrt(tot / np.maximum(self.counts, 1))


def _robust_rms(r: np.ndarray) -> float:
    """RMS after dropping the worst 10 % of point errors (picks the initial solution)."""
    e = np.sqrt(np.sum(r ** 2, axis=1))
    k = max(1, int(np.ceil(0.9 * len(e))))
    return float(np.sqrt(np.mean(np.sort(e)[:k] ** 2)))


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(r ** 2, axis=1))))


#: Reweighting rounds of the robust solve with robot errors, and the weight change that ends them.
IRLS_ROUNDS = 4
IRLS_TOLERANCE = 1e-2


def _solve(prob: _Problem, X0, B0, loss, f_scale, idx=None, deltas0=None):
    """One robust least-squares over (X, B[, robot errors]); ``idx`` selects the poses (bootstrap),
    ``deltas0`` starts the robot errors. Returns (X, B, solution, robot errors); the solution's
    ``jac`` is scaled for the robust loss, its ``fun`` holds the unscaled residuals."""
    sub = prob if idx is None else prob.subset(idx)

    def fun(p):
        return sub.full(*sub.unpack(X0, B0, p))

    if sub.robot_sigma is None:
        sol = least_squares(fun, np.zeros(sub.n_params), loss=loss, f_scale=f_scale, x_scale="jac", method="trf",
                            max_nfev=200)
        X, B, deltas = sub.unpack(X0, B0, sol.x)
        return X, B, sol, deltas
    p = np.zeros(sub.n_params)
    if deltas0 is not None:
        p[12:] = (deltas0 if idx is None else deltas0[idx]).ravel()
    sol = _robust_sparse(fun, p, sub.sparsity(), loss, f_scale)
    X, B, deltas = sub.unpack(X0, B0, sol.x)
    return X, B, sol, deltas


def _robust_sparse(fun, p, sparsity, loss, f_scale):
    """The robust fit with robot errors as iteratively reweighted Levenberg-Marquardt solves on a dense
    Jacobian (finite differences grouped by ``sparsity``): scipy's sparse trust-region solver stops
    short on these prior-bound unknowns (tens of micrometres off in X) and takes many more steps."""
    from scipy.optimize._numdiff import approx_derivative

    w = _robust_weights(fun(p), loss, f_scale)
    for _ in range(IRLS_ROUNDS):
        def weighted(q, w=w):
            return fun(q) * w

        sol = least_squares(weighted, p, jac=lambda q, f=weighted: approx_derivative(f, q, sparsity=sparsity).toarray(),
                            method="lm", x_scale=1.0)
        p = sol.x
        w_new = _robust_weights(fun(p), loss, f_scale)
        done = np.max(np.abs(w_new - w)) < IRLS_TOLERANCE
        w = w_new
        if done:
            break
    sol.fun = fun(p)
    return sol


def _rpy_cov(X, cov_local):
    """Propagate the (t, local rotvec) covariance of X to (x, y, z, roll, pitch, yaw)."""
    J = np.zeros((6, 6))
    J[:3, :3] = np.eye(3)
    rpy0 = Rotation.from_matrix(X[:3, :3]).as_euler("xyz")
    h = 1e-7
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        rpy = Rotation.from_matrix(X[:3, :3] @ Rotation.from_rotvec(d).as_matrix()).as_euler("xyz")
        J[3:, 3 + k] = (np.unwrap(np.stack([rpy0, rpy]), axis=0)[1] - rpy0) / h
    return J @ cov_local @ J.T


def _as_list(arrs, n, name, dim=None):
    if arrs is None:
        return None
    if len(arrs) != n:
        raise bad_input(CalibInputError, f"len({name})", len(arrs), f"give one array per pose ({n})")
    out = []
    for i, a in enumerate(arrs):
        a = np.asarray(a, float)
        if a.ndim != 2 or (dim is not None and a.shape[1] not in dim) or len(a) < 1:
            raise bad_input(CalibInputError, f"{name}[{i}].shape", a.shape,
                            f"expected (M, {'|'.join(map(str, dim or (3,)))}) with M >= 1")
        if not np.all(np.isfinite(a)):
            raise bad_input(CalibInputError, f"{name}[{i}]", "NaN/inf", "remove non-finite points")
        out.append(a)
    return out


@dataclass
class _Inputs:
    """Validated inputs of one hand-eye solve; ``prob`` is None for a poses-only solve."""

    H_gi: np.ndarray
    H_bs: np.ndarray
    prob: _Problem | None
    motion: MotionReport
    min_rotation: float
    min_second_axis: float

    @property
    def image(self) -> bool:
        return self.prob is not None and self.prob.image

    @property
    def unit_weight(self) -> np.ndarray | float:
        """Multiplier from the problem's residual units back to metres (or pixels)."""
        return 1.0 if self.prob is None else self.prob.weight


@dataclass
class _Initial:
    """OpenCV's solutions, their failures, their scores and the start chosen for the refinement."""

    initial: dict
    failures: dict
    errors: dict
    best: str
    X0: np.ndarray
    B0: np.ndarray


@dataclass
class _Refined:
    """The refined (X, B), its per-pose residuals (m or px) and what the uncertainty needs."""

    X: np.ndarray
    B: np.ndarray
    per_pose: np.ndarray
    rms: float
    cov12: np.ndarray
    noise: PoseNoise | None
    solve_again: Callable[[np.random.Generator], np.ndarray | None]  # one bootstrap re-solve of X
    noise_scale: dict = field(default_factory=dict)


def _check_sigmas(image, rotation_sigma, robot_sigma):
    if rotation_sigma is not None:
        if image:
            raise bad_input(CalibInputError, "rotation_sigma", rotation_sigma,
                            "image residuals already carry the orientation; use rotation_sigma with 3-D points only")
        rs = np.broadcast_to(np.asarray(rotation_sigma, float), (3,)).copy() if np.size(rotation_sigma) in (1, 3) \
            else None
        if rs is None or not np.all(np.isfinite(rs) & (rs > 0)):
            raise bad_input(CalibInputError, "rotation_sigma", rotation_sigma,
                            "give a positive angle in radians, or three (about board x, y, z)")
        rotation_sigma = rs
    if robot_sigma is not None:
        rsig = np.asarray(robot_sigma, float).ravel()
        if rsig.shape != (2,) or not np.all(np.isfinite(rsig) & (rsig > 0)):
            raise bad_input(CalibInputError, "robot_sigma", robot_sigma,
                            "give (translation sigma in m, rotation sigma in rad), e.g. (15e-6, 5e-5)")
        robot_sigma = (float(rsig[0]), float(rsig[1]))
    return rotation_sigma, robot_sigma


def _problem_from_inputs(H_gi, H_board_sensor, object_points, observed, K, dist, point_sigma, rotation_sigma,
                         robot_sigma, min_rotation, min_second_axis) -> _Inputs:
    """Stage 1: validate every input (CalibInputError naming it) and build the residual problem."""
    H_gi = check_poses(H_gi, "H_gi", CalibInputError)
    H_bs = check_poses(H_board_sensor, "H_board_sensor", CalibInputError)
    n = len(H_gi)
    if len(H_bs) != n:
        raise bad_input(CalibInputError, "len(H_board_sensor)", len(H_bs), f"give one board pose per robot pose ({n})")
    motion = check_motion(H_gi, min_rotation, min_second_axis)
    image = K is not None
    if image:
        K = np.asarray(K, float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise bad_input(CalibInputError, "K", K.tolist(), "give a finite 3x3 camera matrix")
        dist = np.zeros(5) if dist is None else np.asarray(dist, float).ravel()
        if observed is None:
            raise bad_input(CalibInputError, "observed", None, "image residuals (K given) need the pixel observations")
    obj = _as_list(object_points, n, "object_points", (3,))
    obs = _as_list(observed, n, "observed", (2,) if image else (3,))
    if (obj is None) != (obs is None):
        raise bad_input(CalibInputError, "object_points/observed", "only one given",
                        "give both the board points and their observations, or neither")
    if obj is None:
        return _Inputs(H_gi, H_bs, None, motion, min_rotation, min_second_axis)
    for i in range(n):
        if len(obj[i]) != len(obs[i]):
            raise bad_input(CalibInputError, f"len(observed[{i}])", len(obs[i]),
                            f"must match len(object_points[{i}]) = {len(obj[i])}")
    weight = np.ones(1) if image else np.broadcast_to(np.asarray(point_sigma, float), (3,)).copy()
    if not np.all(weight > 0):
        raise bad_input(CalibInputError, "point_sigma", point_sigma, "give positive noise levels in metres")
    rotation_sigma, robot_sigma = _check_sigmas(image, rotation_sigma, robot_sigma)
    prob = _Problem(H_gi, obj, obs, K if image else None, dist if image else None, weight,
                    H_bs[:, :3, :3] if rotation_sigma is not None else None, rotation_sigma, robot_sigma)
    return _Inputs(H_gi, H_bs, prob, motion, min_rotation, min_second_axis)


def _pose_rms(X, B, H_gi, H_bs) -> float:
    """RMS translation of the left pose errors (m): the poses-only residual."""
    return float(np.sqrt(np.mean(np.sum(pose_errors(X, B, H_gi, H_bs)[:, 3:] ** 2, axis=1))))


def _initial_guesses(inp: _Inputs) -> _Initial:
    """Stage 2: OpenCV's five closed forms, each scored on the data; the best starts the refinement."""
    initial, failures = _opencv_solutions(inp.H_gi, inp.H_bs)
    if not initial:
        raise CalibError(f"no OpenCV hand-eye method produced a solution: {failures}")
    scores: dict[str, float] = {}
    boards: dict[str, np.ndarray] = {}
    errors: dict[str, float] = {}
    for name, X in initial.items():
        B = boards[name] = _board_in_rw(inp.H_gi, X, inp.H_bs)
        if inp.prob is None:
            scores[name] = errors[name] = _pose_rms(X, B, inp.H_gi, inp.H_bs)
            continue
        r = inp.prob.residual(X, B)
        scores[name] = _robust_rms(r)
        errors[name] = _rms(r * inp.unit_weight)
    best = min(scores, key=lambda name: scores[name])
    return _Initial(initial, failures, errors, best, initial[best], boards[best])


def _gauss_newton_cov(J, r_all, n_params, unit_variance: bool) -> np.ndarray:
    J = J.toarray() if hasattr(J, "toarray") else J
    s2 = 1.0 if unit_variance else float(np.sum(r_all ** 2) / max(r_all.size - n_params, 1))
    try:
        return np.linalg.inv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        return np.linalg.pinv(J.T @ J) * s2


def _refine(inp: _Inputs, start: _Initial, loss: str, f_scale: float | None, estimate_noise: bool = True) -> _Refined:
    """Stage 3: the joint refinement of X and the board pose (and robot errors, when modelled)."""
    if inp.prob is None:
        sol = solve_pose_only(start.X0, start.B0, inp.H_gi, inp.H_bs)
        per_pose = np.linalg.norm(pose_errors(sol.X, sol.B, inp.H_gi, inp.H_bs)[:, 3:], axis=1)
        cov = _gauss_newton_cov(sol.jacobian, sol.whitened, 12, unit_variance=True)

        def again_pose_only(rng: np.random.Generator) -> np.ndarray | None:
            idx = _pose_resample(inp, rng)
            return None if idx is None else solve_pose_only(sol.X, sol.B, inp.H_gi[idx], inp.H_bs[idx], noise=sol.noise).X

        return _Refined(sol.X, sol.B, per_pose, _pose_rms(sol.X, sol.B, inp.H_gi, inp.H_bs), cov, sol.noise,
                        again_pose_only)
    prob = inp.prob
    if f_scale is None:
        e = np.sqrt(np.sum(prob.residual(start.X0, start.B0) ** 2, axis=1))
        f_scale = float(max(3.0 * np.median(e), 1e-9))
    prob, f_scale, X, B, sol, deltas, scale = _fit_with_noise(prob, start.X0, start.B0, loss, f_scale,
                                                              NOISE_ITERATIONS if estimate_noise else 0)
    r = prob.residual(X, B) * prob.weight  # with the recorded poses, comparable with the initial solutions
    cov = _gauss_newton_cov(sol.jac, sol.fun, prob.n_params, unit_variance=estimate_noise)

    corrected: list = []

    def again(rng: np.random.Generator) -> np.ndarray:
        if not corrected:
            corrected.extend(_wild_residuals(prob, X, B, sol.jac))
        signs = rng.choice([-1.0, 1.0], len(prob.H_gi))
        start = None if deltas is None else signs[:, None] * deltas
        return _solve(_wild_problem(prob, X, B, signs, corrected), X, B, loss, f_scale, deltas0=start)[0]

    return _Refined(X, B, prob.per_pose_rms(r), _rms(r), cov, None, again, scale)


#: Variance-component iterations of the point / pixel refinement, and the agreement that ends them.
NOISE_ITERATIONS = 20
NOISE_TOLERANCE = 0.02


def _robust_weights(r: np.ndarray, loss: str, f_scale: float) -> np.ndarray:
    """sqrt(rho'(z)) of scipy's robust losses at residuals r (z = (r / f_scale)^2)."""
    z = (r / f_scale) ** 2
    d = {"linear": np.ones_like(z), "soft_l1": (1 + z) ** -0.5, "huber": np.maximum(z, 1.0) ** -0.5,
         "cauchy": 1 / (1 + z), "arctan": 1 / (1 + z ** 2)}
    if loss not in d:
        raise bad_input(CalibInputError, "loss", loss, f"use one of {sorted(d)}")
    return np.sqrt(d[loss])


def _fit_with_noise(prob: _Problem, X0, B0, loss, f_scale, iterations: int):
    """Refine, estimate every group's noise from the residuals (:mod:`calib.noise`) and refine once
    more with it. The noise iteration runs on the fit linearised at the first solution (a group's
    new sigma rescales its rows of the Jacobian and the residuals; one Gauss-Newton step gives the
    solution under it), so it costs matrix products, not solves."""
    X, B, sol, deltas = _solve(prob, X0, B0, loss, f_scale)
    total = _noise_factors(sol.jac, sol.fun * _robust_weights(sol.fun, loss, f_scale), prob.groups(), iterations)
    if not np.all(np.abs(np.sqrt(total) - 1) < NOISE_TOLERANCE / 2):
        prob = prob.rescaled(total)
        f_scale /= float(np.sqrt(total[0]))  # the robust threshold stays at the same size in metres / pixels
        X, B, sol, deltas = _solve(prob, X, B, loss, f_scale, deltas0=deltas)
    return prob, f_scale, X, B, sol, deltas, dict(zip(prob.group_names(), np.sqrt(total).tolist()))


def _noise_factors(J, r: np.ndarray, groups: np.ndarray, iterations: int) -> np.ndarray:
    """Variance factor per group (on the sigmas the Jacobian ``J`` and residuals ``r`` are whitened with)."""
    J = dense(J)
    total = np.ones(int(groups.max()) + 1)
    for _ in range(iterations):
        s = np.sqrt(total)[groups]
        Js, rs = J / s[:, None], r / s
        r_new = rs - Js @ np.linalg.lstsq(Js, rs, rcond=None)[0]
        f = variance_factors(Js, r_new, groups)
        total *= f
        if np.all(np.abs(np.sqrt(f) - 1) < NOISE_TOLERANCE / 2):
            break
    return total


@dataclass
class _Uncertainty:
    covariance: np.ndarray
    sigma_xyz: np.ndarray
    sigma_rpy: np.ndarray
    sigma_rot: float
    bootstrap: np.ndarray
    sigma_covariance: np.ndarray
    sigma_bootstrap: np.ndarray


def bootstrap_sigma(H: np.ndarray) -> np.ndarray:
    """(6,) sample 1-sigma of poses H (B, 4, 4): translation x, y, z (m) and rotation about the
    mean pose's own axes (rad), as :attr:`HandEyeResult.sigma_covariance` states them."""
    R = Rotation.from_matrix(H[:, :3, :3])
    dev = (R.mean().inv() * R).as_rotvec()
    return np.r_[H[:, :3, 3].std(axis=0, ddof=1), np.sqrt(np.sum(dev ** 2, axis=0) / (len(H) - 1))]


def _bootstrap(ref: _Refined, count: int, seed) -> np.ndarray:
    """(B, 4, 4) bootstrap re-solves of X (degenerate or failed resamples skipped)."""
    rng = np.random.default_rng(seed)
    sols = []
    for _ in range(int(count)):
        try:
            X = ref.solve_again(rng)
        except (CalibError, ValueError, np.linalg.LinAlgError):  # a failed resample is not counted
            continue
        if X is not None:
            sols.append(X)
    return np.stack(sols) if len(sols) >= 3 else np.zeros((0, 4, 4))


def _pose_resample(inp: _Inputs, rng: np.random.Generator) -> np.ndarray | None:
    """Pose indices drawn with replacement, None when their motion is degenerate."""
    n = len(inp.H_gi)
    idx = rng.integers(0, n, n)
    if len(np.unique(idx)) < 3:
        return None
    m = motion_report(inp.H_gi[idx])
    return None if m.max_rotation < inp.min_rotation or m.second_axis < inp.min_second_axis else idx


def _wild_residuals(prob: _Problem, X, B, J) -> list:
    """Per frame: its whitened residuals (observed - predicted at zero robot error: points or pixels,
    then the orientation) corrected for the share the fit of X and B absorbed, as ``(points (n, dim),
    orientation (3,) or None)`` in the observations' units (m or px, rad).

    A frame's residual e has covariance V - A M A^T (V: its noise and robot error, A: its rows of
    the Jacobian in X and B, M: their covariance); ``V^1/2 (I - V^-1/2 A M A^T V^-1/2)^-1/2 V^-1/2 e``
    has covariance V again. A uniform factor would under-correct the frames that carry a direction
    of X (the few poses that tilt about one axis), the ones whose residuals the fit absorbs most."""
    J = dense(J)
    n = len(prob.obj)
    M = np.linalg.pinv(J.T @ J)[:12, :12]
    starts = np.r_[0, np.cumsum(prob.counts)] * prob.dim
    n_pts = int(starts[-1])
    n_rot = 3 * n if prob.rot_sigma is not None else 0
    e = -prob.full(X, B)
    out = []
    for g in range(n):
        rows = np.arange(starts[g], starts[g + 1])
        if n_rot:
            rows = np.r_[rows, n_pts + 3 * g + np.arange(3)]
        A = J[rows, :12]
        V = np.eye(len(rows))
        if prob.robot_sigma is not None:
            cols = 12 + 6 * g + np.arange(6)
            G, P = J[rows][:, cols], J[n_pts + n_rot + 6 * g + np.arange(6)][:, cols]
            V += G @ np.linalg.pinv(P.T @ P) @ G.T
        lam, Q = np.linalg.eigh(V)
        L, L_inv = (Q * np.sqrt(lam)) @ Q.T, (Q / np.sqrt(lam)) @ Q.T
        mu, W = np.linalg.eigh(np.eye(len(rows)) - L_inv @ A @ M @ A.T @ L_inv)
        eg = L @ ((W / np.sqrt(np.clip(mu, 0.05, None))) @ W.T) @ L_inv @ e[rows]
        k = starts[g + 1] - starts[g]
        pts = eg[:k].reshape(-1, prob.dim) * prob.weight
        out.append((pts, eg[k:] * prob.rot_sigma if n_rot else None))
    return out


def _wild_problem(prob: _Problem, X, B, signs: np.ndarray, corrected: list) -> _Problem:
    """The same poses with every frame's ``corrected`` residuals (:func:`_wild_residuals`) added back
    to its prediction at zero robot error with the frame's sign."""
    M = invert(X) @ invert(prob.H_gi) @ B
    obs = []
    for i, P in enumerate(prob.obj):
        p = (M[i, :3, :3] @ P.T).T + M[i, :3, 3]
        if prob.image:
            p = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), prob.K, prob.dist)[0].reshape(-1, 2)
        obs.append(p + signs[i] * corrected[i][0])
    R_obs = prob.R_obs
    if R_obs is not None:
        d = np.array([signs[i] * c[1] for i, c in enumerate(corrected)])
        R_obs = M[:, :3, :3] @ Rotation.from_rotvec(d).as_matrix()
    return _Problem(prob.H_gi, prob.obj, obs, prob.K, prob.dist, prob.weight, R_obs, prob.rot_sigma, prob.robot_sigma)


def _uncertainty(inp: _Inputs, ref: _Refined, bootstrap: int, seed) -> _Uncertainty:
    """Stage 4: Gauss-Newton covariance of X; bootstrap sigmas over poses when requested."""
    cov6 = _rpy_cov(ref.X, ref.cov12[:6, :6])
    local = np.sqrt(np.clip(np.diag(ref.cov12)[:6], 0, None))
    out = _Uncertainty(cov6, np.sqrt(np.diag(cov6)[:3]), np.sqrt(np.diag(cov6)[3:]),
                       float(np.sqrt(np.trace(ref.cov12[3:6, 3:6]))), np.zeros((0, 4, 4)), local, np.full(6, np.nan))
    if bootstrap <= 0:
        return out
    boots = _bootstrap(ref, bootstrap, seed)
    if len(boots):
        Rb = Rotation.from_matrix(boots[:, :3, :3])
        dev = (Rb.mean().inv() * Rb).magnitude()
        out = _Uncertainty(cov6, boots[:, :3, 3].std(axis=0, ddof=1),
                           np.unwrap(Rb.as_euler("xyz"), axis=0).std(axis=0, ddof=1),
                           float(np.sqrt(np.sum(dev ** 2) / (len(dev) - 1))), boots, local, bootstrap_sigma(boots))
    return out


@single_blas_thread
def hand_eye(H_gi: ArrayLike, H_board_sensor: ArrayLike, object_points: Sequence[ArrayLike] | None = None,
             observed: Sequence[ArrayLike] | None = None, K: ArrayLike | None = None, dist: ArrayLike | None = None, *,
             point_sigma: float | ArrayLike = 1.0, rotation_sigma: float | ArrayLike | None = None,
             robot_sigma: tuple[float, float] | None = None, loss: str = "soft_l1", f_scale: float | None = None,
             bootstrap: int = 0, seed: SeedLike = None, min_rotation: float = np.deg2rad(15.0),
             min_second_axis: float = np.deg2rad(5.0), estimate_noise: bool = True) -> HandEyeResult:
    """Solve AX = XB for X = sensor -> flange, refined jointly with the board pose in RW.

    Parameters
    ----------
    H_gi : (N, 4, 4) recorded flange poses, flange G -> robot world RW (metres).
        Eye-to-hand (sensor fixed in the cell, board on the flange): pass
        ``robots.invert(H_gi)``; then ``.H`` is sensor -> RW and ``.H_board_rw`` is board -> flange.
    H_board_sensor : (N, 4, 4) per-pose board poses, board CW -> sensor (PnP or 3-D fit).
    object_points : optional list of N arrays (M_i, 3): board points in CW (metres).
    observed : optional list of N arrays: the same points observed in the sensor, either
        (M_i, 3) sensor-frame points in metres (OCT) or (M_i, 2) pixels (camera, needs K).
        Without observations (poses only) the solve is the maximum-likelihood one of
        :mod:`calib.pose_ml`: rotation and translation noise (isotropic or per sensor axis)
        are estimated from the data; ``point_sigma``, ``rotation_sigma`` and ``robot_sigma`` do
        not apply and ``.pose_noise`` holds the estimate.
    K, dist : camera matrix (3x3) and distortion coefficients for image residuals.
    point_sigma : scalar or (3,) expected noise of 3-D points along sensor x, y, z (metres, weights
        the residuals; e.g. OCT lateral corners are noisier than depth). Ignored for images.
    rotation_sigma : 3-D sensors only: also fit each frame's measured board orientation
        (``H_board_sensor``) with this noise (radians), scalar or (3,) about the board's x, y, z
        axes. A sensor that sees only a small patch (the OCT's 10 mm field: 4 corners 5 mm
        apart) measures the board's orientation far better than its few corners convey: the
        OCT's tilt (about board x, y) from the dense plane to ~0.001 deg, its in-plane rotation
        (about board z) from the dense fit to ~0.05 deg; add the robot's orientation noise.
    robot_sigma : (sigma_t (m), sigma_r (rad)) noise of the recorded flange poses; when given, each
        frame gets a 6-dof robot-pose correction with that Gaussian prior (estimated jointly).
        A robot error moves all points of a frame together; modelling it keeps the solve from
        over-trusting positions. None: the flange poses are taken as exact.
    loss, f_scale : robust loss of :func:`scipy.optimize.least_squares` and its scale (in units of
        the weighted residual: px for images, sigma-units for points). Default: 3x the robust
        spread of the best initial solution's residuals.
    bootstrap : number of bootstrap re-solves (0 = covariance only). With observations a wild
        bootstrap by pose: the poses stay, each pose's residuals get a random sign (resampling whole
        poses drops a third of them from each re-solve and inflates the sigma of a few-pose dataset);
        poses only: poses resampled with replacement.
    seed : seed or numpy Generator for the bootstrap.
    min_rotation, min_second_axis : motion diversity required (radians); see :func:`check_motion`.
    estimate_noise : with observations, estimate every group's noise (points or pixels, orientations,
        robot translation and rotation) from the residuals, starting from the given sigmas
        (``.noise_scale``); False: keep the given sigmas' ratios and scale them all by one factor.

    Returns
    -------
    HandEyeResult

    Raises
    ------
    CalibInputError
        On bad shapes, fewer than 3 poses, or degenerate motion (pure translation, rotations below
        ``min_rotation``, or all rotations about one axis) — the message names the missing motion.
    CalibError
        When no OpenCV method yields an initial solution.
    """
    inp = _problem_from_inputs(H_gi, H_board_sensor, object_points, observed, K, dist, point_sigma,
                               rotation_sigma, robot_sigma, min_rotation, min_second_axis)
    start = _initial_guesses(inp)
    ref = _refine(inp, start, loss, f_scale, estimate_noise)
    unc = _uncertainty(inp, ref, bootstrap, seed)
    return HandEyeResult(H=ref.X, H_board_rw=ref.B, residuals=ref.per_pose, residual_unit="px" if inp.image else "m",
                         covariance=unc.covariance, sigma_xyz=unc.sigma_xyz, sigma_rpy=unc.sigma_rpy,
                         initial=start.initial, method_errors={**start.errors, "refined": ref.rms},
                         method_failures=start.failures, best_initial=start.best, motion=inp.motion,
                         bootstrap=unc.bootstrap, sigma_rot=unc.sigma_rot, pose_noise=ref.noise,
                         sigma_covariance=unc.sigma_covariance, sigma_bootstrap=unc.sigma_bootstrap,
                         noise_scale=ref.noise_scale)
