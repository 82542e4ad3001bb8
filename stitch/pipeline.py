"""The stitching pipeline of one scan dataset: placement, surfaces (PLY), seams, sphere fit, fusion, figures.

Composition only; every step lives in its own module. Used by ``oct6d stitch``.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from robots.files import atomic_write_json
from robots.transforms import check_pose
from robots.typing import ArrayLike, PathLike

from .errors import StitchInputError, bad_input

if TYPE_CHECKING:
    from distributed import Client

    from robots.dataset import Dataset
    from robots.robot import Robot

    from .surface import SurfacePoints

SUMMARY_SCHEMA = "oct6d.stitch_summary/1"


@dataclass(frozen=True)
class StitchOptions:
    """Options of :func:`stitch_scan` (SI units).

    voxel : fused grid voxel (m). margin : grid margin around the volumes (m).
    bounds : ((x0, y0, z0), (x1, y1, z1)) RW box of the fused grid (m), None = all volumes.
    mode : "mean" | "max". fuse : run the fusion at all. chunks : Zarr chunk shape.
    refractive_index : depth scaling below the surface; None = the dataset's OctSpec value.
    min_ratio : surface validity (peak-to-background ratio). source : "auto" | "joints" | "flange".
    fit_sphere : fit a sphere to the surface and draw profiles. true_radius : for the radius error (m).
    H_cg : camera -> flange (4x4) to merge the RGB-D frames of the dataset (None = no merge).
    rgbd_stride : pixel stride of the RGB-D back-projection.
    memory_limit : bytes for the concurrent fusion tasks. dtype : fused storage, "uint8" or "float32".
    refine : ICP pose-graph refinement of the placements (off by default; reports the shifts).
    """

    voxel: float = 50e-6
    margin: float = 0.0
    bounds: tuple | None = None
    mode: str = "mean"
    fuse: bool = True
    chunks: tuple = (64, 64, 64)
    refractive_index: float | None = None
    min_ratio: float = 6.0
    source: str = "auto"
    fit_sphere: bool = False
    true_radius: float | None = None
    H_cg: np.ndarray | None = None
    rgbd_stride: int = 4
    memory_limit: int = 4 * 2**30
    dtype: str = "uint8"
    refine: bool = False


def _rgbd_cloud(ds, placed, H_cg, stride, source="auto", robot=None):
    from .rgbd import depth_to_points

    if ds.camera is None:
        return None, None
    from .placement import flange_pose

    by_index = {pv.index: pv for pv in placed}
    pts, cols = [], []
    for e in ds.with_rgb():
        if e.depth is None:
            continue
        if e.index in by_index:
            G = by_index[e.index].H_g_rw  # the same flange pose as the volume's placement
        else:
            if robot is None and e.q is not None and source != "flange":
                from robots import load_robot

                robot = load_robot(ds.robot)
            G = flange_pose(e.q, e.H_g_rw, robot, source, name=f"dataset entry {e.index}")
        p, c = depth_to_points(e.load_depth(), ds.camera.K, G @ H_cg, e.load_rgb(), ds.camera.dist, stride)
        pts.append(p)
        cols.append(c)
    if not pts:
        return None, None
    return np.concatenate(pts), np.concatenate(cols)


def stitch_scan(dataset: Dataset | PathLike, H_og: ArrayLike, out_dir: PathLike,
                options: StitchOptions = StitchOptions(), client: Client | None = None,
                progress: Callable | None = None, robot: Robot | None = None) -> dict:
    """Stitch a scan dataset into ``out_dir``; returns the summary (also written as summary.json).

    robot : the arm whose forward kinematics of the recorded joints places the volumes (e.g. an identified
    model, ``robots.load_robot(name, calibration=...)``); None loads the dataset's robot by name.

    Writes ``surface.ply`` (OCT surface points in RW, grey by intensity), ``surface_rgbd.ply``
    (OCT blue + RGB-D orange, when ``options.H_cg`` is given and the dataset has RGB-D frames),
    ``fused.zarr`` + ``fusion_state`` (when ``options.fuse``), figures (``profile.png``,
    ``deviation.png`` with ``fit_sphere``; ``fused_mip.png`` with fusion) and ``summary.json``.
    """
    from robots.dataset import Dataset, read_dataset

    from .evaluate import seam_errors, summarize_seams
    from .io import extract_surfaces, placed_volumes
    from .surface import intensity_colors, write_ply

    t0 = time.perf_counter()
    o = options
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ds = dataset if isinstance(dataset, Dataset) else read_dataset(dataset)
    if ds.kind != "scan":
        raise bad_input(StitchInputError, "dataset kind", ds.kind, "stitch a scan dataset (kind 'scan')")
    H_og = check_pose(H_og, "H_og", StitchInputError)
    placed = placed_volumes(ds, H_og, robot=robot, source=o.source)
    pts, maps = extract_surfaces(placed, ds.oct.shape, min_ratio=o.min_ratio)
    if len(pts) == 0:
        raise bad_input(StitchInputError, "dataset", str(ds.path), "no volume holds a valid surface")
    refinement = None
    if o.refine:
        placed, pts, refinement = _refine(ds, placed, pts, maps)
    # every refusal comes before the first file is written: the fusion store is checked here
    job = _prepare_fusion(ds, placed, maps, out, o, client) if o.fuse else None
    summary = {"schema": SUMMARY_SCHEMA, "dataset": str(ds.path), "dataset_id": ds.id, "volumes": len(placed),
               "surface_points": len(pts),
               "valid_fraction": [float(m.valid_fraction) for m in maps],
               "placement_source": _used_source(placed), "H_og": H_og.tolist(), "files": {}}
    if refinement is not None:
        summary["refinement"] = refinement
    summary["files"]["surface_ply"] = str(write_ply(out / "surface.ply", pts.points, intensity_colors(pts.intensity)))
    if o.H_cg is not None:
        _add_rgbd(summary, ds, placed, pts, check_pose(o.H_cg, "H_cg", StitchInputError), o, out, robot)
    summary["seams"] = summarize_seams(seam_errors(maps, [p.H_o_rw for p in placed], fov=max(ds.oct.fov_x, ds.oct.fov_y)))
    if o.fit_sphere:
        _add_sphere(summary, ds, pts, o, out)
    if job is not None:
        _add_fusion(summary, job, o, out, client, progress)
    summary["options"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(o).items()}
    summary["seconds"] = time.perf_counter() - t0
    atomic_write_json(out / "summary.json", summary, keep_nonfinite=True)  # NaN stays NaN, as before
    return summary


def _refine(ds, placed: list, pts: SurfacePoints, maps) -> tuple[list, SurfacePoints, dict]:
    """Placements refined by pose-graph ICP of the surfaces (volumes with >= 10 points), and the
    surface points again from the refined placements."""
    from dataclasses import replace

    from .refine import refine_placements
    from .surface import concat_points, surface_points

    ids = [k for k in range(len(placed)) if (pts.source == k).sum() >= 10]
    ref = refine_placements([pts.points[pts.source == k] for k in ids], fov=max(ds.oct.fov_x, ds.oct.fov_y))
    placed = list(placed)
    for k, C in zip(ids, ref.corrections):
        placed[k] = replace(placed[k], H_o_rw=C @ placed[k].H_o_rw)
    pts = concat_points([surface_points(m, pv.H_o_rw, k) for k, (pv, m) in enumerate(zip(placed, maps))])
    return placed, pts, {**ref.summary(), "volume_indices": [placed[k].index for k in ids]}


def _add_rgbd(summary: dict, ds, placed: list, pts: SurfacePoints, H_cg: np.ndarray, o: StitchOptions, out: Path,
              robot: Robot | None = None) -> None:
    """The OCT surface merged with the RGB-D cloud (surface_rgbd.ply), when the dataset has RGB-D frames."""
    from .surface import merge_with_rgbd, write_ply

    rp, _ = _rgbd_cloud(ds, placed, H_cg, o.rgbd_stride, o.source, robot)
    if rp is not None:
        mp, mc, _ = merge_with_rgbd(pts.points, rp)
        summary["files"]["merged_ply"] = str(write_ply(out / "surface_rgbd.ply", mp, mc))
        summary["rgbd_points"] = int(len(rp))


def _add_sphere(summary: dict, ds, pts: SurfacePoints, o: StitchOptions, out: Path) -> None:
    """Sphere fit of the surface, its profile and deviation figures."""
    from .evaluate import cross_section, fit_sphere
    from .figures import deviation_figure, profile_figure

    fit = fit_sphere(pts.points)
    summary["sphere"] = fit.summary(o.true_radius)
    u, v = cross_section(pts.points, fit.center, [0, 1.0, 0], half_thickness=max(ds.oct.spacing[0], 0.1e-3))
    summary["files"]["profile_png"] = profile_figure({"OCT surface": (u, v)}, out / "profile.png",
                                                     circle=(0.0, 0.0, fit.radius))
    summary["files"]["deviation_png"] = deviation_figure({"OCT surface": fit.residual}, out / "deviation.png")


def _prepare_fusion(ds, placed: list, maps, out: Path, o: StitchOptions, client):
    """The checked fusion job (stitch.fusion.prepare_fusion): grid, sources, store; writes nothing."""
    from .fusion import FusionSource, prepare_fusion
    from .grid import grid_for_volumes, grid_from_bounds

    n = ds.oct.refractive_index if o.refractive_index is None else float(o.refractive_index)
    sources = [FusionSource(pv.H_o_rw, pv.spacing, path=str(pv.path),
                            surface_index=m.depth_index.astype(np.float32) if n != 1.0 else None)
               for pv, m in zip(placed, maps)]
    if o.bounds is None:
        grid = grid_for_volumes([(s.shape, s.spacing, s.H_o_rw) for s in sources], o.voxel, o.margin)
    else:
        grid = grid_from_bounds(o.bounds[0], o.bounds[1], o.voxel)
    return prepare_fusion(sources, grid, out, mode=o.mode, chunks=o.chunks, refractive_index=n, client=client,
                          memory_limit=o.memory_limit, dtype=o.dtype)


def _add_fusion(summary: dict, job, o: StitchOptions, out: Path, client, progress) -> None:
    """Run the checked fusion job (fused.zarr) and draw its en-face maximum projection."""
    from .figures import enface_figure
    from .fusion import fused_as_dask

    res = job.run(client=client, progress=progress)
    grid = job.store.grid
    mip = fused_as_dask(out).max(axis=0).compute().T  # stored z, y, x -> MIP indexed [x, y]
    x, y, _ = grid.axes()
    summary["files"]["fused_zarr"] = res.zarr_path
    summary["files"]["fused_mip_png"] = enface_figure(mip, out / "fused_mip.png", (x[0], x[-1], y[0], y[-1]))
    summary["fusion"] = {"grid": grid.to_dict(), "mode": o.mode, "dtype": o.dtype, "chunks": list(res.chunks),
                         "chunks_touched": len(res.touched), "chunks_written_now": len(res.written_now),
                         "chunks_resumed": res.resumed, "refractive_index": job.rule.refractive_index}


def _used_source(placed) -> str:
    """Which flange poses placed the volumes: "joints", "flange" or "joints+flange"."""
    return "+".join(sorted({pv.source for pv in placed}))
