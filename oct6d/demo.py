"""``oct6d demo``: the whole method on built-in simulated data, beside the paper's figures.

1. calibration: simulate camera and OCT calibration datasets (3 runs), calibrate H_cg and H_og,
   report errors against the simulated truth, repeatability (Table 1), the cross-modal error,
   error vs number of OCT volumes and held-out markers (Fig. 3);
2. plan a 6D and a 3D-translation scan of the 50 mm sphere, export RAPID, check feasibility;
3. simulate both acquisitions (robot noise on, the true tool), stitch with the *estimated* H_og,
   fit the sphere: deviation and radius error;
4. the same on the freeform tissue phantom: coverage and surface completeness (Fig. 5).

Composition only; see oct6d/demo_calib.py and oct6d/demo_scan.py for the stages. The simulated
"world" (the true tool and the true robot with its kinematic errors) is fixed for the whole demo,
as in a real lab; each calibration run differs only in its noise.
"""
from __future__ import annotations

import html
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .demo_calib import CalibDemoConfig, CalibrationStageResult, calibration_stage
from .demo_protocol import ProtocolResult, realistic_stage, sphere_protocol_stage
from .demo_scan import (
    PAPER,
    ScanDemoConfig,
    SphereStageResult,
    TissueStageResult,
    _spec,
    sphere_stage,
    tissue_stage,
    write_json,
)
from .demo_world import ArmModel, ArmModels, World

if TYPE_CHECKING:
    from robots.cell import Cell
    from robots.typing import PathLike

SUMMARY_SCHEMA = "oct6d.demo_summary/2"


@dataclass(frozen=True)
class DemoConfig:
    """Quick (default, <= 5 min on 2 cores) or full (the paper's sizes) demo settings."""

    calib: CalibDemoConfig = field(default_factory=CalibDemoConfig)
    scan: ScanDemoConfig = field(default_factory=ScanDemoConfig)
    world_seed: int = 2024
    mode: str = "quick"

    @classmethod
    def quick(cls) -> DemoConfig:
        return cls()

    @classmethod
    def full(cls) -> DemoConfig:
        return cls(calib=CalibDemoConfig.full(), mode="full",
                   scan=ScanDemoConfig(oct_shape=(512, 512, 512), sphere_cap_deg=60.0, tissue_roi=None,
                                       fuse_voxel=0.05e-3, protocol_shape=(512, 512, 512),
                                       keep_volumes=False))


#: The demo's main world is an uncalibrated IRB 120: sim.robot_noise.RobotNoise's default kinematic
#: error (0.3-0.5 mm absolute flange error) plus 0.01 mm repeatability, as the paper's arm. The
#: calibration is repeated on an arm with calibrated kinematics: the error scaled by this factor
#: (~0.02 mm absolute), the documented noise model of a calibrated arm (0.01-0.02 mm). No
#: hand-eye solve can absorb a pose-dependent kinematic error, so the difference between the two is
#: what the robot's own accuracy costs.
CALIBRATED_KINEMATICS = 0.05


def make_world(seed: int, kinematic_error_scale: float = 1.0) -> World:
    """The simulated set-up: true tool (sim.datasets.true_tool) and true robot (RobotNoise)."""
    from sim.datasets import true_tool
    from sim.robot_noise import RobotNoise

    d = RobotNoise()
    noise = RobotNoise(seed=seed, placement_sigma_xyz=d.placement_sigma_xyz * kinematic_error_scale,
                       placement_sigma_rot=d.placement_sigma_rot * kinematic_error_scale,
                       joint_offset_sigma=d.joint_offset_sigma * kinematic_error_scale)
    return World(tool=true_tool(seed), noise=noise)


@dataclass
class StageTimes:
    """Wall time (s) of each demo stage and of the whole run."""

    calibration_s: float = 0.0
    calibration_calibrated_arm_s: float = 0.0
    sphere_s: float = 0.0
    paper_protocol_s: float = 0.0
    tissue_s: float = 0.0
    total_s: float = 0.0


@contextmanager
def _timed(times: StageTimes, name: str) -> Iterator[None]:
    """Store the wall time of the ``with`` block in ``times.<name>`` (s)."""
    t = time.perf_counter()
    yield
    setattr(times, name, time.perf_counter() - t)


@dataclass(frozen=True)
class DemoResults:
    """What the demo's stages hand on, one field per stage; summary.json is written from it.

    calibration, calibration_calibrated_arm : oct6d.demo_calib.calibration_stage on the uncalibrated arm and
    on an arm of calibrated kinematics; paper_protocol(_realistic) : the paper's own protocols by name.
    """

    config: DemoConfig
    world: World
    calibration: CalibrationStageResult
    calibration_calibrated_arm: CalibrationStageResult
    sphere: SphereStageResult
    paper_protocol: dict[str, ProtocolResult]
    paper_protocol_realistic: dict[str, ProtocolResult]
    tissue: TissueStageResult
    times: StageTimes

    def outputs(self, out: Path) -> dict:
        """The demo's main files (paths as strings) for the summary's "outputs"."""
        sph, tis = self.sphere, self.tissue
        return {
            "sphere_6d_surface_ply": sph.sixd.stitch["files"]["surface_ply"],
            "sphere_3d_surface_ply": sph.translation.stitch["files"]["surface_ply"],
            "tissue_6d_surface_ply": tis.sixd.stitch["files"]["surface_ply"],
            "tissue_3d_surface_ply": tis.translation.stitch["files"]["surface_ply"],
            "calibration_json": self.calibration.files.calibration_json,
            "rapid_6d": sph.sixd.plan.files.rapid, "report_6d": sph.sixd.plan.files.report_html,
            "results_txt": str(out / "results.txt"), "summary_html": str(out / "summary.html"),
            "summary_json": str(out / "summary.json"),
        }

    def summary(self, out: Path) -> dict:
        """The content of summary.json (schema SUMMARY_SCHEMA) but its results table."""
        cfg, noise = self.config, self.world.noise
        return {"schema": SUMMARY_SCHEMA, "mode": cfg.mode, "paper": PAPER, "calibration": self.calibration.to_dict(),
                "calibration_calibrated_arm": self.calibration_calibrated_arm.to_dict(),
                "world": {"seed": cfg.world_seed,
                          "uncalibrated_arm": {k: getattr(noise, k) for k in noise.__dataclass_fields__},
                          "calibrated_arm_kinematic_error_scale": CALIBRATED_KINEMATICS},
                "sphere": self.sphere.to_dict(),
                "paper_protocol": {k: v.to_dict() for k, v in self.paper_protocol.items()},
                "paper_protocol_realistic": {k: v.to_dict() for k, v in self.paper_protocol_realistic.items()},
                "tissue": self.tissue.to_dict(), "times": asdict(self.times),
                "config": {"oct_shape": list(cfg.scan.oct_shape), "sphere_cap_deg": cfg.scan.sphere_cap_deg,
                           "tissue_roi_m": cfg.scan.tissue_roi, "calibration": cfg.calib.describe()},
                "outputs": self.outputs(out)}


def arm_models(cell: Cell, cal: CalibrationStageResult) -> ArmModels:
    """The cell's arm before identification (its nominal model, the hand-eye calibration file) and after (the
    model ``robots.load_robot(name, calibration=...)`` loads from the identified calibration file)."""
    import robots

    ia = cal.identified_arm
    assert ia is not None  # calibration_stage always identifies the arm
    nominal = ArmModel("nominal", cell.robot, robots.Tool.from_calibration(cal.files.calibration_json), cal.H_board_rw)
    identified = ArmModel("identified", robots.load_robot(cell.robot.name, calibration=ia.calibration_json),
                          robots.Tool.from_calibration(ia.calibration_json), ia.H_board_rw)
    return ArmModels(nominal, identified, cal.H_board_rw_true)


def run_stages(cfg: DemoConfig, out: Path, log: Callable[..., None] = print) -> DemoResults:
    """The demo's stages in order (calibration twice, sphere, the paper's protocols, tissue), each writing its
    files under its own folder of ``out``."""
    import robots

    t0 = time.perf_counter()
    world = make_world(cfg.world_seed)
    cell = robots.default_cell()
    times = StageTimes()
    log(f"[1/4] calibration: simulate, detect, hand-eye ({cfg.calib.runs} runs), uncalibrated arm")
    with _timed(times, "calibration_s"):
        cal = calibration_stage(world, cfg.calib, out / "calibration", log=log)
    log("[1/4] calibration again with an arm of calibrated kinematics (~0.02 mm absolute)")
    with _timed(times, "calibration_calibrated_arm_s"):
        cal_alt = calibration_stage(make_world(cfg.world_seed, CALIBRATED_KINEMATICS), cfg.calib,
                                    out / "calibration_calibrated_arm", log=log, accuracy=False, identify=False)
    arms = arm_models(cell, cal)

    log("[2-3/4] sphere: plan 6D and 3D-translation scans on the identified arm, RAPID, feasibility, acquire, stitch")
    with _timed(times, "sphere_s"):
        sph = sphere_stage(cell, arms, world, cfg.scan, out / "sphere", log=log)
    log("[3/4] sphere: the paper's own protocols (6D rings, 3D-translation line and plus), both methods")
    spec = _spec(cfg.scan, cfg.scan.protocol_shape)
    with _timed(times, "paper_protocol_s"):
        proto = sphere_protocol_stage(cell, world, arms, spec, out / "paper_protocol", cfg.scan.seed + 40,
                                      log=log, keep_volumes=cfg.scan.keep_volumes)
        real = realistic_stage(cell, world, arms, spec, out / "paper_protocol_realistic", cfg.scan.seed + 50,
                               log=log, keep_volumes=cfg.scan.keep_volumes)
    log("[4/4] tissue phantom: 6D vs 3D-translation coverage and completeness")
    with _timed(times, "tissue_s"):
        tis = tissue_stage(cell, arms, world, cfg.scan, out / "tissue", log=log)
    times.total_s = time.perf_counter() - t0
    return DemoResults(cfg, world, cal, cal_alt, sph, proto, real, tis, times)


def run_demo(out_dir: PathLike, config: DemoConfig | None = None, log: Callable[[str], None] = print) -> dict:
    """Run the demo into ``out_dir``; returns the summary (also written as summary.json)."""
    cfg = config or DemoConfig.quick()
    out = prepare_output(Path(out_dir))
    summary = run_stages(cfg, out, log).summary(out)
    rows = results_table(summary)
    summary["table"] = [list(r) for r in rows]
    text = format_table(rows)
    (out / "results.txt").write_text(text + "\n")
    write_json(out / "summary.json", summary)
    _write_html(out / "summary.html", rows, summary)
    log("")
    log(text)
    log(f"\nwrote {out / 'summary.json'}, {out / 'summary.html'} ({summary['times']['total_s']:.0f} s)")
    return summary


DEMO_ENTRIES = {"calibration", "calibration_calibrated_arm", "sphere", "paper_protocol",
                "paper_protocol_realistic", "tissue", "summary.json",
                "summary.html", "results.txt"}


def prepare_output(out: Path) -> Path:
    """Create ``out`` or clear a previous demo run in it; refuse a folder holding anything else."""
    import shutil

    from robots.errors import Oct6dInputError, bad_input

    if out.exists() and not out.is_dir():
        raise bad_input(Oct6dInputError, "--out", str(out), "it is a file; give a folder")
    if out.exists():
        foreign = sorted(p.name for p in out.iterdir() if p.name not in DEMO_ENTRIES and not p.name.startswith(".tmp_"))
        if foreign:
            raise bad_input(Oct6dInputError, "--out", str(out),
                            f"it holds files that are not a previous demo's ({foreign[:5]}); give an empty or new folder")
        for p in out.iterdir():
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise bad_input(Oct6dInputError, "--out", str(out), f"it cannot be created ({e.strerror or e})") from None
    return out


def _mm(x) -> str:
    return "n/a" if x is None else f"{1000 * float(x):.3f}"


Row = tuple[str, str, str, str, str]


def _err(e: dict) -> str:
    return f"{_mm(e['translation_m'])} / {e['rotation_deg']:.3f}"


def _calib_rows(c: dict, alt: dict) -> list[Row]:
    """Calibration rows: (figure, paper, nominal arm, identified arm, calibrated arm); c : the uncalibrated arm's
    section, alt : the calibrated arm's."""
    ia = c["identified_arm"]["error"]
    rows: list[Row] = [
        (f"{label} error vs truth (mm / deg)", "-", _err(c["error"][k]), _err(ia[k]), _err(alt["error"][k]))
        for k, label in (("H_cg", "H_cg"), ("H_og", "H_og"), ("camera_to_oct", "camera -> OCT (H_cg^-1 H_og)"))]
    def rep(s, k):
        r = s["repeatability"][k]
        rot = max(r["sd_rpy_rad"]) if k == "H_cg" else r["rot_sd_rad"]
        return f"{_mm(max(r['sd_xyz_m']))} / {np.rad2deg(rot):.3f}"

    for k, paper in (("H_cg", "0.40 / 0.13"), ("H_og", "0.22 / 0.24")):
        rows.append((f"{k} repeatability, max sd over {c['repeatability'][k]['n']} runs (mm / deg)", paper,
                     rep(c, k), "", rep(alt, k)))

    def cm(s):
        return f"{_mm(s['cross_modal']['mean_m'])} +- {_mm(s['cross_modal']['sd_m'])}"

    def best(s):
        return f"{s['best_opencv_method']} {_mm(s['best_opencv_residual_m'])} vs {_mm(s['refined_residual_m'])}"

    rows += [("cross-modal error, eq. 1 (mm)", "0.36 +- 0.25", cm(c), "", cm(alt)),
             ("OpenCV best single method vs refined, H_og residual (mm)", "-", best(c), "", best(alt))]
    k = c["kinematics"]
    rows.append((f"OCT at {k['n_held_out']} held-out poses, board frame (mm RMS)", "-", _mm(k["held_out_before_m"]),
                 _mm(k["held_out_after_m"]), ""))
    return rows


def _scan_rows(sp: dict, ti: dict) -> list[Row]:
    """Rows of the planned sphere and tissue scans (identified arm; nominal arm where evaluated)."""
    rows: list[Row] = []
    for k, name in (("6d", "6D"), ("translation", "3D-transl.")):
        st, nom = sp[k]["stitch"]["sphere"], sp[k]["nominal_arm"]
        rows.append((f"sphere {name}: scan poses / ROI coverage planned", "35 / -" if k == "6d" else "5 / -", "",
                     f"{sp[k]['patches_planned']} / {100 * (sp[k]['roi_coverage'] or 0):.1f} %", ""))
        rows.append((f"sphere {name}: deviation from fitted sphere (mm)", "0.13 +- 0.12" if k == "6d" else "-",
                     "" if nom is None else f"{_mm(nom['deviation_mean_m'])} +- {_mm(nom['deviation_sd_m'])}",
                     f"{_mm(st['deviation_mean_m'])} +- {_mm(st['deviation_sd_m'])}", ""))
        rows.append((f"sphere {name}: radius error (mm)", "0.35" if k == "6d" else "8.26",
                     "" if nom is None else _mm(nom["radius_error_m"]),
                     f"{_mm(st['radius_error_m'])} (paper's plain-max detector: "
                     f"{_mm(sp[k]['plain_max']['radius_error_m'])})", ""))
    for k, name in (("6d", "6D"), ("translation", "3D-transl.")):
        t = ti[k]
        cp, pl = t["completeness"], t["placement"]
        rows.append((f"tissue {name}: scan poses / ROI coverage planned", "65 / -" if k == "6d" else "32 / -", "",
                     f"{t['patches_planned']} / {100 * (t['roi_coverage'] or 0):.1f} %", ""))
        rows.append((f"tissue {name}: surface completeness / shape error (mm)", "qualitative (Fig. 5)", "",
                     f"{100 * cp['completeness']:.1f} % / {_mm(cp['error_mean_m'])}", ""))
        for key, label in (("absolute_m", "absolute placement error, RW"),
                           ("board_frame_m", "placement error relative to the board")):
            rows.append((f"tissue {name}: {label} (mm)", "-", _mm(pl["nominal_arm"][key]),
                         _mm(pl["identified_arm"][key]), ""))
    return rows


def results_table(s: dict) -> list[Row]:
    """(figure, paper, ours on the nominal arm model, ours on the identified arm model, ours on an arm of calibrated
    kinematics) rows; "" where not run."""
    c, sp, ti = s["calibration"], s["sphere"], s["tissue"]
    rows = _calib_rows(c, s["calibration_calibrated_arm"])
    rows += [
        ("error plateau reached at (OCT volumes)", "~25", str(c["plateau_volumes"]), "", ""),
        ("held-out markers, max mean error (mm)", "0.53 +- 0.13",
         f"{_mm(c['held_out']['max_mean_m'])} +- {_mm(c['held_out']['sd_at_max_m'])}", "", ""),
    ]
    rows += _scan_rows(sp, ti)
    rows += _protocol_rows(s["paper_protocol"], ti["paper_counts"])
    rr = s["paper_protocol_realistic"]["sixd"]
    rows.append(("paper protocol, 6D rings, styrofoam relief + spectral-domain OCT: deviation / radius error, "
                 "paper's method (mm)", "0.13 +- 0.12 / 0.35",
                 f"{rr['paper_method']['deviation_mean_mm']:.3f} +- {rr['paper_method']['deviation_sd_mm']:.3f} / "
                 f"{rr['paper_method']['radius_error_mm']:.3f}", "", ""))
    rows.append(("sphere 6D plan: cycle time (s), feasible", "-", "",
                 f"{sp['6d']['cycle_time_s']:.0f}, {'yes' if sp['6d']['feasible'] else 'no'}", ""))
    return rows


def _protocol_rows(pp: dict, counts: dict) -> list[Row]:
    """Rows of the paper's own protocols beside the paper's figures: the paper's method (nominal arm model) and
    oct6d's (identified arm model) in their columns."""
    def one(m, key, sd=None):
        return f"{m[key]:.3f}" if sd is None else f"{m[key]:.3f} +- {m[sd]:.3f}"

    names = {"sixd": ("6D rings", "0.35", "0.13 +- 0.12"), "translation_line": ("3D-transl. line", "8.26", "-"),
             "translation_plus": ("3D-transl. plus", "-", "-")}
    rows: list[Row] = []
    for k, (label, r_paper, dev_paper) in names.items():
        p = pp[k]
        a, b = p["paper_method"], p["oct6d"]
        rows.append((f"paper protocol, {label} ({p['volumes']} vol.): radius error, paper's | oct6d's method (mm)",
                     r_paper, one(a, "radius_error_mm"), one(b, "radius_error_mm"), ""))
        rows.append((f"paper protocol, {label}: deviation, paper's | oct6d's method (mm)", dev_paper,
                     one(a, "deviation_mean_mm", "deviation_sd_mm"), one(b, "deviation_mean_mm", "deviation_sd_mm"), ""))
        d = p["decomposition"]
        rows.append(((f"paper protocol, {label}: paper's method's off-surface A-scans / radius error without them "
                      "(mm); oct6d's radius per mm shift of one volume"), "-",
                     f"{100 * d['off_surface_fraction']:.1f} % / {d['radius_error_without_them_mm']:.3f}",
                     f"{d['radius_per_shift']:.1f}", ""))
    for k, label in (("6d", "6D"), ("translation", "3D-transl.")):
        c = counts[k]
        paper_n = PAPER["tissue_volumes_6d" if k == "6d" else "tissue_volumes_3d"]
        label = f"tissue {label}, paper's count ({c['grid'][0]} x {c['grid'][1]} grid)"
        rows.append((f"{label}: volumes / completeness / shape error (mm)", f"{paper_n} / qualitative", "",
                     f"{c['volumes']} / {100 * c['completeness']:.1f} % / {c['error_mean_mm']:.3f}", ""))
    return rows


HEADER = ("figure", "paper", "ours, nominal arm model", "ours, identified arm model",
          "ours, arm of calibrated kinematics")


def format_table(rows: Sequence[Sequence[object]]) -> str:
    """Plain-text table (also valid Markdown)."""
    w = [max(len(str(r[i])) for r in [HEADER, *rows]) for i in range(len(HEADER))]

    def line(r):
        return "| " + " | ".join(f"{str(x):<{w[i]}}" for i, x in enumerate(r)) + " |"

    return "\n".join([line(HEADER), "|" + "|".join("-" * (x + 2) for x in w) + "|", *map(line, rows)])


def _write_html(path: Path, rows, summary: dict) -> None:
    import base64

    from robots.files import atomic_write_text

    figs = []
    for p in summary["calibration"]["files"].get("figures", []):
        if str(p).endswith(".png") and Path(p).exists():
            figs.append(base64.b64encode(Path(p).read_bytes()).decode())
    for k in ("6d", "translation"):
        p = summary["sphere"][k]["stitch"]["files"].get("profile_png")
        if p and Path(p).exists():
            figs.append(base64.b64encode(Path(p).read_bytes()).decode())
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in r) + "</tr>" for r in rows)
    head = "".join(f"<th>{html.escape(h)}</th>" for h in HEADER)
    imgs = "".join(f'<img src="data:image/png;base64,{b}" style="max-width:48%">' for b in figs)
    text = ("<!doctype html><html><head><meta charset='utf-8'><title>oct6d demo</title>"
            "<style>body{font-family:sans-serif;margin:2em}td,th{padding:4px 10px;border-bottom:1px solid #ddd}"
            "</style></head><body><h1>oct6d demo (" + html.escape(summary["mode"]) + " mode)</h1>"
            f"<table><tr>{head}</tr>{body}</table>"
            f"<p>Total time {summary['times']['total_s']:.0f} s.</p>{imgs}</body></html>")
    atomic_write_text(path, text)
