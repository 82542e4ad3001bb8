"""Demo stage: the paper's own scan protocols, evaluated with the paper's method and with oct6d's.

Sphere (r = 50 mm): the 6D protocol (35 volumes rotating about the centre, planner.protocol.sphere_rings)
and the 3D-translation protocol (5 volumes, 10 mm steps, in a line and in a plus), each volume's axial
position set from the surface depth detected in a first volume (the plain per-A-scan maximum, as the
paper does; the controller solves each pose on the arm's nominal model, as the paper's did). Every
dataset is stitched from the recorded joints of the uncalibrated arm, once with the paper's method (the
nominal arm model with the hand-eye H_og, plain maximum, least-squares sphere) and once with oct6d's (the
identified arm model with its H_og, validity test, robust fit). Tissue: the paper's counts (65 6D / 32
translation volumes on lateral grids, oct6d's method) beside the planner's own plans. Composition only.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from robots.errors import Oct6dInputError, bad_input

if TYPE_CHECKING:
    from robots.cell import Cell
    from robots.scanhead import OctSpec
    from robots.typing import ArrayLike, PathLike
    from sim.datasets import AxialAdjust
    from sim.oct import OctSignalModel
    from sim.phantoms import SceneObject
    from sim.sdoct import SdOctModel

    from .demo_world import ArmModel, ArmModels, World

PROTOCOLS = ("sixd", "translation_line", "translation_plus")
#: Lateral grids (nx, ny) with the paper's tissue volume counts: 65 (6D) and 32 (3D translation).
TISSUE_GRIDS = {"6d": ((13, 5), "normal"), "translation": ((8, 4), "down")}


@dataclass(frozen=True)
class MethodResult:
    """One protocol evaluated with one method (mm; valid_fraction a share of all A-scans)."""

    ply: str
    radius_error_mm: float
    deviation_mean_mm: float
    deviation_sd_mm: float
    valid_fraction: float
    n_points: int


@dataclass(frozen=True)
class Decomposition:
    """Why the paper's method fails where it does (measured against the true sphere).

    off_surface_fraction : share of the paper method's points > 0.1 mm from the true sphere (the
        maxima of A-scans whose surface lies outside the depth window).
    radius_error_without_them_mm : the same least-squares fit on the remaining points.
    radius_per_shift : |d radius / d shift| of the fit when the outermost volume moves along its beam
        (mm of radius per mm of shift): the conditioning of the fit to this footprint.
    """

    off_surface_fraction: float
    radius_error_without_them_mm: float
    radius_per_shift: float


@dataclass(frozen=True)
class ProtocolResult:
    """A protocol's volumes and its two evaluations."""

    name: str
    volumes: int
    paper_method: MethodResult
    oct6d: MethodResult
    decomposition: Decomposition
    dataset: str

    def to_dict(self) -> dict:
        return asdict(self)


def release_volumes(dataset: PathLike, keep: bool) -> None:
    """Delete the volumes of an evaluated dataset unless ``keep`` (its dataset.json, poses and truth stay)."""
    if keep:
        return
    for f in sorted((Path(dataset) / "volumes").glob("*.npy")):
        f.unlink()


def _sphere(phantom: SceneObject) -> tuple[np.ndarray, float]:
    """(centre (3,) m, radius m) of a sphere phantom; Oct6dInputError for any other phantom."""
    if phantom.sphere is None:
        raise bad_input(Oct6dInputError, "phantom", phantom.name, "the sphere protocols run over a sphere phantom "
                        "(sim.phantoms.sphere_phantom)")
    centre, radius = phantom.sphere
    return np.asarray(centre, float), float(radius)


def protocol_poses(name: str, phantom: SceneObject) -> np.ndarray:
    """Nominal OCT poses of protocol ``name`` over the sphere phantom (surface at the window centre)."""
    from planner.protocol import sphere_rings, translation_line, translation_plus
    from robots.scanhead import OctSpec

    centre, radius = _sphere(phantom)
    depth = OctSpec().depth / 2
    top = np.asarray(centre, float)[:2]
    if name == "sixd":
        return sphere_rings(centre, radius, depth_offset=depth)
    if name == "translation_line":
        return translation_line(phantom.mesh, top, n=5, step=0.010, depth_offset=depth)
    return translation_plus(phantom.mesh, top, step=0.010, depth_offset=depth)


def axial_adjustment(target_depth: float) -> AxialAdjust:
    """The paper's correction: move along the beam so the detected surface (median of the plain
    per-A-scan maxima) sits at ``target_depth`` (m)."""
    from planner.protocol import axial_shift
    from stitch.surface import median_surface_depth

    def adjust(H, volume, spacing):
        return axial_shift(H, median_surface_depth(volume, spacing), target_depth)

    return adjust


def _method_result(res, true_radius: float, path: Path) -> MethodResult:
    from stitch.surface import write_ply

    s = res.summary(true_radius)
    write_ply(path, res.points)
    return MethodResult(str(path), s["radius_error_mm"], s["deviation_mean_mm"], s["deviation_sd_mm"],
                        s["valid_fraction"], s["n_points"])


def _true_points(res, placed, dataset: Path) -> np.ndarray:
    """Where each surface point really is: its OCT-frame position mapped with the TRUE pose (truth.json)."""
    from robots.files import read_json
    from robots.transforms import invert, transform_points

    truth = {e["index"]: np.asarray(e["H_o_rw_true"], float)
             for e in read_json(Path(dataset) / "truth.json", "truth")["entries"]}
    out = np.empty_like(res.points)
    for k, pv in enumerate(placed):
        m = res.source == k
        out[m] = transform_points(truth[pv.index] @ invert(pv.H_o_rw), res.points[m])
    return out


def _decompose(paper, oct6d, placed_paper, placed, sphere, dataset: Path) -> Decomposition:
    """``sphere``: the phantom (its analytic sphere and relief are the truth); ``placed_paper``, ``placed``: the
    volumes as the paper's and oct6d's method place them."""
    from stitch.evaluate import fit_sphere, radius_sensitivity

    centre, radius = sphere.sphere
    true = _true_points(paper, placed_paper, dataset)
    height = np.linalg.norm(true - np.asarray(centre), axis=1) - radius
    if sphere.relief is not None:  # the true surface is the sphere plus its relief
        height -= sphere.relief(true)
    off = np.abs(height) > 0.1e-3
    kept = paper.points[~off]
    err = abs(fit_sphere(kept, loss="linear").radius - radius) if len(kept) >= 4 else float("nan")
    lateral = [np.linalg.norm(pv.H_o_rw[:2, 3] - np.asarray(centre)[:2]) for pv in placed]
    k = int(np.argmax(lateral))
    sens = radius_sensitivity(oct6d.points, oct6d.source, k, placed[k].H_o_rw[:3, 2])
    return Decomposition(float(off.mean()), 1e3 * err, abs(float(sens)))


def run_protocol(name: str, phantom: SceneObject, world: World, arms: ArmModels, spec: OctSpec, out: Path, seed: int,
                 keep_volumes: bool = True, model: OctSignalModel | SdOctModel | None = None) -> ProtocolResult:
    """Acquire protocol ``name`` on the TRUE tool and arm of ``world`` (image formation ``model``, None =
    the fast intensity model), evaluate with both methods (the paper's on ``arms.nominal``, oct6d's on
    ``arms.identified``)."""
    from sim.datasets import write_scan_dataset
    from stitch.evaluate import OCT6D_METHOD, PAPER_METHOD, evaluate_sphere_scan
    from stitch.io import placed_volumes


    ds = write_scan_dataset(out / "dataset", phantom, list(protocol_poses(name, phantom)), spec=spec,
                            tool=world.tool, noise=world.noise, seed=seed, overwrite=True,
                            adjust=axial_adjustment(spec.depth / 2), model=model)
    placed_paper = placed_volumes(ds, arms.nominal.tool.H_og, robot=arms.nominal.robot)
    placed = placed_volumes(ds, arms.identified.tool.H_og, robot=arms.identified.robot)
    paper = evaluate_sphere_scan(placed_paper, spec.shape, PAPER_METHOD)
    ours = evaluate_sphere_scan(placed, spec.shape, OCT6D_METHOD)
    radius = _sphere(phantom)[1]
    result = ProtocolResult(name, len(placed), _method_result(paper, radius, out / "surface_paper_method.ply"),
                            _method_result(ours, radius, out / "surface_oct6d.ply"),
                            _decompose(paper, ours, placed_paper, placed, phantom, ds), str(ds))
    release_volumes(ds, keep_volumes)
    return result


def sphere_protocol_stage(cell: Cell, world: World, arms: ArmModels, spec: OctSpec, out: Path, seed: int, log: Callable[[str], None] = print,
                          keep_volumes: bool = True) -> dict[str, ProtocolResult]:
    """The three sphere protocols of the paper; one folder each under ``out``."""
    from sim.phantoms import sphere_phantom

    phantom = sphere_phantom(0.05, site=cell.object_site)
    res = {}
    for k, name in enumerate(PROTOCOLS):
        log(f"  paper protocol {name}: acquiring (axial position from the detected depth), evaluating")
        res[name] = run_protocol(name, phantom, world, arms, spec, out / name, seed + k, keep_volumes)
        r = res[name]
        log(f"    {r.volumes} volumes; radius error paper's method {r.paper_method.radius_error_mm:.3f} mm, "
            f"oct6d's {r.oct6d.radius_error_mm:.3f} mm")
    return res


def realistic_stage(cell: Cell, world: World, arms: ArmModels, spec: OctSpec, out: Path, seed: int, log: Callable[[str], None] = print,
                    keep_volumes: bool = True) -> dict[str, ProtocolResult]:
    """The 6D protocol on a real styrofoam ball (sim.phantoms.EPS_RELIEF) imaged by the spectral-domain
    simulator (sim.sdoct): where the paper's 0.13 +- 0.12 mm deviation comes from."""
    from sim.phantoms import EPS_RELIEF, sphere_phantom
    from sim.sdoct import SdOctModel

    phantom = sphere_phantom(0.05, site=cell.object_site, relief=EPS_RELIEF)
    log("  paper protocol sixd on a styrofoam ball (relief), spectral-domain simulator")
    r = run_protocol("sixd", phantom, world, arms, spec, out / "sixd", seed, keep_volumes, SdOctModel())
    log(f"    deviation paper's method {r.paper_method.deviation_mean_mm:.3f} +- {r.paper_method.deviation_sd_mm:.3f} mm")
    return {"sixd": r}


@dataclass(frozen=True)
class TissueProtocolResult:
    """The tissue phantom scanned with the paper's volume count on a lateral grid (6D or translation).

    completeness : share of the region's area with a surface point; error_mean_mm : shape error after
    a rigid alignment (stitch.completeness.surface_completeness).
    """

    strategy: str
    volumes: int
    grid: tuple
    completeness: float
    error_mean_mm: float
    ply: str


def tissue_protocol_stage(phantom: SceneObject, region_faces: np.ndarray, centre_xy: ArrayLike, region_size: tuple[float, float], world: World, arm: ArmModel, spec: OctSpec, out: Path,
                          seed: int, log: Callable[[str], None] = print, keep_volumes: bool = True) -> dict[str, TissueProtocolResult]:
    """The paper's tissue counts (65 6D, 32 translation volumes) on grids spanning ``region_size``
    (x, y metres) about ``centre_xy``; placed with ``arm``, evaluated with oct6d's method against the faces
    ``region_faces``."""
    from planner.protocol import surface_grid
    from sim.datasets import write_scan_dataset
    from stitch.completeness import surface_completeness
    from stitch.io import extract_surfaces, placed_volumes
    from stitch.surface import write_ply


    mesh = phantom.mesh
    res = {}
    for k, (strategy, (shape, orient)) in enumerate(TISSUE_GRIDS.items()):
        step = (region_size[0] / shape[0], region_size[1] / shape[1])
        poses = surface_grid(mesh, centre_xy, shape, step, orient, depth_offset=spec.depth / 2)
        log(f"  tissue, paper's count ({strategy}): {len(poses)} volumes on a {shape[0]} x {shape[1]} grid")
        d = out / f"tissue_{strategy}"
        ds = write_scan_dataset(d / "dataset", phantom, list(poses), spec=spec, tool=world.tool, noise=world.noise,
                                seed=seed + 20 + k, overwrite=True, adjust=axial_adjustment(spec.depth / 2))
        placed = placed_volumes(ds, arm.tool.H_og, robot=arm.robot)
        pts, _ = extract_surfaces(placed, spec.shape)
        comp = surface_completeness(pts.points, mesh, region_faces, align=True)
        ply = write_ply(d / "surface.ply", pts.points)
        release_volumes(ds, keep_volumes)
        res[strategy] = TissueProtocolResult(strategy, len(placed), tuple(shape), float(comp.fraction),
                                             1e3 * float(comp.error_mean_m), str(ply))
    return res
