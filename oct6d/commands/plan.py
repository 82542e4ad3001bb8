"""``oct6d plan MESH --fov 10mm --overlap 20% --out DIR``: plan a coverage scan and write everything the cell needs.

DIR receives plan.json (with its ``patches``), the RAPID program (``<name>.pgf`` and
modules), joint waypoints (waypoints.csv / .json), report.html, report.json and the
PNG figures. Everything is written into a staging folder inside DIR, checked
(RAPID syntax and round trip) and only then moved into place: a failure leaves
nothing half-written. A DIR holding an earlier result is refused unless ``--force``
(which replaces only the files oct6d wrote there); a DIR holding the inputs always.
A plan that fails the planner's independent validation (collision, limits) gets
plan.json and the report, but no RAPID program or waypoints; so does a NOT FEASIBLE
plan (e.g. coverage below --min-coverage) unless --allow-infeasible. The OCT handshake
signals come from the cell file's [controller] section or the --*-signal flags.
Exit codes: 0 plan written and feasible, 1 plan written but not feasible (or
planning failed), 2 bad input, 3 internal error.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from robots.errors import Oct6dInputError, bad_input

from ..outputs import OutputFolder
from ..progress import Steps
from ..units import parse_fraction, parse_joints, parse_length, parse_point, parse_speed, seed

if TYPE_CHECKING:
    import argparse

    import trimesh

    from planner.coverage.roi import Roi
    from planner.plan import CoveragePlan
    from planner.rapid.options import RapidOptions
    from robots.cell import Cell
    from robots.tool import Tool


def add_planning_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments shared by ``plan`` and ``check``."""
    p.add_argument("mesh", nargs="?", default=None,
                   help="surface mesh (STL/PLY/OBJ) in the robot frame RW, metres (see --units); default: the "
                        "[object] mesh of --cell, placed at its pose")
    p.add_argument("--fov", default="10mm", help="patch footprint with a unit (default 10mm)")
    p.add_argument("--overlap", default="20%", help="overlap between neighbouring patches (default 20%%)")
    p.add_argument("--cell", default=None, help="cell description (TOML); default: the built-in IRB 120 cell")
    p.add_argument("--calib", default=None, help="calibration JSON with H_og/H_cg (default: paper values)")
    p.add_argument("--units", choices=("m", "mm"), default=None,
                   help="mesh units (default: metres, refused if the size suggests mm)")
    p.add_argument("--strategy", choices=("6d", "translation"), default="6d",
                   help="6d: probe along the surface normal (default); translation: fixed downward probe")
    p.add_argument("--roi-center", default=None,
                   help="region of interest: the surface within --roi-radius of this RW point, 'x,y,z' with "
                        "units (e.g. 350mm,0mm,100mm); default: the side of the mesh seen from above")
    p.add_argument("--roi-radius", default=None, help="radius of the region of interest with a unit (e.g. 30mm)")
    p.add_argument("--min-coverage", default="95%", help="coverage of the ROI a feasible plan reaches (default 95%%)")
    p.add_argument("--seed", type=seed, default=0, help="random seed of the planners (default 0)")
    p.add_argument("--json", action="store_true", help="print a machine-readable JSON result on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary")
    p.add_argument("--tissue-speed", default="50mm/s",
                   help="top speed of the probe (OCT origin) near the tissue (default 50mm/s)")
    p.add_argument("--near-tissue", default="30mm",
                   help="distance from the mesh within which --tissue-speed applies (default 30mm)")
    p.add_argument("--max-faces", type=int, default=None,
                   help="a mesh with more faces is decimated to the resolution the field needs (--fov / 20 edges, "
                        "within 50 um of the input) before planning (default 400000)")
    p.add_argument("--no-decimate", action="store_true",
                   help="plan on MESH as given however fine it is (slow and memory-hungry above --max-faces)")
    p.add_argument("--home", default=None,
                   help="joint configuration the motion starts and ends at, six angles with units, e.g. "
                        "0deg,0deg,0deg,0deg,30deg,0deg (default: the cell file's [controller] home_deg, else that one)")
    p.add_argument("--approach", default="20mm",
                   help="each scan pose is approached from and retracted to this far back along the beam (default 20mm)")
    p.add_argument("--repair", action="store_true",
                   help="repair the mesh (drop faces on non-manifold edges, make the winding consistent) instead "
                        "of refusing it")


def quiet(args: argparse.Namespace) -> bool:
    """No progress bars: --quiet, --json, or OCT6D_QUIET=1 in the environment (tests, batch jobs)."""
    return bool(args.quiet or args.json or os.environ.get("OCT6D_QUIET") == "1")


def load_inputs(args: argparse.Namespace,
                steps: Steps) -> tuple[trimesh.Trimesh, Cell, Tool, float, float, float]:
    """(mesh, cell, tool, fov, overlap, min_coverage) from the arguments, the mesh decimated to the field's
    resolution (see :func:`planning_resolution`); Oct6dInputError on bad input."""
    import robots
    from planner.coverage.mesh import load_mesh

    fov = parse_length(args.fov, "--fov")
    if not 0.001 <= fov <= 0.05:
        raise bad_input(Oct6dInputError, "--fov", args.fov, "give the patch size of the OCT field of view, e.g. 10mm")
    overlap = parse_fraction(args.overlap, "--overlap")
    if not 0.0 <= overlap < 0.9:
        raise bad_input(Oct6dInputError, "--overlap", args.overlap, "give an overlap in [0%, 90%), e.g. 20%")
    min_cov = parse_fraction(args.min_coverage, "--min-coverage")
    if args.max_faces is not None and args.max_faces <= 0:
        raise bad_input(Oct6dInputError, "--max-faces", args.max_faces, "give a positive face count, e.g. 400000")
    if args.cell is not None:
        if not Path(args.cell).is_file():
            raise bad_input(Oct6dInputError, "--cell", args.cell, "give an existing cell TOML file")
        cell = robots.load_cell(args.cell)
    else:
        cell = robots.default_cell()
    tool = cell.tool
    if args.calib is not None:
        tool = robots.Tool.from_calibration(args.calib, base=cell.tool, require=("H_og",))  # never a nominal H_og
        from dataclasses import replace

        from robots.identified import model_for_calibration

        # a calibration with a kinematics section: IK on the identified arm, compensated robtargets
        cell = replace(cell, robot=model_for_calibration(cell.robot, args.calib))
    steps.start("reading the mesh", Path(args.mesh).name if args.mesh is not None else "the cell's [object] mesh")
    mesh = object_mesh(args, cell, load_mesh)
    steps.done(f"{len(mesh.faces):,} faces, {1e4 * mesh.area:.1f} cm^2")
    mesh = planning_resolution(args, mesh, fov, tool.oct.axial_resolution, steps)
    args.roi = roi_from_args(args, mesh)
    args.tissue_speed_m_s = parse_speed(args.tissue_speed, "--tissue-speed")
    args.near_tissue_m = parse_length(args.near_tissue, "--near-tissue", positive=True)
    args.approach_m = parse_length(args.approach, "--approach", positive=True)
    args.home_rad = None if args.home is None else parse_joints(args.home, "--home")
    return mesh, cell, tool, fov, overlap, min_cov


def object_mesh(args: argparse.Namespace, cell: Cell, load_mesh: Callable[..., trimesh.Trimesh]) -> trimesh.Trimesh:
    """The mesh to plan on, in RW: MESH, or the cell file's [object] mesh at its pose (exactly one of them)."""
    if cell.object_mesh is not None and args.mesh is not None:
        raise bad_input(Oct6dInputError, "MESH", args.mesh, f"the cell file {cell.source} places the object mesh "
                        f"{cell.object_mesh} (its [object] section); give MESH or the [object] section, not both")
    if args.mesh is not None:
        return load_mesh(args.mesh, units=args.units, repair=args.repair)
    if cell.object_mesh is None:
        raise bad_input(Oct6dInputError, "MESH", None, "give the surface mesh to scan, or a --cell file whose "
                        "[object] section names it")
    args.mesh = str(cell.object_mesh)
    mesh = load_mesh(args.mesh, units=args.units, repair=args.repair)
    mesh.apply_transform(cell.H_object_rw)
    return mesh


def planning_resolution(args: argparse.Namespace, mesh: trimesh.Trimesh, fov: float, axial_resolution: float,
                        steps: Steps) -> trimesh.Trimesh:
    """``mesh``, or its decimation to what the field ``fov`` (m) needs when it has more than --max-faces faces
    (planner.coverage.resolution.planning_mesh); what was done goes to ``args.mesh_resolution``."""
    from planner.coverage.resolution import MAX_DEVIATION, MAX_PLAN_FACES, planning_mesh

    max_faces = MAX_PLAN_FACES if args.max_faces is None else args.max_faces
    n = len(mesh.faces)
    if args.no_decimate or n <= max_faces:
        steps.start("mesh resolution", f"{n:,} faces")
        args.mesh_resolution = {"decimated": False, "faces": n}
        steps.done("planned as given (--no-decimate)" if args.no_decimate else f"at most --max-faces {max_faces:,}: "
                   "planned as given")
        return mesh
    steps.start("mesh resolution", f"{n:,} faces, more than --max-faces {max_faces:,}: decimating to "
                f"{1e3 * fov / 20:.2f} mm edges")
    out, fig = planning_mesh(mesh, fov=fov, max_faces=max_faces)
    dev = fig["max_deviation_m"]
    bound = (f"the OCT's axial resolution ({1e6 * axial_resolution:.1f} um)" if dev < axial_resolution else
             f"the {1e6 * MAX_DEVIATION:.0f} um planning tolerance")
    fig["message"] = (f"mesh decimated from {n:,} to {fig['faces']:,} faces ({1e3 * fig['edge_target_m']:.2f} mm edges "
                      f"for a {1e3 * fov:g} mm field): max deviation {1e6 * dev:.1f} um, under {bound}")
    args.mesh_resolution = fig
    steps.done(fig["message"])
    return out


def roi_from_args(args: argparse.Namespace, mesh: trimesh.Trimesh) -> Roi | None:
    """planner.roi_sphere from --roi-center/--roi-radius (both or neither), else None (the default ROI)."""
    from planner.coverage.roi import roi_sphere

    c, r = getattr(args, "roi_center", None), getattr(args, "roi_radius", None)
    if c is None and r is None:
        return None
    if c is None or r is None:
        raise bad_input(Oct6dInputError, "--roi-center/--roi-radius", (c, r), "give both, e.g. "
                        "--roi-center 350mm,0mm,100mm --roi-radius 30mm")
    radius = parse_length(r, "--roi-radius")
    if radius <= 0:
        raise bad_input(Oct6dInputError, "--roi-radius", r, "give a positive radius, e.g. 30mm")
    return roi_sphere(mesh, parse_point(c, "--roi-center"), radius)


def plan_from_args(args: argparse.Namespace, mesh: trimesh.Trimesh, cell: Cell, tool: Tool, fov: float,
                   overlap: float) -> CoveragePlan:
    """Run ``planner.plan_coverage``; an infeasible validation still returns the (rejected) plan."""
    from planner.api import PlanInvalidError, plan_coverage
    from planner.settings import ApproachSettings, TimingSettings

    try:
        return plan_coverage(mesh, fov=fov, overlap=overlap, cell=cell, tool=tool, strategy=args.strategy,
                             roi=getattr(args, "roi", None), seed=args.seed,
                             timing=TimingSettings(cartesian_speed=args.tissue_speed_m_s, near_tissue=args.near_tissue_m),
                             approach=ApproachSettings(home=None if args.home_rad is None else tuple(args.home_rad),
                                                       distance=args.approach_m))
    except PlanInvalidError as e:
        return e.plan


def planned(args: argparse.Namespace, steps: Steps, mesh: trimesh.Trimesh, cell: Cell, tool: Tool, fov: float,
            overlap: float) -> CoveragePlan:
    """:func:`plan_from_args` as a stage: what it plans on, and the patches it planned."""
    steps.start("planning coverage", f"{len(mesh.faces):,} faces, {1e3 * fov:g} mm field, {100 * overlap:g} % overlap, "
                f"{args.strategy} strategy")
    plan = plan_from_args(args, mesh, cell, tool, fov, overlap)
    steps.done(f"{len(plan.order)} of {len(plan.patches)} patches planned")
    return plan


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("plan", help="plan a coverage scan; write plan.json, RAPID, waypoints and the report",
                              description=__doc__.split("\n\n")[0].replace("``", ""))
    add_planning_arguments(p)
    p.add_argument("--out", required=True, help="output folder (created; one holding earlier results is refused, "
                                                "see --force; one holding the inputs always)")
    p.add_argument("--force", action="store_true",
                   help="replace the files an earlier oct6d run wrote in --out (other files are kept)")
    p.add_argument("--name", default="Oct6dScan",
                   help="RAPID program/module name (letters, digits, '_', <= 24 characters)")
    p.add_argument("--allow-infeasible", action="store_true",
                   help="also write RAPID for a NOT FEASIBLE plan (e.g. coverage below --min-coverage); a plan "
                        "that fails its validation never gets one")
    p.add_argument("--handshake", choices=("pulse_wait", "pulse_waitdi"), default=None,
                   help="OCT handshake at each scan pose: pulse the trigger and wait the dwell, or wait for "
                        "--done-signal (default: the cell file's, else pulse_wait)")
    p.add_argument("--trigger-signal", default=None,
                   help="controller digital output that starts a volume (default: the cell file's, else doOctTrigger)")
    p.add_argument("--done-signal", default=None,
                   help="controller digital input the OCT raises when done (default: the cell file's, else diOctDone)")
    p.add_argument("--field-signal", default=None,
                   help="controller group output that receives each patch's scan field in 0.1 mm (default: none)")
    p.set_defaults(func=run)


def planning_inputs(args: argparse.Namespace) -> list:
    """The files ``plan`` and ``check`` read (an output folder may hold none of them)."""
    return [args.mesh, args.cell, args.calib, getattr(args, "plan", None)]


def rapid_options(args: argparse.Namespace, cell: Cell) -> RapidOptions:
    """planner.rapid.RapidOptions from --name, the cell's controller I/O and the signal flags."""
    from planner.rapid import AcquisitionHook, RapidOptions

    hook = AcquisitionHook.from_controller(cell.controller, mode=args.handshake, trigger_signal=args.trigger_signal,
                                           done_signal=args.done_signal, field_signal=args.field_signal)
    return RapidOptions(name=args.name, title=f"oct6d scan of {Path(args.mesh).name}", hook=hook).check()


def _write_plan(args, tmp: Path, steps, mesh, cell, tool, fov, overlap, min_cov, options):
    """Plan, then the bundle (plan.json, RAPID + waypoints when exportable, report) into ``tmp``."""
    from planner.bundle import export_bundle
    from planner.errors import PlanError

    plan = planned(args, steps, mesh, cell, tool, fov, overlap)
    if not plan.order:
        raise PlanError("no patch could be planned")
    steps.start("RAPID and report")
    bundle = export_bundle(plan, tmp, robot=cell.robot, tool=tool, mesh=mesh, cell=cell, options=options,
                           spec=tool.oct, min_coverage=min_cov, allow_infeasible=args.allow_infeasible,
                           title=f"oct6d plan: {Path(args.mesh).name}")
    steps.done()
    return bundle


def run(args: argparse.Namespace) -> int:
    from planner.rapid import check_identifier

    check_identifier(args.name, "--name", max_len=24)
    steps = Steps(["mesh", "resolution", "plan", "bundle"], quiet(args))
    out = Path(args.out)
    try:
        mesh, cell, tool, fov, overlap, min_cov = load_inputs(args, steps)
        options = rapid_options(args, cell)
        with OutputFolder(out, "--out", inputs=planning_inputs(args), force=args.force) as folder:
            assert folder.staging is not None  # entering the folder made it
            b = _write_plan(args, folder.staging, steps, mesh, cell, tool, fov, overlap, min_cov, options)
            steps.close()
            folder.commit()
    finally:
        steps.close()
    rep = b.feasibility
    result = {"feasible": rep.feasible, "out": str(out), "plan": str(out / "plan.json"),
              "rapid": None if b.pgf is None else
              {"pgf": str(out / b.pgf.name), "modules": [str(out / m.name) for m in b.modules]},
              "rapid_skipped": b.rapid_skipped or None, "report": str(out / "report.html"),
              "round_trip": None if b.pgf is None else
              {"max_joint_error_rad": b.max_joint_error_rad, "tool_error_m": b.tool_error_m},
              "feasibility": rep.to_dict(), "mesh": args.mesh_resolution}
    if args.json:
        print(json.dumps(result, indent=1))
    elif not args.quiet:
        if "message" in args.mesh_resolution:
            print(args.mesh_resolution["message"])
        print(rep.summary())
        if b.pgf is None:
            print(f"wrote {out}/: plan.json, report.html (no RAPID: {b.rapid_skipped})")
        else:
            print(f"wrote {out}/: plan.json, {b.pgf.name} + {len(b.modules)} modules, waypoints, report.html")
    return 0 if rep.feasible else 1
