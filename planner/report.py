"""Offline feasibility report of a coverage plan: figures, verdict, self-contained HTML.

:func:`feasibility_report` answers "can this scan run?" from a validated
:class:`planner.plan.CoveragePlan` with no hardware: coverage of the ROI by the
*planned* patches, reachable patches and why the others are not, the minimum
clearance to the object (from the plan's independent validation), joint-limit
margins along the trajectory, cycle time (motion + acquisition) and the data
volume to expect (one uint8 volume of ``n_y * n_x * n_z`` bytes per patch:
512^3 = 128 MiB). Each reason of a NOT FEASIBLE verdict has its kind
(:class:`planner.losses.Infeasibility`, ``FeasibilityReport.reason_codes``) beside its message.

:func:`write_report` writes ``report.html`` (no network needed: a small
hand-written canvas viewer and the PNG figures are embedded; no WebGL, so it
renders anywhere, headless browsers included), ``coverage.png`` (mesh coloured
by how many planned patches see each face), ``joints.png`` (joint trajectories
against their limits) and ``report.json``.
"""
from __future__ import annotations

import base64
import html
import io
import json
import math
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robots.files import atomic_write_bytes

from .cycle import CycleParts, cycle_parts
from .errors import PlanInputError, bad_input
from .losses import Infeasibility, Reason
from .plan import CoveragePlan

if TYPE_CHECKING:
    import trimesh

    from robots.cell import Cell
    from robots.robot import Robot
    from robots.scanhead import OctSpec
    from robots.tool import Tool
    from robots.typing import PathLike

#: Default coverage (fraction of the ROI area seen by planned patches) a feasible scan must reach.
DEFAULT_MIN_COVERAGE = 0.95
#: Faces kept in the HTML 3D view (the mesh is decimated above this).
VIEW_FACES = 6000


@dataclass
class FeasibilityReport:
    """Can the plan run, and what will it cost.

    feasible : validation passed, at least one patch planned, coverage >= min_coverage.
    reasons : why not feasible, in words (empty when feasible); reason_codes : the
        :class:`planner.losses.Infeasibility` kind of each reason, in the same order (``typed_reasons``
        pairs them as :class:`planner.losses.Reason`).
    coverage : fraction of the ROI area seen validly by the planned patches (None without a mesh
        and ROI area); coverage_all_patches : the same for every sampled patch (from planning).
    patches_total, patches_planned ; unreachable : [{"id", "reason", "detail"}] (detail: the evidence, e.g.
        the colliding pair) ; unreachable_by_reason : {reason: n} ; lost_area_m2_by_reason : {reason: m^2}
        of ROI area no planned patch sees, from the pose-set search (empty when unknown).
    min_clearance_m : smallest true clearance robot/tool <-> object (scan poses and motion), from the
        plan's validation; min_clearance_scan_m, min_clearance_motion_m separately.
    joint_margin_rad : (6,) smallest distance to [q_min, q_max] per joint along the trajectory.
    cycle_time_s = motion_time_s + acquisition_time_s; motion_time_s = transition_time_s (home -> approach points
        -> home) + approach_time_s + retract_time_s (along the beam, planner.cycle).
    home_rad : (6,) where the motion starts and ends, None for a plan without a home / approach record;
        approach_distance_m : how far back along the beam each scan pose is approached from and retracted to.
    beam_segments : [BeamSegment.to_dict()] one per planned patch in visiting order (times, valid, problems), each
        re-checked on the trajectory; beam_segments_valid of beam_segments_total are on the beam line.
    data_bytes : expected raw volume data (uint8, one volume per planned patch).
    """

    feasible: bool
    reasons: list
    coverage: float | None
    coverage_all_patches: float | None
    min_coverage: float
    patches_total: int
    patches_planned: int
    unreachable: list
    unreachable_by_reason: dict
    min_clearance_m: float | None
    min_clearance_scan_m: float | None
    min_clearance_motion_m: float | None
    joint_margin_rad: list
    cycle_time_s: float
    motion_time_s: float
    acquisition_time_s: float
    data_bytes: int
    validation_valid: bool
    validation_failures: list = field(default_factory=list)
    lost_area_m2_by_reason: dict = field(default_factory=dict)
    home_rad: list | None = None
    approach_distance_m: float | None = None
    transition_time_s: float = float("nan")
    approach_time_s: float = 0.0
    retract_time_s: float = 0.0
    beam_segments: list = field(default_factory=list)
    beam_segments_valid: int = 0
    beam_segments_total: int = 0
    reason_codes: list = field(default_factory=list)

    def __post_init__(self) -> None:
        if len(self.reason_codes) != len(self.reasons):
            raise ValueError(f"{len(self.reason_codes)} reason codes for {len(self.reasons)} reasons: give the "
                             "planner.losses.Infeasibility kind of every reason")
        self.reason_codes = [Infeasibility(k) for k in self.reason_codes]

    @property
    def typed_reasons(self) -> list[Reason]:
        """The reasons with their kinds, as :class:`planner.losses.Reason` (``str()`` of one is its message)."""
        return [Reason(k, m) for k, m in zip(self.reason_codes, self.reasons)]

    @property
    def min_joint_margin_rad(self) -> float:
        return float(min(self.joint_margin_rad)) if self.joint_margin_rad else float("nan")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["schema"] = "oct6d.feasibility/1"
        d["reason_codes"] = [k.value for k in self.reason_codes]
        d["min_joint_margin_rad"] = self.min_joint_margin_rad
        d["data_gib"] = self.data_bytes / 2 ** 30
        return d

    def _approach_lines(self) -> list[str]:
        if self.home_rad is None:
            return ["  home / approach: none recorded (the plan predates approaches along the beam)"]
        home = ", ".join(f"{math.degrees(x):.1f}" for x in self.home_rad)
        dist = "n/a" if self.approach_distance_m is None else f"{1000 * self.approach_distance_m:.1f} mm"
        return [f"  home (start and end): [{home}] deg",
                f"  approach / retract along the beam: {dist}, {self.beam_segments_valid} of {self.beam_segments_total} "
                f"segments on the beam line; motion = transitions {self.transition_time_s:.1f} s + approach "
                f"{self.approach_time_s:.1f} s + retract {self.retract_time_s:.1f} s"]

    def summary(self) -> str:
        """A few lines for the terminal."""
        pct = "n/a" if self.coverage is None else f"{100 * self.coverage:.1f} %"
        clr = "n/a" if self.min_clearance_m is None else f"{1000 * self.min_clearance_m:.1f} mm"
        lines = [f"{'FEASIBLE' if self.feasible else 'NOT FEASIBLE'}",
                 f"  coverage of the ROI by planned patches: {pct} (required {100 * self.min_coverage:.0f} %)",
                 f"  patches planned: {self.patches_planned} / {self.patches_total}"
                 + (f"  (unreachable: {self.unreachable_by_reason})" if self.unreachable else ""),
                 *(["  lost area by reason: " + ", ".join(f"{k} {1e6 * v:.0f} mm^2" for k, v in
                                                          self.lost_area_m2_by_reason.items())]
                   if self.lost_area_m2_by_reason else []),
                 f"  minimum clearance to the object: {clr}",
                 f"  smallest joint-limit margin: {math.degrees(self.min_joint_margin_rad):.1f} deg",
                 f"  cycle time: {self.cycle_time_s:.1f} s (motion {self.motion_time_s:.1f} s + acquisition "
                 f"{self.acquisition_time_s:.1f} s)",
                 *self._approach_lines(),
                 f"  expected data: {self.data_bytes / 2 ** 30:.2f} GiB ({self.patches_planned} volumes)"]
        lines += [f"  reason: {r}" for r in self.reasons]
        return "\n".join(lines)


def _check_plan(plan):
    if not isinstance(plan, CoveragePlan):
        raise bad_input(PlanInputError, "plan", type(plan).__name__, "pass a planner.CoveragePlan (see planner.load_plan)")


def face_counts(plan: CoveragePlan, n_faces: int) -> np.ndarray:
    """(n_faces,) number of planned patches that see each mesh face validly (from ``Patch.face_ids``)."""
    counts = np.zeros(int(n_faces), np.int64)
    for pid in plan.order:
        f = np.asarray(plan.patch(pid).face_ids, np.int64)
        if f.size and (f.min() < 0 or f.max() >= n_faces):
            raise bad_input(PlanInputError, f"patch {pid}.face_ids", [int(f.min()), int(f.max())],
                            f"face ids must index the mesh's {n_faces} faces: pass the mesh the plan was made on")
        np.add.at(counts, np.unique(f), 1)
    return counts


def joint_margins(plan: CoveragePlan, robot: Robot, dt: float = 0.01) -> np.ndarray:
    """(6,) smallest distance (rad) of each joint to its limits over the trajectory (or the scan poses)."""
    if plan.trajectory is not None:
        ts = np.arange(0.0, plan.trajectory.duration + dt, dt)
        Q = plan.trajectory(ts)
    else:
        Q = plan.scan_joints()
    if len(Q) == 0:
        return np.full(robot.n, np.nan)
    return np.minimum(Q - robot.q_min, robot.q_max - Q).min(axis=0)


def _verdict(plan: CoveragePlan, robot: Robot, coverage: float | None, min_coverage: float, margins: np.ndarray,
             cyc: CycleParts) -> list[Reason]:
    """Why ``plan`` is not feasible (empty when it is): the report's own checks, then the export re-validation."""
    from .plan_checks import plan_reasons

    failures = [] if plan.validation is None else list(plan.validation.failures)
    out = []
    if len(plan.order) == 0:
        out.append(Reason(Infeasibility.NO_REACHABLE_PATCH, "no patch is reachable"))
    if not plan.valid:
        out.append(Reason(Infeasibility.VALIDATION_FAILED,
                          "the plan failed its validation: " + "; ".join(failures[:3])))
    if coverage is not None and coverage < min_coverage:
        out.append(Reason(Infeasibility.COVERAGE_BELOW_REQUIRED,
                          f"coverage {100 * coverage:.1f} % is below the required {100 * min_coverage:.0f} %"))
    if coverage is None and plan.unreachable and min_coverage >= 1.0:
        out.append(Reason(Infeasibility.UNREACHABLE_PATCHES, f"{len(plan.unreachable)} patches are unreachable"))
    if np.any(margins < 0):
        out.append(Reason(Infeasibility.JOINT_LIMITS, "the trajectory leaves the joint limits"))
    out += [r for r in plan_reasons(plan, robot) if r.kind is not Infeasibility.VALIDATION_FAILED]
    bad = [sg for sg in cyc.segments if not sg.valid]
    if bad:
        out.append(Reason(Infeasibility.APPROACH_RETRACT, f"{len(bad)} of {len(cyc.segments)} approach / retract "
                          f"segments fail their check (patch {', '.join(str(sg.id) for sg in bad[:5])}): "
                          f"{bad[0].problems[0]}"))
    return out


def feasibility_report(plan: CoveragePlan, robot: Robot | None = None, mesh: trimesh.Trimesh | None = None, spec: OctSpec | None = None,
                       min_coverage: float = DEFAULT_MIN_COVERAGE) -> FeasibilityReport:
    """Feasibility figures of ``plan``; ``mesh`` (the planned surface, metres) enables area coverage.

    spec : robots.OctSpec for the data volume (default OctSpec(): 512^3).
    """
    from robots import OctSpec, load_robot

    _check_plan(plan)
    if not (0.0 <= min_coverage <= 1.0):
        raise bad_input(PlanInputError, "min_coverage", min_coverage, "give a fraction in [0, 1], e.g. 0.95")
    robot = robot or load_robot(plan.robot)
    spec = spec or OctSpec()
    n_planned = len(plan.order)
    cov_info = plan.coverage or {}
    roi_area = cov_info.get("roi_area_m2")
    coverage = None
    if mesh is not None and roi_area:
        counts = face_counts(plan, len(mesh.faces))
        coverage = float(np.asarray(mesh.area_faces)[counts > 0].sum() / roi_area)
        coverage = min(coverage, 1.0)
    elif cov_info.get("patches_total"):
        coverage = None
    val = plan.validation

    def finite(x):
        return None if x is None or not np.isfinite(x) else float(x)

    clr_s = None if val is None else finite(val.min_object_clearance_scan)
    clr_m = None if val is None else finite(val.min_object_clearance_motion)
    failures = [] if val is None else list(val.failures)
    clrs = [c for c in (clr_s, clr_m) if c is not None and np.isfinite(c)]
    margins = joint_margins(plan, robot)
    acq = n_planned * float(plan.dwell)
    by_reason: dict[str, int] = {}
    for _, r in plan.unreachable:
        by_reason[r] = by_reason.get(r, 0) + 1
    cyc = cycle_parts(plan, robot)
    verdict = _verdict(plan, robot, coverage, min_coverage, margins, cyc)
    total = int(cov_info.get("patches_total", len(plan.patches)))
    return FeasibilityReport(
        feasible=not verdict, reasons=[r.message for r in verdict], reason_codes=[r.kind for r in verdict],
        coverage=coverage, coverage_all_patches=cov_info.get("coverage"), min_coverage=float(min_coverage),
        patches_total=total, patches_planned=n_planned,
        unreachable=[{"id": int(i), "reason": loss.reason.value, "detail": str(loss)} for i, loss in plan.losses],
        lost_area_m2_by_reason=dict((cov_info.get("pose_search") or {}).get("lost_area_m2_by_reason", {})),
        unreachable_by_reason=by_reason,
        min_clearance_m=float(min(clrs)) if clrs else None,
        min_clearance_scan_m=None if clr_s is None else float(clr_s),
        min_clearance_motion_m=None if clr_m is None else float(clr_m),
        joint_margin_rad=[float(m) for m in margins], cycle_time_s=float(plan.cycle_time),
        motion_time_s=float(plan.cycle_time) - acq, acquisition_time_s=acq,
        data_bytes=int(n_planned * spec.n_x * spec.n_y * spec.n_z), validation_valid=plan.valid,
        validation_failures=failures[:20], home_rad=None if cyc.home_rad is None else list(cyc.home_rad),
        approach_distance_m=cyc.distance_m, transition_time_s=cyc.transitions_s, approach_time_s=cyc.approach_s,
        retract_time_s=cyc.retract_s, beam_segments=[sg.to_dict() for sg in cyc.segments],
        beam_segments_valid=cyc.segments_valid, beam_segments_total=len(cyc.segments))


# ----------------------------------------------------------------------------- figures

def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def coverage_figure(plan: CoveragePlan, mesh: trimesh.Trimesh | None = None) -> bytes:
    """PNG: top view of the mesh coloured by coverage count, planned patch centres joined in order, unreachable in red."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    if mesh is not None:
        counts = face_counts(plan, len(mesh.faces))
        tri = np.asarray(mesh.triangles)[:, :, :2] * 1000.0
        order = np.argsort(np.asarray(mesh.triangles_center)[:, 2])  # draw low faces first
        cmax = max(int(counts.max()), 1)
        cmap = matplotlib.colors.ListedColormap(np.array(_palette(cmax + 1)) / 255.0)
        pc = PolyCollection(tri[order], array=counts[order], cmap=cmap, edgecolors="none")
        pc.set_clim(-0.5, cmax + 0.5)
        ax.add_collection(pc)
        fig.colorbar(pc, ax=ax, label="planned patches seeing the face", ticks=range(cmax + 1))
    c = np.array([plan.patch(i).center for i in plan.order]).reshape(-1, 3) * 1000.0
    if len(c):
        ax.plot(c[:, 0], c[:, 1], "-", color="white", lw=0.8, alpha=0.8)
        ax.plot(c[:, 0], c[:, 1], "o", ms=3, color="orange", label="planned patch centre (in order)")
    bad = np.array([plan.patch(i).center for i, _ in plan.unreachable]).reshape(-1, 3) * 1000.0
    if len(bad):
        ax.plot(bad[:, 0], bad[:, 1], "x", color="red", ms=5, label="unreachable patch")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x in RW (mm)")
    ax.set_ylabel("y in RW (mm)")
    ax.set_title("Coverage map (top view)")
    if len(c) or len(bad):
        ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    return _png(fig)


def joints_figure(plan: CoveragePlan, robot: Robot) -> bytes:
    """PNG: the six joint trajectories (deg) against their limits, scan arrivals marked."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(8.0, 6.4), sharex=True)
    if plan.trajectory is not None:
        ts = np.linspace(0.0, plan.trajectory.duration, 1500)
        Q = np.degrees(plan.trajectory(ts))
    else:
        ts, Q = np.zeros(1), np.degrees(plan.scan_joints()[:1])
    for j, ax in enumerate(axes.T.ravel()):
        ax.plot(ts, Q[:, j], lw=1.0)
        for lim in (robot.q_min[j], robot.q_max[j]):
            ax.axhline(math.degrees(lim), color="red", lw=0.8, ls="--")
        for t in plan.scan_times:
            ax.axvline(t, color="grey", lw=0.3)
        ax.set_ylabel(f"q{j + 1} (deg)")
        lo, hi = math.degrees(robot.q_min[j]), math.degrees(robot.q_max[j])
        ax.set_ylim(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle("Joint trajectories vs limits (red); grey: scan arrivals")
    fig.tight_layout()
    return _png(fig)


# ----------------------------------------------------------------------------- 3D scene for the viewer

def _box_edges(H, size):
    hx, hy, hz = np.asarray(size, float) / 2
    corners = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
    P = corners @ H[:3, :3].T + H[:3, 3]
    idx = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)]
    return [(P[a], P[b]) for a, b in idx]


def _shape_edges(shape, H_parent_rw):
    H = H_parent_rw @ np.asarray(shape.H_shape_parent, float)
    if shape.kind == "box":
        return _box_edges(H, shape.dims)
    if shape.kind == "cylinder":
        r, length = shape.dims
        return _box_edges(H, (2 * r, 2 * r, length))
    r = shape.dims[0]
    return _box_edges(H, (2 * r, 2 * r, 2 * r))


def _decimate(mesh, counts, n_faces: int):
    """(vertices, faces, per-face counts) with at most ~n_faces faces, counts from the nearest original face."""
    if len(mesh.faces) <= n_faces:
        return np.asarray(mesh.vertices), np.asarray(mesh.faces), counts
    import open3d as o3d
    from scipy.spatial import cKDTree

    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(mesh.vertices)),
                                  o3d.utility.Vector3iVector(np.asarray(mesh.faces, np.int32)))
    d = m.simplify_quadric_decimation(target_number_of_triangles=int(n_faces))
    V, F = np.asarray(d.vertices), np.asarray(d.triangles)
    _, nearest = cKDTree(np.asarray(mesh.triangles_center)).query(V[F].mean(axis=1))
    return V, F, counts[nearest]


def scene_data(plan: CoveragePlan, robot: Robot, mesh: trimesh.Trimesh | None = None, cell: Cell | None = None, tool: Tool | None = None, max_faces: int = VIEW_FACES) -> dict:
    """JSON-ready 3D scene for the HTML viewer (millimetres): mesh + coverage counts, cell, robot, patches, path."""
    segs = []  # (p0, p1, colour)

    def add(edges, colour):
        segs.extend((a, b, colour) for a, b in edges)

    out: dict[str, Any] = {"faces": [], "vertices": [], "counts": [], "segments": [], "path": []}
    if mesh is not None:
        counts = face_counts(plan, len(mesh.faces))
        V, F, C = _decimate(mesh, counts, max_faces)
        out.update(vertices=np.round(V * 1000.0, 2).tolist(), faces=np.asarray(F).tolist(),
                   counts=np.asarray(C).astype(int).tolist())
    table = getattr(cell, "table_shape", None)
    if table is not None:  # robots.Cell: the table slab
        add(_shape_edges(table, np.eye(4)), "#8d6e63")
    elif cell is not None and cell.table_z is not None:  # only a height: a 0.9 m square around the object
        H = np.eye(4)
        H[:3, 3] = [0.35, 0.0, float(cell.table_z) - 0.0005]
        add(_box_edges(H, (0.9, 0.9, 0.001)), "#8d6e63")
    for ob in getattr(cell, "obstacles", ()) or ():
        add(_shape_edges(ob, np.eye(4)), "#d32f2f")
    for ob in getattr(cell, "obstacle_meshes", ()) or ():  # drawn as their bounding boxes
        import trimesh

        m = trimesh.load(ob.path, force="mesh")
        lo, hi = m.bounds
        H = np.asarray(ob.H_mesh_rw, float) @ np.block([[np.eye(3), ((lo + hi) / 2)[:, None]], [np.zeros((1, 3)), 1]])
        add(_box_edges(H, hi - lo), "#d32f2f")
    q0 = plan.scan_joints()[0] if plan.order else np.zeros(robot.n)
    poses = robot.link_poses(q0)
    chain = [poses[name][:3, 3] for name in robot.link_names]
    add(list(zip(chain[:-1], chain[1:])), "#37474f")
    for link, shapes in robot.collision_shapes.items():
        for sh in shapes:
            add(_shape_edges(sh, poses[link]), "#90a4ae")
    H_g = robot.fk(q0, robot.flange_frame)
    for sh in getattr(tool, "shapes", ()) or ():
        add(_shape_edges(sh, H_g), "#ff9800")
    half = plan.fov / 2
    sq = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]])
    for p in plan.patches:
        H = np.asarray(p.H_o_rw, float)
        P = sq + [0, 0, p.depth_offset]
        P = P @ H[:3, :3].T + H[:3, 3]
        colour = "#2e7d32" if p.id in set(plan.order) else "#e53935"
        add([(P[i], P[(i + 1) % 4]) for i in range(4)], colour)
    if plan.approach is not None and len(plan.order) and np.shape(plan.approach.q) == (len(plan.order), 6):
        H_og = np.asarray(plan.tool["H_og"], float)
        up = (robot.fk(np.asarray(plan.approach.q, float), robot.flange_frame) @ H_og)[:, :3, 3]
        add(list(zip(up, plan.scan_poses()[:, :3, 3])), "#6a1b9a")
    if plan.trajectory is not None:
        ts = np.linspace(0.0, plan.trajectory.duration, min(2000, max(50, int(plan.trajectory.duration * 50))))
        H_og = np.asarray(plan.tool["H_og"], float)
        G = robot.fk(plan.trajectory(ts), robot.flange_frame)
        out["path"] = np.round((G @ H_og)[:, :3, 3] * 1000.0, 2).tolist()
    out["segments"] = [[np.round(np.asarray(a) * 1000.0, 2).tolist(), np.round(np.asarray(b) * 1000.0, 2).tolist(), c]
                       for a, b, c in segs]
    return out


_VIEWER_JS = r"""
(function () {
  var errs = document.getElementById('js-errors');
  window.addEventListener('error', function (e) { errs.textContent += 'error: ' + e.message + '\n'; });
  var S = JSON.parse(document.getElementById('scene-data').textContent);
  var cv = document.getElementById('view'), g = cv.getContext('2d');
  function bounds(pts) {
    var lo = [1e9, 1e9, 1e9], hi = [-1e9, -1e9, -1e9];
    pts.forEach(function (p) { for (var k = 0; k < 3; k++) { lo[k] = Math.min(lo[k], p[k]); hi[k] = Math.max(hi[k], p[k]); } });
    if (!pts.length) { lo = [-1, -1, -1]; hi = [1, 1, 1]; }
    return {ctr: [0, 1, 2].map(function (k) { return (lo[k] + hi[k]) / 2; }),
            ext: Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1)};
  }
  var all = S.vertices.slice();
  S.segments.forEach(function (s) { all.push(s[0]); all.push(s[1]); });
  var obj = S.vertices.concat(S.path);
  var fits = {cell: bounds(all), object: bounds(obj.length ? obj : all)};
  var fit = fits.object, ctr = fit.ctr, ext = fit.ext;
  var view = {yaw: -0.6, pitch: 0.8, zoom: 1.0};
  var pal = S.palette;
  function proj(p) {
    var x = p[0] - ctr[0], y = p[1] - ctr[1], z = p[2] - ctr[2];
    var cy = Math.cos(view.yaw), sy = Math.sin(view.yaw), cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
    var x1 = cy * x - sy * y, y1 = sy * x + cy * y;
    var d = cp * y1 - sp * z, z1 = sp * y1 + cp * z;
    var s = view.zoom * 0.9 * Math.min(cv.width, cv.height) / ext;
    return [cv.width / 2 + s * x1, cv.height / 2 - s * z1, d];
  }
  function draw() {
    g.fillStyle = '#ffffff'; g.fillRect(0, 0, cv.width, cv.height);
    var P = S.vertices.map(proj), tris = [];
    for (var i = 0; i < S.faces.length; i++) {
      var f = S.faces[i], a = P[f[0]], b = P[f[1]], c = P[f[2]];
      var ux = b[0] - a[0], uy = b[1] - a[1], vx = c[0] - a[0], vy = c[1] - a[1];
      var A = S.vertices[f[0]], B = S.vertices[f[1]], C = S.vertices[f[2]];
      var e1 = [B[0] - A[0], B[1] - A[1], B[2] - A[2]], e2 = [C[0] - A[0], C[1] - A[1], C[2] - A[2]];
      var n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
      var nl = Math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) || 1;
      var shade = 0.45 + 0.55 * Math.abs((0.3 * n[0] + 0.3 * n[1] + 0.9 * n[2]) / nl);
      tris.push([(a[2] + b[2] + c[2]) / 3, a, b, c, S.counts[i], shade]);
    }
    tris.sort(function (p, q) { return q[0] - p[0]; });
    tris.forEach(function (t) {
      var col = pal[Math.min(t[4], pal.length - 1)];
      var r = Math.round(col[0] * t[5]), gg = Math.round(col[1] * t[5]), bb = Math.round(col[2] * t[5]);
      g.fillStyle = 'rgb(' + r + ',' + gg + ',' + bb + ')'; g.strokeStyle = g.fillStyle;
      g.beginPath(); g.moveTo(t[1][0], t[1][1]); g.lineTo(t[2][0], t[2][1]); g.lineTo(t[3][0], t[3][1]);
      g.closePath(); g.fill(); g.stroke();
    });
    g.lineWidth = 1;
    S.segments.forEach(function (s) {
      var a = proj(s[0]), b = proj(s[1]);
      g.strokeStyle = s[2]; g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.stroke();
    });
    if (S.path.length > 1) {
      g.strokeStyle = '#1565c0'; g.lineWidth = 1.5; g.beginPath();
      S.path.forEach(function (p, i) { var a = proj(p); if (i) g.lineTo(a[0], a[1]); else g.moveTo(a[0], a[1]); });
      g.stroke();
    }
    document.body.setAttribute('data-viewer', 'drawn ' + S.faces.length + ' faces ' + S.segments.length + ' segments');
  }
  var drag = null;
  cv.addEventListener('mousedown', function (e) { drag = [e.clientX, e.clientY]; });
  window.addEventListener('mouseup', function () { drag = null; });
  window.addEventListener('mousemove', function (e) {
    if (!drag) return;
    view.yaw += 0.01 * (e.clientX - drag[0]); view.pitch += 0.01 * (e.clientY - drag[1]);
    drag = [e.clientX, e.clientY]; draw();
  });
  cv.addEventListener('wheel', function (e) { e.preventDefault(); view.zoom *= e.deltaY < 0 ? 1.1 : 1 / 1.1; draw(); },
                      {passive: false});
  function show(name) { fit = fits[name]; ctr = fit.ctr; ext = fit.ext; view = {yaw: -0.6, pitch: 0.8, zoom: 1.0}; draw(); }
  document.getElementById('view-object').addEventListener('click', function () { show('object'); });
  document.getElementById('view-cell').addEventListener('click', function () { show('cell'); });
  draw();
})();
"""

_CSS = """
body{font-family:sans-serif;margin:1.5em;color:#222;max-width:1200px}
h1{font-size:1.5em} .ok{background:#e8f5e9;border-left:6px solid #2e7d32;padding:.6em}
.bad{background:#ffebee;border-left:6px solid #c62828;padding:.6em}
table{border-collapse:collapse;margin:.5em 0} td,th{border:1px solid #ccc;padding:.2em .6em;text-align:left;font-size:.9em}
canvas{border:1px solid #bbb;cursor:grab} .legend span{display:inline-block;width:1em;height:1em;margin:0 .3em 0 1em;vertical-align:middle}
#js-errors{color:#c62828;white-space:pre}
"""


def _palette(n: int) -> list:
    import matplotlib

    cmap = matplotlib.colormaps["viridis"].resampled(max(n, 2))
    pal = [[int(255 * c) for c in cmap(i)[:3]] for i in range(max(n, 2))]
    pal[0] = [200, 200, 200]  # not covered: grey
    return pal


def _motion_rows(report: FeasibilityReport) -> list[tuple[str, str, str]]:
    """Summary rows of the cycle time, the home configuration and the approach / retract along the beam."""
    cycle = ("cycle-time", "Cycle time", f"{report.cycle_time_s:.1f} s = motion {report.motion_time_s:.1f} s "
             f"(transitions {report.transition_time_s:.1f} s + approach {report.approach_time_s:.1f} s + retract "
             f"{report.retract_time_s:.1f} s) + acquisition {report.acquisition_time_s:.1f} s")
    if report.home_rad is None:
        return [cycle, ("home", "Home (start and end)", "none recorded (the plan predates approaches along the beam)")]
    dist = "n/a" if report.approach_distance_m is None else f"{1000 * report.approach_distance_m:.1f} mm"
    return [cycle, ("home", "Home (start and end)", "[" + ", ".join(f"{math.degrees(x):.1f}" for x in report.home_rad)
                    + "] deg"),
            ("approach", "Approach / retract along the beam", f"{dist} back along the beam; "
             f"{report.beam_segments_valid} of {report.beam_segments_total} segments on the beam line")]


def _patch_rows(plan: CoveragePlan, report: FeasibilityReport) -> str:
    """The patch table's rows: geometry, loss, joints and the approach / retract segment of each patch."""
    e = html.escape
    rank = {pid: k + 1 for k, pid in enumerate(plan.order)}
    reason = dict(plan.unreachable)
    segs = {int(sg["id"]): sg for sg in report.beam_segments}
    out = []
    for p in plan.patches:
        q = "" if p.q is None else ", ".join(f"{math.degrees(x):.1f}" for x in p.q)
        sg = segs.get(p.id)
        beam = ("<td></td><td></td><td></td>" if sg is None else "<td>{:.3f}</td><td>{:.3f}</td><td>{}</td>".format(
            sg["approach_s"], sg["retract_s"], "on the beam line" if sg["valid"] else e("; ".join(sg["problems"]))))
        out.append(f"<tr data-patch='{p.id}'><td>{p.id}</td><td>{rank.get(p.id, '')}</td>"
                   f"<td>{'yes' if p.id in rank else 'no'}</td><td>{e(p.reason or reason.get(p.id, ''))}</td>"
                   f"<td>{1000 * p.fov:g}</td><td>{100 * p.coverage:.0f} %</td><td>{q}</td>{beam}</tr>")
    return "".join(out)


def report_html(plan: CoveragePlan, report: FeasibilityReport, scene: dict, figures: dict, title: str) -> str:
    """Self-contained HTML text (inline CSS/JS, figures as base64 PNG, no external resource)."""
    e = html.escape
    cmax = max(scene["counts"]) if scene["counts"] else 1
    scene = dict(scene, palette=_palette(cmax + 1))
    scene_json = json.dumps(scene, separators=(",", ":")).replace("</", "<\\/")
    items = "".join(f"<li data-code='{r.kind.value}'>{e(r.message)}</li>" for r in report.typed_reasons)
    verdict = ("<div class='ok'><b>FEASIBLE</b></div>" if report.feasible else
               f"<div class='bad'><b>NOT FEASIBLE</b><ul>{items}</ul></div>")
    pct = "n/a" if report.coverage is None else f"{100 * report.coverage:.1f} %"

    def clr(v):
        return "n/a" if v is None else f"{1000 * v:.2f} mm"

    rows = [("coverage", "Coverage of the ROI (planned patches)", f"{pct} (required {100 * report.min_coverage:.0f} %)"),
            ("patches", "Patches planned / sampled", f"{report.patches_planned} / {report.patches_total}"),
            ("unreachable", "Unreachable by reason", e(json.dumps(report.unreachable_by_reason)) or "none"),
            ("lost-area", "Lost area by reason", e(", ".join(f"{k}: {1e6 * v:.0f} mm^2" for k, v in
                                                             report.lost_area_m2_by_reason.items())) or "none"),
            ("clearance", "Minimum clearance to the object", f"{clr(report.min_clearance_m)} (scan poses "
                                                             f"{clr(report.min_clearance_scan_m)}, motion "
                                                             f"{clr(report.min_clearance_motion_m)})"),
            ("joint-margins", "Joint-limit margins", ", ".join(f"q{j + 1} {math.degrees(m):.1f}&deg;"
                                                               for j, m in enumerate(report.joint_margin_rad))),
            *_motion_rows(report),
            ("data", "Expected data", f"{report.data_bytes / 2 ** 30:.2f} GiB ({report.patches_planned} volumes of "
                                      f"{report.data_bytes // max(report.patches_planned, 1) / 2 ** 20:.0f} MiB)"),
            ("validation", "Validation", "passed" if report.validation_valid
             else e("; ".join(report.validation_failures[:5])))]
    summary = "".join(f"<tr data-key='{key}'><th>{k}</th><td>{v}</td></tr>" for key, k, v in rows)
    figs = "".join(f"<figure><img alt='{e(name)}' src='data:image/png;base64,{base64.b64encode(png).decode()}'>"
                   f"<figcaption>{e(name)}</figcaption></figure>" for name, png in figures.items())
    swatches = "".join(f"<span style='background:rgb({c[0]},{c[1]},{c[2]})'></span>{k}"
                       for k, c in enumerate(scene["palette"][:cmax + 1]))
    legend = (f"<div class='legend'>planned patches seeing each face: {swatches}</div><div class='legend'>"
              "<span style='background:#2e7d32'></span>planned patch<span style='background:#e53935'></span>unreachable"
              "<span style='background:#1565c0'></span>OCT tool path<span style='background:#6a1b9a'></span>"
              "approach / retract<span style='background:#90a4ae'></span>robot"
              "<span style='background:#ff9800'></span>tool<span style='background:#8d6e63'></span>table</div>")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{e(title)}</title>
<style>{_CSS}</style></head>
<body>
<h1>{e(title)}</h1>
{verdict}
<table>{summary}</table>
<h2>3D view</h2>
<p>Drag to rotate, wheel to zoom. <button id="view-object">object and tool path</button>
<button id="view-cell">whole cell</button></p>
<canvas id="view" width="900" height="620"></canvas>
{legend}
<div id="js-errors"></div>
<h2>Figures</h2>
{figs}
<h2>Patches</h2>
<table><tr><th>id</th><th>order</th><th>planned</th><th>reason</th><th>field (mm)</th><th>A-scan coverage</th><th>q (deg)</th>
<th>approach (s)</th><th>retract (s)</th><th>approach / retract</th></tr>
{_patch_rows(plan, report)}</table>
<script type="application/json" id="scene-data">{scene_json}</script>
<script>{_VIEWER_JS}</script>
</body></html>
"""


def write_report(plan: CoveragePlan, out_dir: PathLike, robot: Robot | None = None, mesh: trimesh.Trimesh | None = None, cell: Cell | None = None, tool: Tool | None = None, spec: OctSpec | None = None,
                 min_coverage: float = DEFAULT_MIN_COVERAGE, title: str = "oct6d feasibility report",
                 report: FeasibilityReport | None = None) -> dict:
    """Write report.html, report.json, coverage.png and joints.png into ``out_dir``; returns {name: path}.

    Everything is rendered in memory first; each file is written atomically.
    """
    from robots import load_robot

    _check_plan(plan)
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out_dir, prefix=".probe", delete=True)
        probe.close()
    except OSError as e:
        raise bad_input(PlanInputError, "output folder", str(out_dir),
                        f"it cannot be written ({e.strerror or e}); choose a writable folder") from None
    robot = robot or load_robot(plan.robot)
    report = report or feasibility_report(plan, robot, mesh, spec, min_coverage)
    figures = {"coverage.png": coverage_figure(plan, mesh), "joints.png": joints_figure(plan, robot)}
    scene = scene_data(plan, robot, mesh, cell, tool)
    text = report_html(plan, report, scene, figures, title)
    paths = {}
    for name, data in [*figures.items(), ("report.json", json.dumps(report.to_dict(), indent=1).encode()),
                       ("report.html", text.encode("utf-8"))]:
        atomic_write_bytes(out_dir / name, data, mode=0o644)
        paths[name] = out_dir / name
    return paths
