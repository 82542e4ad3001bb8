"""Joint waypoints of a plan, as executed by a controller, and their CSV/JSON export.

:func:`plan_waypoints` turns a :class:`planner.plan.CoveragePlan` into the
sequence a controller executes: the home configuration; for every scan pose, the
via points of the transition to its approach point (chosen from the validated,
timed trajectory so that joint linear interpolation between consecutive points
stays within ``tolerance`` of it), the approach point, the scan pose (reached
along the beam) and the approach point again (the retract); then the via points
of the way back and home. Each waypoint carries the peak TCP and
orientation speeds of the planned trajectory on the segment that ends there,
so a controller program can be limited to them (never faster than planned).
The RAPID writer (:mod:`planner.rapid`) uses the same waypoints.
"""
from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robots.fields import integer, number, number_array, string
from robots.files import atomic_write_text

from .errors import PlanError, PlanInputError, bad_input
from .motion.kinematics import ProbeKinematics
from .plan import CoveragePlan

if TYPE_CHECKING:
    from planner.motion.trajectory import JointTrajectory
    from robots.robot import Robot
    from robots.typing import ArrayLike, PathLike

WAYPOINTS_SCHEMA = "oct6d.joint_waypoints/1"

#: Default maximum joint deviation (rad) between the trajectory and joint-linear motion through the via points.
DEFAULT_VIA_TOLERANCE = np.deg2rad(0.5)


@dataclass(frozen=True)
class Waypoint:
    """One point of the executed sequence.

    index : position in the sequence (0-based).
    time : time on the planned trajectory (s) at which it is reached.
    kind : "home" (start and end, at rest), "via" (a transition point, passed through), "approach" (the
        approach point, reached at rest), "scan" (a scan pose: stop and acquire; reached along the beam) or
        "retract" (back at the approach point, along the beam).
    patch_id : the patch acquired at a scan pose; for the other points the patch they lead to or come from.
    scan_index : index in ``plan.order`` of the scan pose this point belongs to (leads to).
    q : (6,) joint angles (rad).
    v_tcp : peak TCP speed (m/s) of the planned trajectory on the segment ending here (0 for the first).
    v_ori : peak tool angular speed (rad/s) on that segment.
    """

    index: int
    time: float
    kind: str
    patch_id: int
    scan_index: int
    q: np.ndarray
    v_tcp: float
    v_ori: float


def _check_plan(plan, robot=None) -> CoveragePlan:
    if not isinstance(plan, CoveragePlan):
        raise bad_input(PlanInputError, "plan", type(plan).__name__, "pass a planner.CoveragePlan (see planner.load_plan)")
    if not plan.order:
        raise bad_input(PlanInputError, "plan.order", plan.order, "the plan has no reachable scan pose to export")
    if len(plan.scan_times) != len(plan.order):
        raise bad_input(PlanInputError, "plan.scan_times", len(plan.scan_times),
                        f"need one time per entry of plan.order ({len(plan.order)})")
    for pid in plan.order:
        q = plan.patch(pid).q
        if q is None or np.shape(q) != (6,) or not np.all(np.isfinite(q)):
            raise bad_input(PlanInputError, f"patch {pid}.q", q, "every planned patch needs 6 finite joint angles (rad)")
    if len(plan.order) > 1 and plan.trajectory is None:
        raise bad_input(PlanInputError, "plan.trajectory", None, "a plan with several scan poses needs its timed trajectory")
    from .plan_checks import check_exportable

    check_exportable(plan, robot)
    return plan


def _via_times(traj, ta: float, tb: float, tol: float, n_check: int = 16, depth: int = 0) -> list[float]:
    """Interior times in (ta, tb) such that joint-linear interpolation stays within ``tol`` of ``traj``."""
    ts = np.linspace(ta, tb, n_check + 2)[1:-1]
    q = traj(ts)
    qa, qb = traj(ta), traj(tb)
    lin = qa + ((ts - ta) / (tb - ta))[:, None] * (qb - qa)
    if np.abs(q - lin).max() <= tol:
        return []
    if depth > 14:
        raise PlanError(f"could not approximate the trajectory on [{ta:.4f}, {tb:.4f}] s within {tol:.2e} rad")
    tm = 0.5 * (ta + tb)
    return (_via_times(traj, ta, tm, tol, n_check, depth + 1) + [tm]
            + _via_times(traj, tm, tb, tol, n_check, depth + 1))


def segment_peak_speeds(kin: ProbeKinematics, traj: JointTrajectory, ta: float, tb: float, n: int = 33
                        ) -> tuple[float, float]:
    """Peak TCP speed (m/s) and tool angular speed (rad/s) of ``traj`` on [ta, tb], sampled at ``n`` times.

    ``kin``: the :class:`ProbeKinematics` of the robot with the TCP (e.g. H_og) as its point; speeds exact at
    each sample (batched forward kinematics). The sampled peak never exceeds the true peak.
    """
    ts = np.linspace(ta, tb, n)
    Q, dQ = traj(ts), traj(ts, 1)
    return float(np.max(kin.speeds(Q, dQ))), float(np.max(kin.angular_speeds(Q, dQ)))


def _check_passage(traj, t: float, q, what: str) -> None:
    err = float(np.abs(traj(t) - np.asarray(q, float)).max())
    if err > 1e-6:
        raise bad_input(PlanInputError, f"plan trajectory at {what}", f"{err:.2e} rad",
                        "the trajectory must pass through every scan pose, approach point and home at its time; re-plan")


def _move_to(out: list, plan, kin: ProbeKinematics, ta: float, tb: float, end: tuple, vias: bool,
             tolerance: float) -> None:
    """Append the (via points and the) end point ``end`` = (kind, patch id, scan index, q) of the motion
    on [ta, tb], each with the planned peak speeds of the segment ending there (``kin``: the TCP's)."""
    traj = plan.trajectory
    kind, pid, k, q = end
    inner = _via_times(traj, ta, tb, tolerance) if vias else []
    edges = [ta] + inner + [tb]
    for j, tv in enumerate(inner):
        v, w = segment_peak_speeds(kin, traj, edges[j], edges[j + 1])
        out.append(Waypoint(len(out), float(tv), "via", int(pid), k, traj(tv), v, w))
    v, w = segment_peak_speeds(kin, traj, edges[-2], edges[-1]) if tb > ta else (0.0, 0.0)
    _check_passage(traj, tb, q, f"{kind} {k} (patch {pid})")
    out.append(Waypoint(len(out), float(tb), kind, int(pid), k, np.asarray(q, float).copy(), v, w))


def _approach_waypoints(plan: CoveragePlan, robot, H_tcp, tolerance: float) -> list[Waypoint]:
    """home, then per scan: vias, approach, scan, retract; then vias and home (see the module docstring)."""
    ap, times, traj = plan.approach, np.asarray(plan.scan_times, float), plan.trajectory
    assert ap is not None and traj is not None
    _check_passage(traj, 0.0, ap.home, "home (start)")
    kin = ProbeKinematics(robot, H_tcp)
    out = [Waypoint(0, 0.0, "home", int(plan.order[0]), 0, np.asarray(ap.home, float).copy(), 0.0, 0.0)]
    t_prev = 0.0
    for k, pid in enumerate(plan.order):
        q_scan = np.asarray(plan.patch(pid).q, float)
        _move_to(out, plan, kin, t_prev, float(ap.arrive[k]), ("approach", pid, k, ap.q[k]), True, tolerance)
        _move_to(out, plan, kin, float(ap.arrive[k]), float(times[k]), ("scan", pid, k, q_scan), False,
                 tolerance)
        _move_to(out, plan, kin, float(times[k] + plan.dwell), float(ap.leave[k]),
                 ("retract", pid, k, ap.q[k]), False, tolerance)
        t_prev = float(ap.leave[k])
    n = len(plan.order) - 1
    _move_to(out, plan, kin, t_prev, traj.duration, ("home", plan.order[-1], n, ap.home), True, tolerance)
    return out


def plan_waypoints(plan: CoveragePlan, robot: Robot, H_tcp_flange: ArrayLike | None = None,
                   tolerance: float = DEFAULT_VIA_TOLERANCE) -> list[Waypoint]:
    """The executed sequence of a plan: home, via points, approach points, scan poses, with planned peak speeds.

    Parameters
    ----------
    plan : a CoveragePlan with joint solutions, scan times and trajectory.
    robot : robots.Robot used for the speeds (Jacobian of the flange).
    H_tcp_flange : TCP pose in the flange frame G (default: plan.tool["H_og"]).
    tolerance : max joint deviation (rad) between the trajectory and joint-linear motion between points.
    """
    _check_plan(plan, robot)
    if not (np.isfinite(tolerance) and 0 < tolerance < 0.5):
        raise bad_input(PlanInputError, "tolerance", tolerance, "give a joint tolerance in radians, e.g. 0.0087 (0.5 deg)")
    H_tcp = np.asarray(plan.tool["H_og"] if H_tcp_flange is None else H_tcp_flange, float)
    return _approach_waypoints(plan, robot, H_tcp, tolerance)


# ----------------------------------------------------------------------------- files

def _atomic_write_text(path: Path, text: str) -> Path:
    path = Path(path)
    if path.is_dir():
        raise bad_input(PlanInputError, "path", str(path), "give a file name, not a folder")
    try:
        return atomic_write_text(path, text, mode=0o644)
    except OSError as e:
        raise bad_input(PlanInputError, "output folder", str(path.parent),
                        f"it cannot be written ({e.strerror or e}); choose a writable folder") from None


def waypoints_csv(waypoints: Sequence[Waypoint]) -> str:
    """CSV text: index,time_s,kind,patch_id,scan_index,q1_rad..q6_rad,v_tcp_m_s,v_ori_rad_s (repr precision)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["index", "time_s", "kind", "patch_id", "scan_index"] + [f"q{i}_rad" for i in range(1, 7)]
               + ["v_tcp_m_s", "v_ori_rad_s"])
    for p in waypoints:
        w.writerow([p.index, repr(p.time), p.kind, p.patch_id, p.scan_index] + [repr(float(x)) for x in p.q]
                   + [repr(p.v_tcp), repr(p.v_ori)])
    return buf.getvalue()


def waypoints_dict(waypoints: Sequence[Waypoint], plan: CoveragePlan | None = None) -> dict:
    """JSON-ready dict (schema ``oct6d.joint_waypoints/1``), radians / seconds / m/s."""
    d: dict[str, Any] = {"schema": WAYPOINTS_SCHEMA, "units": {"q": "rad", "time": "s", "v_tcp": "m/s", "v_ori": "rad/s"},
         "waypoints": [{"index": p.index, "time": p.time, "kind": p.kind, "patch_id": p.patch_id,
                        "scan_index": p.scan_index, "q": [float(x) for x in p.q],
                        "v_tcp": p.v_tcp, "v_ori": p.v_ori} for p in waypoints]}
    if plan is not None:
        d.update(robot=plan.robot, dwell=float(plan.dwell), cycle_time=float(plan.cycle_time),
                 H_og=np.asarray(plan.tool["H_og"], float).tolist())
    return d


def write_waypoints(path: PathLike, waypoints: Sequence[Waypoint], plan: CoveragePlan | None = None) -> Path:
    """Write waypoints as CSV (``.csv``) or JSON (``.json``) atomically; returns the path."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return _atomic_write_text(path, waypoints_csv(waypoints))
    if path.suffix.lower() == ".json":
        return _atomic_write_text(path, json.dumps(waypoints_dict(waypoints, plan), indent=1))
    raise bad_input(PlanInputError, "waypoint file", str(path), "use a .csv or .json file name")


def read_waypoints(path: PathLike) -> list[Waypoint]:
    """Read a waypoint file written by :func:`write_waypoints` (CSV or JSON)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise bad_input(PlanInputError, "waypoint file", str(path), "the file does not exist") from None
    try:
        if path.suffix.lower() == ".json":
            d = json.loads(text)
            if d.get("schema") != WAYPOINTS_SCHEMA:
                raise bad_input(PlanInputError, f"{path}: schema", d.get("schema"), f"expected '{WAYPOINTS_SCHEMA}'")
            rows = d["waypoints"]
            return _checked_waypoints([_json_waypoint(r, f"{path}: waypoints[{k}]") for k, r in enumerate(rows)], path)
        rows = list(csv.DictReader(io.StringIO(text)))
        return _checked_waypoints(
            [Waypoint(int(r["index"]), float(r["time_s"]), r["kind"], int(r["patch_id"]), int(r["scan_index"]),
                      np.array([float(r[f"q{i}_rad"]) for i in range(1, 7)]), float(r["v_tcp_m_s"]),
                      float(r["v_ori_rad_s"])) for r in rows], path)
    except (KeyError, ValueError, TypeError, AttributeError) as e:
        if isinstance(e, PlanInputError):
            raise
        raise bad_input(PlanInputError, "waypoint file", str(path), f"malformed ({e!r}); re-export it") from None


def _json_waypoint(r: dict, where: str) -> Waypoint:
    """One row of a waypoint JSON, each field of its JSON type (no coercion of text or true/false)."""
    if not isinstance(r, dict):
        raise bad_input(PlanInputError, where, r, "expected a JSON object per waypoint")
    return Waypoint(integer(r["index"], f"{where}.index", PlanInputError),
                    number(r["time"], f"{where}.time", PlanInputError), string(r["kind"], f"{where}.kind", PlanInputError),
                    integer(r["patch_id"], f"{where}.patch_id", PlanInputError),
                    integer(r["scan_index"], f"{where}.scan_index", PlanInputError),
                    number_array(r["q"], f"{where}.q", PlanInputError, shape=(6,)),
                    number(r["v_tcp"], f"{where}.v_tcp", PlanInputError),
                    number(r["v_ori"], f"{where}.v_ori", PlanInputError))


def _checked_waypoints(waypoints: list[Waypoint], path: Path) -> list[Waypoint]:
    """Finite joints (6, rad), times (s, non-decreasing from 0) and speeds of read waypoints."""
    last = 0.0
    for k, w in enumerate(waypoints):
        where = f"{path}: waypoint {k}"
        number_array(w.q, f"{where}.q", PlanInputError, shape=(6,))
        t = number(w.time, f"{where}.time", PlanInputError, minimum=last)
        number(w.v_tcp, f"{where}.v_tcp", PlanInputError, minimum=0.0)
        number(w.v_ori, f"{where}.v_ori", PlanInputError, minimum=0.0)
        last = t
    return waypoints

