"""planner: surface mesh -> coverage patches -> poses, order, collision-free timed plan -> RAPID.

Subpackages: :mod:`planner.coverage` (meshes, ROIs, patch layouts, coverage by ray casting) and
:mod:`planner.motion` (collision world, reach, ordering, transitions, timing, validation);
:mod:`planner.api` composes them into :func:`plan_coverage`; :mod:`planner.plan` is its result and file.
"""

from .api import PlanInvalidError, plan_coverage
from .bundle import Bundle, export_bundle
from .coverage import (
    DEFAULT_DEPTH_OFFSET,
    CoverageReport,
    Patch,
    PatchSet,
    Roi,
    UncoveredRegion,
    check_mesh,
    clean_mesh,
    load_mesh,
    mesh_from_rgbd,
    roi_box,
    roi_from_faces,
    roi_from_mask,
    roi_sphere,
    roi_visible_from_above,
    sample_patches,
    verify_poses,
)
from .coverage.overlap import PlacementError, auto_overlap
from .errors import PlanError, PlanInputError
from .export import plan_waypoints, read_waypoints, write_waypoints
from .losses import Infeasibility, Loss, LossReason, Reason
from .motion import CollisionWorld, JointTrajectory, PlannedPose, ValidationReport, validate_trajectory
from .plan import PLAN_SCHEMA, CoveragePlan, PlannedPatch, load_plan, save_plan
from .rapid import (
    AcquisitionHook,
    RapidOptions,
    RapidSyntaxError,
    check_module,
    check_program,
    read_rapid,
    render_rapid,
    robconf,
    round_trip,
    sanitize_identifier,
    solve_robtarget,
    write_rapid,
)
from .report import FeasibilityReport, feasibility_report, write_report
from .settings import CollisionSettings, MotionLimits, PoseSetSettings, TimingSettings

__all__ = [
    "Bundle",
    "export_bundle",
    "PlanError",
    "PlanInputError",
    "load_mesh",
    "clean_mesh",
    "check_mesh",
    "mesh_from_rgbd",
    "Roi",
    "roi_box",
    "roi_from_faces",
    "roi_from_mask",
    "roi_sphere",
    "roi_visible_from_above",
    "Patch",
    "PatchSet",
    "CoverageReport",
    "UncoveredRegion",
    "sample_patches",
    "DEFAULT_DEPTH_OFFSET",
    "verify_poses",
    "AcquisitionHook",
    "RapidOptions",
    "render_rapid",
    "robconf",
    "sanitize_identifier",
    "write_rapid",
    "read_rapid",
    "round_trip",
    "solve_robtarget",
    "RapidSyntaxError",
    "check_module",
    "check_program",
    "plan_waypoints",
    "write_waypoints",
    "read_waypoints",
    "FeasibilityReport",
    "feasibility_report",
    "write_report",
    "CoveragePlan",
    "PlannedPatch",
    "PLAN_SCHEMA",
    "load_plan",
    "save_plan",
    "JointTrajectory",
    "CollisionWorld",
    "PlannedPose",
    "PlanInvalidError",
    "plan_coverage",
    "ValidationReport",
    "validate_trajectory",
    "Loss",
    "LossReason",
    "Infeasibility",
    "Reason",
    "CollisionSettings",
    "MotionLimits",
    "PoseSetSettings",
    "TimingSettings",
    "PlacementError",
    "auto_overlap",
]
