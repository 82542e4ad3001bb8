"""A coverage plan as a RAPID program: syntax trees built from the plan, printed, checked, written atomically.

What the program does
---------------------
``PROC main()`` sets ``ConfJ \\On`` / ``ConfL \\On`` (every robtarget is reached in the arm
configuration of its robconf, i.e. the joint solution the planner validated; the controller stops
rather than switching branch) and ``SingArea \\Off`` (the tool orientation is followed exactly),
moves to the declared home jointtarget ``jHome`` and runs the part routines. The motion follows
the plan's executed sequence (:func:`planner.export.plan_waypoints`):

``MoveAbsJ jHome`` (from wherever the robot stands, at ``vApproach``: jog it near home first), then
for every scan pose the planned transition as ``MoveAbsJ`` via points of the validated trajectory,
``MoveJ`` to the approach point ``pApp_<id>`` (the scan pose moved the plan's approach distance back
along the beam), ``MoveL`` along the beam to ``pPatch_<id>``, the acquisition, and ``MoveL`` back to
``pApp_<id>``; after the last one the planned way back (via points) and ``MoveAbsJ jHome``: the
program ends retracted, at home. A plan without home / approach record is refused
(:func:`planner.plan_checks.check_exportable`).

Every segment has its own speeddata: the peak TCP and orientation speeds of the planned
trajectory on it, rounded down, so the controller is never asked to move faster than planned.
The main module's header states the plan's verdict and coverage.

Data: ``PERS tooldata`` (the OCT TCP, frame O, in tool0; point-mass load from the Tool),
``PERS wobjdata`` (user frame ``H_wobj_rw``), ``CONST robtarget`` (mm, quaternion [w, x, y, z],
robconf, extax 9E9), ``CONST jointtarget`` / ``CONST speeddata`` per segment.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from robots import Robot

from ..errors import PlanError, PlanInputError, bad_input
from ..export import Waypoint, plan_waypoints
from ..plan import CoveragePlan
from .check import check_trees
from .names import MAX_STRING, ascii_text
from .nodes import Arg, Binary, Comment, Decl, FuncCall, Module, Name, Num, ProcCall, Routine, Statement, Str, num
from .options import AcquisitionHook, RapidOptions
from .parser import parse_module
from .printer import format_module
from .values import (
    jointtarget_node,
    robconf,
    robtarget_node,
    speed_node,
    tool_load,
    tooldata_node,
    wobjdata_node,
)

if TYPE_CHECKING:
    from planner.report import FeasibilityReport
    from robots.tool import Tool
    from robots.typing import PathLike


@dataclass(frozen=True)
class RapidFiles:
    """Files written by :func:`write_rapid`: program file, modules (main first)."""

    pgf: Path
    modules: tuple


@dataclass(frozen=True)
class _Context:
    """What every part of the program needs: plan, robot, names, transforms."""

    plan: CoveragePlan
    robot: Robot
    options: RapidOptions
    H_og: np.ndarray
    H_rw_wobj: np.ndarray

    def move(self, instr: str, target: str, speed: str, zone: str) -> ProcCall:
        o = self.options
        return ProcCall(instr, (Arg(Name(target)), Arg(Name(speed)), Arg(Name(zone)), Arg(Name(o.tool_name)),
                                Arg(Name(o.wobj_name), "WObj")))

    def robtarget(self, name: str, q) -> Decl:
        # an identified arm: the pose the controller's nominal model gives q (compensated robtarget)
        controller = getattr(self.robot, "controller", self.robot)
        H_tcp_rw = controller.fk(q, self.robot.flange_frame) @ self.H_og
        return Decl("CONST", "robtarget", name, robtarget_node(self.H_rw_wobj @ H_tcp_rw, robconf(self.robot, q)))


def _c(text: str) -> Comment:
    return Comment(" " + ascii_text(text))


def scan_field_mm(plan: CoveragePlan, pid: int) -> float:
    """Side of the square scan field (mm) the OCT scans at patch ``pid``: its own field of view, else the plan's."""
    patch = plan.patch(pid)
    fov = getattr(patch, "fov", None)
    return 1000.0 * float(plan.fov if fov is None else fov)


# ----------------------------------------------------------------------------- part modules

def _scan_statements(ctx: _Context, k: int, wps: list[Waypoint]) -> tuple[list, list]:
    """(data, statements) of the sequence that ends at scan k (approach, scan, acquisition, retract)."""
    plan, o = ctx.plan, ctx.options
    data: list[Decl] = []
    body: list[Statement] = []
    scan = next(w for w in wps if w.kind == "scan")
    pid = scan.patch_id
    cx, cy, cz = np.asarray(plan.patch(pid).center, float) * 1000.0
    body.append(_c(f"scan {k + 1}/{len(plan.order)}: patch {pid}, surface point ({cx:.2f}, {cy:.2f}, {cz:.2f}) mm, "
                   f"planned arrival t = {scan.time:.3f} s"))
    data.append(ctx.robtarget(f"pPatch_{pid}", scan.q))
    along_beam = any(w.kind in ("approach", "retract") for w in wps)
    if along_beam:
        app = next(w for w in wps if w.kind in ("approach", "retract"))
        data.append(ctx.robtarget(f"pApp_{pid}", app.q))
    m = 0
    for w in wps:
        if w.kind == "home":
            if w.index > 0:  # the way back: the program ends at home (the first home is the main routine's)
                data.append(Decl("CONST", "speeddata", "vHome", speed_node(w.v_tcp, w.v_ori)))
                body.append(ctx.move("MoveAbsJ", "jHome", "vHome", "fine"))
            continue
        if w.kind == "via":
            m += 1
            jn, vn = f"jVia_{k + 1}_{m}", f"vSeg_{k + 1}_{m}"
            data += [Decl("CONST", "jointtarget", jn, jointtarget_node(w.q)),
                     Decl("CONST", "speeddata", vn, speed_node(w.v_tcp, w.v_ori))]
            body.append(ctx.move("MoveAbsJ", jn, vn, o.via_zone))
            continue
        vn = {"approach": f"vApp_{k + 1}", "scan": f"vScan_{k + 1}", "retract": f"vRet_{k + 1}"}[w.kind]
        speed = Name("vApproach") if w.v_tcp <= 0 and w.v_ori <= 0 else None
        if speed is None:
            data.append(Decl("CONST", "speeddata", vn, speed_node(w.v_tcp, w.v_ori)))
        target = f"pPatch_{pid}" if w.kind == "scan" else f"pApp_{pid}"
        linear = w.kind == "retract" or (w.kind == "scan" and along_beam)
        body.append(ctx.move("MoveL" if linear else "MoveJ", target, vn if speed is None else "vApproach", "fine"))
        if w.kind == "scan":
            body.append(ProcCall(o.hook.routine, (Arg(Num(str(pid))), Arg(num(scan_field_mm(plan, pid), 3)))))
    return data, body


def _part_module(ctx: _Context, c: int, n_parts: int, scans: list[int], by_scan: dict) -> tuple[Module, str]:
    base = ctx.options.name
    mname, pname = f"{base}_P{c}", f"{base}_R{c}"
    data, body = [], []
    for k in scans:
        d, b = _scan_statements(ctx, k, by_scan[k])
        data += d
        body += b
    head = _c(f"oct6d scan poses {scans[0] + 1}..{scans[-1] + 1} of {len(ctx.plan.order)} (part {c} of {n_parts})")
    return Module(mname, (), (head, *data, Routine(pname, (), (), tuple(body)))), pname


# ----------------------------------------------------------------------------- main module

def _verdict_lines(plan: CoveragePlan, verdict) -> list[str]:
    cov = plan.coverage or {}
    planned = getattr(verdict, "coverage", None) if verdict is not None else None
    planned = cov.get("planned_coverage") if planned is None else planned
    pct = "n/a" if planned is None else f"{100 * float(planned):.1f} %"
    n = f"{len(plan.order)} of {int(cov.get('patches_total', len(plan.patches)))} patches planned"
    if verdict is None:
        state = "validation passed" if plan.valid else "VALIDATION FAILED"
    else:
        state = "FEASIBLE" if verdict.feasible else "NOT FEASIBLE: " + "; ".join(verdict.reasons)
    return [f"Plan verdict: {state}", f"Planned coverage of the ROI: {pct} ({n})"]


def _header(ctx: _Context, verdict) -> list[Comment]:
    plan, o, hook = ctx.plan, ctx.options, ctx.options.hook
    lines = [o.title[:100],
             f"generated by oct6d from a plan for robot {plan.robot}: {len(plan.order)} scan poses, planned cycle "
             f"time {plan.cycle_time:.1f} s",
             *_verdict_lines(plan, verdict),
             "Frames: robtargets are the OCT TCP (tooldata below, frame O: z along the beam) in the work",
             "  object, in mm; orientations are unit quaternions [q1, q2, q3, q4] = [w, x, y, z].",
             "ConfJ \\On / ConfL \\On: every robtarget is reached in the arm configuration of its robconf",
             "  [cf1, cf4, cf6, cfx] (the planned joint solution); the controller stops instead of switching.",
             "SingArea \\Off: the tool orientation is followed exactly (scan poses need the planned beam",
             "  direction); transitions are joint moves (MoveAbsJ) through via points of the validated path.",
             "Start: jog the robot near jHome; the move to jHome runs at vApproach and is not planned.",
             *_approach_lines(plan),
             "Speeds: each segment's speeddata is the planned peak TCP / orientation speed, rounded down.",
             "Tool load: point mass estimate from the tool model; refine it with LoadIdentify."]
    if hook.mode == "call":
        lines.append(f"Acquisition: PROC {hook.proc}(num patch, num field) must be defined in another module; "
                     "field = scan field in mm.")
    else:
        wait = (f"wait {_wait(ctx):.3f} s." if hook.mode == "pulse_wait"
                else f"wait for {hook.done_signal} = 1 (at most {hook.max_wait:g} s).")
        field = f"set {hook.field_signal} to the scan field in 0.1 mm, " if hook.field_signal else ""
        lines.append(f"Acquisition: {field}pulse {hook.trigger_signal} (digital output), then {wait}")
    return [_c(t) for t in lines]


def _approach_lines(plan: CoveragePlan) -> list[str]:
    ap = plan.approach
    assert ap is not None  # plans without it are refused before (plan_checks)
    return [f"Motion: jHome -> for each scan pose its approach point pApp_<id>, {1000 * ap.distance:.1f} mm back "
            "along the beam", "  (MoveJ), MoveL along the beam to pPatch_<id>, the acquisition, MoveL back to "
            "pApp_<id>; then back to jHome."]


def _wait(ctx: _Context) -> float:
    hook = ctx.options.hook
    return float(ctx.plan.dwell if hook.wait_time is None else hook.wait_time)


def _hook_routine(ctx: _Context) -> Routine:
    hook: AcquisitionHook = ctx.options.hook
    body: list = [_c("acquisition hook: patch = patch id, field = side of the square scan field (mm)")]
    if hook.field_signal is not None:
        tenths = FuncCall("Round", (Binary("*", Name("field"), Num("10")),))
        body.append(ProcCall("SetGO", (Arg(Name(hook.field_signal)), Arg(tenths))))
    body.append(ProcCall("PulseDO", (Arg(num(hook.pulse_length, 4), "PLength"), Arg(Name(hook.trigger_signal)))))
    if hook.mode == "pulse_wait":
        body.append(ProcCall("WaitTime", (Arg(num(_wait(ctx), 4)),)))
    else:
        body.append(ProcCall("WaitDI", (Arg(Name(hook.done_signal)), Arg(Num("1")),
                                        Arg(num(hook.max_wait, 3), "MaxTime"))))
    return Routine("OctAcquire", (("num", "patch"), ("num", "field")), (), tuple(body))


def _main_module(ctx: _Context, part_procs: list[str], home_q, tool, verdict) -> Module:
    o = ctx.options
    mass, com = tool_load(tool)
    va, vo = o.approach_speed
    items: list = [*_header(ctx, verdict),
                   Decl("PERS", "tooldata", o.tool_name, tooldata_node(ctx.H_og, mass, com)),
                   Decl("PERS", "wobjdata", o.wobj_name, wobjdata_node(o.H_wobj_rw)),
                   Decl("CONST", "speeddata", "vApproach", speed_node(va / 1000.0, np.radians(vo))),
                   Decl("CONST", "jointtarget", "jHome", jointtarget_node(home_q)),
                   Decl("CONST", "string", "sTitle", _string(o.title))]
    if o.hook.mode != "call":
        items.append(_hook_routine(ctx))
    body = [ProcCall("ConfJ", (Arg(None, "On"),)), ProcCall("ConfL", (Arg(None, "On"),)),
            ProcCall("SingArea", (Arg(None, "Off"),)), ProcCall("TPWrite", (Arg(Name("sTitle")),)),
            ctx.move("MoveAbsJ", "jHome", "vApproach", "fine"),
            *[ProcCall(p) for p in part_procs],
            ProcCall("TPWrite", (Arg(_string("oct6d: scan complete")),))]
    items.append(Routine("main", (), (), tuple(body)))
    return Module(o.name, (), tuple(items))


def _string(text: str) -> Str:
    """A string node holding ``text`` made ASCII and cut to 80 characters."""
    return Str(ascii_text(text)[:MAX_STRING])


# ----------------------------------------------------------------------------- program

def build_program(plan: CoveragePlan, robot: Robot, tool: Tool | None = None, options: RapidOptions | None = None,
                  waypoints: list[Waypoint] | None = None, verdict: FeasibilityReport | None = None) -> list[Module]:
    """The RAPID modules (main first) of ``plan`` as syntax trees.

    robot : robots.Robot (FK and robconf). tool : robots.Tool for the load (default ``Tool(H_og=plan's)``);
    its H_og must equal the plan's. verdict : a planner.FeasibilityReport stated in the header (optional).
    """
    from robots import Tool, invert

    options = (options or RapidOptions()).check()
    H_og = np.asarray(plan.tool["H_og"], float)
    if tool is None:
        tool = Tool(H_og=H_og, H_cg=np.asarray(plan.tool.get("H_cg", np.eye(4)), float))
    elif np.abs(np.asarray(tool.H_og) - H_og).max() > 1e-12:
        raise bad_input(PlanInputError, "tool.H_og", np.asarray(tool.H_og).round(6).tolist(),
                        "the tool must be the one the plan was made with (plan.tool['H_og'])")
    if waypoints is None:
        waypoints = plan_waypoints(plan, robot, H_og, options.via_tolerance)
    ctx = _Context(plan, robot, options, H_og, invert(np.asarray(options.H_wobj_rw, float)))
    by_scan: dict[int, list[Waypoint]] = {}
    for wp in waypoints:
        by_scan.setdefault(wp.scan_index, []).append(wp)
    n, per = len(plan.order), options.scans_per_module
    chunks = [list(range(i, min(i + per, n))) for i in range(0, n, per)]
    parts = [_part_module(ctx, c, len(chunks), scans, by_scan) for c, scans in enumerate(chunks, start=1)]
    home_q = waypoints[0].q
    main = _main_module(ctx, [p for _, p in parts], home_q, tool, verdict)
    return [main, *[m for m, _ in parts]]


def _pgf(modules: list[Module]) -> str:
    lines = ['<?xml version="1.0" encoding="ISO-8859-1" ?>', "<Program>"]
    lines += [f"    <Module>{m.name}.mod</Module>" for m in modules]
    return "\n".join(lines + ["</Program>", ""])


def render_program(modules: list[Module], external_procs: Iterable[str] = ()) -> dict[str, str]:
    """{file name: text} of the .pgf and every module, after checking the trees and that each text reads back
    to its tree (an internal error otherwise)."""
    try:
        check_trees(modules, external_procs)
    except PlanInputError as e:
        raise PlanError(f"internal error: the generated RAPID does not pass the checks: {e}") from e
    texts = {}
    for m in modules:
        text = format_module(m)
        if parse_module(text, f"{m.name}.mod") != m:
            raise PlanError(f"internal error: the text of module {m.name} does not read back to its syntax tree")
        texts[f"{m.name}.mod"] = text
    return {f"{modules[0].name}.pgf": _pgf(modules), **texts}


def render_rapid(plan: CoveragePlan, robot: Robot, tool: Tool | None = None, options: RapidOptions | None = None,
                 waypoints: list[Waypoint] | None = None, verdict: FeasibilityReport | None = None) -> dict[str, str]:
    """RAPID texts of ``plan``: {file name: text} for the .pgf and every .mod (main module first)."""
    options = (options or RapidOptions()).check()
    external = (options.hook.proc,) if options.hook.mode == "call" else ()
    return render_program(build_program(plan, robot, tool, options, waypoints, verdict), external)


def _target_folder(out_dir: Path, names, overwrite: bool) -> Path:
    if out_dir.exists() and not out_dir.is_dir():
        raise bad_input(PlanInputError, "out_dir", str(out_dir), "it is a file; give a folder")
    clashes = [n for n in names if (out_dir / n).exists()]
    if clashes and not overwrite:
        raise bad_input(PlanInputError, "out_dir", str(out_dir), f"it already holds {clashes}; pass overwrite=True")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=".oct6d-rapid-", dir=out_dir))
    except OSError as e:
        raise bad_input(PlanInputError, "out_dir", str(out_dir),
                        f"the folder cannot be written ({e.strerror or e}); choose a writable folder") from None


def write_rapid(plan: CoveragePlan, out_dir: PathLike, robot: Robot | None = None, tool: Tool | None = None, options: RapidOptions | None = None,
                overwrite: bool = False, verdict: FeasibilityReport | None = None, allow_infeasible: bool = False,
                waypoints: list[Waypoint] | None = None) -> RapidFiles:
    """Write ``plan`` as RAPID (.pgf + .mod files) into ``out_dir``; returns the paths. ``waypoints``: the plan's
    :func:`planner.export.plan_waypoints` at ``options.via_tolerance``, when the caller has them.

    The plan is re-validated first (:func:`planner.plan_checks.check_exportable`: validity flag,
    joint limits, dwell, timing): a plan that fails is refused. ``verdict`` (a FeasibilityReport)
    is stated in the header; a NOT FEASIBLE verdict is refused unless ``allow_infeasible``.
    Existing files are refused unless ``overwrite``; the files are written into a temporary
    folder and moved into place only when all are complete. robot defaults to
    ``robots.load_robot(plan.robot)``.
    """
    from robots import load_robot

    from ..plan_checks import check_exportable

    if not isinstance(plan, CoveragePlan):
        raise bad_input(PlanInputError, "plan", type(plan).__name__, "pass a planner.CoveragePlan")
    options = (options or RapidOptions()).check()
    robot = robot or load_robot(plan.robot)
    check_exportable(plan, robot)
    if verdict is not None and not verdict.feasible and not allow_infeasible:
        raise bad_input(PlanInputError, "plan verdict", "NOT FEASIBLE: " + "; ".join(verdict.reasons),
                        "re-plan, or pass allow_infeasible=True (CLI: --allow-infeasible) to export it anyway")
    texts = render_rapid(plan, robot, tool, options, waypoints, verdict=verdict)
    out_dir = Path(out_dir)
    tmp = _target_folder(out_dir, texts, overwrite)
    try:
        for name, text in texts.items():
            (tmp / name).write_bytes(text.encode("ascii"))
        names = list(texts)
        for name in [*names[1:], names[0]]:  # modules first, the program file (the entry point) last
            os.replace(tmp / name, out_dir / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return RapidFiles(out_dir / names[0], tuple(out_dir / n for n in names[1:]))
