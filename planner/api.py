"""plan_coverage(): a short pipeline of named stages with typed hand-offs.

sample (patches on the mesh) -> candidates (each patch's pose set through IK and collision) ->
order (visiting order and one pose per patch) -> approach (the certified straight line along the
beam of each scan pose, and the home configuration) -> connect (certified transitions home ->
approach points -> home) -> time (toppra, dwells) -> validate (the independent check at 1 ms) ->
assemble (the :class:`CoveragePlan`).
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from robots import Cell, Robot, Tool

from .coverage.overlap import PlacementError, area_bound, auto_overlap
from .coverage.patch import DEFAULT_DEPTH_OFFSET, Patch, PatchSet
from .coverage.sampling import sample_patches
from .coverage.visibility import MeshIndex
from .errors import PlanError, PlanInputError, bad_input
from .losses import Loss, LossReason, count_by_reason
from .motion.approach import Approach, BeamLine, LineCache, beam_move_failures, check_home
from .motion.collision import CollisionWorld, check_object_placement
from .motion.kinematics import ProbeKinematics
from .motion.ordering import Ordering, order_patches
from .motion.reach import Candidates, CollisionCache, patch_candidates
from .motion.timing import Limits, NearTissue, make_limits, probe_jacobian, time_path
from .motion.trajectory import JointTrajectory, concatenate, reverse
from .motion.trajectory import dwell as dwell_segment
from .motion.transitions import TransitionRecord, plan_transition
from .motion.validate import ValidationReport, motion_free, validate_trajectory
from .plan import CoveragePlan, PlannedPatch
from .search import Searcher, lost_area, retile
from .settings import (
    ApproachSettings,
    CollisionSettings,
    MotionLimits,
    PoseSetSettings,
    TimingSettings,
    settings_dict,
)

#: the node of the connect stage that stands for the home configuration (transition records: patch id -1)
HOME = (-1, -1)

if TYPE_CHECKING:
    import trimesh

    from planner.coverage.roi import RoiLike
    from robots.scanhead import OctSpec
    from robots.typing import ArrayLike


class PlanInvalidError(PlanError):
    """The final validation failed; ``.plan`` holds the rejected plan (``plan.validation`` says why)."""

    def __init__(self, message, plan):
        super().__init__(message)
        self.plan = plan


@dataclass(frozen=True)
class Setup:
    """What every stage needs: the robot, tool, dwell (s), timing limits and the probe Jacobian."""

    cell: Cell
    robot: Robot
    tool: Tool
    dwell: float
    lim: Limits
    jac: ProbeKinematics | None  # q -> (3, 6) probe Jacobian (m/rad); None: no Cartesian limit
    object_body: Any = None  # the object mesh's FCL body, built by the placement check (for the world)


@dataclass
class Sampled:
    """Stage sample: the patches, the sampled coverage figures and the ROI faces (None if unknown)."""

    patches: list[Patch]
    coverage: dict
    roi_faces: np.ndarray | None


@dataclass
class Reach:
    """Stage candidates: each patch's feasible poses, and the losses of patches with none."""

    cands: list[Candidates]
    losses: dict[int, Loss]

    @property
    def reachable(self) -> list[int]:
        return [i for i, c in enumerate(self.cands) if len(c) > 0]


@dataclass
class Beams:
    """Stage approach: the home configuration (rad), the visiting order with each patch's candidate whose
    approach line is free, those lines by patch index, and the patches lost for want of one."""

    home: np.ndarray
    visit: list[tuple[int, int]]
    lines: dict[int, BeamLine]
    losses: dict[int, Loss]


@dataclass
class Connected:
    """Stage connect: visited (patch index, candidate index) in order; the certified paths home -> first
    approach point, between approach points, and last -> home (len(kept) + 1); every transition tried;
    the patches dropped for want of a transition."""

    kept: list[tuple[int, int]]
    paths: list[np.ndarray]
    transitions: list[TransitionRecord]
    losses: dict[int, Loss]


@dataclass
class Timed:
    """Stage time: the trajectory, the arrival time at each kept scan pose (s), and when the robot reaches
    (arrive) and is back at (leave) its approach point."""

    trajectory: JointTrajectory
    scan_times: np.ndarray
    arrive: np.ndarray
    leave: np.ndarray


def _check_mesh(mesh):
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise bad_input(PlanInputError, "mesh", type(mesh).__name__, "give a non-empty trimesh.Trimesh in RW metres")
    ext = float(np.max(mesh.extents))
    if not np.all(np.isfinite(mesh.vertices)):
        raise bad_input(PlanInputError, "mesh.vertices", "NaN/inf", "mesh vertices must be finite")
    if ext > 5.0:
        raise bad_input(PlanInputError, "mesh.extents", ext,
                        "the mesh is larger than 5 m: it is probably in mm; scale it by 1e-3 "
                        "(planner.load_mesh(..., units='mm'))")


def _obstacle_meshes(cell):
    """(name, trimesh in RW) for the cell's mesh obstacles (robots.MeshObstacle: file + pose)."""
    import trimesh

    out = []
    for ob in getattr(cell, "obstacle_meshes", ()):
        try:
            m = trimesh.load(str(ob.path), force="mesh")
        except Exception as e:  # trimesh raises many types for unreadable files
            raise bad_input(PlanInputError, f"obstacle mesh {ob.name}", str(ob.path), f"it cannot be read ({e})") from None
        m.apply_transform(np.asarray(ob.H_mesh_rw, float))
        out.append((ob.name, m))
    return out


def near_tissue(world: CollisionWorld, robot: Robot, H_og: ArrayLike, distance: float,
                probe: ProbeKinematics | None = None) -> NearTissue:
    """Q (n, 6) -> bool (n,): the probe point (OCT origin) may be within ``distance`` (m) of the object surface
    (conservative, see CollisionWorld.near_object). ``probe``: the probe's kinematics (default: new, from
    ``robot`` and ``H_og``); the timing's own lets it take positions and speeds from one pass."""
    return NearTissue(world, ProbeKinematics(robot, H_og) if probe is None else probe, distance)


def setup(mesh: trimesh.Trimesh, strategy: str, cell: Cell | None, tool: Tool | None, limits: MotionLimits, timing: TimingSettings) -> Setup:
    """Check the inputs and resolve the defaults (cell, tool, dwell, joint limits)."""
    _check_mesh(mesh)
    if strategy not in ("6d", "translation"):
        raise bad_input(PlanInputError, "strategy", strategy, "use '6d' (normal-aligned) or 'translation'")
    if cell is None:
        import robots

        cell = robots.default_cell()
    robot = cell.robot
    body = check_object_placement(robot, mesh, getattr(cell, "table_z", None))  # on the table, clear of the base
    tool = tool if tool is not None else cell.tool
    dwell = float(tool.oct.acquisition_time if timing.dwell is None else timing.dwell)
    if not (np.isfinite(dwell) and dwell > 0):
        raise bad_input(PlanInputError, "dwell", dwell, "the acquisition dwell per patch is > 0 s")
    v_max = np.asarray(robot.v_max if limits.v_max is None else limits.v_max, float)
    a_max = np.asarray(robot.a_max if limits.a_max is None else limits.a_max, float)
    lim = make_limits(v_max, a_max, limits.speed_scale, timing.cartesian_speed)
    for name, mine, robots_own in (("v_max", v_max, robot.v_max), ("a_max", a_max, robot.a_max)):
        if np.any(mine > np.asarray(robots_own) * (1 + 1e-12)):
            raise bad_input(PlanInputError, name, mine.tolist(),
                            f"limits above the robot's own ({np.round(robots_own, 3).tolist()}) contradict it; "
                            "give values <= the robot's, or use speed_scale")
    jac = probe_jacobian(robot, tool.H_og) if timing.cartesian_speed is not None else None
    return Setup(cell, robot, tool, dwell, lim, jac, body)


def sample(mesh: trimesh.Trimesh, fov: float, overlap: float, roi: RoiLike, strategy: str, spec: OctSpec, patches: PatchSet | Sequence[Patch] | None = None, depth_offset: float | None = None) -> Sampled:
    """Stage sample: patches laid out on the mesh (or the given ones)."""
    if patches is None:
        pset = sample_patches(mesh, fov=fov, overlap=overlap, roi=roi, strategy=strategy, spec=spec,
                              depth_offset=DEFAULT_DEPTH_OFFSET if depth_offset is None else depth_offset)
        out = Sampled(list(pset.patches), dict(pset.report.to_dict()), np.asarray(pset.report.roi_faces))
    else:
        rep0 = patches.report if isinstance(patches, PatchSet) else None
        out = Sampled(list(patches.patches if isinstance(patches, PatchSet) else patches), {},
                      None if rep0 is None else np.asarray(rep0.roi_faces))
    if not out.patches:
        raise bad_input(PlanInputError, "patches", 0, "no patch was sampled: check the ROI, fov and mesh")
    return out


def build_world(mesh: trimesh.Trimesh, s: Setup, collision: CollisionSettings, seed: int) -> CollisionWorld:
    """The collision world of the cell with the object mesh (``s`` from :func:`setup` of the same mesh: its FCL body
    is reused)."""
    cell = s.cell
    return CollisionWorld(s.robot, s.tool, object_mesh=mesh, table_z=getattr(cell, "table_z", None),
                          obstacles=tuple(getattr(cell, "obstacles", ())), margin=collision.margin,
                          cell_margin=collision.cell_margin, resolution=collision.resolution,
                          flange=s.robot.flange_frame, seed=seed, obstacle_meshes=_obstacle_meshes(cell),
                          object_body=s.object_body)


def line_cache(world: CollisionWorld, s: Setup, approach: ApproachSettings, poses: PoseSetSettings) -> LineCache:
    """The certified approach lines of scan poses, shared by the candidates and approach stages."""
    return LineCache(world, s.tool, approach.distance, approach.step, poses.singular_threshold)


def candidates(mesh: trimesh.Trimesh, sampled: Sampled, s: Setup, world: CollisionWorld, poses: PoseSetSettings, fov: float,
               overlap: float, approach: ApproachSettings | None = None,
               lines: LineCache | None = None) -> tuple[Sampled, Reach, dict]:
    """Stage candidates: each patch's pose set through IK and collision, then (full search) re-tiling
    of the lost area; refuses when nothing is reachable. Returns the patches (re-tiled ones appended),
    their candidates and the search figures. ``lines`` (default: a fresh one) certifies approach lines."""
    figures: dict = {"search": poses.search}
    if poses.search == "single-normal":
        cands = patch_candidates(sampled.patches, s.robot, s.tool, world, n_angles=poses.n_angles,
                                 singular_threshold=poses.singular_threshold)
    else:
        index = MeshIndex.build(mesh)
        fovs = tuple(f for f in poses.fovs if f < fov - 1e-12)
        cache = CollisionCache(world)
        if approach is not None:  # a patch's best candidate must be approachable along the beam
            lines = lines if lines is not None else line_cache(world, s, approach, poses)
            cache.approach = lambda q, H: lines(q, H)[1]
        searcher = Searcher(index, s.tool.oct, s.robot, s.tool, cache, poses, max(p.fov for p in sampled.patches))
        cands = [searcher.solve(p) for p in sampled.patches]
        roi_faces = sampled.roi_faces
        if roi_faces is not None and len(roi_faces):
            depth_offset = float(sampled.patches[0].depth_offset)
            patches, cands, figures["retile"], proof = retile(searcher, sampled.patches, cands, roi_faces, overlap,
                                                              depth_offset, (float(sampled.patches[0].fov), *fovs))
            figures["loss_proof"] = None if proof is None else proof.summary()
            sampled = Sampled(patches, sampled.coverage, roi_faces)
            figures["lost_area_m2_by_reason"] = lost_area(index, patches, cands, roi_faces)
        figures["solved_at_level"] = dict(searcher.stats)
    reach = Reach(cands, {i: c.loss for i, c in enumerate(cands) if c.loss is not None})  # exactly the empty ones
    if not reach.reachable:
        raise bad_input(PlanInputError, "cell / mesh",
                        f"{len(sampled.patches)} patches, reasons {count_by_reason(reach.losses.values())}",
                        "no patch is reachable: move the object into the robot's workspace (see cell.object_site), "
                        "reduce the margin, or check the tool calibration")
    return sampled, reach, figures


def order(reach: Reach, s: Setup) -> tuple[list[tuple[int, int]], Ordering]:
    """Stage order: visiting order over the reachable patches and one candidate each."""
    ok = reach.reachable
    sub = [reach.cands[i] for i in ok]
    o = order_patches([c.q for c in sub], s.lim.v, [c.configs for c in sub], [c.angles for c in sub])
    return [(ok[i], ch) for i, ch in zip(o.order, o.choice)], o


def cell_home(cell: Cell) -> tuple:
    """The home configuration (rad) of ``cell``: its controller's (the cell file's ``home_deg``), else the default."""
    from robots.cell import DEFAULT_HOME

    return tuple(getattr(getattr(cell, "controller", None), "home", DEFAULT_HOME))


def approaches(visit: list[tuple[int, int]], reach: Reach, s: Setup, world: CollisionWorld, settings: ApproachSettings,
             poses: PoseSetSettings, lines: LineCache | None = None) -> Beams:
    """Stage approach: the certified line along the beam of each visited scan pose (its chosen candidate, else
    the first runner-up whose line is free); a patch with none is lost (the chosen candidate's evidence).
    ``lines``: the candidates stage's (its lines are not certified again), else a fresh one."""
    lines = lines if lines is not None else line_cache(world, s, settings, poses)
    home = check_home(s.robot, world, cell_home(s.cell) if settings.home is None else settings.home)
    out = Beams(home, [], {}, {})
    for pi, ch in visit:
        c = reach.cands[pi]
        first: Loss | None = None
        for k in [ch, *[k for k in range(len(c)) if k != ch]]:
            line, loss = lines(c.q[k], c.H_o_rw[k])
            if line is not None:
                out.visit.append((pi, k))
                out.lines[pi] = line
                break
            first = first or loss
        else:
            assert first is not None
            out.losses[pi] = Loss(first.reason, f"{first.detail}; {len(c)} candidate(s) tried", pair=first.pair)
    if not out.visit:
        raise bad_input(PlanInputError, "approach.distance", settings.distance,
                        f"no scan pose can be approached along the beam ({count_by_reason(out.losses.values())}, "
                        f"e.g. {next(iter(out.losses.values()))}); reduce the approach distance or move the object")
    return out


def connect(beams: Beams, patches: list[Patch], world: CollisionWorld, limits: MotionLimits, seed: int) -> Connected:
    """Stage connect: certified transitions home -> approach points in order -> home; a patch that cannot be
    connected is dropped (when the last kept patch is the trap, it is dropped instead; when no path leads home
    from the last one, it is dropped and the one before tried)."""
    out = Connected([HOME], [], [], {})

    def q_of(node):
        return beams.home if node == HOME else beams.lines[node[0]].approach

    def link(a, b):
        tr = plan_transition(world, q_of(a), q_of(b), max_checks=int(limits.transition_checks),
                             time_cap=limits.transition_time_limit, ompl_resolution=limits.ompl_resolution, seed=seed)
        out.transitions.append(TransitionRecord.of(node_id(a, patches), node_id(b, patches), tr))
        return tr

    fails = 0  # consecutive failures to leave the last kept patch
    for nxt in beams.visit:
        tr = link(out.kept[-1], nxt)
        if tr.ok:
            out.kept.append(nxt)
            out.paths.append(tr.waypoints)
            fails = 0
            continue
        fails += 1
        if fails >= 2 and len(out.kept) >= 2:
            tr2 = link(out.kept[-2], nxt)
            if tr2.ok:
                dropped = out.kept.pop()
                out.paths.pop()
                out.losses[dropped[0]] = Loss(LossReason.TRANSITION, tr.reason)
                out.kept.append(nxt)
                out.paths.append(tr2.waypoints)
                fails = 0
                continue
        out.losses[nxt[0]] = Loss(LossReason.TRANSITION, tr.reason)
    while len(out.kept) > 1:
        tr = link(out.kept[-1], HOME)
        if tr.ok:
            out.paths.append(tr.waypoints)
            break
        dropped = out.kept.pop()
        out.paths.pop()
        out.losses[dropped[0]] = Loss(LossReason.TRANSITION, f"no path back home from it: {tr.reason}")
    if len(out.kept) == 1:
        raise bad_input(PlanInputError, "home", np.degrees(beams.home).round(2).tolist(),
                        "no scan pose is connected to the home configuration by a collision-free path; "
                        "choose another home")
    out.kept.pop(0)
    return out


def node_id(node: tuple[int, int], patches: list[Patch]) -> int:
    """The patch id of a connect-stage node (-1 for home)."""
    return -1 if node == HOME else int(patches[node[0]].id)


#: the probe speed limit timing aims at, as a fraction of the one validated: timing checks its own
#: 1 ms grid per segment, the validation the plan's grid, so a peak between samples must stay below
CARTESIAN_HEADROOM = 0.99


def timing_limits(lim: Limits) -> Limits:
    """The limits the timing stage aims at: the validated ones with CARTESIAN_HEADROOM on the probe speed."""
    if lim.cartesian_speed is None:
        return lim
    return dataclasses.replace(lim, cartesian_speed=lim.cartesian_speed * CARTESIAN_HEADROOM)


def _segment(waypoints, world, lim, jac, near=None):
    """Timed rest-to-rest segment along waypoints; OMPL polylines whose smooth timing leaves the
    certified path fall back to stopping at every corner."""
    traj, info = time_path(waypoints, lim, jac, near=near)
    if len(waypoints) <= 2:
        return traj, info.slowdown, False
    if motion_free(traj, world):  # the smooth timing stays on a collision-free path (limits hold by construction)
        return traj, info.slowdown, False
    parts = [time_path([a, b], lim, jac, near=near)[0] for a, b in zip(waypoints[:-1], waypoints[1:])]
    return concatenate(parts), info.slowdown, True


def _mark_used(con: Connected, a: int, b: int, seg, slowdown: float, corner_stops: bool) -> None:
    """Record on the transition a -> b (patch ids, -1 home) that the trajectory uses it, and its timing."""
    used = [r for r in con.transitions if r.ok and r.from_id == a and r.to_id == b]
    if used:
        used[-1].used, used[-1].duration = True, seg.duration
        used[-1].slowdown, used[-1].corner_stops = slowdown, corner_stops


def time_plan(con: Connected, beams: Beams, patches: list[Patch], s: Setup, world: CollisionWorld,
              near: Callable[[np.ndarray], np.ndarray] | None) -> Timed:
    """Stage time: home, then for each scan its toppra-timed transition, the descent along the beam, the dwell
    and the retract, then back home; marks the used transitions."""
    parts: list[JointTrajectory] = []
    durations: list[float] = []
    lim = timing_limits(s.lim)
    times: dict[str, list[float]] = {"arrive": [], "scan": [], "leave": []}
    nodes = [HOME, *con.kept, HOME]

    def add(seg):
        parts.append(seg)
        durations.append(seg.duration)

    def now() -> float:
        return float(sum(durations))

    for k, path in enumerate(con.paths):
        seg, slowdown, corner_stops = _segment(path, world, lim, s.jac, near)
        _mark_used(con, node_id(nodes[k], patches), node_id(nodes[k + 1], patches), seg, slowdown, corner_stops)
        add(seg)
        if k == len(con.kept):
            break
        line = beams.lines[con.kept[k][0]]
        times["arrive"].append(now())
        retract = _segment(line.q, world, lim, s.jac, near)[0]
        add(reverse(retract))  # the descent: the retract run backwards (same path, same limits)
        times["scan"].append(now())
        add(dwell_segment(line.q[0], s.dwell))
        add(retract)
        times["leave"].append(now())
    return Timed(concatenate(parts), np.array(times["scan"]), np.array(times["arrive"]), np.array(times["leave"]))


def validate(timed: Timed, con: Connected, beams: Beams, reach: Reach, s: Setup, world: CollisionWorld, timing: TimingSettings,
             near: Callable[[np.ndarray], np.ndarray] | None, distance: float) -> ValidationReport:
    """Stage validate: the independent check of the timed trajectory (1 ms by default), the home / approach /
    retract sequence included."""
    scan_q = np.array([reach.cands[pi].q[ch] for pi, ch in con.kept])
    ap = plan_approach(beams, con, timed, distance)
    rep = validate_trajectory(timed.trajectory, world, s.lim, timed.scan_times, scan_q, s.dwell, jac=s.jac,
                              dt=timing.validate_dt, near=near, extra_rest=np.vstack([ap.home, ap.q]))
    H_scans = np.array([reach.cands[pi].H_o_rw[ch] for pi, ch in con.kept])
    rep.failures += beam_move_failures(timed.trajectory, ap, timed.scan_times, s.dwell, H_scans, s.robot, s.tool.H_og,
                                       dt=timing.validate_dt)
    rep.valid = not rep.failures
    return rep


def plan_approach(beams: Beams, con: Connected, timed: Timed, distance: float) -> Approach:
    """The plan's :class:`Approach` record of the kept scans."""
    return Approach(beams.home.copy(), float(distance), np.array([beams.lines[pi].approach for pi, _ in con.kept]),
                    timed.arrive, timed.leave)


def planned_coverage(mesh: trimesh.Trimesh, patches: list[Patch], kept_idx: Sequence[int], roi_faces: np.ndarray) -> float:
    """ROI area fraction seen validly by the planned patches (``kept_idx`` indexes ``patches``)."""
    seen = np.zeros(len(mesh.faces), bool)
    for pi in kept_idx:
        seen[np.asarray(patches[pi].face_ids, int)] = True
    area = mesh.area_faces
    return float(area[roi_faces][seen[roi_faces]].sum() / area[roi_faces].sum())


def assemble(mesh: trimesh.Trimesh, sampled: Sampled, reach: Reach, con: Connected, timed: Timed, rep: ValidationReport,
             ordering: Ordering, s: Setup, settings: dict, fov: float, overlap: float, strategy: str,
             stage: dict, search: dict, ap: Approach) -> CoveragePlan:
    """Stage assemble: the :class:`CoveragePlan` (planned patches with their pose, the rest with their loss)."""
    patches = sampled.patches
    losses = {**reach.losses, **con.losses}
    chosen = {pi: reach.cands[pi].pose(ch) for pi, ch in con.kept}
    out = [PlannedPatch(p, chosen.get(i), None if i in chosen else losses.get(i, Loss(LossReason.TRANSITION)))
           for i, p in enumerate(patches)]
    coverage = dict(sampled.coverage)
    if sampled.roi_faces is not None and len(sampled.roi_faces):
        coverage["planned_coverage"] = planned_coverage(mesh, patches, [pi for pi, _ in con.kept], sampled.roi_faces)
    lost = [p.loss for p in out if p.loss is not None]
    coverage.update({"patches_total": len(patches), "patches_planned": len(con.kept),
                     "fraction_planned": len(con.kept) / len(patches), "losses_by_reason": count_by_reason(lost),
                     "pose_search": search, "overlap_used": float(overlap)})
    if "roi_area_m2" in coverage:
        bound = area_bound(coverage["roi_area_m2"], fov, overlap)
        coverage.update({"area_bound_patches": bound, "patches_per_bound": len(con.kept) / max(bound, 1e-12)})
    return CoveragePlan(
        patches=out, order=[int(patches[pi].id) for pi, _ in con.kept], trajectory=timed.trajectory,
        scan_times=timed.scan_times, dwell=s.dwell, cycle_time=timed.trajectory.duration, coverage=coverage,
        robot=s.robot.name, tool={"H_og": s.tool.H_og.copy(), "H_cg": s.tool.H_cg.copy()}, strategy=strategy,
        fov=float(fov), overlap=float(overlap), ordering={**ordering.to_dict(), "patches_ordered": len(reach.reachable)},
        transitions=con.transitions, validation=rep, settings=settings, stage_times=stage, approach=ap)


def resolve_overlap(overlap: float | str, fov: float, placement: PlacementError | None) -> float:
    """The overlap fraction: a number in [0, 0.9], or "auto" from ``placement`` (planner.coverage.overlap)."""
    if isinstance(overlap, str):
        if overlap != "auto":
            raise bad_input(PlanInputError, "overlap", overlap, "give a fraction in [0, 0.9] or 'auto'")
        if placement is None:
            raise bad_input(PlanInputError, "placement", None, "overlap='auto' needs the placement error: pass "
                            "placement=PlacementError.from_calibration(calibration, robot_sigma=...)")
        return auto_overlap(fov, placement)
    return float(overlap)


def plan_coverage(mesh: trimesh.Trimesh, fov: float = 0.010, overlap: float | str = 0.2, cell: Cell | None = None, tool: Tool | None = None, strategy: str = "6d",
                  *, roi: RoiLike = None, patches: PatchSet | Sequence[Patch] | None = None, depth_offset: float | None = None, placement: PlacementError | None = None,
                  collision: CollisionSettings = CollisionSettings(), poses: PoseSetSettings = PoseSetSettings(),
                  limits: MotionLimits = MotionLimits(), timing: TimingSettings = TimingSettings(),
                  approach: ApproachSettings = ApproachSettings(), seed: int = 0) -> CoveragePlan:
    """Plan a coverage scan of ``mesh`` (trimesh in RW, metres).

    fov, overlap : patch footprint (m) and overlap fraction (see :func:`planner.sample_patches`), or
        overlap="auto": what the placement error needs (``placement``, see planner.coverage.overlap).
    cell : robots.Cell (default ``robots.default_cell()``); tool : robots.Tool (default ``cell.tool``).
    strategy : "6d" (normal-aligned probe) or "translation" (fixed downward probe).
    roi, depth_offset : passed to ``sample_patches``; patches : a PatchSet or list of Patch to use instead.
    collision, poses, limits, timing, approach : settings groups (:mod:`planner.settings`); the
        motion starts and ends at the home configuration and approaches / retracts every scan pose along
        the beam (``approach``).
    seed : the plan seed (each OMPL query's seed is derived from it and the query: plans are reproducible).

    Returns a :class:`CoveragePlan` that passed the final validation; raises PlanInputError for bad
    input (including "nothing reachable") and PlanInvalidError if the final validation fails.
    """
    stage: dict[str, float] = {}
    t_all = t0 = time.perf_counter()
    c_all = c0 = time.process_time()

    def lap(name):  # wall time "<stage>_s" and this process's CPU time "<stage>_cpu_s"
        nonlocal t0, c0
        now, cpu = time.perf_counter(), time.process_time()
        stage[name] = now - t0
        stage[name[:-2] + "_cpu_s"] = cpu - c0
        t0, c0 = now, cpu

    s = setup(mesh, strategy, cell, tool, limits, timing)
    overlap = resolve_overlap(overlap, fov, placement)
    sampled = sample(mesh, fov, overlap, roi, strategy, s.tool.oct, patches, depth_offset)
    lap("patches_s")
    world = build_world(mesh, s, collision, seed)
    near = near_tissue(world, s.robot, s.tool.H_og, timing.near_tissue, s.jac) if timing.cartesian_speed is not None else None
    lap("world_s")
    if strategy == "translation":  # the baseline keeps its one probe orientation: no turns, tilts or fields
        poses = replace(poses, search="single-normal")
    lines = line_cache(world, s, approach, poses)
    sampled, reach, search = candidates(mesh, sampled, s, world, poses, fov, overlap, approach, lines)
    lap("ik_s")
    visit, ordering = order(reach, s)
    lap("ordering_s")
    beams = approaches(visit, reach, s, world, approach, poses, lines)
    reach = Reach(reach.cands, {**reach.losses, **beams.losses})
    lap("approach_s")
    con = connect(beams, sampled.patches, world, limits, seed)
    lap("transitions_s")
    timed = time_plan(con, beams, sampled.patches, s, world, near)
    lap("timing_s")
    rep = validate(timed, con, beams, reach, s, world, timing, near, approach.distance)
    lap("validate_s")
    stage["total_s"] = time.perf_counter() - t_all
    stage["total_cpu_s"] = time.process_time() - c_all
    settings = {**settings_dict(collision, poses, limits, timing, approach), "seed": seed,
                "excluded_pairs": [list(p) for p in world.excluded_pairs]}
    plan = assemble(mesh, sampled, reach, con, timed, rep, ordering, s, settings, fov, overlap, strategy, stage, search,
                    plan_approach(beams, con, timed, approach.distance))
    if not rep.valid:
        raise PlanInvalidError("the planned trajectory failed the final validation: " + "; ".join(rep.failures[:5]),
                               plan)
    return plan

