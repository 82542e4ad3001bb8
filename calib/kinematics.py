"""Kinematic identification: the arm's geometric errors, H_cg, H_og and the board, in one solve.

Every camera view and every OCT volume of the one board is an observation of the same chain::

    board points in the sensor = X^-1 @ FK(q_i; delta)^-1 @ B @ P        (X = H_cg or H_og)

with ``FK(q; delta)`` the arm's forward kinematics with the placement corrections of
:mod:`robots.identified`, the recorded joints ``q_i`` and the board pose ``B`` shared by both
sensors (so the OCT's weakly seen along-beam offset of H_og is pinned by the camera). Residuals:
reprojection errors (pixels / ``pixel_sigma``) and OCT corner errors (metres / ``point_sigma``).

Stages: :class:`ArmViews` (observations, built by :func:`calib.calibrate.arm_from_calibrations`) -> :func:`observability` (which of the 36
placement parameters this dataset can see; refuse with the parameter and the motion that would
identify it) -> :func:`identify_arm` (one least-squares solve; the camera's and the OCT's noise
estimated from their residuals, :mod:`calib.noise`) -> uncertainty (Gauss-Newton covariance of the
identified parameters, H_cg and H_og; optionally a wild bootstrap by view).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.linalg import qr
from scipy.optimize import least_squares

from robots.identified import COMPONENTS, Chain, KinematicCorrection
from robots.robot import Robot
from robots.transforms import invert
from robots.typing import SeedLike

from .errors import CalibInputError, bad_input
from .pose_ml import perturb
from .threads import single_blas_thread

#: A parameter counts as identified when its 1-sigma is below these (m, rad): 0.01 mm at the
#: flange for a 0.5 m reach.
SIGMA_MAX_TRANSLATION = 50e-6
SIGMA_MAX_ROTATION = 1e-4

#: Joint spread (rad) tried when naming the motion that would identify a parameter.
SUGGESTED_SPREAD = np.deg2rad(30.0)


@dataclass
class ArmViews:
    """Observations of the board for the identification.

    q_camera : (N, n) recorded joints of the camera views; camera_object / camera_pixels: per view
    (M, 3) board points (m, CW) and (M, 2) pixels; K, dist: the intrinsics.
    q_oct : (M, n) recorded joints of the OCT volumes; oct_object / oct_observed: per volume (k, 3)
    board points and the same points in the OCT frame (m).
    """

    q_camera: np.ndarray
    camera_object: list
    camera_pixels: list
    K: np.ndarray
    dist: np.ndarray
    q_oct: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    oct_object: list = field(default_factory=list)
    oct_observed: list = field(default_factory=list)


@dataclass
class Observability:
    """What a dataset can identify.

    identified : (n, 6) bool. sigma : (n, 6) predicted 1-sigma (m, rad; inf = not seen at all).
    structural : (n, 6) bool, parameters any motion could identify (the rest are absorbed by the
    board pose, H_cg or H_og). condition : condition number of the identified parameters' scaled
    Jacobian. missing : [(parameter name, motion that would identify it)].
    """

    identified: np.ndarray
    sigma: np.ndarray
    structural: np.ndarray
    condition: float
    missing: list


@dataclass
class ArmBootstrap:
    """Wild bootstrap over views (see :func:`_bootstrap`).

    sigma_delta : (n, 6) 1-sigma of the fitted placement parameters (NaN where not fitted).
    sigma_H_cg, sigma_H_og : (6,) as :attr:`ArmCalibration.sigma_H_cg`. count : re-solves used.
    """

    sigma_delta: np.ndarray
    sigma_H_cg: np.ndarray
    sigma_H_og: np.ndarray
    count: int


@dataclass
class ArmCalibration:
    """Result of :func:`identify_arm`: the correction, H_cg, H_og, board pose, residuals, and the
    1-sigma of H_cg and H_og as (translation x, y, z (m), rotation about the transform's own
    x, y, z axes (rad)), from the Gauss-Newton covariance; ``noise`` the camera's (px) and the OCT's
    (m) noise estimated from the residuals; ``bootstrap`` when requested."""

    correction: KinematicCorrection
    H_cg: np.ndarray
    H_og: np.ndarray
    H_board_rw: np.ndarray
    sigma_H_cg: np.ndarray
    sigma_H_og: np.ndarray
    observability: Observability
    camera_rms_px: float
    oct_rms_m: float
    covariance: np.ndarray
    noise: dict = field(default_factory=dict)
    bootstrap: ArmBootstrap | None = None

    def to_dict(self) -> dict:
        """The calibration file's ``kinematics`` section (with the observability report)."""
        from robots.files import to_jsonable

        from .io import sigma_dict
        from .noise import choose_sigma

        d = self.correction.to_dict()
        o = self.observability
        fit = self.correction.identified
        b = self.bootstrap
        boot = b.sigma_delta[fit] if b else np.full(int(fit.sum()), np.nan)
        use, chosen, why = choose_sigma(self.correction.sigma[fit], boot)
        sigma = np.full(fit.shape, -1.0)
        sigma[fit] = chosen
        d.update({"sigma": sigma, "condition_number": o.condition,
                  "not_identified": [parameter_name(j, c) for j, c in zip(*np.nonzero(~o.identified))],
                  "uncertainty_method": "Gauss-Newton covariance of the joint camera + OCT solve, the camera's "
                                        "and the OCT's noise estimated from the residuals"
                                        + (f"; wild bootstrap by view ({b.count} re-solves)" if b else ""),
                  "sigma_use": use, "sigma_why": why,
                  "sigma_covariance": np.where(fit, self.correction.sigma, -1.0),
                  "sigma_bootstrap": np.where(fit, b.sigma_delta, -1.0) if b else None,
                  "sigma_H_cg": sigma_dict(self.sigma_H_cg, b.sigma_H_cg if b else np.full(6, np.nan)),
                  "sigma_H_og": sigma_dict(self.sigma_H_og, b.sigma_H_og if b else np.full(6, np.nan)),
                  "noise": self.noise, "camera_rms_px": self.camera_rms_px, "oct_rms_m": self.oct_rms_m})
        return to_jsonable(d)


def parameter_name(joint: int, component: int) -> str:
    """Readable name of placement parameter (joint index from 0, component 0-5)."""
    return f"joint {joint + 1} placement {COMPONENTS[component]}"


def _sigma_max() -> np.ndarray:
    return np.r_[[SIGMA_MAX_TRANSLATION] * 3, [SIGMA_MAX_ROTATION] * 3]


def parameter_scale(n_joints: int = 6) -> np.ndarray:
    """(6 n,) identification thresholds of the placement parameters (m, rad): columns of the
    Jacobian times these compare translations with rotations (1 = just identified)."""
    return np.tile(_sigma_max(), n_joints)


class _Residuals:
    """Whitened residuals of the joint solve over (free placement params, X_cg, X_og, B)."""

    def __init__(self, chain: Chain, views: ArmViews, free: np.ndarray, X_cg, X_og, B, pixel_sigma, point_sigma):
        self.chain, self.v, self.free = chain, views, free
        self.X_cg0, self.X_og0, self.B0 = X_cg, X_og, B
        self.px, self.pt = pixel_sigma, point_sigma
        self.cam_idx = np.repeat(np.arange(len(views.q_camera)), [len(o) for o in views.camera_object])
        self.cam_obj = np.concatenate(views.camera_object) if len(views.camera_object) else np.zeros((0, 3))
        self.cam_uv = np.concatenate(views.camera_pixels) if len(views.camera_pixels) else np.zeros((0, 2))
        self.oct_idx = np.repeat(np.arange(len(views.q_oct)), [len(o) for o in views.oct_object])
        self.oct_obj = np.concatenate(views.oct_object) if len(views.oct_object) else np.zeros((0, 3))
        self.oct_obs = np.concatenate(views.oct_observed) if len(views.oct_observed) else np.zeros((0, 3))
        self.n_free = int(free.sum())

    def unpack(self, p):
        delta = np.zeros(self.free.shape)
        delta[self.free] = p[:self.n_free]
        k = self.n_free
        return (delta, perturb(self.X_cg0, p[k:k + 6]), perturb(self.X_og0, p[k + 6:k + 12]),
                perturb(self.B0, p[k + 12:k + 18]))

    @staticmethod
    def _in_sensor(H_g, X, B, idx, obj):
        M = invert(X) @ invert(H_g) @ B
        Mp = M[idx]
        return np.einsum("nij,nj->ni", Mp[:, :3, :3], obj) + Mp[:, :3, 3]

    def __call__(self, p):
        delta, X_cg, X_og, B = self.unpack(p)
        parts = []
        if len(self.cam_obj):
            pc = self._in_sensor(self.chain.fk(self.v.q_camera, delta), X_cg, B, self.cam_idx, self.cam_obj)
            pc[:, 2] = np.maximum(pc[:, 2], 1e-6)
            uv, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.v.K, self.v.dist)
            parts.append(((uv.reshape(-1, 2) - self.cam_uv) / self.px).ravel())
        if len(self.oct_obj):
            po = self._in_sensor(self.chain.fk(self.v.q_oct, delta), X_og, B, self.oct_idx, self.oct_obj)
            parts.append(((po - self.oct_obs) / self.pt).ravel())
        return np.concatenate(parts)

    def jacobian(self, p, h=1e-7):
        r0 = self(p)
        J = np.empty((r0.size, p.size))
        for k in range(p.size):
            d = np.zeros(p.size)
            d[k] = h
            J[:, k] = (self(p + d) - r0) / h
        return J


@single_blas_thread
def identification_jacobian(robot: Robot, views: ArmViews, H_cg: np.ndarray, H_og: np.ndarray, B: np.ndarray, *,
                            pixel_sigma: float = 0.15, point_sigma: float = 5e-6) -> np.ndarray:
    """Whitened Jacobian of the joint solve's residuals at zero corrections: rows as
    :func:`identify_arm` orders them (camera pixels u, v per corner, view by view; then OCT x, y, z),
    columns the 6n placement parameters (joint by joint, :data:`COMPONENTS`) then H_cg, H_og and the
    board pose (6 each: translation (m), rotation vector (rad))."""
    res = _Residuals(Chain.of(robot), views, np.ones((robot.n, 6), bool), H_cg, H_og, B, pixel_sigma, point_sigma)
    return res.jacobian(np.zeros(6 * robot.n + 18))


def _pose_design_sigma(chain: Chain, Q: np.ndarray, t_noise=5e-5, r_noise=1e-4) -> np.ndarray:
    """Predicted sigma (n, 6) of every placement parameter when the flange pose relative to an
    unknown board and an unknown tool is measured at joints Q with the given noise."""
    def res(p):
        delta = p[:36].reshape(-1, 6)
        H = invert(perturb(np.eye(4), p[42:48])) @ chain.fk(Q, delta) @ perturb(np.eye(4), p[36:42])
        from scipy.spatial.transform import Rotation
        return np.hstack([(H[:, :3, 3] - H0[:, :3, 3]) / t_noise,
                          Rotation.from_matrix(np.swapaxes(H0[:, :3, :3], 1, 2) @ H[:, :3, :3]).as_rotvec() / r_noise]
                         ).ravel()

    H0 = chain.fk(Q)
    p0 = np.zeros(48)
    r0 = res(p0)
    J = np.empty((r0.size, 48))
    for k in range(48):
        d = np.zeros(48)
        d[k] = 1e-7
        J[:, k] = (res(p0 + d) - r0) / 1e-7
    return _marginal_sigma(J, 36)


def _marginal_sigma(J: np.ndarray, n_k: int) -> np.ndarray:
    """1-sigma (n_k/6, 6) of the first n_k columns after the nuisance columns are projected out;
    inf for directions the data do not see (pivoted QR on columns scaled by SIGMA_MAX)."""
    Jk, Jn = J[:, :n_k], J[:, n_k:]
    Q, _ = np.linalg.qr(Jn)
    Jp = Jk - Q @ (Q.T @ Jk)
    scale = np.tile(_sigma_max(), n_k // 6)
    A = Jp * scale
    _, R, piv = qr(A, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    keep = piv[d > 1e-6 * max(d.max(), 1e-300)]
    sig = np.full(n_k, np.inf)
    if len(keep):
        C = np.linalg.pinv(A[:, keep].T @ A[:, keep])
        sig[keep] = np.sqrt(np.clip(np.diag(C), 0, None)) * scale[keep]
    return sig.reshape(-1, 6)


def _rich_design(robot, rng) -> np.ndarray:
    return rng.uniform(0.8 * robot.q_min, 0.8 * robot.q_max, (80, robot.n))


def _suggest_motions(robot: Robot, chain: Chain, Q: np.ndarray, params: list) -> list[str]:
    """For each parameter (j, c): the joint whose wider motion identifies it, as an instruction."""
    if not params:
        return []
    base = _pose_design_sigma(chain, Q)
    widened = []
    for k in range(robot.n):
        aug = [Q]
        for s in (-SUGGESTED_SPREAD, SUGGESTED_SPREAD):
            Qa = Q.copy()
            Qa[:, k] = np.clip(Qa[:, k] + s, robot.q_min[k], robot.q_max[k])
            aug.append(Qa)
        widened.append(_pose_design_sigma(chain, np.vstack(aug)))
    rng_deg = np.rad2deg(np.ptp(Q, axis=0))
    out = []
    for j, c in params:
        sig = np.array([w[j, c] for w in widened])
        best = int(np.argmin(sig))
        if not sig[best] < base[j, c]:
            out.append("add views with the arm in other configurations (wider joint ranges overall)")
        else:
            out.append(f"add views with joint {best + 1} spread further (the dataset spans {rng_deg[best]:.0f} deg "
                       f"of it; +-{np.rad2deg(SUGGESTED_SPREAD):.0f} deg more, the camera still seeing the board)")
    return out


_STRUCTURAL: dict = {}


def _structural(robot: Robot, chain: Chain) -> np.ndarray:
    """(n, 6) bool: the placement parameters a rich design identifies (cached per chain and limits)."""
    key = (chain.placements.tobytes(), chain.H_end.tobytes(), robot.q_min.tobytes(), robot.q_max.tobytes())
    if key not in _STRUCTURAL:
        _STRUCTURAL[key] = np.isfinite(_pose_design_sigma(chain, _rich_design(robot, np.random.default_rng(0))))
    return _STRUCTURAL[key].copy()


def observability(robot: Robot, views: ArmViews, J: np.ndarray, n_free: int = 36) -> Observability:
    """Which placement parameters ``views`` identify (from the whitened Jacobian ``J`` of the joint
    solve, columns: 36 placement params then 18 nuisance), which any motion could, and why not."""
    chain = Chain.of(robot)
    structural = _structural(robot, chain)
    sigma = _marginal_sigma(J, n_free)
    identified = sigma <= np.r_[[SIGMA_MAX_TRANSLATION] * 3, [SIGMA_MAX_ROTATION] * 3]
    Q = np.vstack([views.q_camera, views.q_oct])
    params = list(zip(*np.nonzero(structural & ~identified)))
    missing = [(parameter_name(j, c), m) for (j, c), m in zip(params, _suggest_motions(robot, chain, Q, params))]
    A = J[:, :n_free][:, identified.ravel()] * np.tile(_sigma_max(), 6)[identified.ravel()]
    s = np.linalg.svd(A, compute_uv=False) if A.size else np.ones(1)
    return Observability(identified, sigma, structural, float(s[0] / max(s[-1], 1e-300)), missing)


def _residual_groups(views: ArmViews) -> np.ndarray:
    """Row groups of the joint solve's residuals: 0 camera pixels, 1 OCT points."""
    n_cam = 2 * sum(len(o) for o in views.camera_object)
    n_oct = 3 * sum(len(o) for o in views.oct_object)
    return np.r_[np.zeros(n_cam, int), np.ones(n_oct, int)]


#: Variance-component iterations of the joint solve and the agreement (of sigma) that ends them.
NOISE_ITERATIONS = 4
NOISE_TOLERANCE = 0.05


def _solve(res: _Residuals, p0: np.ndarray, scale: np.ndarray):
    return least_squares(res, p0, method="trf", x_scale=scale, loss="huber", f_scale=3.0,
                         jac=lambda p: res.jacobian(p))


def _fit_with_noise(chain, views, free, H_cg0, H_og0, B0, pixel_sigma, point_sigma, scale, iterations):
    """The joint solve, the camera's and the OCT's noise re-estimated from their residuals
    (:mod:`calib.noise`) and the solve repeated until they agree. Returns (residuals, solution)."""
    from .noise import variance_factors

    res = _Residuals(chain, views, free, H_cg0, H_og0, B0, pixel_sigma, point_sigma)
    sol = _solve(res, np.zeros(res.n_free + 18), scale)
    groups = _residual_groups(views)
    for _ in range(iterations):
        f = np.ones(2)
        f[:groups.max() + 1] = variance_factors(sol.jac, sol.fun, groups)
        if np.all(np.abs(np.sqrt(f) - 1) < NOISE_TOLERANCE):
            break
        _, X_cg, X_og, B = res.unpack(sol.x)
        res = _Residuals(chain, views, free, X_cg, X_og, B, res.px * np.sqrt(f[0]), res.pt * np.sqrt(f[1]))
        sol = _solve(res, np.r_[sol.x[:res.n_free], np.zeros(18)], scale)
    return res, sol


def _with_observations(views: ArmViews, pixels: np.ndarray, points: np.ndarray) -> ArmViews:
    """The same views with the camera pixels (M, 2) and OCT points (K, 3) replaced (concatenated order)."""
    cut_c = np.cumsum([len(o) for o in views.camera_object])[:-1]
    cut_o = np.cumsum([len(o) for o in views.oct_object])[:-1]
    return ArmViews(views.q_camera, views.camera_object, np.split(pixels, cut_c), views.K, views.dist,
                    views.q_oct, views.oct_object, np.split(points, cut_o) if len(points) else [])


def _local(H: np.ndarray, H0: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.r_[H[:3, 3] - H0[:3, 3], Rotation.from_matrix(H0[:3, :3].T @ H[:3, :3]).as_rotvec()]


def _view_rows(res: _Residuals) -> list:
    """Row indices of every view in the joint solve's residuals (camera views, then OCT views)."""
    n_c = 2 * len(res.cam_obj)
    cam = [np.ravel(2 * np.flatnonzero(res.cam_idx == g)[:, None] + np.arange(2)) for g in range(len(res.v.q_camera))]
    oct_ = [n_c + np.ravel(3 * np.flatnonzero(res.oct_idx == g)[:, None] + np.arange(3))
            for g in range(len(res.v.q_oct))]
    return [g for g in cam + oct_ if len(g)]


def _bootstrap(res: _Residuals, sol, scale: np.ndarray, count: int, seed) -> ArmBootstrap:
    """Wild bootstrap by view: every re-solve keeps the views (the design) and adds each view's
    residuals back to its prediction with a random sign (one per view, so what a view's points share,
    the arm's error at that pose, stays together), each view's residuals corrected for the share the
    fit absorbed (:func:`calib.noise.cluster_corrected`).
    Resampling whole views instead would drop a third of the joint configurations from each
    re-solve, and with them the directions only those configurations identify."""
    from .noise import cluster_corrected

    rng = np.random.default_rng(seed)
    v = res.v
    _, X_cg, X_og, B = res.unpack(sol.x)
    r = res(sol.x)  # (predicted - observed) / sigma
    e = cluster_corrected(res.jacobian(sol.x), r, _view_rows(res))
    n_c = 2 * len(res.cam_obj)
    pred_cam = res.cam_uv + r[:n_c].reshape(-1, 2) * res.px
    pred_oct = res.oct_obs + r[n_c:].reshape(-1, 3) * res.pt
    e_cam, e_oct = e[:n_c].reshape(-1, 2) * res.px, e[n_c:].reshape(-1, 3) * res.pt
    rows = []
    for _ in range(int(count)):
        w_c = rng.choice([-1.0, 1.0], len(v.q_camera))[res.cam_idx, None]
        w_o = rng.choice([-1.0, 1.0], len(v.q_oct))[res.oct_idx, None]
        sub = _with_observations(v, pred_cam - w_c * e_cam, pred_oct - w_o * e_oct)
        rb = _Residuals(res.chain, sub, res.free, X_cg, X_og, B, res.px, res.pt)
        d, c, o, _ = rb.unpack(_solve(rb, np.r_[sol.x[:res.n_free], np.zeros(18)], scale).x)
        rows.append(np.r_[d[res.free], _local(c, X_cg), _local(o, X_og)])
    a = np.array(rows).reshape(len(rows), -1)
    sd = a.std(axis=0, ddof=1) if len(a) > 1 else np.full(a.shape[1], np.nan)
    sigma = np.full(res.free.shape, np.nan)
    sigma[res.free] = sd[:res.n_free]
    k = res.n_free
    return ArmBootstrap(sigma, sd[k:k + 6], sd[k + 6:k + 12], len(a))


@single_blas_thread
def identify_arm(robot: Robot, views: ArmViews, H_cg0: np.ndarray, H_og0: np.ndarray, B0: np.ndarray, *,
                 pixel_sigma: float = 0.15, point_sigma: float = 5e-6, allow_unidentified: bool = False,
                 fit_weak: bool = False, bootstrap: int = 0, seed: SeedLike = None,
                 estimate_noise: bool = True) -> ArmCalibration:
    """One joint solve of the arm's placement errors, H_cg, H_og and the board pose.

    H_cg0, H_og0, B0 : starting values (the separate hand-eye solves). pixel_sigma (px) and
    point_sigma (m): measurement noise that weights camera and OCT residuals at the start; both are
    then estimated from the residuals (``.noise``).
    allow_unidentified : keep going when structurally identifiable parameters are not seen by
    this dataset (they stay 0); otherwise CalibInputError names them and the motion needed.
    fit_weak : fit every structurally identifiable parameter (a minimal set), also those this dataset
    sees above the thresholds (their sigma says how well); default: only the identified ones.
    bootstrap, seed : wild-bootstrap re-solves for ``.bootstrap`` (0: covariance only).
    estimate_noise : False: keep the ratio of pixel_sigma to point_sigma (one common factor from the residuals).
    """
    if len(views.q_camera) < 3:
        raise bad_input(CalibInputError, "camera views", len(views.q_camera),
                        "kinematic identification needs camera views over a wide joint range (>= 20)")
    chain = Chain.of(robot)
    all_free = np.ones((robot.n, 6), bool)
    res = _Residuals(chain, views, all_free, H_cg0, H_og0, B0, pixel_sigma, point_sigma)
    obs = observability(robot, views, res.jacobian(np.zeros(36 + 18)))
    if obs.missing and not allow_unidentified:
        name, motion = obs.missing[0]
        more = f" (and {len(obs.missing) - 1} more)" if len(obs.missing) > 1 else ""
        raise bad_input(CalibInputError, "calibration dataset", f"cannot identify {name}{more}",
                        f"{motion}; or accept an arm model without it (allow_unidentified / --partial)")
    free = obs.structural if fit_weak else obs.identified
    # x_scale from the identification thresholds: the Jacobian's own scale takes huge first steps along
    # weakly seen directions (H_og from few OCT volumes over one marker) and stalls there
    scale = np.r_[parameter_scale(robot.n)[free.ravel()], np.full(18, 1e-4)]
    res, sol = _fit_with_noise(chain, views, free, H_cg0, H_og0, B0, pixel_sigma, point_sigma, scale,
                               NOISE_ITERATIONS if estimate_noise else 0)
    delta, X_cg, X_og, B = res.unpack(sol.x)
    J = res.jacobian(sol.x)
    r = res(sol.x)
    s2 = 1.0 if estimate_noise else float(np.sum(r ** 2) / max(r.size - sol.x.size, 1))
    cov = np.linalg.pinv(J.T @ J) * s2  # unit variance when the noise is estimated from these residuals
    # rotation columns perturb X right-multiplied (perturb), so H_cg's and H_og's sigmas are about their own axes
    sig = np.sqrt(np.clip(np.diag(cov), 0, None))
    sigma = np.full((robot.n, 6), np.nan)
    sigma[free] = sig[:res.n_free]
    k = res.n_free
    n_cam = sum(len(o) for o in views.camera_object)
    cam_rms = float(np.sqrt(np.mean(r[:2 * n_cam] ** 2)) * res.px) if n_cam else float("nan")
    oct_rms = float(np.sqrt(np.mean(r[2 * n_cam:] ** 2) * 3) * res.pt) if len(r) > 2 * n_cam else float("nan")
    corr = KinematicCorrection(robot.name, delta, sigma, free.copy())
    boot = _bootstrap(res, sol, scale, bootstrap, seed) if bootstrap > 0 else None
    return ArmCalibration(corr, X_cg, X_og, B, sig[k:k + 6], sig[k + 6:k + 12], obs, cam_rms, oct_rms, cov,
                          {"camera_px": res.px, "oct_m": res.pt}, boot)
