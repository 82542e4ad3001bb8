"""The demo's simulated physical set-up, shared by its stages, and the arm models the stages work with."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from robots import Robot, Tool
    from sim.robot_noise import RobotNoise


@dataclass(frozen=True)
class World:
    """The simulated physical set-up: the true tool (H_og, H_cg) and the true robot (noise model)."""

    tool: Tool
    noise: RobotNoise


@dataclass(frozen=True)
class ArmModel:
    """One model of the arm with the calibration estimated on it.

    name : "nominal" (the arm's URDF with the hand-eye H_og, H_cg) or "identified" (the identified kinematics
    with the joint solve's H_og, H_cg). robot : the kinematics the stages solve IK and place volumes with.
    tool : H_og, H_cg (m). H_board_rw : the calibration board's pose in RW as that calibration estimated it.
    """

    name: str
    robot: Robot
    tool: Tool
    H_board_rw: np.ndarray


@dataclass(frozen=True)
class ArmModels:
    """The two models of the demo's one physical arm: before and after identification.

    The scan stages plan, export and stitch with ``identified`` and also place the same volumes with
    ``nominal`` for the before/after figures. board_rw_true : the board's TRUE pose in RW (4x4, m), used only
    to evaluate placements relative to the board (what board data determine, docs/calib.md).
    """

    nominal: ArmModel
    identified: ArmModel
    board_rw_true: np.ndarray

    def to_board_frame(self, arm: ArmModel) -> np.ndarray:
        """(4, 4) map of RW points placed with ``arm`` into the true RW through the board: the pose of
        anything relative to the board as ``arm``'s calibration estimated it, put on the true board."""
        from robots.transforms import invert

        return self.board_rw_true @ invert(arm.H_board_rw)
