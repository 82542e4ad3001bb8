"""Benchmarks of calib/: 3x3x3 median vs scipy.ndimage, the per-volume OCT target pipeline, the
pose-only hand-eye solve vs every OpenCV method, and the reported 1-sigma vs the spread of the errors.

    .venv/bin/python benchmarks/calib.py            # median 512^3 (scipy at 256^3, scaled x8), pipeline 512^3
    .venv/bin/python benchmarks/calib.py --full     # scipy also at 512^3 (~60 s)
    .venv/bin/python benchmarks/calib.py --only handeye --seeds 50
    .venv/bin/python benchmarks/calib.py --only sigma --sigma-seeds 20 --bootstrap 20

Prints, for each: ours, the baseline, and the ratio. Timings on shared cores under load are
pessimistic: the script prints ``os.getloadavg()``.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

# this file is named like the package it measures: keep benchmarks/ off the import path
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))


def _best(f, reps):
    ts = []
    out = None
    for _ in range(reps):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def bench_median(full: bool):
    from scipy import ndimage

    from calib.median import median3

    rng = np.random.default_rng(0)
    v = rng.integers(0, 256, (512, 512, 512), dtype=np.uint8)
    median3(v[:8, :8, :8])  # compile / load the numba cache
    t_ours, ours = _best(lambda: median3(v), 3)
    if full:
        t_sp, ref = _best(lambda: ndimage.median_filter(v, size=3, mode="reflect"), 1)
        same = np.array_equal(ours, ref)
        note = "512^3"
    else:
        s = v[:256, :256, :256]
        t_s, ref = _best(lambda: ndimage.median_filter(s, size=3, mode="reflect"), 1)
        t_sp = 8.0 * t_s
        same = np.array_equal(median3(s), ref)
        note = "256^3 x 8 (run with --full for 512^3)"
    print(f"median 3x3x3, 512^3 uint8: ours {t_ours:.3f} s, scipy.ndimage {t_sp:.2f} s ({note}); "
          f"speed-up {t_sp / t_ours:.1f}x; identical output (incl. borders): {same}")


def bench_oct_target():
    from scipy.spatial.transform import Rotation

    from calib.oct_target import oct_board_pose
    from robots import CharucoBoard, OctSpec, invert, make_pose, transform_points
    from sim.oct import acquire
    from sim.phantoms import Scene, board_phantom

    board = CharucoBoard()
    H_cw_rw = make_pose(Rotation.from_euler("xyz", [180, 0, 3], degrees=True), [0.45, 0.0, 0.05])
    scene = Scene((board_phantom(board, H_cw_rw),))
    spec = OctSpec()  # 512^3
    rng = np.random.default_rng(1)
    rows = []
    for k in range(3):
        R = Rotation.from_euler("zxy", [rng.uniform(-90, 90), *rng.uniform(-8, 8, 2)], degrees=True)
        H_ob = make_pose(R, board.marker_center(17) - R.apply([0, 0, 0.0013]))
        acq = acquire(scene, H_cw_rw @ H_ob, spec, rng=k)
        if k == 0:
            oct_board_pose(acq.volume, board)  # warm-up (numba caches)
        truth = invert(H_ob)
        t = time.perf_counter()
        ours = oct_board_pose(acq.volume, board)
        t_ours = time.perf_counter() - t
        t = time.perf_counter()
        base = oct_board_pose(acq.volume, board, corner_refinement="SUBPIX", refine=False, detect_size=512,
                              median="volume")
        t_base = time.perf_counter() - t
        err = {}
        for name, r in (("ours", ours), ("baseline", base)):
            if not r.ok:
                err[name] = float("nan")
                continue
            err[name] = float(np.abs(r.observed_points - transform_points(truth, r.object_points))[:, :2].max())
        rows.append((t_ours, t_base, err["ours"], err["baseline"], ours.timings))
    t_o = np.median([r[0] for r in rows])
    t_b = np.median([r[1] for r in rows])
    e_o = np.nanmax([r[2] for r in rows])
    e_b = np.nanmax([r[3] for r in rows]) if not all(np.isnan([r[3] for r in rows])) else float("nan")
    print(f"OCT target pipeline, 512^3: ours {t_o:.2f} s per volume (target <= 2 s), stages "
          + ", ".join(f"{k} {v:.2f}" for k, v in rows[-1][4].items() if k not in ("total", "refined")))
    print(f"  max lateral corner error vs truth: ours (APRILTAG + dense refinement) {1e6 * e_o:.1f} um, "
          f"baseline (paper-like: whole-volume median, full-resolution SUBPIX corners, no dense refinement) "
          f"{1e6 * e_b:.1f} um "
          f"(ratio {e_b / e_o:.1f}x); baseline time {t_b:.2f} s, ours {t_b / t_o:.1f}x faster (nan = failed to detect)")


def bench_pose_only_hand_eye(seeds: int):
    """Mean errors vs truth of calib.hand_eye (poses only) and of each OpenCV method, per noise mix."""
    import cv2
    from scipy.spatial.transform import Rotation

    from calib import hand_eye
    from calib.handeye import OPENCV_METHODS
    from robots import make_pose, pose_error
    from sim.handeye_views import NOISE_MIXES, field_error, pose_only_views

    def opencv(v, flag):
        R, t = cv2.calibrateHandEye([h[:3, :3] for h in v.H_gi], [h[:3, 3] for h in v.H_gi],
                                    [h[:3, :3] for h in v.H_board_sensor], [h[:3, 3] for h in v.H_board_sensor],
                                    method=flag)
        return make_pose(Rotation.from_matrix(np.asarray(R)), np.asarray(t).ravel())

    print(f"pose-only hand-eye, OCT-like views (20 poses, tilts <= 12 deg), {seeds} seeds per mix; "
          "mean field placement error / translation error / rotation error; ratio = method / ours")
    for mix, (rot, trans) in NOISE_MIXES.items():
        err = {m: [] for m in ["ours", *OPENCV_METHODS]}
        for seed in range(seeds):
            v = pose_only_views(seed, rot, trans)
            sols = {"ours": hand_eye(v.H_gi, v.H_board_sensor).H}
            for m, flag in OPENCV_METHODS.items():
                try:
                    sols[m] = opencv(v, flag)
                except cv2.error:
                    sols[m] = None
            for m, X in sols.items():
                err[m].append((np.inf,) * 3 if X is None else (field_error(v.X_true, X), *pose_error(v.X_true, X)))
        mean = {m: np.mean(e, axis=0) for m, e in err.items()}
        print(f"  {mix}: sensor noise {np.rad2deg(rot).round(3).tolist()} deg, {(1e3 * trans).round(3).tolist()} mm")
        for m, (f, t, r) in mean.items():
            o = mean["ours"]
            print(f"    {m:11s} field {1e3 * f:7.4f} mm  t {1e3 * t:7.4f} mm  r {np.rad2deg(r):7.4f} deg   "
                  f"ratio {f / o[0]:5.2f} / {t / o[1]:5.2f} / {r / o[2]:5.2f}")


def bench_arm_identification(seed: int = 0):
    """Held-out OCT placement (in the board frame) of the identified arm vs the nominal one."""
    import robots
    from calib.handeye import hand_eye
    from calib.kinematics import ArmViews, identify_arm
    from robots import invert
    from sim.arm_views import ArmWorld, observe_camera, observe_oct, oct_joints, wide_camera_joints

    world = ArmWorld.make(2024)
    rng = np.random.default_rng(seed)
    Qc, oc, uc, _ = observe_camera(world, wide_camera_joints(world, 40, rng), rng)
    Qo, oo, po, _ = observe_oct(world, oct_joints(world, 17, 25, rng), 17, rng)
    v = ArmViews(Qc, oc, uc, world.camera.K, world.camera.dist, Qo, oo, po)
    rob = world.noise.nominal
    t = time.perf_counter()
    cam = hand_eye(rob.fk(Qc, "flange"), np.array([_pnp(o, u, v.K, v.dist) for o, u in zip(oc, uc)]), oc, uc,
                   K=v.K, dist=v.dist)
    octr = hand_eye(rob.fk(Qo, "flange"), np.array([_fit3d(o, p) for o, p in zip(oo, po)]), oo, po, point_sigma=5e-6)
    cal = identify_arm(rob, v, cam.H, octr.H, cam.H_board_rw, allow_unidentified=True)
    t_id = time.perf_counter() - t
    ident = robots.load_robot("irb120", calibration=cal.correction)
    Qh = np.vstack([wide_camera_joints(world, 30, rng), oct_joints(world, 11, 10, rng), oct_joints(world, 19, 10, rng)])
    e = {"identified": [], "nominal + hand-eye": []}
    for q in Qh:
        st = world.noise.move(q, rng)
        truth = invert(world.H_board_rw) @ st.H_g_rw_true @ world.tool.H_og
        est = invert(cal.H_board_rw) @ ident.fk(st.q_recorded, "flange") @ cal.H_og
        nom = invert(octr.H_board_rw) @ rob.fk(st.q_recorded, "flange") @ octr.H
        e["identified"].append(np.linalg.norm(est[:3, 3] - truth[:3, 3]))
        e["nominal + hand-eye"].append(np.linalg.norm(nom[:3, 3] - truth[:3, 3]))
    rms = {k: float(np.sqrt(np.mean(np.square(x)))) for k, x in e.items()}
    o = cal.observability
    print(f"arm identification (40 camera views, 25 OCT volumes; compliance and backlash on): "
          f"{int(o.identified.sum())}/{int(o.structural.sum())} parameters, condition {o.condition:.0f}, {t_id:.0f} s")
    print(f"  held-out OCT origin in the board frame, RMS over {len(Qh)} poses: identified "
          f"{1e3 * rms['identified']:.4f} mm, nominal arm + hand-eye {1e3 * rms['nominal + hand-eye']:.4f} mm "
          f"(ratio {rms['nominal + hand-eye'] / rms['identified']:.1f}x)")


def bench_sigma(seeds: int, bootstrap: int, hand_eye_arm: str, only: tuple = ("camera", "oct", "arm")):
    """Per quantity: covariance 1-sigma, bootstrap 1-sigma (RMS over seeds) and the spread (std over
    seeds) and RMS of the errors against the simulator's truth, for H_cg and H_og (calibrate_camera's
    and calibrate_oct's solves, on ``hand_eye_arm``) and the joint identification on the rigid
    uncalibrated arm (kinematic parameters, H_cg, H_og); ``only`` selects the blocks. Baseline: the
    same covariance with the given noise levels kept (one common factor), the uncertainty before the
    noise was estimated per group."""
    from tests.calib.sigma_runs import arm_runs, hand_eye_runs, units, world

    print(f"reported 1-sigma vs spread of the errors over {seeds} seeds ({bootstrap} bootstrap re-solves per seed; "
          "sigmas are RMS over the seeds; within 1.5x wanted)")
    w, w_arm = world(hand_eye_arm), world("rigid")
    blocks = {"camera": ("H_cg, camera hand-eye (20 views, " + hand_eye_arm + " arm)",
                         lambda b, **kw: hand_eye_runs(w, "camera", seeds, 20, b, **kw)),
              "oct": ("H_og, OCT hand-eye (12 volumes, " + hand_eye_arm + " arm)",
                      lambda b, **kw: hand_eye_runs(w, "oct", seeds, 12, b, **kw)),
              "arm": ("joint identification (16 camera views, 6 OCT volumes, rigid uncalibrated arm)",
                      lambda b, **kw: arm_runs(w_arm, seeds, 16, 6, b, **kw))}
    for key in only:
        label, run = blocks[key]
        t = time.perf_counter()
        r = run(bootstrap)
        print(f"  {label}: {(time.perf_counter() - t) / seeds:.1f} s per seed")
        for row in r.table(*units(r.names)):
            print("    " + row)
        q = r.ratios()
        base = run(0, estimate_noise=False).ratios()[:, 0]
        print(f"    worst disagreement (max of ratio, 1/ratio): ours {np.max(np.maximum(q, 1 / q)):.2f}; "
              f"baseline covariance with the given noise levels {np.max(np.maximum(base, 1 / base)):.2f} "
              f"(ratio {np.max(np.maximum(base, 1 / base)) / np.max(np.maximum(q, 1 / q)):.1f}x)", flush=True)


def _pnp(obj, uv, K, dist):
    import cv2

    from robots import make_pose

    _, rv, tv = cv2.solvePnP(obj, uv, K, dist)
    return make_pose(cv2.Rodrigues(rv)[0], tv.ravel())


def _fit3d(obj, o):
    from scipy.spatial.transform import Rotation

    from robots import make_pose

    R, _ = Rotation.align_vectors(o - o.mean(0), obj - obj.mean(0))
    return make_pose(R, o.mean(0) - R.apply(obj.mean(0)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--full", action="store_true", help="run scipy's median at 512^3 too (~60 s)")
    ap.add_argument("--only", choices=["median", "oct", "handeye", "arm", "sigma"], default=None,
                    help="run one benchmark")
    ap.add_argument("--seeds", type=int, default=30, help="seeds per noise mix of the hand-eye benchmark")
    ap.add_argument("--sigma-seeds", type=int, default=20, help="seeds of the sigma agreement")
    ap.add_argument("--bootstrap", type=int, default=20, help="bootstrap re-solves per seed of the sigma agreement")
    ap.add_argument("--hand-eye-arm", choices=["calibrated", "rigid", "full"], default="calibrated",
                    help="sigma agreement of the hand-eye solves: arm with known kinematics (repeatability only), "
                         "the rigid uncalibrated arm, or with compliance and backlash")
    ap.add_argument("--sigma-blocks", default="camera,oct,arm", help="blocks of the sigma agreement (comma-separated)")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if args.only in (None, "median"):
        bench_median(args.full)
    if args.only in (None, "oct"):
        bench_oct_target()
    if args.only in (None, "handeye"):
        bench_pose_only_hand_eye(args.seeds)
    if args.only in (None, "arm"):
        bench_arm_identification()
    if args.only in (None, "sigma"):
        bench_sigma(args.sigma_seeds, args.bootstrap, args.hand_eye_arm, tuple(args.sigma_blocks.split(",")))


if __name__ == "__main__":
    main()
