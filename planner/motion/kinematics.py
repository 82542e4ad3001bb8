"""Batched forward kinematics in numpy, from a Pinocchio model's constant joint placements.

Pinocchio computes one configuration per call; the planner's dense checks (1 ms samples of a timed
trajectory, certification of continuous motion) need thousands at once. :func:`joint_placements` gives
every joint's pose for N configurations, and :class:`ProbeKinematics` the position, linear Jacobian and
speed of a point fixed to the flange (the OCT frame origin), by numba kernels (compiled once, cached on
disk) that chain the constant placements one configuration at a time, about 0.1 us per joint.
Revolute joints about their own x, y or z axis only (others are refused).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from ..errors import PlanInputError, bad_input

if TYPE_CHECKING:
    from robots.typing import ArrayLike


@dataclass
class JointTables:
    """The robot's constant kinematics for batched forward kinematics (per joint, 0-based)."""

    axes: np.ndarray                  # (n, 3) unit rotation axis of each joint in its own frame
    axis_names: list[str]             # "X", "Y" or "Z" per joint
    parents: list[int]                # parent joint of each joint, -1 for the base
    placements: list[np.ndarray]      # (4, 4) placement of each joint in its parent joint's frame
    frame_joint: dict[str, tuple[int, np.ndarray]]  # frame -> (joint moving it, placement in that joint)


def joint_tables(model: Any, frame_ids: dict[str, int]) -> JointTables:
    """Joint axes, parents and placements of a Pinocchio model with revolute x/y/z joints (others are refused),
    and the placement of each frame in ``frame_ids`` in the joint moving it."""
    axes = []
    for j in range(1, model.njoints):
        kind = model.joints[j].shortname()
        if kind not in ("JointModelRX", "JointModelRY", "JointModelRZ"):
            raise bad_input(PlanInputError, f"robot joint {model.names[j]}", kind,
                            "the planner handles revolute joints about x, y or z")
        axes.append(np.eye(3)["XYZ".index(kind[-1])])
    joints = range(1, model.njoints)
    frame_joint = {}
    for ln, fid in frame_ids.items():
        f = model.frames[fid]
        frame_joint[ln] = (int(f.parentJoint) - 1, np.array(f.placement.homogeneous))
    return JointTables(np.array(axes), [model.joints[j].shortname()[-1] for j in joints],
                       [int(model.parents[j]) - 1 for j in joints],
                       [np.array(model.jointPlacements[j].homogeneous) for j in joints], frame_joint)


@njit(cache=True)
def _chain(Q, placements, parents, axis, out):  # pragma: no cover - compiled
    """out[n, j] = pose in RW of joint j at configuration Q[n] (see :func:`joint_placements`)."""
    N, nj = Q.shape
    for n in range(N):
        for j in range(nj):
            jp = placements[j]
            p = parents[j]
            o = out[n, j]
            if p < 0:
                for r in range(3):
                    for k in range(4):
                        o[r, k] = jp[r, k]
            else:
                P = out[n, p]
                for r in range(3):
                    for k in range(4):
                        o[r, k] = P[r, 0] * jp[0, k] + P[r, 1] * jp[1, k] + P[r, 2] * jp[2, k]
                    o[r, 3] += P[r, 3]
            o[3, 0] = 0.0
            o[3, 1] = 0.0
            o[3, 2] = 0.0
            o[3, 3] = 1.0
            # the joint's own turn about its axis mixes the two other columns
            b = (axis[j] + 1) % 3
            d = (axis[j] + 2) % 3
            c, s_ = np.cos(Q[n, j]), np.sin(Q[n, j])
            for r in range(3):
                cb, cd = o[r, b], o[r, d]
                o[r, b] = c * cb + s_ * cd
                o[r, d] = c * cd - s_ * cb


def _kernel_tables(tables: JointTables) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(placements (n, 4, 4), parents (n,), axis index 0/1/2 (n,)) as contiguous arrays for the kernels."""
    return (np.ascontiguousarray(np.array(tables.placements, float)), np.asarray(tables.parents, np.int64),
            np.array(["XYZ".index(a) for a in tables.axis_names], np.int64))


def joint_placements(tables: JointTables, Q: ArrayLike) -> np.ndarray:
    """Pose in RW of every joint frame for N configurations: Q (N, n) rad -> (N, n, 4, 4)."""
    Q = np.ascontiguousarray(np.atleast_2d(np.asarray(Q, float)))
    placements, parents, axis = _kernel_tables(tables)
    out = np.empty((len(Q), len(parents), 4, 4))
    _chain(Q, placements, parents, axis, out)
    return out


@njit(cache=True)
def _frames(oMi, joint, placement, out):  # pragma: no cover - compiled
    """out[n, k] = oMi[n, joint[k]] @ placement[k] (placement[k] itself where joint[k] < 0)."""
    for n in range(oMi.shape[0]):
        for k in range(joint.shape[0]):
            B = placement[k]
            o = out[n, k]
            if joint[k] < 0:
                o[:, :] = B
                continue
            A = oMi[n, joint[k]]
            for r in range(3):
                for c in range(4):
                    o[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]
                o[r, 3] += A[r, 3]
            o[3, :] = B[3, :]


def frame_poses(tables: JointTables, Q: ArrayLike, joint: ArrayLike, placement: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(joint poses (N, n, 4, 4), frame poses (N, K, 4, 4)) in RW for N configurations Q (N, n) rad, of K frames
    fixed to joints ``joint`` (K,) (-1: the base) at ``placement`` (K, 4, 4) in them."""
    oMi = joint_placements(tables, Q)
    placement = np.ascontiguousarray(np.asarray(placement, float))
    out = np.empty((len(oMi), len(placement), 4, 4))
    _frames(oMi, np.asarray(joint, np.int64), placement, out)
    return oMi, out


@njit(cache=True)
def _probe(Q, dQ, placements, parents, axis, joint, H, moves, points, speeds):  # pragma: no cover - compiled
    """points[n] = position of the point H (4x4 in joint ``joint``'s frame) at Q[n]; speeds[n] = |J(Q[n]) dQ[n]|
    (skipped when dQ has no rows)."""
    N, nj = Q.shape
    M = np.empty((1, nj, 4, 4))
    for n in range(N):
        _chain(Q[n:n + 1], placements, parents, axis, M)
        F = M[0, joint]
        for r in range(3):
            points[n, r] = F[r, 0] * H[0, 3] + F[r, 1] * H[1, 3] + F[r, 2] * H[2, 3] + F[r, 3]
        if dQ.shape[0] == 0:
            continue
        vx = vy = vz = 0.0
        for j in range(nj):
            if not moves[j]:
                continue
            z = M[0, j, :3, axis[j]]
            dx = points[n, 0] - M[0, j, 0, 3]
            dy = points[n, 1] - M[0, j, 1, 3]
            dz = points[n, 2] - M[0, j, 2, 3]
            w = dQ[n, j]
            vx += w * (z[1] * dz - z[2] * dy)
            vy += w * (z[2] * dx - z[0] * dz)
            vz += w * (z[0] * dy - z[1] * dx)
        speeds[n] = np.sqrt(vx * vx + vy * vy + vz * vz)


class ProbeKinematics:
    """Pose, position, linear Jacobian and speed of a frame fixed to the flange (e.g. the OCT frame), batched.

    robot : robots.Robot; H_og : (4, 4) pose of the point's frame in the flange frame (only its origin counts).
    ``kin(q)`` is the (3, 6) Jacobian (m/rad) at one configuration, ``kin(Q)`` the (N, 3, 6) ones at Q (N, 6).
    """

    def __init__(self, robot, H_og):
        model = robot.model
        self._tables = joint_tables(model, {"flange": model.getFrameId(robot.flange_frame)})
        pj, Hf = self._tables.frame_joint["flange"]
        if pj < 0:
            raise bad_input(PlanInputError, "robot flange frame", robot.flange_frame, "no joint moves it: not an arm")
        self._joint, self._H = pj, Hf @ np.asarray(H_og, float)
        up, j = set(), pj
        while j >= 0:
            up.add(j)
            j = self._tables.parents[j]
        self._moves = np.array([j in up for j in range(len(self._tables.axes))], bool)
        self._kernel = _kernel_tables(self._tables)

    def poses(self, Q: ArrayLike) -> np.ndarray:
        """Q (N, 6) rad -> (N, 4, 4) poses in RW of the point's frame (``H_og`` on the flange)."""
        return frame_poses(self._tables, Q, [self._joint], self._H[None])[1][:, 0]

    def points(self, Q: ArrayLike) -> np.ndarray:
        """Q (N, 6) rad -> (N, 3) positions (m) of the point in RW."""
        return self.points_speeds(Q)[0]

    def points_speeds(self, Q: ArrayLike, dQ: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(positions (N, 3) m, speeds (N,) m/s) of the point at joint positions Q (N, 6) rad and rates dQ (N, 6)
        rad/s, one kinematics pass for both (without dQ the speeds are empty)."""
        Q = np.ascontiguousarray(np.atleast_2d(np.asarray(Q, float)))
        dQ = np.zeros((0, Q.shape[1])) if dQ is None else np.ascontiguousarray(np.atleast_2d(np.asarray(dQ, float)))
        if len(dQ) and dQ.shape != Q.shape:
            raise bad_input(PlanInputError, "dQ.shape", dQ.shape, f"give one joint rate per configuration {Q.shape}")
        points, speeds = np.empty((len(Q), 3)), np.empty(len(dQ))
        placements, parents, axis = self._kernel
        _probe(Q, dQ, placements, parents, axis, self._joint, self._H, self._moves, points, speeds)
        return points, speeds

    def __call__(self, q) -> np.ndarray:
        q = np.asarray(q, float)
        oMi = joint_placements(self._tables, np.atleast_2d(q))
        p = (oMi[:, self._joint] @ self._H)[:, :3, 3]
        z = np.einsum("njab,jb->nja", oMi[:, :, :3, :3], self._tables.axes)
        J = np.cross(z, p[:, None, :] - oMi[:, :, :3, 3]) * self._moves[None, :, None]
        J = np.transpose(J, (0, 2, 1))
        return J[0] if q.ndim == 1 else J

    def angular_speeds(self, Q: ArrayLike, dQ: ArrayLike) -> np.ndarray:
        """(N,) angular speed (rad/s) of the flange (and of the point's frame) for Q (N, 6) rad, dQ (N, 6) rad/s."""
        Q = np.atleast_2d(np.asarray(Q, float))
        dQ = np.atleast_2d(np.asarray(dQ, float))
        oMi = joint_placements(self._tables, Q)
        z = np.einsum("njab,jb->nja", oMi[:, :, :3, :3], self._tables.axes) * self._moves[None, :, None]
        return np.linalg.norm(np.einsum("nja,nj->na", z, dQ), axis=1)

    def speeds(self, Q: ArrayLike, dQ: ArrayLike) -> np.ndarray:
        """(N,) speed (m/s) of the point for joint positions Q (N, 6) rad and rates dQ (N, 6) rad/s."""
        Q = np.atleast_2d(np.asarray(Q, float))
        dQ = np.atleast_2d(np.asarray(dQ, float))
        if len(Q) == 0:
            return np.zeros(0)
        return self.points_speeds(Q, dQ)[1]
