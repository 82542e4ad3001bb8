"""Output folders: never the inputs' folder, --force replaces only oct6d's files, no leftovers, locks."""
import errno
import fcntl
import json
import os
import shutil

from .fault_helpers import copy_dataset, run_cli


def _stitch(tiny, out, *extra):
    return run_cli("stitch", tiny["scan"], "--calib", tiny["calib"], "--out", out, "--no-fuse", *extra)


def test_plan_refuses_an_output_folder_holding_the_mesh(tiny, tmp_path):
    d = tmp_path / "work"
    d.mkdir()
    mesh = shutil.copy(tiny["mesh"], d / "surface.ply")
    (d / "notes.txt").write_text("mine")
    code, _, err = run_cli("plan", mesh, "--out", d, "--force")
    assert code == 2 and "holds the input" in err and "surface.ply" in err
    assert sorted(os.listdir(d)) == ["notes.txt", "surface.ply"]


def test_plan_out_dot_with_the_mesh_in_it_is_refused(tiny, tmp_path, monkeypatch):
    shutil.copy(tiny["mesh"], tmp_path / "surface.ply")
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli("plan", "surface.ply", "--out", ".", "--force")
    assert code == 2 and "holds the input" in err
    assert sorted(os.listdir(tmp_path)) == ["surface.ply"]


def test_stitch_refuses_writing_into_the_dataset(tiny, tmp_path):
    ds = copy_dataset(tiny["scan"], tmp_path / "scan")
    before = sorted(os.listdir(ds))
    code, _, err = run_cli("stitch", ds, "--calib", tiny["calib"], "--out", ds, "--no-fuse")
    assert code == 2 and "holds the input" in err
    assert sorted(os.listdir(ds)) == before


def test_force_replaces_only_what_oct6d_wrote(tiny, tmp_path):
    out = tmp_path / "st"
    assert _stitch(tiny, out)[0] == 0
    (out / "notes.txt").write_text("the user's")
    (out / "surface.ply").write_bytes(b"stale")
    code, _, err = _stitch(tiny, out, "--force")
    assert code == 0, err
    assert (out / "notes.txt").read_text() == "the user's"
    assert (out / "surface.ply").read_bytes()[:3] == b"ply"
    manifest = json.loads((out / ".oct6d-manifest.json").read_text())
    assert manifest["state"] == "complete" and "notes.txt" not in manifest["files"]
    assert "surface.ply" in manifest["files"] and "summary.json" in manifest["files"]


def test_simulate_overwrite_keeps_foreign_files_and_leaves_no_stale_volumes(tmp_path):
    out = tmp_path / "cal"
    args = ["simulate", "calibration", out, "--size", "16", "--n-camera", "0", "--quiet"]
    assert run_cli(*args, "--n-oct", "3")[0] == 0
    (out / "notes.txt").write_text("mine")
    code, _, err = run_cli(*args, "--n-oct", "2")
    assert code == 2 and "--overwrite" in err  # a complete dataset is not replaced silently
    assert run_cli(*args, "--n-oct", "2", "--overwrite")[0] == 0
    assert (out / "notes.txt").read_text() == "mine"
    assert sorted(os.listdir(out / "volumes")) == ["0000.npy", "0001.npy"]  # none left from the first run


def test_missing_dataset_creates_no_output_folder(tiny, tmp_path):
    out = tmp_path / "never"
    code, _, err = run_cli("stitch", tmp_path / "no_such_dataset", "--calib", tiny["calib"], "--out", out)
    assert code == 2 and "no_such_dataset" in err
    assert not out.exists()


def test_a_failing_run_removes_the_folder_it_created(tiny, tmp_path):
    out = tmp_path / "st"
    code, _, _ = _stitch(tiny, out, "--bounds", "0mm,0mm,0mm,1mm,1mm,1mm", "--min-ratio", "1e9")
    assert code == 2 and not out.exists()


def test_existing_fused_zarr_that_oct6d_did_not_write_is_kept(tiny, tmp_path):
    out = tmp_path / "st"
    (out / "fused.zarr").mkdir(parents=True)
    (out / "fused.zarr" / "precious.bin").write_bytes(b"x")
    code, _, err = run_cli("stitch", tiny["scan"], "--calib", tiny["calib"], "--out", out, "--chunk", "16",
                           "--voxel", "500um")
    assert code == 2 and "fused.zarr" in err
    assert (out / "fused.zarr" / "precious.bin").read_bytes() == b"x"


def test_stale_temporaries_of_a_killed_fusion_are_removed(tiny, tmp_path):
    out = tmp_path / "st"
    args = ("stitch", tiny["scan"], "--calib", tiny["calib"], "--out", out, "--chunk", "16", "--voxel", "500um")
    assert run_cli(*args)[0] == 0
    stale = [out / "fusion_state" / ".done.0.0.0.k2j3.tmp", out / ".summary.json.abcd.tmp"]
    for s in stale:
        s.write_text("1")
    assert run_cli(*args)[0] == 0
    assert not any(s.exists() for s in stale)


def test_two_runs_into_one_folder_at_once_the_second_is_refused(tiny, tmp_path):
    out = tmp_path / "st"
    out.mkdir()
    fd = os.open(out / ".oct6d.lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a first run holds the folder's lock
        code, _, err = _stitch(tiny, out)
    finally:
        os.close(fd)
    assert code == 2 and "another oct6d run" in err
    assert _stitch(tiny, out)[0] == 0  # free again once the first has finished


def test_dangling_symlink_output_folder(tiny, tmp_path):
    link = tmp_path / "lnk"
    link.symlink_to(tmp_path / "gone" / "away")
    code, _, err = _stitch(tiny, link)
    assert code == 2 and "symbolic link" in err


def test_output_folder_that_cannot_be_created(tiny):
    code, _, err = _stitch(tiny, "/proc/oct6d-fault-test/out")  # /proc refuses new folders, even to root
    assert code == 2 and "/proc" in err


def test_full_disk_is_bad_input_with_the_fix(tiny, tmp_path, monkeypatch):
    import robots.files

    def no_space(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", k.get("dir"))

    monkeypatch.setattr(robots.files.tempfile, "mkstemp", no_space)
    out = tmp_path / "st"
    code, _, err = _stitch(tiny, out)
    assert code == 2 and "free disk space" in err
    assert not out.exists() or not (out / "summary.json").exists()


def test_a_refused_stitch_rerun_leaves_the_first_runs_files_as_they_were(tiny, tmp_path):
    out = tmp_path / "st"
    moved = tmp_path / "moved.json"  # the same tool 1 mm off: another surface, another fusion
    H = tiny["H_og"].copy()
    H[0, 3] += 1e-3
    moved.write_text(json.dumps({"schema": "oct6d.calibration/1", "H_og": H.tolist(), "H_cg": None}))
    base = ("stitch", tiny["scan"], "--out", out, "--chunk", "16", "--voxel", "500um")
    assert run_cli(*base, "--calib", tiny["calib"])[0] == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    code, _, err = run_cli(*base, "--calib", moved)  # other inputs: refused
    assert code == 2 and "different inputs" in err
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before  # surface.ply, summary.json and fused.zarr all still the first run's



def test_what_a_killed_plan_left_in_its_folder_is_removed_by_the_next_run(tmp_path):
    """plan/check write into a staging folder inside the output folder: the next run removes a killed one's."""
    from oct6d.outputs import OutputFolder

    out = tmp_path / "plan"
    with OutputFolder(out, "--out") as folder:
        (folder.staging / "plan.json").write_text("{}")
        folder.commit()
    dead = 2 ** 22 + 12345  # above the kernel's largest pid: no such process
    stale = [out / f".oct6d-staging-{dead}", out / f".plan.json.pid{dead}.x1y2.tmp"]
    stale[0].mkdir()
    (stale[0] / "report.json").write_text("{")
    stale[1].write_text("{")
    with OutputFolder(out, "--out", force=True) as folder:
        assert not any(s.exists() for s in stale)
        (folder.staging / "plan.json").write_text("{}")
        folder.commit()
    assert sorted(os.listdir(out)) == [".oct6d-manifest.json", ".oct6d.lock", "plan.json"]
