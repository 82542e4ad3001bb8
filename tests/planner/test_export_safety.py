"""What reaches a controller: NOT FEASIBLE plans get no RAPID unless asked, one atomic bundle, the verdict in the
program header, the OCT handshake signals from the cell file and the command line, no nominal H_og in place of
a missing calibration."""
import json

import numpy as np
import pytest
import trimesh

from oct6d.cli import main
from planner.errors import PlanInputError
from robots import load_cell
from robots.errors import RobotInputError

from .cell_files import cell_toml


def strip_mesh(path, x0=0.70, x1=0.80):
    """A 6 mm wide flat strip on the table whose far half lies beyond the IRB 120's reach, tilted probe included."""
    xs, ys = np.meshgrid(np.linspace(x0, x1, 81), np.linspace(-0.003, 0.003, 6), indexing="ij")
    v = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 0.03)])
    nx, ny = xs.shape
    f = [[i * ny + j, (i + 1) * ny + j, i * ny + j + 1] for i in range(nx - 1) for j in range(ny - 1)]
    f += [[(i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1] for i in range(nx - 1) for j in range(ny - 1)]
    trimesh.Trimesh(v, f).export(path)
    return path


CONTROLLER = """[controller]
trigger_signal = "doScanStart"
done_signal = "diScanStored"
field_signal = "goScanField"
handshake = "pulse_waitdi"
max_wait_s = 12.5
"""
CELL = cell_toml((1.6, 0.8), (0.4, 0.0), CONTROLLER)


@pytest.fixture(scope="module")
def strip(tmp_path_factory):
    d = tmp_path_factory.mktemp("strip")
    return strip_mesh(d / "strip.stl"), d


def test_a_not_feasible_plan_exits_1_and_gets_no_rapid(strip, capsys):
    mesh, d = strip
    rc = main(["plan", str(mesh), "--out", str(d / "out"), "--json"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 1 and not res["feasible"]
    assert res["feasibility"]["coverage"] < 0.95 and res["feasibility"]["unreachable_by_reason"]["out of reach"] > 0
    names = {p.name for p in (d / "out").iterdir()}
    assert {"plan.json", "report.html", "report.json"} <= names
    assert not [n for n in names if n.endswith((".pgf", ".mod")) or n.startswith("waypoints")], names
    assert res["rapid"] is None and "NOT FEASIBLE" in res["rapid_skipped"]


def test_allow_infeasible_exports_it_with_the_verdict_and_the_cell_signals(strip, capsys):
    mesh, d = strip
    (d / "cell.toml").write_text(CELL)
    out = d / "forced"
    rc = main(["plan", str(mesh), "--out", str(out), "--cell", str(d / "cell.toml"), "--allow-infeasible",
               "--done-signal", "diOverride", "--json"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 1 and res["rapid"] is not None
    main_mod = (out / "Oct6dScan.mod").read_text()
    cov = 100 * res["feasibility"]["coverage"]
    assert "! Plan verdict: NOT FEASIBLE: coverage" in main_mod
    assert f"! Planned coverage of the ROI: {cov:.1f} %" in main_mod
    # the cell file's signals, the command line's override, and the scan field on a group output
    assert "PulseDO \\PLength:=0.1, doScanStart;" in main_mod
    assert "WaitDI diOverride, 1 \\MaxTime:=12.5;" in main_mod
    assert "SetGO goScanField, Round(field * 10);" in main_mod
    assert "doOctTrigger" not in main_mod and "diScanStored" not in main_mod


def test_a_calibration_without_H_og_is_refused_not_replaced_by_the_nominal_one(strip, capsys):
    from robots import H_CG_PAPER
    from sim.datasets import write_phantom_mesh

    _, d = strip
    mesh = write_phantom_mesh(d / "sphere.ply", "sphere")  # a 6 mm cap of it plans: only the calibration can stop it
    cal = d / "cam_only.json"
    cal.write_text(json.dumps({"schema": "oct6d.calibration/1", "H_cg": H_CG_PAPER.tolist(), "H_og": None}))
    rc = main(["plan", str(mesh), "--calib", str(cal), "--out", str(d / "cal_out"), "--roi-center", "350mm,0mm,100mm",
               "--roi-radius", "6mm"])
    err = capsys.readouterr().err
    assert rc == 2 and "H_og" in err
    assert not (d / "cal_out").exists()


def test_export_bundle_states_the_verdict_and_is_all_or_nothing(tmp_path):
    from planner.bundle import export_bundle

    from .rapid_plan_fixtures import make_plan_with_mesh

    plan, mesh = make_plan_with_mesh("sphere", 4, seed=1)
    b = export_bundle(plan, tmp_path / "ok", mesh=mesh, min_coverage=0.0)
    assert b.feasibility.feasible and b.pgf is not None and b.rapid_skipped == ""
    text = b.pgf.with_suffix(".mod").read_text()
    assert "! Plan verdict: FEASIBLE" in text
    assert f"! Planned coverage of the ROI: {100 * b.feasibility.coverage:.1f} % (4 of 4 patches planned)" in text
    assert b.max_joint_error_rad <= 1e-6
    # NOT FEASIBLE (coverage below 100 %): plan.json and report only
    b2 = export_bundle(plan, tmp_path / "short", mesh=mesh, min_coverage=1.0)
    assert not b2.feasibility.feasible and b2.pgf is None and not list((tmp_path / "short").glob("*.mod"))
    assert (tmp_path / "short" / "plan.json").exists() and (tmp_path / "short" / "report.html").exists()
    # an existing result is refused unless replaced; a failing export leaves neither a folder nor a leftover
    with pytest.raises(Exception, match="already holds files"):
        export_bundle(plan, tmp_path / "ok", mesh=mesh, min_coverage=0.0)
    wrong = trimesh.creation.box()  # face ids of the plan do not index this mesh: the report fails late
    with pytest.raises(PlanInputError, match="face ids"):
        export_bundle(plan, tmp_path / "bad", mesh=wrong, min_coverage=0.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok", "short"]


@pytest.mark.parametrize("line, words", [
    ('trigger_signal = "do Oct"', "controller.trigger_signal"),
    ('handshake = "blink"', "controller.handshake"),
    ('home_deg = [0, 0, 0, 0, 200, 0]', "joint limits"),
    ('done_signal = "doOctTrigger"', "own name"),
    ('speed = 3', "unknown field"),
])
def test_bad_controller_sections_are_named(line, words, tmp_path):
    p = tmp_path / "cell.toml"
    p.write_text(cell_toml((1.6, 0.8), (0.4, 0.0), "[controller]\n" + line + "\n"))
    with pytest.raises(RobotInputError, match=words):
        load_cell(p)


def test_the_controller_section_is_read(tmp_path):
    from robots import ControllerIO

    p = tmp_path / "cell.toml"
    p.write_text(CELL + "home_deg = [0, -10, 20, 0, 45, 90]\n")
    io = load_cell(p).controller
    assert io == ControllerIO("doScanStart", "diScanStored", "goScanField", "pulse_waitdi", 12.5,
                              tuple(np.radians([0, -10, 20, 0, 45, 90])))


def test_the_acquisition_hook_gets_each_patch_s_own_scan_field(tmp_path):
    import dataclasses

    from planner.bundle import export_bundle
    from planner.rapid import read_rapid

    from .rapid_plan_fixtures import make_plan

    plan = make_plan("sphere", 3, seed=2)
    small = plan.order[1]
    plan.patches = [dataclasses.replace(p, pose=dataclasses.replace(p.pose, fov=0.007)) if p.id == small else p
                    for p in plan.patches]
    files = export_bundle(plan, tmp_path / "b", min_coverage=0.0)
    prog = read_rapid(files.pgf)
    assert prog.scan_fields == {pid: (0.007 if pid == small else 0.010) for pid in plan.order}
    assert f"OctAcquire {small}, 7;" in files.modules[1].read_text()
