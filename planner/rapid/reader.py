"""Read RAPID programs back into SI units, re-solve their robtargets and compare them with the plan.

:func:`read_rapid` parses and checks a program (.pgf and its modules) and collects its data and
motions in execution order; :func:`solve_robtarget` re-solves a robtarget with the robot's IK
honouring its robconf (the one solution whose cf1/cf4/cf6 quadrants and cfx match, as the
controller does with ConfJ/ConfL on); :func:`round_trip` checks a written program against its
plan: re-solved joints vs planned joints (scan poses and approach points), the home jointtarget,
tooldata vs H_og, the sequence of moves (home, then per scan pose approach point, scan pose,
approach point, then home) and segment speeds vs the planned trajectory.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import PlanError, PlanInputError, bad_input
from .check import check_program
from .nodes import Decl, Name, ProcCall, literal_value
from .values import pose_from_rapid, robconf

if TYPE_CHECKING:
    from planner.motion.trajectory import JointTrajectory
    from planner.plan import CoveragePlan
    from robots.robot import Robot
    from robots.typing import ArrayLike, PathLike

#: Tolerance (rad) on the quadrant boundaries of cf1/cf4/cf6 when matching a re-solved joint vector.
QUADRANT_TOL = 1e-6
#: Relative tolerance when comparing a programmed speed with the (densely sampled) planned peak.
SPEED_RTOL = 1e-3
MOVES = ("MOVEABSJ", "MOVEJ", "MOVEL")


@dataclass(frozen=True)
class RapidTarget:
    """A robtarget: TCP pose in the work object (4x4, m) and robconf (cf1, cf4, cf6, cfx)."""

    name: str
    H_tcp_wobj: np.ndarray
    conf: tuple


@dataclass(frozen=True)
class RapidMove:
    """One motion instruction in execution order: instr, target name, speed name, zone, tool, wobj."""

    instr: str
    target: str
    speed: str
    zone: str
    tool: str
    wobj: str | None
    module: str
    line: int


@dataclass
class RapidProgram:
    """A program read back in SI units.

    tools : {name: (H_tcp_tool0 4x4 m, mass kg, centre of mass in tool0 (3,) m)}.
    wobjs : {name: H_uframe_rw 4x4 m (the object frame is composed in)}.
    robtargets : {name: RapidTarget}; jointtargets : {name: (6,) rad}.
    speeds : {name: (v_tcp m/s, v_ori rad/s)}.
    moves : motions in execution order; acquisitions : [(patch id, index of the preceding move)];
    scan_fields : {patch id: scan field (m) passed to the acquisition hook}.
    """

    pgf: Path
    modules: list
    tools: dict = field(default_factory=dict)
    wobjs: dict = field(default_factory=dict)
    robtargets: dict = field(default_factory=dict)
    jointtargets: dict = field(default_factory=dict)
    speeds: dict = field(default_factory=dict)
    moves: list = field(default_factory=list)
    acquisitions: list = field(default_factory=list)
    scan_fields: dict = field(default_factory=dict)


def _pose(v) -> np.ndarray:
    return pose_from_rapid(v[0], v[1])


def _collect(prog: RapidProgram, d: Decl) -> None:
    if d.value is None or d.type not in ("tooldata", "wobjdata", "robtarget", "jointtarget", "speeddata"):
        return
    v = literal_value(d.value)
    if d.type == "tooldata":
        prog.tools[d.name] = (_pose(v[1]), float(v[2][0]), np.asarray(v[2][1], float) / 1000.0)
    elif d.type == "wobjdata":
        prog.wobjs[d.name] = _pose(v[3]) @ _pose(v[4])
    elif d.type == "robtarget":
        prog.robtargets[d.name] = RapidTarget(d.name, _pose(v), tuple(int(c) for c in v[2]))
    elif d.type == "jointtarget":
        prog.jointtargets[d.name] = np.radians(np.asarray(v[0], float))
    else:
        prog.speeds[d.name] = (float(v[0]) / 1000.0, math.radians(float(v[1])))


def _move(st: ProcCall, module: str) -> RapidMove:
    names: list[str] = []
    for a in st.args:
        if a.switch is not None:
            continue
        if not isinstance(a.value, Name):
            raise bad_input(PlanInputError, f"{module}:{st.line}", st.name,
                            "the reader expects named targets, speeds, zones and tools")
        names.append(a.value.name)
    wobj = [a.value.name for a in st.args if a.switch and a.switch.upper() == "WOBJ" and isinstance(a.value, Name)]
    return RapidMove(st.name.upper(), names[0], names[1], names[2], names[3], wobj[0] if wobj else None, module,
                     st.line)


def _acquisition(prog: RapidProgram, st: ProcCall, module: str) -> None:
    args = [literal_value(a.value) for a in st.args if a.switch is None]
    if not args or float(args[0]) != int(args[0]):
        raise bad_input(PlanInputError, f"{module}:{st.line}", st.name, "the hook is called with the patch id first")
    pid = int(args[0])
    prog.acquisitions.append((pid, len(prog.moves) - 1))
    if len(args) > 1:
        prog.scan_fields[pid] = float(args[1]) / 1000.0


def read_rapid(pgf_path: PathLike, external_procs: Iterable[str] = (), hook_procs: Iterable[str] = ("OctAcquire",)) -> RapidProgram:
    """Parse and check a program written by :func:`planner.rapid.write_rapid`.

    hook_procs : names of the acquisition routine(s); their calls ``Hook <patch id>, <field mm>;``
    are recorded in ``acquisitions`` and ``scan_fields``. Raises :class:`RapidSyntaxError` on bad text.
    """
    pgf_path = Path(pgf_path)
    mods = check_program(pgf_path, external_procs=external_procs)
    prog = RapidProgram(pgf_path, [m.name for m in mods])
    routines = {}
    for m in mods:
        for d in m.decls:
            _collect(prog, d)
        for r in m.routines:
            routines[r.name.upper()] = (m.name, r)
    hooks = {h.upper() for h in hook_procs}

    def run(name: str, depth: int = 0) -> None:
        if depth > 16:
            raise bad_input(PlanInputError, f"{pgf_path}: routine", name, "routines call each other too deeply")
        mname, r = routines[name.upper()]
        for st in r.statements:
            if not isinstance(st, ProcCall):
                continue
            key = st.name.upper()
            if key in MOVES:
                prog.moves.append(_move(st, mname))
            elif key in hooks:
                _acquisition(prog, st, mname)
            elif key in routines:
                run(key, depth + 1)

    run("main")
    return prog


def solve_robtarget(robot: Robot, H_tcp_rw: ArrayLike, conf: Sequence[int], H_tcp_flange: ArrayLike, seed: ArrayLike | None = None) -> np.ndarray:
    """Joint vector (rad) reaching TCP pose ``H_tcp_rw`` in the configuration ``conf`` = (cf1, cf4, cf6, cfx).

    Uses the robot's closed-form IK (every branch and 2 pi alternative within the limits)
    and keeps the solution whose cfx equals conf[3] and whose axes 1, 4, 6 lie in the
    quadrants cf1, cf4, cf6 (boundaries widened by 1e-6 rad). Raises PlanError when none does.
    """
    res = robot.ik(np.asarray(H_tcp_rw, float), tool=np.asarray(H_tcp_flange, float), seed=seed)
    matches = []
    for q in res.solutions:
        c = robconf(robot, q)
        inside = all(cf * math.pi / 2 - QUADRANT_TOL <= q[j] <= (cf + 1) * math.pi / 2 + QUADRANT_TOL
                     for j, cf in zip((0, 3, 5), conf[:3]))
        if c[3] == conf[3] and inside:
            matches.append(q)
    if not matches:
        raise PlanError(f"no IK solution with robconf {list(conf)} (IK: {len(res.solutions)} solutions, "
                        f"{res.reason or 'none matches'})")
    if len(matches) > 1 and max(np.abs(m - matches[0]).max() for m in matches) > 1e-6:
        raise PlanError(f"robconf {list(conf)} is ambiguous: {len(matches)} IK solutions match")
    return matches[0]


@dataclass
class RoundTripReport:
    """Program vs plan.

    joint_errors : {patch id: max |q_resolved - q_planned| (rad)} of the scan poses.
    tool_error_m, tool_error_rad : tooldata vs plan H_og (translation m, rotation rad).
    order_ok : the program visits the robtargets in the plan's order and acquires at each; for a plan with
        approach record also: starts with jHome, each scan pose between two moves to its approach point, ends
        with jHome.
    speed_violations : segments whose programmed speed exceeds the planned peak (name list).
    approach_errors : {patch id: max |q_resolved - q_planned| (rad)} of the approach points ({} without).
    home_error : max |jHome - planned home| (rad), 0 for a plan without approach record.
    """

    joint_errors: dict
    tool_error_m: float
    tool_error_rad: float
    order_ok: bool
    speed_violations: list
    approach_errors: dict = field(default_factory=dict)
    home_error: float = 0.0

    @property
    def max_joint_error(self) -> float:
        """Largest joint error (rad) of the scan poses, approach points and home."""
        return max([*self.joint_errors.values(), *self.approach_errors.values(), self.home_error])

    def ok(self, tol_rad: float = 1e-6, tol_m: float = 1e-6) -> bool:
        return (self.max_joint_error <= tol_rad and self.tool_error_m <= tol_m and self.tool_error_rad <= tol_rad
                and self.order_ok and not self.speed_violations)


def _one(d: dict, name, what: str):
    if name is not None:
        if name not in d:
            raise bad_input(PlanInputError, what, name, f"the program declares {sorted(d)}")
        return d[name]
    if len(d) != 1:
        raise bad_input(PlanInputError, what, sorted(d), "the program must declare exactly one; name it")
    return next(iter(d.values()))


def _patch_id(target: str, prefix: str = "pPatch_") -> int | None:
    return int(target.split("_", 1)[1]) if target.startswith(prefix) else None


def _planned_q(plan, name: str) -> np.ndarray | None:
    """The planned joints (rad) of a robtarget of the writer ("pPatch_<id>", "pApp_<id>"), None for others."""
    pid = _patch_id(name)
    if pid is not None:
        return np.asarray(plan.patch(pid).q, float)
    pid = _patch_id(name, "pApp_")
    if pid is not None and plan.approach is not None and pid in plan.order:
        return np.asarray(plan.approach.q[plan.order.index(pid)], float)
    return None


def _resolved_targets(plan, prog: RapidProgram, robot, H_wobj_rw, H_og) -> tuple[dict, dict, dict]:
    """({patch id: scan pose joint error}, {patch id: approach point joint error}, {robtarget name: q}) of the
    program's robtargets: re-solved; the planned joints where the plan has them."""
    errors: dict[int, float] = {}
    app_errors: dict[int, float] = {}
    resolved: dict[str, np.ndarray] = {}
    for name, tgt in prog.robtargets.items():
        seed = _planned_q(plan, name)
        q = solve_robtarget(robot, H_wobj_rw @ tgt.H_tcp_wobj, tgt.conf, H_og, seed=seed)
        resolved[name] = q
        if seed is None:
            continue
        pid, app = _patch_id(name), _patch_id(name, "pApp_")
        if pid is not None:  # the segment search follows the planned joints; their error is reported here
            errors[pid] = float(np.abs(q - seed).max())
        elif app is not None:
            app_errors[app] = float(np.abs(q - seed).max())
        resolved[name] = seed
    return errors, app_errors, resolved


def _sequence_ok(plan, prog: RapidProgram) -> bool:
    """The program's stops (moves other than via points) are those of the plan, in its order."""
    if plan.approach is None:
        return True
    want = ["jHome"]
    for pid in plan.order:
        want += [f"pApp_{pid}", f"pPatch_{pid}", f"pApp_{pid}"]
    return [m.target for m in prog.moves if not m.target.startswith("jVia_")] == [*want, "jHome"]


def _speed_violations(plan, prog: RapidProgram, robot, resolved: dict, H_og) -> list[str]:
    from ..export import segment_peak_speeds
    from ..motion.kinematics import ProbeKinematics

    traj, prev_t = plan.trajectory, 0.0
    out: list[str] = []
    if traj is None:
        return out
    kin = ProbeKinematics(robot, H_og)
    for m in prog.moves:
        q_end = prog.jointtargets[m.target] if m.instr == "MOVEABSJ" else resolved[m.target]
        t_end = time_of_passage(traj, q_end, prev_t)
        if m.speed in prog.speeds and t_end - prev_t > 1e-9:
            v_plan, w_plan = segment_peak_speeds(kin, traj, prev_t, t_end, n=129)
            v_prog, w_prog = prog.speeds[m.speed]
            # the writer's smallest speeds are 0.001 mm/s and 0.001 deg/s: a slower planned peak is written as those
            if v_prog > max(v_plan * (1 + SPEED_RTOL), 1e-6) + 1e-9 or \
                    w_prog > max(w_plan * (1 + SPEED_RTOL), math.radians(0.001)) + 1e-9:
                out.append(f"{m.speed}: {v_prog * 1000:.3f} mm/s, {math.degrees(w_prog):.3f} deg/s "
                           f"> planned {v_plan * 1000:.3f} mm/s, {math.degrees(w_plan):.3f} deg/s")
        prev_t = t_end
        pid = _patch_id(m.target)
        if pid is not None and m.instr != "MOVEABSJ":
            # the robot dwells there for the acquisition: the next segment starts when it leaves
            k = plan.order.index(pid)
            t_next = plan.scan_times[k + 1] if k + 1 < len(plan.order) else traj.duration
            prev_t = max(t_end, min(plan.scan_times[k] + plan.dwell, t_next))
    return out


def round_trip(plan: CoveragePlan, pgf_path: PathLike, robot: Robot | None = None, tool_name: str | None = None, wobj_name: str | None = None, hook_procs: Iterable[str] = ("OctAcquire",),
               external_procs: Iterable[str] = ()) -> RoundTripReport:
    """Read the program at ``pgf_path`` and compare it with ``plan`` (see :class:`RoundTripReport`)."""
    from robots import load_robot, pose_error
    from robots.robot import H_TOOL0_FLANGE

    robot = robot or load_robot(plan.robot)
    prog = read_rapid(pgf_path, external_procs=external_procs, hook_procs=hook_procs)
    H_tcp_tool0, _, _ = _one(prog.tools, tool_name, "tooldata")
    H_wobj_rw = _one(prog.wobjs, wobj_name, "wobjdata")
    H_og_read = H_TOOL0_FLANGE @ H_tcp_tool0
    tool_err_m, tool_err_rad = pose_error(np.asarray(plan.tool["H_og"], float), H_og_read)
    # robtargets are what the controller's own model solves: an identified arm's are compensated for it
    controller = getattr(robot, "controller", robot)
    errors, app_errors, resolved = _resolved_targets(plan, prog, controller, H_wobj_rw, H_og_read)
    visited = [_patch_id(m.target) for m in prog.moves if m.instr != "MOVEABSJ" and _patch_id(m.target) is not None]
    acquired = [pid for pid, _ in prog.acquisitions]
    order_ok = visited == list(plan.order) and acquired == list(plan.order) and _sequence_ok(plan, prog)
    violations = _speed_violations(plan, prog, robot, resolved, np.asarray(plan.tool["H_og"], float))
    home_error = 0.0
    if plan.approach is not None:
        home_error = float(np.abs(_one(prog.jointtargets, "jHome", "home jointtarget") - plan.approach.home).max())
    return RoundTripReport(errors, tool_err_m, tool_err_rad, order_ok, violations, app_errors, home_error)


def time_of_passage(traj: JointTrajectory, q: np.ndarray, t0: float, step: float = 0.002, window: float = 20.0) -> float:
    """First time >= t0 (s) at which ``traj`` passes through joint vector ``q`` (closest approach, rad).

    Searches forward in windows of ``window`` s sampled every ``step`` s; PlanError when it never does.
    """
    lo = t0
    while lo <= traj.duration:
        hi = min(lo + window, traj.duration)
        ts = np.arange(lo, hi + step, step)
        d = np.abs(traj(ts) - q).max(axis=1)
        # a sample is at most step * (peak joint speed) from the true passage
        tol = 1e-6 + 1.01 * step * float(np.abs(traj(ts, 1)).max())
        near = np.flatnonzero(d < tol)
        if near.size:
            i = j = near[0]
            while j + 1 < len(ts) and d[j + 1] < tol:
                j += 1
            if j == len(ts) - 1 and hi < traj.duration and i > 1:
                lo = ts[i] - step  # the passage runs past the window: look again from its start
                continue
            return max(_refine(traj, q, ts, i + int(np.argmin(d[i:j + 1]))), t0)
        if hi >= traj.duration:
            break
        lo = hi - step
    raise PlanError(f"the program's joint target {np.round(q, 4).tolist()} is not on the planned trajectory "
                    f"after t = {t0:.3f} s")


def _refine(traj, q, ts, k: int) -> float:
    a, b = ts[max(k - 1, 0)], ts[min(k + 1, len(ts) - 1)]
    for _ in range(3):
        fine = np.linspace(a, b, 101)
        m = int(np.argmin(np.abs(traj(fine) - q).max(axis=1)))
        a, b = fine[max(m - 1, 0)], fine[min(m + 1, 100)]
    return float(fine[m])

