"""Feasibility report figures against independent computations; self-contained HTML; PNG figures."""
import base64
import dataclasses
import io
import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest

import robots
from planner.coverage import Patch
from planner.errors import PlanInputError
from planner.losses import Loss, LossReason
from planner.plan import PlannedPatch
from planner.report import face_counts, feasibility_report, write_report
from robots import Tool, load_robot

from .rapid_plan_fixtures import make_plan_with_mesh


@pytest.fixture(scope="module")
def robot():
    return load_robot("irb120")


@pytest.fixture(scope="module")
def case(robot):
    return make_plan_with_mesh("freeform", 5, seed=2, robot=robot)


def test_figures_match_independent_computation(case, robot):
    plan, mesh = case
    rep = feasibility_report(plan, robot, mesh, min_coverage=0.0)
    n = len(plan.order)
    # data: one 512^3 uint8 volume per planned patch = 128 MiB each
    assert rep.data_bytes == n * 128 * 2 ** 20
    assert rep.acquisition_time_s == pytest.approx(n * plan.dwell)
    assert rep.motion_time_s + rep.acquisition_time_s == pytest.approx(plan.trajectory.duration)
    # coverage = area of the union of the faces the planned patches see / ROI area
    seen = set()
    for pid in plan.order:
        seen.update(int(f) for f in plan.patch(pid).face_ids)
    expect = mesh.area_faces[sorted(seen)].sum() / plan.coverage["roi_area_m2"]
    assert rep.coverage == pytest.approx(expect, rel=1e-12) and 0 < rep.coverage < 1
    # joint margins: no larger than at any scan pose, and what dense sampling finds
    Q = plan.scan_joints()
    at_scans = np.minimum(Q - robot.q_min, robot.q_max - Q).min(axis=0)
    assert np.all(np.array(rep.joint_margin_rad) <= at_scans + 1e-12)
    ts = np.linspace(0, plan.trajectory.duration, 20001)
    Qd = plan.trajectory(ts)
    dense = np.minimum(Qd - robot.q_min, robot.q_max - Qd).min(axis=0)
    assert np.allclose(rep.joint_margin_rad, dense, atol=1e-3)
    assert rep.feasible and rep.reasons == []
    assert rep.to_dict()["schema"] == "oct6d.feasibility/1"


def test_verdicts(case, robot):
    plan, mesh = case
    rep = feasibility_report(plan, robot, mesh, min_coverage=0.95)
    assert not rep.feasible and "below the required 95 %" in rep.reasons[0]
    bad = type(plan)(**{**plan.__dict__, "validation": {"valid": False, "failures": ["collision at t=1.2 s"]}})
    rep = feasibility_report(bad, robot, mesh, min_coverage=0.0)
    assert not rep.feasible and "collision at t=1.2 s" in rep.reasons[0]
    with pytest.raises(PlanInputError, match="min_coverage"):
        feasibility_report(plan, robot, mesh, min_coverage=95)
    with pytest.raises(PlanInputError, match="face ids"):
        face_counts(plan, 10)
    with pytest.raises(PlanInputError, match="CoveragePlan"):
        feasibility_report({"schema": "oct6d.plan/1"})


def test_face_counts_count_overlaps(case):
    plan, mesh = case
    counts = face_counts(plan, len(mesh.faces))
    expect = np.zeros(len(mesh.faces), int)
    for pid in plan.order:
        expect[np.unique(plan.patch(pid).face_ids)] += 1
    assert np.array_equal(counts, expect) and counts.max() >= 1


@pytest.fixture(scope="module")
def written(case, robot, tmp_path_factory):
    """{name: path} of the report of ``case`` written into a fresh folder."""
    plan, mesh = case
    out = tmp_path_factory.mktemp("report")
    return write_report(plan, out, robot=robot, mesh=mesh, cell=robots.default_cell(), tool=Tool(), min_coverage=0.0)


def test_written_report_is_self_contained(case, written):
    import matplotlib.image as mpimg

    plan, mesh = case
    paths = written
    tmp_path = paths["report.html"].parent
    assert sorted(paths) == ["coverage.png", "joints.png", "report.html", "report.json"]
    text = paths["report.html"].read_text()
    # nothing fetched from elsewhere: every src/href is inline data
    refs = re.findall(r"""(?:src|href)\s*=\s*['"]([^'"]*)['"]""", text)
    assert refs and all(r.startswith("data:") for r in refs), refs
    assert "http://" not in text and "https://" not in text and "<link" not in text
    imgs = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", text)
    assert len(imgs) == 2
    for b64, name in zip(imgs, ("coverage.png", "joints.png")):
        png = base64.b64decode(b64)
        assert png == paths[name].read_bytes() and png[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(io.BytesIO(png))
        assert img.shape[0] > 300 and img[..., :3].std() > 0.05  # not blank
    assert "FEASIBLE" in text and f"{len(plan.order)} / " in text
    assert not list(tmp_path.glob(".*"))  # no temporary leftovers


def test_unwritable_report_folder(case, robot, tmp_path):
    plan, mesh = case
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(PlanInputError, match="cannot be written"):
        write_report(plan, f / "out", robot=robot, mesh=mesh)


class _Table(HTMLParser):
    """The cell texts of the report's rows tagged ``data-key`` (summary) and ``data-patch`` (patch table)."""

    def __init__(self):
        super().__init__()
        self.rows, self._row, self._cell = {}, None, None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "tr" and ("data-key" in a or "data-patch" in a):
            self._row = a.get("data-key") or int(a["data-patch"])
            self.rows[self._row] = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._row is not None and self._cell is not None:
            self.rows[self._row].append("".join(self._cell))
            self._cell = None
        elif tag == "tr":
            self._row = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _parsed(path):
    t = _Table()
    t.feed(path.read_text())
    return t.rows


def test_report_shows_home_and_the_approach_along_the_beam(case, robot, written):
    """report.json and report.html carry the plan's home, approach distance and each scan's approach / retract
    (times from the plan's own record, re-checked on the trajectory), and they add up to the cycle time."""
    plan, mesh = case
    ap, n = plan.approach, len(plan.order)
    paths = written
    d = json.loads(paths["report.json"].read_text())
    assert d["home_rad"] == pytest.approx(list(ap.home), abs=0) and d["approach_distance_m"] == ap.distance
    assert [s["id"] for s in d["beam_segments"]] == plan.order and d["beam_segments_valid"] == d["beam_segments_total"] == n
    down, up = plan.scan_times - ap.arrive, ap.leave - plan.scan_times - plan.dwell
    assert [s["approach_s"] for s in d["beam_segments"]] == pytest.approx(down, rel=1e-12)
    assert [s["retract_s"] for s in d["beam_segments"]] == pytest.approx(up, rel=1e-12)
    assert min(down.min(), up.min()) > 0
    between = ap.arrive[0] + np.sum(ap.arrive[1:] - ap.leave[:-1]) + plan.trajectory.duration - ap.leave[-1]
    assert d["transition_time_s"] == pytest.approx(between, rel=1e-9)
    assert d["approach_time_s"] + d["retract_time_s"] + d["transition_time_s"] == pytest.approx(d["motion_time_s"])
    # independently: at each approach time the OCT origin is ``distance`` back along the scan pose's beam
    H_og = np.asarray(plan.tool["H_og"])
    for k, H in enumerate(plan.scan_poses()):
        local = np.linalg.inv(H) @ robot.fk(plan.trajectory(ap.arrive[k]), robot.flange_frame) @ H_og
        np.testing.assert_allclose(local[:3, 3], [0, 0, -ap.distance], atol=1e-6)
    rows = _parsed(paths["report.html"])
    assert rows["home"][1] == "[" + ", ".join(f"{np.degrees(x):.1f}" for x in ap.home) + "] deg"
    assert rows["approach"][1] == f"{1000 * ap.distance:.1f} mm back along the beam; {n} of {n} segments on the beam line"
    assert f"approach {down.sum():.1f} s + retract {up.sum():.1f} s" in rows["cycle-time"][1]
    for k, pid in enumerate(plan.order):
        assert rows[pid][-3:] == [f"{down[k]:.3f}", f"{up[k]:.3f}", "on the beam line"]
    summary = feasibility_report(plan, robot, mesh, min_coverage=0.0).summary()
    assert f"{n} of {n} segments on the beam line" in summary and f"{1000 * ap.distance:.1f} mm" in summary


def test_report_flags_a_segment_off_the_beam_and_escapes_text(case, robot, tmp_path):
    """An approach record the trajectory does not follow (a plan file edited by hand) marks that patch's segment
    invalid and the plan not feasible; text from the plan file (a loss detail, the title) is escaped."""
    plan, mesh = case
    ap = plan.approach
    q = ap.q.copy()
    q[1, 0] += 0.01  # the second approach point 10 mrad off the trajectory
    lost = PlannedPatch(Patch(id=99, center=np.zeros(3), normal=np.r_[0, 0, 1.0], H_o_rw=np.eye(4), rot_tolerance=0.0,
                              coverage=0.0), loss=Loss(LossReason.COLLISION, "<script>alert(1)</script> & co"))
    bad = dataclasses.replace(plan, approach=dataclasses.replace(ap, q=q), patches=[*plan.patches, lost])
    rep = feasibility_report(bad, robot, mesh, min_coverage=0.0)
    assert not rep.feasible and rep.beam_segments_valid == len(plan.order) - 1
    assert [s["valid"] for s in rep.beam_segments] == [k != 1 for k in range(len(plan.order))]
    assert any(f"approach / retract segments fail their check (patch {plan.order[1]})" in r for r in rep.reasons)
    paths = write_report(bad, tmp_path, robot=robot, mesh=mesh, min_coverage=0.0, title="a <b> & 'c'")
    text = paths["report.html"].read_text()
    assert "<script>alert" not in text and "&lt;script&gt;alert(1)&lt;/script&gt; &amp; co" in text
    assert "<title>a &lt;b&gt; &amp; &#x27;c&#x27;</title>" in text
    rows = _parsed(paths["report.html"])
    assert rows[plan.order[1]][-1].startswith("the trajectory misses its approach configuration")
    assert rows[99][3] == str(lost.loss) and "<script>alert(1)</script> & co" in rows[99][3]  # parses back
    assert rows["approach"][1].endswith(f"{len(plan.order) - 1} of {len(plan.order)} segments on the beam line")


def test_report_of_a_plan_without_approach_record(case, robot):
    plan, mesh = case
    rep = feasibility_report(dataclasses.replace(plan, approach=None), robot, mesh, min_coverage=0.0)
    assert rep.home_rad is None and rep.beam_segments == [] and not rep.feasible
    assert rep.transition_time_s == pytest.approx(rep.motion_time_s)
    assert "none recorded" in rep.summary()
