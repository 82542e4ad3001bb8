"""``oct6d stitch DATASET --calib calib.json --out DIR``: place the volumes of a scan in the robot frame.

Writes the OCT surface as PLY (and merged with the RGB-D frames when the dataset has them
and the calibration holds H_cg), the fused volume as OME-Zarr (resumable: rerun the same
command after an interruption), figures and summary.json. Exit codes: 0 done, 2 bad input.
"""
from __future__ import annotations

import json
import os
from typing import TYPE_CHECKING

from ..outputs import OutputFolder
from ..progress import Steps
from ..units import parse_bytes, parse_length

if TYPE_CHECKING:
    import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("stitch", help="stitch a scan dataset: surface PLY, fused Zarr, figures, summary",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("dataset", help="scan dataset directory (dataset.json, poses.json, volumes/)")
    p.add_argument("--calib", required=True, help="calibration JSON (oct6d.calibration/1) holding H_og")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--voxel", default="50um", help="fused grid voxel with unit (default 50um)")
    p.add_argument("--margin", default="0mm", help="grid margin around the volumes (default 0mm)")
    p.add_argument("--bounds", default=None,
                   help="RW box of the fused grid, six lengths x0,y0,z0,x1,y1,z1 with units (default: all volumes)")
    p.add_argument("--mode", choices=("mean", "max"), default="mean", help="fusion of overlaps (default mean)")
    p.add_argument("--no-fuse", action="store_true", help="surfaces only, no fused volume")
    p.add_argument("--chunk", type=int, default=64, help="Zarr chunk edge in voxels (default 64)")
    p.add_argument("--dtype", choices=("uint8", "float32"), default="uint8", help="fused voxel type (default uint8)")
    p.add_argument("--refractive-index", type=float, default=None,
                   help="scale depth below the surface by this index (default: the dataset's OCT spec; 1 = off)")
    p.add_argument("--source", choices=("auto", "joints", "flange"), default="auto",
                   help="flange pose from FK of the recorded joints or the recorded flange pose (default auto)")
    p.add_argument("--min-ratio", type=float, default=6.0, help="surface peak-to-background ratio (default 6)")
    p.add_argument("--sphere", action="store_true", help="fit a sphere to the surface (phantom evaluation)")
    p.add_argument("--radius", default=None, help="true sphere radius with unit, for the radius error")
    p.add_argument("--no-rgbd", action="store_true", help="do not merge the RGB-D frames")
    p.add_argument("--refine", action="store_true",
                   help="refine placements by ICP of overlapping surfaces in one pose graph (off by default)")
    p.add_argument("--scheduler", default=None, help="dask.distributed scheduler address (default: local threads)")
    p.add_argument("--memory-limit", default="4GiB", help="memory for concurrent fusion tasks, e.g. 4GiB")
    p.add_argument("--force", action="store_true",
                   help="start afresh: delete what an earlier oct6d stitch wrote in --out (other files are kept)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


STITCH_OUTPUTS = ("surface.ply", "surface_rgbd.ply", "profile.png", "deviation.png", "fused.zarr", "fusion_state",
                  "fused_mip.png", "summary.json")


def run(args: argparse.Namespace) -> int:
    from robots.dataset import read_dataset
    from robots.errors import Oct6dInputError, bad_input
    from robots.tool import Tool
    from stitch.pipeline import StitchOptions

    if not os.path.isfile(args.calib):
        raise bad_input(Oct6dInputError, "--calib", args.calib, "the calibration JSON does not exist")
    if args.chunk < 8:
        raise bad_input(Oct6dInputError, "--chunk", args.chunk, "give a chunk edge >= 8 voxels")
    bounds = None
    if args.bounds is not None:
        parts = args.bounds.split(",")
        if len(parts) != 6:
            raise bad_input(Oct6dInputError, "--bounds", args.bounds, "give six lengths x0,y0,z0,x1,y1,z1, e.g. 250mm,...")
        v = [parse_length(t, "--bounds") for t in parts]
        bounds = (tuple(v[:3]), tuple(v[3:]))
    tool = Tool.from_calibration(args.calib, require=("H_og",))  # never the paper's default in its place
    with open(args.calib) as f:
        has_cg = json.load(f).get("H_cg") is not None
    opts = StitchOptions(
        voxel=parse_length(args.voxel, "--voxel"), margin=parse_length(args.margin, "--margin"), bounds=bounds,
        mode=args.mode,
        fuse=not args.no_fuse, chunks=(args.chunk,) * 3, refractive_index=args.refractive_index,
        min_ratio=args.min_ratio, source=args.source, fit_sphere=args.sphere,
        true_radius=None if args.radius is None else parse_length(args.radius, "--radius", positive=True),
        H_cg=tool.H_cg if (has_cg and not args.no_rgbd) else None,
        memory_limit=parse_bytes(args.memory_limit, "--memory-limit"),
        dtype=args.dtype, refine=args.refine)
    steps = Steps(["dataset", "stitch"], bool(args.json or os.environ.get("OCT6D_QUIET") == "1"))
    steps.start("reading the dataset", str(args.dataset))
    dataset = read_dataset(args.dataset)  # every input is checked before the output folder is touched
    steps.done(f"{len(dataset.entries)} volumes of {dataset.oct.shape} voxels")
    try:
        with OutputFolder(args.out, "--out", inputs=[args.dataset, args.calib], force=args.force,
                          staged=False) as folder:
            folder.claim(STITCH_OUTPUTS)  # the fusion resumes in place: its files are claimed, not staged
            steps.start("stitching", f"placing {len(dataset.entries)} volumes, surfaces, seams"
                        + (f", fusion on {1e6 * opts.voxel:.0f} um voxels" if opts.fuse else ""))
            steps.unit = "chunks fused"
            summary = _stitch(args, dataset, tool.H_og, folder.path, opts, steps)
            folder.complete([n for n in STITCH_OUTPUTS if (folder.path / n).exists()])
            fused = summary.get("fusion", {}).get("chunks_touched")
            steps.done(f"{summary['surface_points']:,} surface points" + (f", {fused} chunks fused" if fused else ""))
    finally:
        steps.close()
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    _print_summary(summary, args.out)
    return 0


def _stitch(args, dataset, H_og, out, opts, steps: Steps) -> dict:
    from stitch.pipeline import stitch_scan

    client = None
    if args.scheduler:
        from distributed import Client

        client = Client(args.scheduler)
    try:
        # a remote scheduler runs the chunk callback in its workers: counted only on local threads
        return stitch_scan(dataset, H_og, out, opts, client=client, progress=None if client else steps.tick,
                           robot=_arm(dataset, args.calib, opts.source))
    finally:
        if client is not None:
            client.close()


def _arm(dataset, calib: str, source: str):
    """The arm that places the volumes: the dataset's robot, on the identified kinematics when the calibration
    has a ``kinematics`` section; None when the recorded flange poses place them."""
    if source == "flange" or all(e.q is None for e in dataset.entries):
        return None
    from robots import load_robot
    from robots.identified import model_for_calibration

    return model_for_calibration(load_robot(dataset.robot), calib)


def _print_summary(summary: dict, out) -> None:
    """The human-readable summary of a stitch."""
    print(f"{summary['volumes']} volumes, {summary['surface_points']} surface points -> {out}")
    s = summary["seams"]
    if s["pairs"]:
        print(f"seams: {s['pairs']} overlapping pairs, mean |error| {s['mean_abs_m'] * 1e3:.3f} mm")
    if "sphere" in summary:
        sp = summary["sphere"]
        line = (f"sphere: r = {sp['radius_m'] * 1e3:.3f} mm, deviation {sp['deviation_mean_m'] * 1e3:.3f} "
                f"+- {sp['deviation_sd_m'] * 1e3:.3f} mm")
        if "radius_error_m" in sp:
            line += f", radius error {sp['radius_error_m'] * 1e3:.3f} mm"
        print(line)
    if "refinement" in summary:
        r = summary["refinement"]
        print(f"refinement: {r['edges']} ICP edges, volumes moved by up to {r['max_shift_m'] * 1e3:.3f} mm "
              f"(mean {r['mean_shift_m'] * 1e3:.3f} mm)")
    if "fusion" in summary:
        fu = summary["fusion"]
        print(f"fused: {fu['grid']['shape']} voxels of {fu['grid']['voxel'] * 1e6:.0f} um, "
              f"{fu['chunks_touched']} chunks ({fu['chunks_resumed']} resumed)")
