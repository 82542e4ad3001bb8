"""Identified kinematics: a robot model whose joint placements carry calibrated corrections.

Parametrisation (product of exponentials on the URDF's joint placements): joint j's placement
``M_j`` (parent joint -> joint j at zero angle) becomes ``M_j @ Exp(delta_j)`` with
``delta_j = (dx, dy, dz, rx, ry, rz)`` (metres, rotation vector in radians, in joint j's frame
before its rotation). A rotation about joint j's own axis is its zero offset; translations and
the other rotations are link-length and twist errors. The calibration file's versioned
``kinematics`` section (schema ``oct6d.kinematics/1``) holds ``delta`` (n, 6), its 1-sigma and
which parameters were identified (the others stay 0: the data could not see them).

:func:`identified_robot` returns a :class:`robots.Robot` whose FK, Jacobians and numerical IK use
the corrected model; its closed-form IK solves the nominal OPW arm and refines every branch with
Newton steps on the corrected model (the corrections are sub-millimetre, 2-3 steps reach 1e-12).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import RobotInputError, bad_input
from .robot import LIMIT_TOL, Robot
from .typing import PathLike

KINEMATICS_SCHEMA = "oct6d.kinematics/1"

#: Names of the six correction components of a joint placement.
COMPONENTS = ("translation x", "translation y", "translation z", "rotation about x", "rotation about y",
              "rotation about z")

#: Largest plausible correction of one placement: beyond it the numbers are in the wrong unit
#: or belong to another robot (an uncalibrated IRB 120 is within ~1 mm and ~0.1 deg).
MAX_TRANSLATION = 5e-3
MAX_ROTATION = np.deg2rad(1.0)


def se3_exp(p: np.ndarray) -> np.ndarray:
    """(..., 4, 4) pose of twist-like p = (translation, rotation vector): R = Exp(r), t = translation."""
    p = np.asarray(p, float)
    H = np.zeros(p.shape[:-1] + (4, 4))
    H[..., :3, :3] = Rotation.from_rotvec(p[..., 3:].reshape(-1, 3)).as_matrix().reshape(p.shape[:-1] + (3, 3))
    H[..., :3, 3] = p[..., :3]
    H[..., 3, 3] = 1.0
    return H


@dataclass(frozen=True)
class KinematicCorrection:
    """Calibrated placement corrections of an arm (see the module docstring).

    robot : robot name. delta : (n, 6) corrections (m, rad). sigma : (n, 6) 1-sigma (NaN where not
    identified). identified : (n, 6) bool, the parameters the data determined.
    """

    robot: str
    delta: np.ndarray
    sigma: np.ndarray
    identified: np.ndarray

    def to_dict(self) -> dict:
        return {"schema": KINEMATICS_SCHEMA, "robot": self.robot, "parametrisation":
                "joint placement M_j @ Exp(dx, dy, dz, rx, ry, rz), metres and radians, joint j frame",
                "delta": self.delta.tolist(), "sigma": np.where(np.isfinite(self.sigma), self.sigma, -1.0).tolist(),
                "identified": self.identified.astype(bool).tolist()}

    @classmethod
    def from_dict(cls, d: Any, where: str = "kinematics") -> KinematicCorrection:
        if not isinstance(d, dict) or d.get("schema") != KINEMATICS_SCHEMA:
            got = d.get("schema") if isinstance(d, dict) else type(d).__name__
            raise bad_input(RobotInputError, f"{where}.schema", got, f"expected '{KINEMATICS_SCHEMA}'")
        try:
            delta = np.asarray(d["delta"], float)
            sigma = np.asarray(d.get("sigma", np.full(delta.shape, -1.0)), float)
            ident = np.asarray(d.get("identified", np.ones(delta.shape, bool)), bool)
        except (KeyError, TypeError, ValueError) as e:
            raise bad_input(RobotInputError, where, type(e).__name__, "give delta as n x 6 numbers") from None
        if delta.ndim != 2 or delta.shape[1] != 6 or sigma.shape != delta.shape or ident.shape != delta.shape \
                or not np.all(np.isfinite(delta)):
            raise bad_input(RobotInputError, f"{where}.delta", delta.shape, "give n x 6 finite corrections")
        t, r = np.abs(delta[:, :3]).max(), np.abs(delta[:, 3:]).max()
        if t > MAX_TRANSLATION or r > MAX_ROTATION:
            raise bad_input(RobotInputError, f"{where}.delta", f"{1e3 * t:.3g} mm / {np.rad2deg(r):.3g} deg",
                            f"placement corrections above {1e3 * MAX_TRANSLATION:g} mm or "
                            f"{np.rad2deg(MAX_ROTATION):g} deg are not calibration errors (wrong unit or robot?)")
        return cls(str(d.get("robot", "")), delta, np.where(sigma < 0, np.nan, sigma), ident)


def corrected_model(model: Any, delta: np.ndarray) -> Any:
    """A copy of the Pinocchio ``model`` with joint placements ``M_j @ Exp(delta_j)``."""
    import pinocchio as pin

    delta = np.asarray(delta, float)
    if delta.shape != (model.nq, 6):
        raise bad_input(RobotInputError, "kinematics.delta.shape", delta.shape,
                        f"the robot has {model.nq} joints: give ({model.nq}, 6)")
    out = pin.Model(model)
    for j in range(1, model.njoints):
        E = se3_exp(delta[j - 1])
        out.jointPlacements[j] = model.jointPlacements[j] * pin.SE3(E[:3, :3], E[:3, 3])
    return out


@dataclass(frozen=True)
class Chain:
    """A serial chain of revolute joints as arrays for fast batched FK (identification).

    placements : (n, 4, 4) nominal joint placements. axes : (n, 3) unit joint axes (joint frames).
    H_end : (4, 4) the end frame (flange) in the last joint's frame.
    """

    placements: np.ndarray
    axes: np.ndarray
    H_end: np.ndarray

    @classmethod
    def of(cls, robot: Robot, frame: str | None = None) -> Chain:
        """The chain of a :class:`robots.Robot` ending in ``frame`` (default its flange)."""
        import pinocchio as pin

        m = robot.model
        if not np.all(robot.revolute):
            raise bad_input(RobotInputError, "robot", robot.name, "kinematic identification needs revolute joints")
        P = np.array([m.jointPlacements[j].homogeneous for j in range(1, m.njoints)])
        axes = []
        for j in range(1, m.njoints):
            name = m.joints[j].shortname()
            axes.append(np.asarray(m.joints[j].extract().axis, float) if "Unaligned" in name
                        else np.eye(3)["XYZ".index(name[-1])])
        fr = m.frames[robot.frame_id(frame or robot.flange_frame)]
        if fr.parentJoint != m.njoints - 1:
            raise bad_input(RobotInputError, "frame", frame, "the end frame must ride on the last joint")
        return cls(P, np.array(axes), pin.SE3(fr.placement).homogeneous)

    def fk(self, Q: np.ndarray, delta: np.ndarray | None = None) -> np.ndarray:
        """(N, 4, 4) end-frame poses in RW at joints Q (N, n) with corrections ``delta`` (n, 6)."""
        Q = np.atleast_2d(Q)
        P = self.placements if delta is None else self.placements @ se3_exp(delta)
        H = np.broadcast_to(np.eye(4), (len(Q), 4, 4)).copy()
        for j in range(len(P)):
            R = np.eye(4)[None].repeat(len(Q), 0)
            R[:, :3, :3] = Rotation.from_rotvec(Q[:, j, None] * self.axes[j]).as_matrix()
            H = H @ P[j] @ R
        return H @ self.H_end


NEWTON_STEPS = 3


def _refine(robot, q: np.ndarray, H_end: np.ndarray, frame_id: int) -> np.ndarray:
    """Newton steps from ``q`` towards the frame pose ``H_end`` on ``robot``'s (corrected) model."""
    import pinocchio as pin

    m, d = robot.model, robot._data()
    target = pin.SE3(H_end[:3, :3], H_end[:3, 3])
    for _ in range(NEWTON_STEPS):
        pin.forwardKinematics(m, d, q)
        err = pin.log6(pin.updateFramePlacement(m, d, frame_id).actInv(target)).vector
        J = pin.computeFrameJacobian(m, d, q, frame_id, pin.LOCAL)
        q = q + np.linalg.lstsq(J, err, rcond=None)[0]
    return q


class IdentifiedRobot(Robot):
    """A :class:`robots.Robot` on identified kinematics; closed-form IK = nominal OPW + Newton.

    ``controller`` is the nominal robot: the model the robot controller itself computes with.
    Exports to the controller (RAPID robtargets) use it: joints solved on the identified model are
    written as the pose the controller's nominal model gives those joints (a compensated
    robtarget), so the controller's own IK returns the identified joints and the arm lands on the
    true pose. Joint targets (MoveAbsJ) need no compensation.
    """

    correction: KinematicCorrection
    controller: Robot

    @classmethod
    def wrap(cls, robot: Robot, correction: KinematicCorrection) -> IdentifiedRobot:
        """``robot`` (nominal) with ``correction`` applied; the nominal one is left unchanged."""
        if correction.robot and correction.robot != robot.name:
            raise bad_input(RobotInputError, "kinematics.robot", correction.robot,
                            f"the calibration identifies '{correction.robot}', not '{robot.name}'")
        import threading

        new = cls.__new__(cls)
        new.__dict__.update(robot.__dict__)  # the nominal robot's frozen state, then the corrected model
        new.__dict__.update(model=corrected_model(robot.model, correction.delta), correction=correction,
                            controller=robot, _scratch=threading.local(), _tables={}, _tables_lock=threading.Lock())
        return new

    def _opw_core(self, H, tool, seed):
        q, configs, count, reachable = super()._opw_core(H, tool, seed)
        H_fix = self._target_to_flange(tool) @ self._H_opw_flange
        fid = self.frame_id(self.opw_frame)
        for i in range(len(q)):
            kept = [(qk, configs[i, k]) for k in range(int(count[i]))
                    for qk in [_refine(self, q[i, k], H[i] @ H_fix, fid)]
                    if np.all((qk >= self.q_min - LIMIT_TOL) & (qk <= self.q_max + LIMIT_TOL))]
            for k, (qk, ck) in enumerate(kept):
                q[i, k], configs[i, k] = qk, ck
            q[i, len(kept):int(count[i])] = np.nan
            count[i] = len(kept)
        return q, configs, count, reachable

    def __repr__(self) -> str:
        return f"IdentifiedRobot({self.name!r}, joints={self.n})"


def load_calibrated(robot: Robot, calibration: PathLike | dict | KinematicCorrection) -> IdentifiedRobot:
    """``robot`` with the ``kinematics`` section of ``calibration`` (path, dict or KinematicCorrection)."""
    from .files import read_json

    if isinstance(calibration, KinematicCorrection):
        return IdentifiedRobot.wrap(robot, calibration)
    doc = calibration if isinstance(calibration, dict) else read_json(calibration, "calibration file", RobotInputError)
    if not isinstance(doc, dict) or doc.get("kinematics") is None:
        raise bad_input(RobotInputError, "calibration", str(calibration) if not isinstance(calibration, dict) else "dict",
                        "it has no 'kinematics' section: run 'oct6d calib arm DATASET' to identify the arm")
    return IdentifiedRobot.wrap(robot, KinematicCorrection.from_dict(doc["kinematics"]))


def model_for_calibration(robot: Robot, calibration: PathLike | dict) -> Robot:
    """The arm model a calibration file implies: ``robot`` on its identified kinematics when the file has a
    ``kinematics`` section (``oct6d calib arm``), else ``robot`` itself (a hand-eye calibration made on the
    nominal model)."""
    from .files import read_json

    doc = calibration if isinstance(calibration, dict) else read_json(calibration, "calibration file", RobotInputError)
    if isinstance(doc, dict) and doc.get("kinematics") is not None:
        return load_calibrated(robot, doc)
    return robot
