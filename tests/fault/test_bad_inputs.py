"""Bad inputs end in exit 2 and a message naming the input, never a traceback."""
import json

import numpy as np
import pytest

from .fault_helpers import copy_dataset, run_cli


def _stitch(ds, calib, out, *extra):
    return run_cli("stitch", ds, "--calib", calib, "--out", out, "--no-fuse", *extra)


def _pickle(path):
    np.save(path, np.array([{"voxels": 1}], dtype=object), allow_pickle=True)


@pytest.mark.parametrize("damage", ["empty", "truncated", "garbage", "pickled", "float64"])
def test_broken_volume_file_is_named(tiny, tmp_path, damage):
    ds = copy_dataset(tiny["scan"], tmp_path / "scan")
    vol = ds / "volumes" / "0001.npy"
    good = vol.read_bytes()
    if damage == "empty":
        vol.write_bytes(b"")
    elif damage == "truncated":
        vol.write_bytes(good[: len(good) // 2])
    elif damage == "garbage":
        vol.write_bytes(b"\x00garbage" * 100)
    elif damage == "pickled":
        _pickle(vol)
    else:
        np.save(vol, np.zeros((16, 16, 16)))
    code, out, err = _stitch(ds, tiny["calib"], tmp_path / "out")
    assert code == 2, err
    assert "0001.npy" in err and "Traceback" not in err


def test_string_where_a_number_is_expected_in_dataset_json(tiny, tmp_path):
    ds = copy_dataset(tiny["scan"], tmp_path / "scan")
    meta = json.loads((ds / "dataset.json").read_text())
    meta["oct"]["fov_x"] = "10mm"
    (ds / "dataset.json").write_text(json.dumps(meta))
    code, _, err = _stitch(ds, tiny["calib"], tmp_path / "out")
    assert code == 2 and "oct.fov_x" in err and "'10mm'" in err


@pytest.mark.parametrize("value", ["identity", 0, [], [[1, 0], [0, 1]], {"x": 1}])
def test_calibration_transform_that_is_not_a_matrix(tiny, tmp_path, value):
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"schema": "oct6d.calibration/1", "H_og": value, "H_cg": None}))
    code, _, err = _stitch(tiny["scan"], cal, tmp_path / "out")
    assert code == 2 and "H_og" in err, err


CAP = ["--roi-center", "350mm,0mm,100mm", "--roi-radius", "6mm"]  # a small cap of the sphere: any planning is short


@pytest.mark.parametrize("argv", [
    ["check", "MESH", "--seed", "-1", *CAP],
    ["plan", "MESH", "--out", "OUT", "--seed", "-1", *CAP],
    ["simulate", "scan", "OUT", "--seed", "-1"],
    ["simulate", "phantom", "OUT.ply", "--seed", "99999999999"],
    ["calib", "oct", "DATASET", "--seed", "-1"],
])
def test_negative_seed_is_a_usage_error(tiny, tmp_path, argv):
    argv = [str(tiny["mesh"]) if a == "MESH" else str(tmp_path / a) if a.isupper() else a for a in argv]
    code, _, err = run_cli(*argv)
    assert code == 2 and "--seed" in err and "Traceback" not in err


@pytest.mark.parametrize("limit", ["infGiB", "nanGiB", "-4GiB", "0GiB", "4", "1e400GiB"])
def test_memory_limit_must_be_a_positive_size(tiny, tmp_path, limit):
    code, _, err = run_cli("stitch", tiny["scan"], "--calib", tiny["calib"], "--out", tmp_path / "o",
                           "--memory-limit", limit)
    assert code == 2 and "--memory-limit" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("radius", ["-5mm", "0mm", "infmm"])
def test_sphere_radius_must_be_positive(tiny, tmp_path, radius):
    code, _, err = _stitch(tiny["scan"], tiny["calib"], tmp_path / "o", "--sphere", f"--radius={radius}")
    assert code == 2 and "--radius" in err


def test_survey_distance_must_be_positive(tmp_path):
    code, _, err = run_cli("simulate", "survey", tmp_path / "s", "--distance=-220mm", "--n-views", "1")
    assert code == 2 and "--distance" in err and not (tmp_path / "s").exists()
