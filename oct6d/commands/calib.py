"""``oct6d calib board --out board.pdf``, ``oct6d calib camera DATASET``, ``oct6d calib oct DATASET``.

``board``: the printable ChArUco board at 1:1 scale with a 10 mm scale bar (PDF or PNG).
``camera``: H_cg (camera -> flange) from the dataset's RGB frames; ``oct``: H_og (OCT -> flange)
from its OCT volumes. Both print a summary table (transform, uncertainty, residuals, rejected
frames with reasons, OpenCV's methods vs the refinement, and the error vs truth.json for
simulated data) and write/merge the calibration JSON (``--out``, default DATASET/calibration.json).
``oct`` also writes the accuracy figure (error vs number of volumes, held-out markers) when the
dataset has RGB frames and the calibration file holds H_cg. ``repeat CAL.json CAL.json ...``:
mean and sd of x, y, z, roll, pitch, yaw of H_cg and H_og over calibration runs (the paper's Table 1).
Exit codes: 0 calibrated, 1 calibration failed, 2 bad input.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from robots.errors import Oct6dInputError, bad_input

from ..units import parse_length, seed

if TYPE_CHECKING:
    import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("calib", help="calibration board, camera -> flange (H_cg) and OCT -> flange (H_og)",
                              description=__doc__.split("\n\n")[0].replace("``", ""))
    sub = p.add_subparsers(dest="what", metavar="WHAT")
    sub.required = True
    b = sub.add_parser("board", help="write the printable ChArUco board (PDF/PNG, 1:1, 10 mm scale bar)")
    b.add_argument("--out", required=True, help="output file, .pdf or .png")
    b.add_argument("--dpi", type=float, default=600.0, help="print resolution (default 600)")
    b.add_argument("--squares", default="10x7", help="squares along x and y (default 10x7)")
    b.add_argument("--square", default="10mm", help="square side with unit (default 10mm)")
    b.add_argument("--marker", default="5mm", help="marker side with unit (default 5mm)")
    b.add_argument("--dictionary", default="DICT_4X4_50", help="OpenCV ArUco dictionary (default DICT_4X4_50)")
    b.add_argument("--legacy-pattern", action="store_true", help="OpenCV < 4.6 layout (boards with even rows)")
    b.set_defaults(func=run_board)
    for name, helptext in (("camera", "H_cg from the RGB frames of a calibration dataset"),
                           ("oct", "H_og from the OCT volumes of a calibration dataset")):
        c = sub.add_parser(name, help=helptext)
        c.add_argument("dataset", help="calibration dataset directory (real or 'oct6d simulate calibration')")
        c.add_argument("--out", default=None, help="calibration JSON to write or update (default DATASET/calibration.json)")
        c.add_argument("--bootstrap", type=int, default=30, help="bootstrap re-solves for the uncertainty (default 30)")
        c.add_argument("--seed", type=seed, default=0, help="seed of the bootstrap (default 0)")
        c.add_argument("--figures", default=None, help="folder for figures (default next to --out)")
        c.add_argument("--quiet", action="store_true", help="no progress output")
        c.add_argument("--merge-other-dataset", action="store_true",
                       help="merge into an --out calibration made from another dataset (refused otherwise)")
        if name == "camera":
            c.add_argument("--intrinsics", default="file",
                           help="'file' (the dataset's camera.json, factory values), 'calibrate' (calibrateCamera "
                                "on the same frames) or a JSON file with K, dist, width, height")
        else:
            c.add_argument("--no-curve", action="store_true",
                           help="skip the error-vs-number-of-volumes curve (the slowest accuracy step)")
            c.add_argument("--marker", type=int, default=17,
                           help="calibrate on volumes over this marker; others are held out (default 17; -1: all)")
        c.set_defaults(func=run_camera if name == "camera" else run_oct)
    a = sub.add_parser("arm", help="the arm's kinematic errors with H_cg, H_og and the board in one solve")
    a.add_argument("dataset", help="calibration dataset with camera views over a wide joint range (and OCT volumes)")
    a.add_argument("--out", required=True, help="calibration JSON to write (H_cg, H_og and a 'kinematics' section)")
    a.add_argument("--marker", type=int, default=17, help="OCT volumes over this marker (default 17; -1: all)")
    a.add_argument("--partial", action="store_true",
                   help="accept a model without the parameters this dataset cannot identify (refused otherwise)")
    a.add_argument("--merge-other-dataset", action="store_true",
                   help="merge into an --out calibration made from another dataset (refused otherwise)")
    a.add_argument("--bootstrap", type=int, default=0,
                   help="wild-bootstrap re-solves beside the covariance (default 0: covariance only)")
    a.add_argument("--seed", type=seed, default=0, help="seed of the bootstrap (default 0)")
    a.add_argument("--quiet", action="store_true", help="no progress output")
    a.set_defaults(func=run_arm)
    from . import calib_poses

    calib_poses.register(sub)
    r = sub.add_parser("repeat", help="repeatability of H_cg and H_og over calibration runs (Table 1)")
    r.add_argument("calibrations", nargs="+", help="two or more calibration JSON files")
    r.set_defaults(func=run_repeat)


def run_repeat(args: argparse.Namespace) -> int:
    import numpy as np

    from calib.accuracy import repeatability
    from calib.io import read_calibration

    docs = [read_calibration(p) for p in args.calibrations]
    print(f"{'':6s} {'':5s} {'x mm':>9s} {'y mm':>9s} {'z mm':>9s} {'roll deg':>9s} {'pitch deg':>9s} {'yaw deg':>9s}"
          f" {'rot sd deg':>10s}  runs")
    for key in ("H_cg", "H_og"):
        Hs = [d[key] for d in docs if d.get(key) is not None]
        if len(Hs) < 2:
            print(f"{key}: fewer than 2 runs hold it")
            continue
        rep = repeatability(np.array(Hs))
        m = np.r_[1e3 * rep.mean_xyz, np.rad2deg(rep.mean_rpy)]
        s = np.r_[1e3 * rep.sd_xyz, np.rad2deg(rep.sd_rpy)]
        print(f"{key:6s} mean  " + " ".join(f"{v:9.3f}" for v in m))
        print(f"{'':6s} sd    " + " ".join(f"{v:9.3f}" for v in s) + f" {np.rad2deg(rep.rot_sd):10.4f}  {rep.n}")
    return 0


def run_board(args: argparse.Namespace) -> int:
    from calib.printable import write_board
    from robots.board import CharucoBoard

    try:
        nx, ny = (int(v) for v in str(args.squares).lower().split("x"))
    except ValueError:
        raise bad_input(Oct6dInputError, "--squares", args.squares, "give squares as NXxNY, e.g. 10x7") from None
    board = CharucoBoard(nx, ny, parse_length(args.square, "--square"), parse_length(args.marker, "--marker"),
                         args.dictionary, bool(args.legacy_pattern))
    out = write_board(args.out, board, dpi=args.dpi)
    print(f"wrote {out}: {nx} x {ny} squares of {board.square * 1e3:g} mm, markers {board.marker * 1e3:g} mm, "
          f"{board.dictionary}; print at 100 % and check the 10 mm bar")
    return 0


def _paths(args):
    ds = Path(args.dataset)
    out = Path(args.out) if args.out else ds / "calibration.json"
    fig = Path(args.figures) if args.figures else out.parent / f"{out.stem}_figures"
    return ds, out, fig


def _fmt_pose(H):
    from robots.transforms import pose_to_xyz_rpy

    xyz, rpy = pose_to_xyz_rpy(H, degrees=True)
    return "xyz " + " ".join(f"{1e3 * v:9.3f}" for v in xyz) + " mm   rpy " + " ".join(f"{v:8.3f}" for v in rpy) + " deg"


def _summary(name, res, used, rejected, truth_H, unit):
    import numpy as np

    from calib.noise import choose_sigma
    from robots.transforms import pose_error

    use, sig, why = choose_sigma(res.sigma_covariance, res.sigma_bootstrap)
    lines = [f"{name}  ({len(used)} frames used, {len(rejected)} rejected)", "  " + _fmt_pose(res.H)]
    for label, s in (("covariance", res.sigma_covariance), (f"bootstrap ({len(res.bootstrap)})", res.sigma_bootstrap)):
        if np.all(np.isfinite(s)):
            lines.append(f"  1-sigma {label:15s} xyz " + " ".join(f"{1e3 * v:.4f}" for v in s[:3]) +
                         " mm   about own x y z " + " ".join(f"{np.rad2deg(v):.4f}" for v in s[3:]) + " deg")
    lines.append(f"  use: {use} ({why})")
    scale = 1e3 if unit == "m" else 1.0
    u = "mm" if unit == "m" else "px"
    lines.append(f"  residual per frame: {scale * res.residuals.mean():.3f} +- {scale * res.residuals.std():.3f} {u}")
    lines.append(f"  {'method':11s} {'RMS residual':>14s}" + ("   error vs truth (mm / deg)" if truth_H is not None else ""))
    for m in list(res.initial) + ["refined"]:
        H = res.H if m == "refined" else res.initial[m]
        row = f"  {m:11s} {scale * res.method_errors[m]:11.4f} {u}"
        if truth_H is not None:
            t, r = pose_error(truth_H, H)
            row += f"   {1e3 * t:8.3f} / {np.rad2deg(r):7.4f}"
        lines.append(row)
    for m, why in res.method_failures.items():
        lines.append(f"  {m:11s} failed: {why}")
    for i, why in rejected:
        lines.append(f"  frame {i} rejected: {why}")
    return "\n".join(lines)


def _truth(ds_path, key):
    import numpy as np

    from robots.dataset import read_truth

    t = read_truth(ds_path)
    return None if not t or t.get(key) is None else np.asarray(t[key], float)


def run_camera(args: argparse.Namespace) -> int:
    import numpy as np

    from calib.calibrate import calibrate_camera
    from calib.intrinsics import read_intrinsics
    from calib.io import calibration_dict, check_same_dataset, write_calibration
    from robots.dataset import read_dataset

    ds_path, out, _ = _paths(args)
    ds = read_dataset(ds_path)
    check_same_dataset(out, ds.id, args.merge_other_dataset)  # before any work or any write
    intr = args.intrinsics if args.intrinsics in ("file", "calibrate") else read_intrinsics(args.intrinsics)
    cal = calibrate_camera(ds, intrinsics=intr, bootstrap=args.bootstrap, seed=args.seed, progress=not args.quiet)
    cam = {"K": cal.intrinsics.K, "dist": cal.intrinsics.dist, "width": cal.intrinsics.size[0],
           "height": cal.intrinsics.size[1], "rms_px": cal.intrinsics.rms_px, "source": cal.intrinsics.source}
    assert ds.board is not None  # calibrate_* refuses a dataset without a board
    doc = calibration_dict(ds.id, ds.board, H_cg=cal.result, camera=cam, camera_residuals_m=cal.residuals_m,
                           extra={"rejected": {"camera": [{"index": i, "reason": r} for i, r in cal.rejected]}})
    write_calibration(out, doc, allow_other_dataset=args.merge_other_dataset)
    print(_summary("H_cg (camera -> flange)", cal.result, cal.used, cal.rejected, _truth(ds_path, "H_cg"), "px"))
    if np.isfinite(cal.intrinsics.rms_px):
        print(f"  intrinsics: calibrateCamera RMS {cal.intrinsics.rms_px:.3f} px")
    print(f"wrote {out}")
    return 0


def _camera_views(ds):
    """SensorViews of the dataset's RGB frames with a detected board (None when there are none)."""
    import numpy as np

    from calib.accuracy import SensorViews
    from calib.detect import board_pose

    H_g, H_bc = [], []
    for e in ds.with_rgb():
        bp = board_pose(e.load_rgb(), ds.board, ds.camera.K, ds.camera.dist)
        if bp.ok:
            H_g.append(e.H_g_rw)
            H_bc.append(bp.H)
    return SensorViews(np.array(H_g), np.array(H_bc), [list(ds.board.marker_ids)] * len(H_g)) if H_g else None


def _oct_accuracy(args, ds, cal, H_cg, marker, fig_dir, doc) -> None:
    """Cross-modal error (eq. 1), error vs number of volumes (unless --no-curve) and held-out markers."""
    import numpy as np

    from calib.accuracy import SensorViews, cross_modal_error, error_vs_volume_count, held_out_errors, plot_accuracy
    from calib.errors import CalibInputError

    cam = _camera_views(ds)
    if cam is None:
        return
    t = [cal.targets[i] for i in cal.used]
    oct_views = SensorViews(cal.H_g_rw, np.array([x.H for x in t]), [x.marker_ids for x in t],
                            [x.object_points for x in t], [x.observed_points for x in t])
    cm = cross_modal_error(cam, oct_views, H_cg, cal.result.H, ds.board)
    print(f"  cross-modal error (eq. 1): {1e3 * cm.mean:.3f} +- {1e3 * cm.sd:.3f} mm over {len(cm.errors)} pairs")
    doc["accuracy"] = {"cross_modal_mean_m": cm.mean, "cross_modal_sd_m": cm.sd, "n_pairs": len(cm.errors)}
    n = len(oct_views)
    curve = None
    if n >= 4 and not args.no_curve:
        curve = error_vs_volume_count(cam, oct_views, H_cg, ds.board,
                                      counts=sorted({c for c in (3, 5, 8, 12, 16, 20, 25, n) if 3 <= c <= n}),
                                      repeats=3, seed=args.seed, progress=not args.quiet, point_sigma=5e-6,
                                      rotation_sigma=(2e-5, 2e-5, 1e-3), robot_sigma=(1e-4, 5e-5))
    held = None
    if cal.held_out:
        entry = {e.index: e for e in ds.entries}
        ht = [cal.targets[i] for i in cal.held_out]
        hv = SensorViews(np.array([entry[i].H_g_rw for i in cal.held_out]), np.array([x.H for x in ht]),
                         [x.marker_ids for x in ht])
        try:
            held = held_out_errors(cam, hv, H_cg, cal.result.H, ds.board, marker if marker is not None else 17)
            for j, d, m, s in zip(held.marker, held.distance, held.mean, held.sd):
                print(f"  held-out marker {j:2d} at {1e3 * d:5.1f} mm: {1e3 * m:.3f} +- {1e3 * s:.3f} mm")
        except CalibInputError:
            held = None
    if curve is not None or held is not None:
        path = fig_dir / "accuracy.png"
        plot_accuracy(curve, held, path)
        print(f"  figure: {path}")


def run_oct(args: argparse.Namespace) -> int:
    from calib.calibrate import calibrate_oct
    from calib.io import calibration_dict, check_same_dataset, write_calibration
    from robots.dataset import read_dataset

    ds_path, out, fig_dir = _paths(args)
    ds = read_dataset(ds_path)
    old = check_same_dataset(out, ds.id, args.merge_other_dataset)  # before any work or any write
    marker = None if args.marker < 0 else int(args.marker)
    cal = calibrate_oct(ds, marker_id=marker, bootstrap=args.bootstrap, seed=args.seed, progress=not args.quiet)
    assert ds.board is not None  # calibrate_* refuses a dataset without a board
    doc = calibration_dict(ds.id, ds.board, H_og=cal.result,
                           extra={"rejected": {"oct": [{"index": i, "reason": r} for i, r in cal.rejected]},
                                  "oct_marker": marker, "oct_held_out": cal.held_out})
    print(_summary("H_og (OCT -> flange)", cal.result, cal.used, cal.rejected, _truth(ds_path, "H_og"), "m"))
    # accuracy (paper eq. 1, Fig. 3) when a camera calibration and RGB frames are available
    H_cg = old.get("H_cg") if old else None
    if H_cg is not None and ds.with_rgb() and ds.camera is not None:
        _oct_accuracy(args, ds, cal, H_cg, marker, fig_dir, doc)
    write_calibration(out, doc, allow_other_dataset=args.merge_other_dataset)
    print(f"wrote {out}")
    return 0


def run_arm(args: argparse.Namespace) -> int:
    """``oct6d calib arm``: identify the arm, print the observability report, write the file."""
    import numpy as np

    from calib.calibrate import arm_calibration_dict, calibrate_arm
    from calib.io import check_same_dataset, write_calibration
    from calib.kinematics import parameter_name
    from robots.dataset import read_dataset

    ds = read_dataset(args.dataset)
    out = Path(args.out)
    check_same_dataset(out, ds.id, args.merge_other_dataset)
    arm, cam, octc = calibrate_arm(ds, marker_id=None if args.marker < 0 else args.marker,
                                   allow_unidentified=args.partial, progress=not args.quiet,
                                   bootstrap=args.bootstrap, seed=args.seed)
    o = arm.observability
    print(f"arm: {int(o.identified.sum())} placement parameters identified of {int(o.structural.sum())} any motion "
          f"could identify; condition number {o.condition:.1f}")
    for name, motion in o.missing:
        print(f"  not identified: {name}: {motion}")
    for j, c in zip(*np.nonzero(o.identified)):
        d, s = arm.correction.delta[j, c], arm.correction.sigma[j, c]
        unit, k = ("mm", 1e3) if c < 3 else ("deg", np.rad2deg(1.0))
        b = f" (bootstrap {k * arm.bootstrap.sigma_delta[j, c]:.4f})" if arm.bootstrap else ""
        print(f"  {parameter_name(j, c):38s} {k * d:+9.4f} +- {k * s:.4f}{b} {unit}")
    kin = arm.to_dict()
    print(f"  residuals: camera {arm.camera_rms_px:.3f} px, OCT {1e3 * arm.oct_rms_m:.4f} mm; "
          f"noise estimated from them: camera {arm.noise['camera_px']:.3f} px, OCT {1e3 * arm.noise['oct_m']:.4f} mm")
    print(f"  sigma to use: {kin['sigma_use']} ({kin['sigma_why']})")
    write_calibration(out, arm_calibration_dict(ds, cam, octc, arm), allow_other_dataset=args.merge_other_dataset)
    print(f"wrote {out} (robots.load_robot('{ds.robot}', calibration='{out}') loads the identified arm)")
    return 0
