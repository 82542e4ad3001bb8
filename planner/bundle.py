"""Everything a cell needs from one plan, written as one folder: plan.json, the RAPID program, waypoints, report.

:func:`export_bundle` is the one exporter the command line and the demo use:

1. the feasibility report is computed (:func:`planner.feasibility_report`, which re-validates the plan);
2. into a temporary folder (:func:`robots.files.atomic_directory`) go ``plan.json`` (always), the RAPID
   program with its waypoints (``waypoints.csv`` / ``.json``), read back and compared with the plan
   (:func:`planner.rapid.round_trip`), and ``report.html`` / ``report.json`` / figures (always);
3. the folder is renamed into place: a failure leaves no partial bundle.

RAPID is written only for an exportable plan: a plan that fails re-validation (collision, limits,
dwell) never gets one; a NOT FEASIBLE plan (e.g. coverage below the required fraction) only with
``allow_infeasible=True``, and its program header then says NOT FEASIBLE and why.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from robots.files import atomic_directory

from .errors import PlanError
from .plan import CoveragePlan, save_plan
from .report import DEFAULT_MIN_COVERAGE, FeasibilityReport

if TYPE_CHECKING:
    import trimesh

    from planner.rapid.options import RapidOptions
    from robots.cell import Cell
    from robots.robot import Robot
    from robots.scanhead import OctSpec
    from robots.tool import Tool
    from robots.typing import PathLike


@dataclass(frozen=True)
class Bundle:
    """What :func:`export_bundle` wrote (final paths).

    folder : the bundle folder. plan : plan.json. pgf, modules : the RAPID program (None / () when not written).
    waypoints : (waypoints.csv, waypoints.json) or (). report : {file name: path} of the report.
    feasibility : the verdict. max_joint_error_rad, tool_error_m : the RAPID round trip (None without RAPID).
    rapid_skipped : why no RAPID was written ("" when it was).
    """

    folder: Path
    plan: Path
    pgf: Path | None
    modules: tuple
    waypoints: tuple
    report: dict
    feasibility: FeasibilityReport
    max_joint_error_rad: float | None
    tool_error_m: float | None
    rapid_skipped: str


def _why_no_rapid(plan: CoveragePlan, robot, rep: FeasibilityReport, allow_infeasible: bool) -> str:
    from .plan_checks import plan_problems

    problems = plan_problems(plan, robot)
    if problems:
        return "the plan failed its validation: " + "; ".join(problems[:3])
    if not rep.feasible and not allow_infeasible:
        return "the plan is NOT FEASIBLE (" + "; ".join(rep.reasons) + "); allow_infeasible (--allow-infeasible) exports it"
    return ""


def _rapid(plan, folder: Path, robot, tool, options, rep) -> tuple:
    """Write and read back the RAPID program and the waypoints; returns (files, round trip, waypoint paths)."""
    from .export import plan_waypoints, write_waypoints
    from .rapid import round_trip, write_rapid

    wps = plan_waypoints(plan, robot, tolerance=options.via_tolerance)  # the program's and the files' own
    files = write_rapid(plan, folder, robot=robot, tool=tool, options=options, verdict=rep, allow_infeasible=True,
                        waypoints=wps)
    paths = (write_waypoints(folder / "waypoints.csv", wps, plan), write_waypoints(folder / "waypoints.json", wps, plan))
    hooks = (options.hook.routine,)
    external = (options.hook.proc,) if options.hook.mode == "call" else ()
    rt = round_trip(plan, files.pgf, robot=robot, hook_procs=hooks, external_procs=external)
    if not rt.ok():
        raise PlanError(f"the RAPID program does not reproduce the plan: max joint error {rt.max_joint_error:.2e} rad, "
                        f"tool error {rt.tool_error_m:.2e} m, order ok {rt.order_ok}, speed violations "
                        f"{rt.speed_violations[:3]}")
    return files, rt, paths


def export_bundle(plan: CoveragePlan, out: PathLike, *, robot: Robot | None = None, tool: Tool | None = None, mesh: trimesh.Trimesh | None = None, cell: Cell | None = None, options: RapidOptions | None = None,
                  spec: OctSpec | None = None, min_coverage: float = DEFAULT_MIN_COVERAGE, allow_infeasible: bool = False,
                  replace: bool = False, title: str = "oct6d plan") -> Bundle:
    """Write ``plan`` as a bundle folder ``out`` (see the module docstring); returns the :class:`Bundle`.

    robot : robots.Robot (default ``load_robot(plan.robot)``); tool : robots.Tool of the plan (the load);
    mesh : the planned surface (area coverage in the report); cell : for the report's scene;
    options : planner.rapid.RapidOptions; spec : robots.OctSpec (data volume);
    replace : replace an existing non-empty ``out`` (an empty one is always replaced).
    """
    from robots import load_robot

    from .rapid import RapidOptions
    from .report import feasibility_report, write_report

    robot = robot or load_robot(plan.robot)
    options = (options or RapidOptions()).check()
    rep = feasibility_report(plan, robot, mesh, spec, min_coverage)
    skipped = _why_no_rapid(plan, robot, rep, allow_infeasible)
    out = Path(out)
    with atomic_directory(out, replace=replace) as tmp:
        save_plan(plan, tmp / "plan.json")
        files = rt = None
        wps: tuple = ()
        if not skipped:
            files, rt, wps = _rapid(plan, tmp, robot, tool, options, rep)
        report = write_report(plan, tmp, robot=robot, mesh=mesh, cell=cell, tool=tool, report=rep, title=title)
    return Bundle(out, out / "plan.json", None if files is None else out / files.pgf.name,
                  () if files is None else tuple(out / m.name for m in files.modules),
                  tuple(out / p.name for p in wps), {k: out / Path(v).name for k, v in report.items()}, rep,
                  None if rt is None else rt.max_joint_error, None if rt is None else rt.tool_error_m, skipped)
