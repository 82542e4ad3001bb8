"""Calibration JSON (schema ``oct6d.calibration/1``, docs/architecture.md), written atomically.

``robots.Tool.from_calibration(path)`` reads the same file.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from robots.board import CharucoBoard
from robots.files import atomic_write_json, read_json, to_jsonable
from robots.files import atomic_write_text as _atomic_write_text
from robots.tool import CALIBRATION_SCHEMA, check_tool_offset
from robots.typing import ArrayLike, PathLike

from .errors import CalibInputError, bad_input
from .handeye import HandEyeResult


def atomic_write_text(path: PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same folder, fsync and ``os.replace``."""
    return _atomic_write_text(path, text, fsync=True)


def sigma_dict(cov: ArrayLike, boot: ArrayLike) -> dict:
    """The 1-sigma of one transform: ``translation_m`` (x, y, z, m) and ``rotation_rad`` (about its
    own x, y, z axes, rad) to use, ``use`` and ``why`` (:func:`calib.noise.choose_sigma`), and
    both estimates in the same form: ``covariance`` and ``bootstrap`` (None when none ran)."""
    from .noise import choose_sigma

    cov, boot = np.asarray(cov, float), np.asarray(boot, float)
    use, sigma, why = choose_sigma(cov, boot)

    def split(s: np.ndarray) -> dict:
        return {"translation_m": s[:3], "rotation_rad": s[3:]}

    return {**split(sigma), "use": use, "why": why, "covariance": split(cov),
            "bootstrap": split(boot) if boot.size and np.all(np.isfinite(boot)) else None}


def uncertainty_dict(res: HandEyeResult) -> dict:
    """The ``uncertainty`` entry of one transform: ``sigma`` (:func:`sigma_dict`: the covariance's and
    the bootstrap's 1-sigma about the transform's own axes, which to use and why); ``sigma_xyz_m`` (m)
    and ``sigma_rotation_rad`` (rotation angle, rad) are the ones to use; ``noise_scale``: the factor
    on each given noise sigma estimated from the residuals; ``sigma_rpy_rad`` (roll, pitch, yaw, rad):
    the bootstrap's when it ran, else the covariance's."""
    cov_xyz = np.sqrt(np.clip(np.diag(np.asarray(res.covariance, float))[:3], 0, None))
    sig = sigma_dict(res.sigma_covariance, res.sigma_bootstrap)
    chosen = np.r_[sig["translation_m"], sig["rotation_rad"]]
    return {"sigma_xyz_m": chosen[:3], "sigma_rpy_rad": res.sigma_rpy,
            "sigma_rotation_rad": float(np.sqrt(np.sum(chosen[3:] ** 2))),
            "covariance_6x6": res.covariance, "sigma_xyz_covariance_m": cov_xyz, "sigma": sig,
            "method": "Gauss-Newton covariance" if sig["use"] == "covariance"
            else "larger of covariance and bootstrap",
            "use": sig["use"], "why": sig["why"], "noise_scale": res.noise_scale,
            "n_bootstrap": int(len(res.bootstrap))}


def residual_dict(res: HandEyeResult, per_frame_m: ArrayLike | None = None) -> dict:
    """The ``residuals`` entry of one transform: per-frame RMS in metres (``per_frame``); for
    image residuals also in pixels (``per_frame_px``), metres then come from ``per_frame_m``
    (pixels scaled by depth / focal length)."""
    r = np.asarray(res.residuals, float)
    out: dict[str, object] = {"unit": res.residual_unit, "method_errors": res.method_errors, "best_initial": res.best_initial}
    if res.residual_unit == "px":
        out.update({"mean_px": float(r.mean()), "sd_px": float(r.std()), "per_frame_px": r})
        r = np.asarray(per_frame_m, float) if per_frame_m is not None else np.full(len(r), np.nan)
    out.update({"mean_m": float(np.mean(r)), "sd_m": float(np.std(r)), "per_frame": r})
    return out


def calibration_dict(dataset_id: str, board: CharucoBoard, H_cg: HandEyeResult | None = None,
                     H_og: HandEyeResult | None = None, camera: dict | None = None, extra: dict | None = None,
                     camera_residuals_m: ArrayLike | None = None) -> dict:
    """Assemble the calibration document (JSON-serialisable)."""
    d = {"schema": CALIBRATION_SCHEMA, "dataset_id": str(dataset_id), "board": board.to_dict(),
         "H_cg": None if H_cg is None else H_cg.H, "H_og": None if H_og is None else H_og.H,
         "H_board_rw": {k: (None if r is None else r.H_board_rw) for k, r in (("camera", H_cg), ("oct", H_og))},
         "uncertainty": {k: uncertainty_dict(r) for k, r in (("H_cg", H_cg), ("H_og", H_og)) if r is not None},
         "residuals": {k: residual_dict(r, camera_residuals_m if k == "H_cg" else None)
                       for k, r in (("H_cg", H_cg), ("H_og", H_og)) if r is not None},
         "camera": camera}
    if extra:
        d.update(extra)
    return to_jsonable(d)


def check_same_dataset(path: PathLike, dataset_id: str, allow_other_dataset: bool = False) -> dict | None:
    """The calibration at ``path`` (None if there is none), refused when it comes from another
    dataset than ``dataset_id`` unless ``allow_other_dataset`` (merging then pairs transforms from
    two acquisitions, and the cross-modal error compares them)."""
    path = Path(path)
    if not path.exists():
        return None
    old = read_calibration(path)
    other = old.get("dataset_id")
    if other is not None and str(other) != str(dataset_id) and not allow_other_dataset:
        raise bad_input(CalibInputError, f"{path}: dataset_id", other,
                        f"it calibrates another dataset than this one ({dataset_id}): give another output file, "
                        "or merge on purpose with --merge-other-dataset (allow_other_dataset=True)")
    return old


def write_calibration(path: PathLike, document: dict, merge: bool = True, allow_other_dataset: bool = False) -> Path:
    """Write a calibration document atomically. With ``merge``, transforms absent from
    ``document`` (None) keep the values of an existing file at ``path`` (camera and OCT are
    calibrated by separate commands into one file); a file of another dataset is refused unless
    ``allow_other_dataset`` (see :func:`check_same_dataset`)."""
    path = Path(path)
    doc = dict(document)
    old = check_same_dataset(path, doc.get("dataset_id", ""), allow_other_dataset) if merge else None
    if old is not None:
        for key in ("H_cg", "H_og"):
            if doc.get(key) is None and old.get(key) is not None:
                doc[key] = old[key]
                for sub in ("uncertainty", "residuals"):
                    if key in old.get(sub, {}):
                        doc.setdefault(sub, {})[key] = old[sub][key]
        if doc.get("camera") is None and old.get("camera") is not None:
            doc["camera"] = old["camera"]
        if doc.get("kinematics") is None and old.get("kinematics") is not None:
            doc["kinematics"] = old["kinematics"]
        hb = dict(old.get("H_board_rw") or {})
        hb.update({k: v for k, v in (doc.get("H_board_rw") or {}).items() if v is not None})
        doc["H_board_rw"] = hb
    return atomic_write_json(path, doc, fsync=True)


def read_calibration(path: PathLike) -> dict:
    """Read and validate a calibration JSON; H_cg / H_og come back as 4x4 arrays (or None)."""
    path = Path(path)
    d = read_json(path, "calibration file", CalibInputError)
    if not isinstance(d, dict) or d.get("schema") != CALIBRATION_SCHEMA:
        raise bad_input(CalibInputError, f"{path}: schema", d.get("schema") if isinstance(d, dict) else type(d).__name__,
                        f"expected a calibration file with schema '{CALIBRATION_SCHEMA}'")
    for key in ("H_cg", "H_og"):
        if d.get(key) is not None:
            d[key] = check_tool_offset(d[key], f"{path}: {key}", CalibInputError)
    return d
