"""Rigid transforms as 4x4 float64 arrays.

Naming rule (as in the paper and pytransform3d): ``H_ab`` maps coordinates in
frame *a* to frame *b*: ``p_b = H_ab @ p_a``. Rotations go through
:class:`scipy.spatial.transform.Rotation`; no hand-written quaternion code.

Roll/pitch/yaw convention used everywhere in oct6d (reports, Table 1 of the
paper, calibration JSON): extrinsic x-y-z, i.e. ``R = Rz(yaw) @ Ry(pitch) @
Rx(roll)`` (scipy ``Rotation.from_euler("xyz", [roll, pitch, yaw])``).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import Oct6dInputError, bad_input
from .fields import leaves_are_numbers
from .typing import ArrayLike

ORTHONORMAL_TOL = 1e-6
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_LAST_ROW_TOL = 1e-12 + 1e-5 * _LAST_ROW      # the tolerance of np.allclose(row, _LAST_ROW, atol=1e-12)


def _as_float_array(x: ArrayLike, name: str, error: type[Oct6dInputError], fix: str) -> np.ndarray:
    """``x`` as a float64 array; ``error`` naming ``name`` when it holds text, None or ragged lists."""
    if isinstance(x, (str, bytes, dict)) or (isinstance(x, (list, tuple)) and not leaves_are_numbers(x)):
        raise bad_input(error, name, x, fix)
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise bad_input(error, name, x, fix) from None


def check_pose(H: ArrayLike, name: str = "H", error: type[Oct6dInputError] = Oct6dInputError) -> np.ndarray:
    """Return ``H`` as a float64 (4, 4) array after validating it.

    Raises ``error`` naming ``name`` when the array is not 4x4, holds NaN/inf,
    has a rotation block that is not orthonormal with det +1 (tolerance 1e-6),
    or a last row other than [0, 0, 0, 1].
    """
    A = _as_float_array(H, name, error, "a pose must be a 4x4 homogeneous matrix of numbers (metres)")
    if A.shape != (4, 4):
        raise bad_input(error, f"{name}.shape", A.shape, "a pose must be a 4x4 homogeneous matrix")
    if not np.all(np.isfinite(A)):
        raise bad_input(error, name, A.tolist(), "a pose must not contain NaN or inf")
    if np.any(np.abs(A[3] - _LAST_ROW) > _LAST_ROW_TOL):
        raise bad_input(error, f"{name}[3]", A[3].tolist(), "the last row of a pose must be [0, 0, 0, 1]")
    R = A[:3, :3]
    with np.errstate(over="ignore", invalid="ignore"):  # huge entries: err is inf, and the pose is refused
        err = np.abs(R.T @ R - np.eye(3)).max()
    if err > ORTHONORMAL_TOL or np.linalg.det(R) < 0:
        raise bad_input(error, f"{name}[:3, :3]", R.round(6).tolist(),
                        f"the rotation block must be orthonormal with det +1 (|R^T R - I| = {err:.2e}); "
                        "re-orthonormalise it, e.g. with scipy Rotation.from_matrix(R).as_matrix()")
    return A


def check_poses(H: ArrayLike, name: str = "H", error: type[Oct6dInputError] = Oct6dInputError) -> np.ndarray:
    """Validate a stack of poses, shape (N, 4, 4); returns float64 array."""
    A = _as_float_array(H, name, error, "expected a stack of 4x4 poses of numbers, shape (N, 4, 4)")
    if A.ndim != 3 or A.shape[1:] != (4, 4):
        raise bad_input(error, f"{name}.shape", A.shape, "expected a stack of poses of shape (N, 4, 4)")
    # vectorised fast path; the per-pose check only runs to name the first bad pose
    R = A[:, :3, :3]
    ok = (np.all(np.isfinite(A), axis=(1, 2))
          & np.all(np.abs(A[:, 3] - _LAST_ROW) <= _LAST_ROW_TOL, axis=1)
          & (np.abs(np.einsum("nki,nkj->nij", R, R) - np.eye(3)).max(axis=(1, 2), initial=0) <= ORTHONORMAL_TOL)
          & (np.linalg.det(R) > 0))
    for i in np.flatnonzero(~ok):
        check_pose(A[i], f"{name}[{i}]", error)
    return A


def make_pose(R: ArrayLike | Rotation | None = None, t: ArrayLike | None = None) -> np.ndarray:
    """4x4 pose from a 3x3 rotation (or Rotation) and a translation in metres."""
    H = np.eye(4)
    if R is not None:
        H[:3, :3] = R.as_matrix() if isinstance(R, Rotation) else np.asarray(R, float)
    if t is not None:
        H[:3, 3] = np.asarray(t, float).reshape(3)
    return H


def invert(H: ArrayLike) -> np.ndarray:
    """Inverse of a rigid transform (or a stack of them), exact for rigid poses."""
    H = np.asarray(H, dtype=np.float64)
    R = H[..., :3, :3]
    t = H[..., :3, 3]
    out = np.zeros_like(H)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(H: ArrayLike, p: ArrayLike) -> np.ndarray:
    """Apply pose ``H`` (4x4) to points ``p`` of shape (..., 3)."""
    H = np.asarray(H, float)
    p = np.asarray(p, float)
    return p @ H[:3, :3].T + H[:3, 3]


def pose_from_xyz_rpy(xyz: ArrayLike, rpy: ArrayLike, degrees: bool = False) -> np.ndarray:
    """Pose from a translation (metres) and roll/pitch/yaw (extrinsic xyz; radians unless ``degrees``)."""
    return make_pose(Rotation.from_euler("xyz", rpy, degrees=degrees), xyz)


def pose_to_xyz_rpy(H: ArrayLike, degrees: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`pose_from_xyz_rpy`: (xyz in metres, rpy extrinsic xyz)."""
    H = np.asarray(H, float)
    return H[:3, 3].copy(), Rotation.from_matrix(H[:3, :3]).as_euler("xyz", degrees=degrees)


def pose_error(H_a: ArrayLike, H_b: ArrayLike) -> tuple[float, float]:
    """(translation error in metres, rotation error in radians) between two poses."""
    A, B = np.asarray(H_a, float), np.asarray(H_b, float)
    D = invert(A) @ B
    return float(np.linalg.norm(B[:3, 3] - A[:3, 3])), float(Rotation.from_matrix(D[:3, :3]).magnitude())
