"""Demo stages 2-4: plan, export, check, simulate, stitch and evaluate sphere and tissue scans.

Composition only: every algorithm lives in planner/, sim/ or stitch/. Each stage writes its
files under its own folder and returns a dataclass of figures (SI units) and output paths; its
``to_dict`` is the stage's part of summary.json.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robots.errors import Oct6dError
from robots.files import atomic_write_json

from .demo_protocol import TissueProtocolResult, release_volumes

if TYPE_CHECKING:
    import trimesh

    from oct6d.demo_world import ArmModel, ArmModels, World
    from planner.coverage.roi import Roi
    from robots.cell import Cell
    from robots.tool import Tool
    from sim.phantoms import SceneObject
    from stitch.completeness import Completeness
    from stitch.evaluate import SphereFit

PAPER = {
    "sphere_dev_mean_mm": 0.13, "sphere_dev_sd_mm": 0.12,
    "radius_err_6d_mm": 0.35, "radius_err_3d_mm": 8.26,
    "sphere_volumes_6d": 35, "sphere_volumes_3d": 5,
    "tissue_volumes_6d": 65, "tissue_volumes_3d": 32,
}


@dataclass(frozen=True)
class ScanDemoConfig:
    """Sizes of the scan stages.

    oct_shape : (n_y, n_x, n_z) voxels of the simulated scan volumes (the FOV stays 10 x 10 x 2.66 mm).
    sphere_cap_deg : half-angle of the sphere cap to scan (the ROI), degrees.
    tissue_roi : (x, y) size (m) of the central tissue region to scan, or None for all of it.
    fuse_voxel : voxel (m) of the fused Zarr grid of the 6D sphere scan; None skips fusion.
    protocol_shape : (n_y, n_x, n_z) voxels of the volumes of the paper's own protocols
        (oct6d/demo_protocol.py).
    keep_volumes : keep every dataset's volumes; False deletes them once the dataset has been
        evaluated (poses, truth and results stay): 512^3 scans hold tens of GB.
    """

    oct_shape: tuple = (128, 128, 256)
    sphere_cap_deg: float = 45.0
    tissue_roi: tuple | None = (0.05, 0.04)
    fuse_voxel: float | None = 0.2e-3
    protocol_shape: tuple = (64, 64, 256)
    keep_volumes: bool = True
    seed: int = 7


def _spec(cfg: ScanDemoConfig, shape: tuple | None = None):
    """The scanner with ``shape`` (default ``cfg.oct_shape``) voxels over the paper's 10 x 10 x 2.66 mm."""
    from robots import OctSpec

    ny, nx, nz = shape or cfg.oct_shape
    return replace(OctSpec(), n_y=ny, n_x=nx, n_z=nz)


@dataclass(frozen=True)
class PlanFiles:
    """The files of one exported plan: plan.json, the RAPID program (.pgf first, then its modules; empty when
    none was written) and the feasibility report."""

    plan: str
    rapid: list[str]
    report_html: str


@dataclass(frozen=True)
class PlannedScan:
    """One plan of one strategy ("6d" or "translation") and its feasibility check.

    coverage_planned : planned share of the ROI by the feasibility report; roi_coverage : the plan's own
    ROI coverage (None when not computed); tour_vs_nn : tour cost over the nearest-neighbour tour's;
    min_clearance_m : smallest clearance along the trajectory (m).
    """

    strategy: str
    patches_total: int
    patches_planned: int
    unreachable: int
    coverage_planned: float | None
    feasible: bool
    cycle_time_s: float
    valid: bool
    min_clearance_m: float | None
    tour_vs_nn: float | None
    roi_coverage: float | None
    files: PlanFiles


@dataclass(frozen=True)
class SphereFigures:
    """A sphere fitted to stitched surface points: radius error against the true radius and the deviation from
    the fitted sphere (mean and sd of |distance|), m."""

    radius_error_m: float
    deviation_mean_m: float
    deviation_sd_m: float

    @classmethod
    def of(cls, fit: SphereFit, true_radius: float) -> SphereFigures:
        return cls(fit.radius_error(true_radius), fit.mean_abs, fit.sd_abs)


@dataclass(frozen=True)
class SphereScan:
    """One planned, simulated and stitched scan of the sphere (planned, exported and stitched on the identified
    arm).

    stitch : stitch.pipeline.stitch_scan's summary (with ``dataset_path``); cap_completeness : covered share
    of the scanned cap; plain_max : the paper's detector's sphere fit on the same data; nominal_arm : the same
    volumes placed with the nominal arm and the hand-eye H_og (oct6d's detector), None where not evaluated.
    """

    plan: PlannedScan
    stitch: dict
    cap_completeness: float
    plain_max: SphereFit
    true_radius: float
    nominal_arm: SphereFigures | None = None

    def to_dict(self) -> dict:
        return {**asdict(self.plan), "stitch": self.stitch, "cap_completeness": self.cap_completeness,
                "plain_max": self.plain_max.summary(self.true_radius),
                "nominal_arm": None if self.nominal_arm is None else asdict(self.nominal_arm)}


@dataclass(frozen=True)
class SphereStageResult:
    """Stage 2+3: the 6D and the 3D-translation scan of the sphere (radius in m, cap half-angle in degrees)."""

    radius_m: float
    cap_deg: float
    sixd: SphereScan
    translation: SphereScan

    def to_dict(self) -> dict:
        return {"radius_m": self.radius_m, "cap_deg": self.cap_deg, "6d": self.sixd.to_dict(),
                "translation": self.translation.to_dict()}


@dataclass(frozen=True)
class Placement:
    """Absolute placement error of stitched tissue points (mean distance to the true surface, m): in RW as
    placed, and relative to the board (placed through the board pose the calibration estimated; what board
    data determine, docs/calib.md)."""

    absolute_m: float
    board_frame_m: float


@dataclass(frozen=True)
class PlacementComparison:
    """The same tissue volumes placed with the nominal arm (hand-eye H_og) and with the identified arm."""

    nominal_arm: Placement
    identified_arm: Placement


@dataclass(frozen=True)
class TissueScan:
    """One planned, simulated and stitched scan of the tissue phantom (on the identified arm); completeness
    over the ROI; placement before and after identification."""

    plan: PlannedScan
    stitch: dict
    completeness: Completeness
    placement: PlacementComparison

    def to_dict(self) -> dict:
        return {**asdict(self.plan), "stitch": self.stitch, "completeness": self.completeness.summary(),
                "placement": asdict(self.placement)}


@dataclass(frozen=True)
class TissueStageResult:
    """Stage 4: the 6D and 3D-translation scans of the tissue ROI (area in m^2) and the paper's volume counts."""

    roi_area_m2: float
    sixd: TissueScan
    translation: TissueScan
    paper_counts: dict[str, TissueProtocolResult]

    def to_dict(self) -> dict:
        return {"roi_area_m2": self.roi_area_m2, "6d": self.sixd.to_dict(), "translation": self.translation.to_dict(),
                "paper_counts": {k: asdict(v) for k, v in self.paper_counts.items()}}


def plan_export_check(mesh: trimesh.Trimesh, roi: Roi, cell: Cell, tool: Tool, strategy: str, out: Path, name: str) -> tuple:
    """plan_coverage -> one bundle folder: plan.json, RAPID (.pgf/.mod) + waypoints, feasibility report.

    The demo runs no robot: a plan that is NOT FEASIBLE only for its coverage is still exported (its
    program header says so), so that the simulated acquisition can run along it.
    """
    from planner.api import plan_coverage
    from planner.bundle import export_bundle
    from planner.rapid import RapidOptions

    plan = plan_coverage(mesh, cell=cell, tool=tool, strategy=strategy, roi=roi)
    b = export_bundle(plan, out, robot=cell.robot, tool=tool, mesh=mesh, cell=cell, options=RapidOptions(name=name),
                      allow_infeasible=True, replace=True, title=f"oct6d feasibility: {name}")
    rep, plan_path = b.feasibility, b.plan
    files = PlanFiles(str(plan_path), [] if b.pgf is None else [str(b.pgf), *map(str, b.modules)],
                      str(b.report["report.html"]))
    info = PlannedScan(strategy, len(plan.patches), len(plan.order), len(plan.unreachable), rep.coverage,
                       bool(rep.feasible), float(plan.cycle_time), bool(plan.valid), rep.min_clearance_m,
                       plan.ordering.get("ratio"), (plan.coverage or {}).get("coverage"), files)
    return plan, plan_path, info


def simulate_and_stitch(phantom: str | SceneObject, plan_path: Path, arm: ArmModel, cfg: ScanDemoConfig, out: Path,
                        seed: int, world: World, fit_sphere: bool, true_radius: float | None = None,
                        fuse: bool = False) -> dict:
    """Simulate the acquisition along the plan's joint targets (the TRUE tool and robot of ``world``), stitch
    with ``arm`` (its forward kinematics of the recorded joints and its ESTIMATED H_og), and return the stitch
    summary."""
    from sim.datasets import write_scan_dataset
    from stitch.pipeline import StitchOptions, stitch_scan

    ds = write_scan_dataset(out / "dataset", phantom, str(plan_path), spec=_spec(cfg), tool=world.tool,
                            noise=world.noise, seed=seed, overwrite=True)
    opts = StitchOptions(fit_sphere=fit_sphere, true_radius=true_radius, fuse=fuse,
                         voxel=cfg.fuse_voxel or 50e-6)
    summary = stitch_scan(ds, arm.tool.H_og, out / "stitched", opts, robot=arm.robot)
    summary["dataset_path"] = str(ds)
    return summary


def _surface_points(path: str | Path) -> np.ndarray:
    """(N, 3) points (m, RW) of a stitched surface PLY (stitch writes a point cloud)."""
    import trimesh

    cloud = trimesh.load(str(path))
    if not isinstance(cloud, (trimesh.PointCloud, trimesh.Trimesh)):
        raise Oct6dError(f"{path} holds a {type(cloud).__name__}, not the stitched surface points")
    return np.asarray(cloud.vertices)


def placed_surface(dataset: str | Path, arm: ArmModel, min_ratio: float | None = None) -> np.ndarray:
    """(N, 3) surface points (RW, m) of a scan dataset's volumes placed with ``arm`` (its forward kinematics of
    the recorded joints and its H_og); min_ratio : the detector's validity threshold (None: stitch's default,
    0: the paper's plain maximum per A-scan)."""
    from robots.dataset import read_dataset
    from stitch.io import extract_surfaces, placed_volumes
    from stitch.pipeline import StitchOptions

    ds = read_dataset(dataset)
    ratio = StitchOptions().min_ratio if min_ratio is None else min_ratio
    pts, _ = extract_surfaces(placed_volumes(ds, arm.tool.H_og, robot=arm.robot), ds.oct.shape, min_ratio=ratio)
    return pts.points


def _placement(points: np.ndarray, mesh: trimesh.Trimesh, faces: np.ndarray, arms: ArmModels, arm: ArmModel,
               absolute_m: float | None = None) -> Placement:
    """Placement errors of ``points`` placed with ``arm``: in RW (``absolute_m`` when already measured) and
    through the board."""
    from robots.transforms import transform_points
    from stitch.completeness import surface_completeness

    if absolute_m is None:
        absolute_m = surface_completeness(points, mesh, faces).absolute_error_mean_m
    board = transform_points(arms.to_board_frame(arm), points)
    return Placement(float(absolute_m), float(surface_completeness(board, mesh, faces).absolute_error_mean_m))


def sphere_stage(cell: Cell, arms: ArmModels, world: World, cfg: ScanDemoConfig, out: Path,
                 log: Callable[[str], None] = print) -> SphereStageResult:
    """Stage 2+3: 6D and 3D-translation scans of the 50 mm sphere, planned, exported and stitched on the
    identified arm; the 6D volumes also placed with the nominal arm."""
    from planner.coverage.roi import roi_sphere
    from sim.phantoms import sphere_phantom
    from stitch.evaluate import angular_coverage, fit_sphere

    phantom = sphere_phantom(0.05, site=cell.object_site)
    assert phantom.sphere is not None  # a sphere phantom records its centre and radius
    centre, radius = phantom.sphere
    top = np.asarray(centre, float) + [0, 0, radius]
    cap = np.deg2rad(cfg.sphere_cap_deg)
    roi = roi_sphere(phantom.mesh, top, 2 * radius * np.sin(cap / 2))
    arm = arms.identified
    scans = []
    for k, strategy in enumerate(("6d", "translation")):
        d = out / f"sphere_{strategy}"
        log(f"  sphere, {strategy}: planning on the identified arm")
        plan, plan_path, info = plan_export_check(phantom.mesh, roi, replace(cell, robot=arm.robot), arm.tool,
                                                  strategy, d / "plan", f"sphere_{strategy}")
        log(f"  sphere, {strategy}: {info.patches_planned} scan poses, cycle {info.cycle_time_s:.0f} s; "
            "simulating and stitching")
        st = simulate_and_stitch("sphere", plan_path, arm, cfg, d, cfg.seed + k, world, True, radius,
                                 fuse=(strategy == "6d" and cfg.fuse_voxel is not None))
        pts = _surface_points(st["files"]["surface_ply"])
        nominal = None
        if strategy == "6d":
            nominal = SphereFigures.of(fit_sphere(placed_surface(st["dataset_path"], arms.nominal)), radius)
        scans.append(SphereScan(info, st, angular_coverage(pts, centre, radius, cap),
                                fit_sphere(placed_surface(st["dataset_path"], arm, min_ratio=0.0)), float(radius),
                                nominal))
        release_volumes(st["dataset_path"], cfg.keep_volumes)
    return SphereStageResult(float(radius), float(cfg.sphere_cap_deg), scans[0], scans[1])


def tissue_stage(cell: Cell, arms: ArmModels, world: World, cfg: ScanDemoConfig, out: Path,
                 log: Callable[[str], None] = print) -> TissueStageResult:
    """Stage 4: 6D and 3D-translation scans of the freeform tissue phantom (the paper's Fig. 5), planned,
    exported and stitched on the identified arm; the placement also with the nominal arm."""
    from planner.coverage.roi import roi_box, roi_visible_from_above
    from sim.phantoms import tissue_phantom
    from stitch.completeness import surface_completeness

    from .demo_protocol import tissue_protocol_stage

    phantom = tissue_phantom(cfg.seed, site=cell.object_site)
    mesh = phantom.mesh
    if cfg.tissue_roi is None:
        roi = roi_visible_from_above(mesh)
    else:
        c = np.asarray(cell.object_site, float)
        half = np.asarray(cfg.tissue_roi, float) / 2
        roi = roi_box(mesh, [c[0] - half[0], c[1] - half[1], c[2] + 0.003], [c[0] + half[0], c[1] + half[1], 1.0])
    faces = np.flatnonzero(roi.mask(len(mesh.faces)))
    roi_area = float(roi.area(mesh))
    arm = arms.identified
    scans = []
    for k, strategy in enumerate(("6d", "translation")):
        d = out / f"tissue_{strategy}"
        log(f"  tissue, {strategy}: planning on the identified arm")
        plan, plan_path, info = plan_export_check(mesh, roi, replace(cell, robot=arm.robot), arm.tool, strategy,
                                                  d / "plan", f"tissue_{strategy}")
        log(f"  tissue, {strategy}: {info.patches_planned} scan poses; simulating and stitching")
        st = simulate_and_stitch(phantom, plan_path, arm, cfg, d, cfg.seed + 10 + k, world, False)
        pts = _surface_points(st["files"]["surface_ply"])
        comp = surface_completeness(pts, mesh, faces, align=True)
        placement = PlacementComparison(
            _placement(placed_surface(st["dataset_path"], arms.nominal), mesh, faces, arms, arms.nominal),
            _placement(pts, mesh, faces, arms, arm, comp.absolute_error_mean_m))
        scans.append(TissueScan(info, st, comp, placement))
        release_volumes(st["dataset_path"], cfg.keep_volumes)
    c = np.asarray(cell.object_site, float)
    region = cfg.tissue_roi or tuple(np.ptp(mesh.bounds[:, :2], axis=0) - 0.01)
    counts = tissue_protocol_stage(phantom, faces, c[:2], region, world, arm, _spec(cfg, cfg.protocol_shape),
                                   out / "paper_counts", cfg.seed, log=log, keep_volumes=cfg.keep_volumes)
    return TissueStageResult(roi_area, scans[0], scans[1], counts)


def write_json(path: Path, obj: Any) -> None:
    """Atomic JSON write (numpy-aware; NaN stays NaN, as the demo's summary always had it)."""
    atomic_write_json(path, obj, keep_nonfinite=True)
