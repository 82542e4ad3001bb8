"""Every reason a plan is NOT FEASIBLE or is not exported has its kind (planner.Infeasibility), carried beside the
words users read: in the report, report.json, ``oct6d check --json`` and the re-validation before export."""
import dataclasses
import json
import math
import re

import numpy as np
import pytest

from oct6d.cli import main
from planner import (
    Infeasibility,
    JointTrajectory,
    Loss,
    LossReason,
    PlannedPatch,
    Reason,
    feasibility_report,
    save_plan,
    write_report,
)
from planner.coverage import Patch
from planner.plan_checks import plan_problems, plan_reasons
from robots import load_robot

from .rapid_plan_fixtures import make_plan_with_mesh

K = Infeasibility


@pytest.fixture(scope="module")
def robot():
    return load_robot("irb120")


@pytest.fixture(scope="module")
def case(robot):
    return make_plan_with_mesh("sphere", 3, seed=3, robot=robot)


def _joint_shifted(plan, j, to_deg):
    """Turn joint ``j`` (0-based) by a constant along the whole motion so that one scan pose has it at ``to_deg``."""
    e = np.eye(6)[j] * (math.radians(to_deg) - max(p.pose.joints[j] for p in plan.patches if p.pose is not None))
    patches = [dataclasses.replace(p, pose=dataclasses.replace(p.pose, joints=p.pose.joints + e)) for p in plan.patches]
    c = plan.trajectory.coefficients.copy()
    c[3] += e
    ap = plan.approach
    return dataclasses.replace(plan, patches=patches, trajectory=JointTrajectory(plan.trajectory.breakpoints, c),
                               approach=dataclasses.replace(ap, home=ap.home + e, q=ap.q + e))


def _faster(plan, k):
    """The same motion ``k`` times faster (velocities x k, accelerations x k^2)."""
    tr, ap = plan.trajectory, plan.approach
    c = tr.coefficients * np.array([k ** 3, k ** 2, k, 1.0])[:, None, None]
    return dataclasses.replace(plan, trajectory=JointTrajectory(tr.breakpoints / k, c), scan_times=plan.scan_times / k,
                               dwell=plan.dwell / k, approach=dataclasses.replace(ap, arrive=ap.arrive / k,
                                                                                 leave=ap.leave / k))


def _approach(plan, **change):
    return dataclasses.replace(plan, approach=dataclasses.replace(plan.approach, **change))


def _nothing_reachable(plan):
    lost = [dataclasses.replace(p, pose=None, loss=Loss(LossReason.OUT_OF_REACH)) for p in plan.patches]
    return dataclasses.replace(plan, patches=lost, order=[], trajectory=None, scan_times=np.zeros(0), approach=None)


def _one_lost(plan):
    lost = PlannedPatch(Patch(id=99, center=np.zeros(3), normal=np.r_[0, 0, 1.0], H_o_rw=np.eye(4), rot_tolerance=0.0,
                              coverage=0.0), loss=Loss(LossReason.COLLISION))
    return dataclasses.replace(plan, patches=[*plan.patches, lost])


def _no_joints(plan):
    first = plan.patches[0]
    return dataclasses.replace(plan, patches=[dataclasses.replace(first, pose=dataclasses.replace(
        first.pose, joints=np.full(6, np.nan))), *plan.patches[1:]])


def _second_approach_off(plan):
    q = plan.approach.q.copy()
    q[1, 0] += 0.01
    return _approach(plan, q=q)


#: kind -> (the plan edited, report arguments (mesh: the plan's mesh), words of that kind's message)
CASES = {
    K.NO_REACHABLE_PATCH: (_nothing_reachable, {}, "no patch is reachable"),
    K.VALIDATION_FAILED: (lambda p: dataclasses.replace(p, validation={"valid": False, "failures": ["collision at t=1 s"]}),
                          {}, "the plan failed its validation: collision at t=1 s"),
    K.COVERAGE_BELOW_REQUIRED: (lambda p: p, {"mesh": True, "min_coverage": 0.95}, "below the required 95 %"),
    K.UNREACHABLE_PATCHES: (_one_lost, {"min_coverage": 1.0}, "1 patches are unreachable"),
    K.JOINT_LIMITS: (lambda p: _joint_shifted(p, 5, 432.0), {}, "the trajectory leaves the joint limits"),
    K.APPROACH_RETRACT: (_second_approach_off, {}, "1 of 3 approach / retract segments fail their check (patch"),
    K.DWELL: (lambda p: dataclasses.replace(p, dwell=-5.0), {}, "dwell is -5.0 s"),
    K.SCAN_TIMES: (lambda p: dataclasses.replace(p, scan_times=p.scan_times[:-1]), {}, "2 scan times for 3 scan poses"),
    K.NO_JOINT_SOLUTION: (_no_joints, {}, "no finite joint solution"),
    K.PATCH_JOINT_LIMITS: (lambda p: _joint_shifted(p, 5, 432.0), {}, "joint 6 at 432.0 deg is outside its limits"),
    K.NO_TRAJECTORY: (lambda p: dataclasses.replace(p, trajectory=None), {}, "several scan poses but no trajectory"),
    K.TRAJECTORY_JOINT_LIMITS: (lambda p: _joint_shifted(p, 5, 432.0), {}, "the trajectory moves joint 6 to"),
    K.VELOCITY_LIMIT: (lambda p: _faster(p, 10.0), {}, "joint velocity reaches 2.500 x the robot's limit"),
    K.ACCELERATION_LIMIT: (lambda p: _faster(p, 4.0), {}, "joint acceleration reaches"),
    K.NO_APPROACH_RECORD: (lambda p: dataclasses.replace(p, approach=None), {}, "no home / approach record"),
    K.APPROACH_RECORD_SHAPE: (lambda p: _approach(p, q=p.approach.q[:-1]), {}, "not have one row per scan pose (3)"),
    K.APPROACH_JOINT_LIMITS: (lambda p: _approach(p, home=p.approach.home + [4.0, 0, 0, 0, 0, 0]), {},
                              "the home or an approach point is outside the joint limits (row 0)"),
    K.OFF_HOME_OR_APPROACH: (lambda p: _approach(p, home=p.approach.home + [0.3, 0, 0, 0, 0, 0]), {},
                             "does not start and end at rest at home"),
}
#: the kinds the report finds itself; the others come from the re-validation before export
REPORT_ONLY = {K.NO_REACHABLE_PATCH, K.COVERAGE_BELOW_REQUIRED, K.UNREACHABLE_PATCHES, K.JOINT_LIMITS,
               K.APPROACH_RETRACT}


def _report(case, robot, kind):
    plan, mesh = case
    edit, kwargs, _ = CASES[kind]
    kwargs = {**kwargs, "mesh": mesh if kwargs.get("mesh") else None}
    edited = edit(plan)
    return edited, feasibility_report(edited, robot, **{"min_coverage": 0.0, **kwargs})


def test_every_kind_has_a_case():
    assert set(CASES) == set(Infeasibility)
    assert all(str(k) == k.value and Infeasibility(k.value) is k for k in Infeasibility)


@pytest.mark.parametrize("kind", list(Infeasibility), ids=lambda k: k.value)
def test_each_reason_carries_its_kind(kind, case, robot):
    plan, rep = _report(case, robot, kind)
    words = CASES[kind][2]
    assert not rep.feasible and len(rep.reason_codes) == len(rep.reasons)
    assert kind in rep.reason_codes, (rep.reason_codes, rep.reasons)
    assert any(r.kind is kind and words in r.message for r in rep.typed_reasons), rep.reasons
    assert [str(r) for r in rep.typed_reasons] == rep.reasons
    checks = plan_reasons(plan, robot)
    assert [r.message for r in checks] == plan_problems(plan, robot)
    if kind in REPORT_ONLY:
        assert kind not in {r.kind for r in checks}
    else:
        assert any(r.kind is kind and words in r.message for r in checks), checks
        # the report repeats the re-validation's reasons, kinds and words alike
        assert {r for r in checks if r.kind is not K.VALIDATION_FAILED} <= set(rep.typed_reasons)


def test_a_feasible_report_has_no_reason_and_codes_must_match_reasons(case, robot):
    plan, mesh = case
    rep = feasibility_report(plan, robot, mesh, min_coverage=0.0)
    assert rep.feasible and rep.reasons == [] and rep.reason_codes == [] and rep.to_dict()["reason_codes"] == []
    bad = feasibility_report(dataclasses.replace(plan, dwell=-5.0), robot, mesh, min_coverage=0.0)
    with pytest.raises(ValueError, match="reason codes for"):
        dataclasses.replace(bad, reason_codes=[])
    assert dataclasses.replace(bad, reason_codes=[k.value for k in bad.reason_codes]).reason_codes == bad.reason_codes
    assert str(Reason(K.DWELL, "the words")) == "the words"


def test_report_json_and_html_carry_the_codes(case, robot, tmp_path):
    plan, mesh = case
    bad = _joint_shifted(plan, 5, 432.0)
    rep = feasibility_report(bad, robot, mesh, min_coverage=0.95)
    assert len(rep.reasons) >= 4
    paths = write_report(bad, tmp_path, robot=robot, mesh=mesh, report=rep)
    d = json.loads(paths["report.json"].read_text())
    assert d["schema"] == "oct6d.feasibility/1"
    assert d["reasons"] == rep.reasons and d["reason_codes"] == [k.value for k in rep.reason_codes]
    assert [Infeasibility(c) for c in d["reason_codes"]] == rep.reason_codes
    assert d["reason_codes"][:2] == ["coverage_below_required", "joint_limits"]
    html = paths["report.html"].read_text()
    assert re.findall(r"<li data-code='([a-z_]+)'>", html) == d["reason_codes"]


def test_check_json_prints_the_codes(case, tmp_path, capsys):
    plan, mesh = case
    mesh.export(tmp_path / "sphere.stl")
    save_plan(dataclasses.replace(plan, dwell=-5.0), tmp_path / "bad.json")
    rc = main(["check", str(tmp_path / "sphere.stl"), "--plan", str(tmp_path / "bad.json"), "--min-coverage", "0%",
               "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and not out["feasible"] and len(out["reason_codes"]) == len(out["reasons"])
    assert out["reason_codes"][0] == "dwell" and "dwell is -5.0 s" in out["reasons"][0]
