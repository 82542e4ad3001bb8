"""Why the planner loses a patch or a piece of surface: one enum of reasons for all of planner/.

Face-level reasons say why one A-scan does not see the surface validly (coverage); patch-level
reasons say why no pose of a patch's pose set can be used (reach, collision, motion). A
:class:`Loss` is a reason with the evidence taken over the whole pose set: the colliding pair,
the joint at its limit, how far out of reach.

A plan as a whole is judged in the same terms: :class:`Infeasibility` is the kind of a reason a
plan is NOT FEASIBLE (:func:`planner.feasibility_report`) or may not be exported
(:func:`planner.plan_checks.plan_problems`); a :class:`Reason` is that kind with its message.
"""
from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass


class LossReason(str, enum.Enum):
    """A reason the planner loses surface (the value is the text shown to users)."""

    # face level: the A-scan through a face (see planner.coverage.visibility)
    NO_SURFACE = "no surface under the A-scan"
    OCCLUDED = "occluded by other surface"
    ABOVE_WINDOW = "above the depth window"
    BELOW_WINDOW = "below the depth window"
    INCIDENCE = "incidence above the limit"
    BACKFACE = "surface faces away from the probe"
    OUTSIDE = "in no patch footprint"
    # patch level: no pose of the patch's pose set works
    DEPTH_WINDOW = "no pose keeps the footprint in the depth window"
    OUT_OF_REACH = "out of reach"
    JOINT_LIMIT = "joint limit"
    SINGULAR = "singular"
    COLLISION = "collision"
    APPROACH = "no free approach along the beam"
    TRANSITION = "transition failed"

    def __str__(self) -> str:
        return self.value

    @classmethod
    def parse(cls, text: str) -> LossReason:
        """The reason whose text ``text`` starts with (plan files store the text, maybe with details)."""
        for r in sorted(cls, key=lambda r: -len(r.value)):
            if str(text).startswith(r.value):
                return r
        if str(text).startswith("joint limits"):
            return cls.JOINT_LIMIT
        raise ValueError(f"unknown loss reason {text!r}")


#: patch-level reasons, in the order a pose passes the checks (reach.py reports the furthest one)
PATCH_REASONS = (LossReason.DEPTH_WINDOW, LossReason.OUT_OF_REACH, LossReason.JOINT_LIMIT, LossReason.SINGULAR,
                 LossReason.COLLISION, LossReason.APPROACH, LossReason.TRANSITION)


@dataclass(frozen=True)
class Loss:
    """Why a patch is not planned, with its evidence.

    reason : the :class:`LossReason`.
    detail : what exactly, in words (e.g. "tool/scanhead_lens vs object", "joint 5 at +120.0 deg").
    pair : the colliding pair of bodies (collision), else None.
    joint : the joint (1-based) at its limit (joint limit), else None.
    distance : how far out of reach (m) for "out of reach", else None.
    """

    reason: LossReason
    detail: str = ""
    pair: tuple[str, str] | None = None
    joint: int | None = None
    distance: float | None = None

    def __str__(self) -> str:
        return self.reason.value + (f" ({self.detail})" if self.detail else "")

    def to_dict(self) -> dict:
        return {"reason": self.reason.value, "detail": self.detail,
                "pair": None if self.pair is None else list(self.pair), "joint": self.joint,
                "distance_m": self.distance}

    @classmethod
    def from_dict(cls, d: dict | str) -> Loss:
        """Inverse of :meth:`to_dict`; a plain string (older plan files) is read as the reason."""
        if isinstance(d, str):
            return cls(LossReason.parse(d))
        pair = d.get("pair")
        return cls(LossReason.parse(d["reason"]), str(d.get("detail", "")), None if pair is None else tuple(pair),
                   None if d.get("joint") is None else int(d["joint"]),
                   None if d.get("distance_m") is None else float(d["distance_m"]))


def count_by_reason(losses: Iterable[Loss]) -> dict[str, int]:
    """{reason text: count} of an iterable of :class:`Loss`, most frequent first."""
    out: dict[str, int] = {}
    for loss in losses:
        out[loss.reason.value] = out.get(loss.reason.value, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


class Infeasibility(str, enum.Enum):
    """The kind of a reason a plan is NOT FEASIBLE or is not exported (the value is a stable code for files).

    The message of its :class:`Reason` says what exactly (figures, patch ids, joints).
    """

    # the verdict of planner.report.feasibility_report
    NO_REACHABLE_PATCH = "no_reachable_patch"
    VALIDATION_FAILED = "validation_failed"
    COVERAGE_BELOW_REQUIRED = "coverage_below_required"
    UNREACHABLE_PATCHES = "unreachable_patches"
    JOINT_LIMITS = "joint_limits"
    APPROACH_RETRACT = "approach_retract"
    # the re-validation of a plan before export (planner.plan_checks)
    DWELL = "dwell"
    SCAN_TIMES = "scan_times"
    NO_JOINT_SOLUTION = "no_joint_solution"
    PATCH_JOINT_LIMITS = "patch_joint_limits"
    NO_TRAJECTORY = "no_trajectory"
    TRAJECTORY_JOINT_LIMITS = "trajectory_joint_limits"
    VELOCITY_LIMIT = "velocity_limit"
    ACCELERATION_LIMIT = "acceleration_limit"
    NO_APPROACH_RECORD = "no_approach_record"
    APPROACH_RECORD_SHAPE = "approach_record_shape"
    APPROACH_JOINT_LIMITS = "approach_joint_limits"
    OFF_HOME_OR_APPROACH = "off_home_or_approach"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Reason:
    """One reason a plan is NOT FEASIBLE or is not exported: its kind and the message shown to users."""

    kind: Infeasibility
    message: str

    def __str__(self) -> str:
        return self.message
