"""RAPID export: round trip (robtargets re-solved with their robconf == planned joints), tooldata == H_og,
speeds never above the plan, syntax check of the generated modules, splitting, hooks, names, atomic writes."""
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.errors import PlanError, PlanInputError
from planner.export import plan_waypoints, read_waypoints, write_waypoints
from planner.rapid import (
    AcquisitionHook,
    RapidOptions,
    check_identifier,
    check_module,
    check_program,
    pose_to_rapid,
    rapid_string,
    read_rapid,
    render_rapid,
    robconf,
    round_trip,
    sanitize_identifier,
    solve_robtarget,
    tcp_in_tool0,
    time_of_passage,
    tool_load,
    write_rapid,
)
from robots import Tool, load_robot
from robots.robot import H_TOOL0_FLANGE

from .rapid_plan_fixtures import make_plan


@pytest.fixture(scope="module")
def robot():
    return load_robot("irb120")


@pytest.fixture(scope="module")
def plans(robot):
    return {"sphere": make_plan("sphere", 5, seed=1, robot=robot),
            "freeform": make_plan("freeform", 5, seed=2, robot=robot)}


def test_identified_arm_exports_compensated_robtargets_that_round_trip(tmp_path):
    from robots import pose_error
    from robots.identified import KinematicCorrection

    rng = np.random.default_rng(3)
    delta = np.c_[rng.normal(0, 1e-4, (6, 3)), rng.normal(0, 2e-4, (6, 3))]
    ident = load_robot("irb120", calibration=KinematicCorrection("irb120", delta, np.full((6, 6), np.nan),
                                                                 np.ones((6, 6), bool)))
    plan = make_plan("sphere", 3, seed=1, robot=ident)
    files = write_rapid(plan, tmp_path, robot=ident)
    prog = read_rapid(files.pgf)
    H_og = np.asarray(plan.tool["H_og"], float)
    W = next(iter(prog.wobjs.values()))
    for pid in plan.order:
        q = plan.patch(pid).pose.joints
        # the pose the controller's nominal model gives the identified joints, not the identified pose
        assert pose_error(W @ prog.robtargets[f"pPatch_{pid}"].H_tcp_wobj, ident.controller.fk(q, "flange") @ H_og)[0] < 1e-6
        assert pose_error(ident.fk(q, "flange") @ H_og, ident.controller.fk(q, "flange") @ H_og)[0] > 1e-5
    rep = round_trip(plan, files.pgf, robot=ident)  # the controller's IK of them returns the planned joints
    assert rep.max_joint_error <= 1e-6, rep.joint_errors
    assert rep.order_ok and rep.speed_violations == []


@pytest.mark.parametrize("kind", ["sphere", "freeform"])
def test_round_trip_resolves_planned_joints(kind, plans, robot, tmp_path):
    plan = plans[kind]
    files = write_rapid(plan, tmp_path, robot=robot)
    assert files.pgf.exists() and all(m.exists() for m in files.modules)
    check_program(files.pgf)  # the generated program passes the grammar-level check
    rep = round_trip(plan, files.pgf, robot=robot)
    assert set(rep.joint_errors) == set(plan.order)
    assert rep.max_joint_error <= 1e-6, rep.joint_errors
    assert rep.tool_error_m <= 1e-6 and rep.tool_error_rad <= 1e-6
    assert rep.order_ok
    assert rep.speed_violations == []
    assert rep.ok()
    # no temporary leftovers
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([files.pgf.name] + [m.name for m in files.modules])


def test_robconf_matches_the_opw_branches(robot, rng):
    """cfx from the geometry (ABB table) equals 4*shoulder + 2*elbow + wrist of robots' IK, for every branch."""
    n_checked = 0
    for _ in range(40):
        q = rng.uniform(robot.q_min, robot.q_max)
        res = robot.ik(robot.fk(q, "tool0"))
        confs = set()
        for qs, (s, e, w) in zip(res.solutions, res.configs):
            c = robconf(robot, qs)
            assert c[3] == 4 * s + 2 * e + w
            assert c[:3] == tuple(math.floor(qs[j] / (math.pi / 2)) for j in (0, 3, 5))
            confs.add(c)
            n_checked += 1
        assert len(confs) == len(res.solutions)  # robconf tells every solution apart
    assert n_checked > 100


def test_robconf_is_honoured_when_resolving(plans, robot):
    plan = plans["sphere"]
    H_og = plan.tool["H_og"]
    for pid in plan.order:
        q = plan.patch(pid).q
        H = robot.fk(q, "flange") @ H_og
        conf = robconf(robot, q)
        assert np.abs(solve_robtarget(robot, H, conf, H_og) - q).max() < 1e-9
        others = [robconf(robot, s) for s in robot.ik(H, tool=H_og).solutions]
        other = next(c for c in others if c != conf)
        q2 = solve_robtarget(robot, H, other, H_og)
        assert np.abs(q2 - q).max() > 0.1  # a different configuration, same TCP pose
        assert np.allclose(robot.fk(q2, "flange") @ H_og, H, atol=1e-9)
    with pytest.raises(PlanError, match="robconf"):
        solve_robtarget(robot, H, (conf[0] + 2, conf[1], conf[2], conf[3]), H_og)


def test_tooldata_and_load(tmp_path, plans, robot):
    tool = Tool(mass=1.25, centre_of_mass=(0.05, 0.01, 0.07))
    plan = plans["freeform"]
    files = write_rapid(plan, tmp_path, robot=robot, tool=tool)
    prog = read_rapid(files.pgf)
    H_tcp_tool0, mass, com = prog.tools["tOct"]
    # tool0 z is the flange x axis (z out of the flange) and the TCP is H_og
    assert np.allclose(H_TOOL0_FLANGE @ H_tcp_tool0, tool.H_og, atol=1e-9)
    assert np.allclose(H_TOOL0_FLANGE[:3, :3] @ [0, 0, 1], [1, 0, 0])
    assert mass == pytest.approx(1.25)
    assert np.allclose(H_TOOL0_FLANGE[:3, :3] @ com, tool.centre_of_mass, atol=1e-9)
    t_mm, quat = pose_to_rapid(tcp_in_tool0(tool.H_og))
    assert np.allclose(t_mm / 1000, H_tcp_tool0[:3, 3], atol=1e-9) and quat[0] >= 0
    with pytest.raises(PlanInputError, match="tool"):
        write_rapid(plan, tmp_path / "x", robot=robot, tool=Tool(H_og=np.eye(4)))
    assert not (tmp_path / "x").exists()


def test_speeds_never_exceed_the_plan_and_tampering_is_caught(tmp_path, plans, robot):
    plan = plans["sphere"]
    files = write_rapid(plan, tmp_path, robot=robot)
    prog = read_rapid(files.pgf)
    segs = {k: v for k, v in prog.speeds.items() if k.startswith(("vSeg_", "vScan_"))}
    assert len(segs) >= len(plan.order) - 1 and all(v[0] > 0 for v in segs.values())
    part = files.modules[1]
    text = part.read_text()
    name = max(segs, key=lambda k: segs[k][0])
    line = next(ln for ln in text.splitlines() if f"speeddata {name} :=" in ln)
    vt = line.split("[")[1].split(",")[0]
    part.write_text(text.replace(line, line.replace(f"[{vt},", f"[{float(vt) * 1.05:.3f},")))
    rep = round_trip(plan, files.pgf, robot=robot)
    assert any(v.startswith(name + ":") for v in rep.speed_violations) and not rep.ok()


def test_via_points_follow_the_validated_trajectory(plans, robot, tmp_path):
    plan = plans["freeform"]
    tol = np.radians(0.5)
    wps = plan_waypoints(plan, robot, tolerance=tol)
    assert [w.patch_id for w in wps if w.kind == "scan"] == plan.order
    for a, b in zip(wps[:-1], wps[1:]):
        ta = a.time + (plan.dwell if a.kind == "scan" else 0.0)
        ts = np.linspace(ta, b.time, 200)
        lin = a.q + ((ts - ta) / (b.time - ta))[:, None] * (b.q - a.q)
        assert np.abs(plan.trajectory(ts) - lin).max() <= tol * 1.02
    for fname in ("w.csv", "w.json"):
        write_waypoints(tmp_path / fname, wps, plan)
        back = read_waypoints(tmp_path / fname)
        assert len(back) == len(wps)
        assert all(np.array_equal(x.q, y.q) and x.time == y.time and x.kind == y.kind for x, y in zip(back, wps))
    d = json.loads((tmp_path / "w.json").read_text())
    assert d["schema"] == "oct6d.joint_waypoints/1" and d["units"]["q"] == "rad"
    with pytest.raises(PlanInputError, match="csv or .json"):
        write_waypoints(tmp_path / "w.txt", wps)


def test_large_plans_are_split_over_modules(tmp_path, plans, robot):
    plan = plans["sphere"]
    files = write_rapid(plan, tmp_path, robot=robot, options=RapidOptions(name="Big", scans_per_module=2))
    assert [m.name for m in files.modules] == ["Big.mod", "Big_P1.mod", "Big_P2.mod", "Big_P3.mod"]
    assert round_trip(plan, files.pgf, robot=robot).ok()


@pytest.mark.parametrize("hook", [AcquisitionHook(mode="pulse_waitdi", done_signal="diDone", max_wait=12),
                                  AcquisitionHook(mode="pulse_wait", wait_time=5.0),
                                  AcquisitionHook(mode="call", proc="MyOct")])
def test_acquisition_hooks(hook, plans, robot, tmp_path):
    plan = plans["freeform"]
    files = write_rapid(plan, tmp_path, robot=robot, options=RapidOptions(hook=hook))
    main, part = (m.read_text() for m in files.modules)
    ext = ("MyOct",) if hook.mode == "call" else ()
    assert len(check_program(files.pgf, external_procs=ext)) == 2
    if hook.mode == "call":
        with pytest.raises(Exception, match="unknown instruction or procedure"):
            check_program(files.pgf)
    hooks = ("MyOct",) if hook.mode == "call" else ("OctAcquire",)
    assert round_trip(plan, files.pgf, robot=robot, hook_procs=hooks, external_procs=ext).ok()
    if hook.mode == "pulse_waitdi":
        assert "WaitDI diDone, 1 \\MaxTime:=12;" in main
    elif hook.mode == "pulse_wait":
        assert "WaitTime 5;" in main and "PulseDO \\PLength:=0.1, doOctTrigger;" in main
    else:
        assert "PROC OctAcquire" not in main and all(f"MyOct {pid}, 10;" in part for pid in plan.order)
    # a comment names the patch before each acquisition
    for pid in plan.order:
        assert f": patch {pid}, surface point" in part


@pytest.mark.parametrize("bad", ["my scan", 'sc"an', "Scän", "1scan", "PROC", "x" * 30, ""])
def test_bad_names_raise_and_write_nothing(bad, plans, robot, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(PlanInputError) as e:
        write_rapid(plans["sphere"], out, robot=robot, options=RapidOptions(name=bad))
    assert "RAPID program name" in str(e.value) and "e.g." in str(e.value)
    assert not out.exists()
    for field in ("tool_name", "wobj_name"):
        with pytest.raises(PlanInputError):
            write_rapid(plans["sphere"], out, robot=robot, options=RapidOptions(**{field: (bad or "a b") if len(bad) < 30 else "x" * 33}))
    assert not out.exists()


def test_names_of_generated_data_are_refused(plans, robot, tmp_path):
    for kw in ({"tool_name": "sTitle"}, {"wobj_name": "jStart"}, {"tool_name": "pPatch_3"}, {"name": "main"},
               {"hook": AcquisitionHook(mode="call", proc="vSeg_1_1")}):
        with pytest.raises(PlanInputError, match="used by the generated program"):
            write_rapid(plans["sphere"], tmp_path / "o", robot=robot, options=RapidOptions(**kw))
    assert not (tmp_path / "o").exists()


def test_unwritable_output_and_overwrite(plans, robot, tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder")
    with pytest.raises(PlanInputError, match="cannot be written|is a file"):
        write_rapid(plans["sphere"], blocker / "out", robot=robot)
    with pytest.raises(PlanInputError, match="is a file"):
        write_rapid(plans["sphere"], blocker, robot=robot)
    assert blocker.read_text() == "not a folder"
    write_rapid(plans["sphere"], tmp_path / "o", robot=robot)
    before = {p.name: p.read_bytes() for p in (tmp_path / "o").iterdir()}
    with pytest.raises(PlanInputError, match="overwrite"):
        write_rapid(plans["freeform"], tmp_path / "o", robot=robot)
    assert {p.name: p.read_bytes() for p in (tmp_path / "o").iterdir()} == before


def test_free_text_is_sanitised(plans, robot):
    title = 'Scan of "Bunny" – naïve\\test ' + "x" * 100
    texts = render_rapid(plans["sphere"], robot, options=RapidOptions(title=title))
    check_module(texts["Oct6dScan.mod"], "m.mod", known_procs={"OCT6DSCAN_R1": 0})
    lit = rapid_string(title)
    assert lit.isascii() and '""Bunny""' in lit and "\\\\" in lit
    assert "sTitle := " + lit in texts["Oct6dScan.mod"]


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=60))
def test_sanitize_identifier_always_gives_a_valid_name(text):
    name = sanitize_identifier(text)
    assert check_identifier(name, "name") == name
    check_module(f"MODULE {name}\nENDMODULE\n")


def test_tool_load_in_tool0():
    mass, com_mm = tool_load(Tool(mass=0.9, centre_of_mass=(0.06, -0.02, 0.06)))
    # flange x (axis 6) is tool0 z; flange z is tool0 -x
    assert mass == 0.9 and np.allclose(com_mm, [-60, -20, 60])


def test_bad_plans_are_refused(plans, robot, tmp_path):
    import dataclasses

    plan = plans["sphere"]
    cases = {
        "no scan pose": dataclasses.replace(plan, order=[], scan_times=np.zeros(0)),
        "scan_times": dataclasses.replace(plan, scan_times=plan.scan_times[:-1]),
        "no trajectory": dataclasses.replace(plan, trajectory=None),
        "trajectory": dataclasses.replace(plan, scan_times=plan.scan_times + 0.7),
        "q": dataclasses.replace(plan, patches=[dataclasses.replace(p, pose=None) for p in plan.patches]),
    }
    for what, bad in cases.items():
        with pytest.raises(PlanInputError) as e:
            write_rapid(bad, tmp_path / "out", robot=robot)
        assert "plan" in str(e.value) or "patch" in str(e.value), what
    with pytest.raises(PlanInputError, match="CoveragePlan"):
        write_rapid({"schema": "oct6d.plan/1"}, tmp_path / "out", robot=robot)
    assert not (tmp_path / "out").exists()


def test_passage_search_over_long_dwells():
    from planner.motion.trajectory import concatenate, dwell, rest_to_rest_spline

    q0, q1 = np.zeros(6), np.full(6, 0.5)
    traj = concatenate([dwell(q0, 50.0), rest_to_rest_spline([0, 2.0], np.array([q0, q1])), dwell(q1, 45.0)])
    assert time_of_passage(traj, q0, 0.0) == 0.0
    assert time_of_passage(traj, q1, 0.0) == pytest.approx(52.0, abs=1e-6)
    assert time_of_passage(traj, traj(51.0), 10.0) == pytest.approx(51.0, abs=1e-7)
    with pytest.raises(PlanError, match="not on the planned trajectory"):
        time_of_passage(traj, np.full(6, 2.0), 0.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
       st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1))
def test_pose_numbers_read_back_to_a_nanometre(x, y, z, qv):
    from scipy.spatial.transform import Rotation

    from planner.rapid import format_module, literal_value, parse_module, pose_from_rapid
    from planner.rapid.nodes import Decl, Module
    from planner.rapid.values import robtarget_node
    from robots import make_pose, pose_error

    H = make_pose(Rotation.from_quat(qv), [x, y, z])
    text = format_module(Module("m", (), (Decl("CONST", "robtarget", "p", robtarget_node(H, (0, 0, 0, 0))),)))
    assert "e" not in text.split(":=")[1].split(";")[0].replace("9E9", "").lower()  # fixed point, no exponents
    v = literal_value(parse_module(text).decls[0].value)
    dt, dr = pose_error(H, pose_from_rapid(v[0], v[1]))
    assert dt < 1e-9 and dr < 1e-9
