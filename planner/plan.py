"""CoveragePlan: the result of :func:`planner.plan_coverage`, and its JSON file (schema ``oct6d.plan/1``).

JSON layout (metres, radians, seconds)::

    {"schema": "oct6d.plan/1",
     "robot": "irb120", "strategy": "6d" | "translation", "fov": 0.010, "overlap": 0.2,
     "tool": {"H_og": 4x4, "H_cg": 4x4},
     "patches": [{Patch.to_dict() fields: "id", "center", "normal", "rot_tolerance", "coverage", "face_ids",
                  "depth_offset", "parent", "fov"; "patch_H_o_rw": the patch's nominal pose;
                  "H_o_rw": the scan pose (the chosen pose when planned, else the nominal one),
                  "q": [6] | null, "reason": "" | text, "pose": {"branch", "turn", "fov",
                  "inverse_condition"} (the rest of PlannedPose: joints are "q", its pose "H_o_rw") | null,
                  "loss": Loss.to_dict() | null}, ...],
     "order": [patch ids in visiting order],
     "trajectory": {"kind": "ppoly", "breakpoints": [...], "coefficients": [[[...]]]} | null,
     "scan_times": [s, one per entry of order: time the scan pose is reached],
     "dwell": s, "cycle_time": s,
     "unreachable": [[patch id, reason text], ...],
     "coverage": {...}, "ordering": {...}, "transitions": [TransitionRecord.to_dict()],
     "validation": ValidationReport.to_dict(), "settings": {...}, "stage_times": {...},
     "approach": {"home": [6], "distance": m, "q": [[6], one per entry of order], "arrive": [s, ...],
                  "leave": [s, ...]} | null}

``scan_times[k]`` is when the robot arrives at the k-th scan pose of ``order``; it
then dwells ``dwell`` seconds for the acquisition (the trajectory holds still). "approach" is the
motion around the scan poses (:class:`planner.motion.approach.Approach`): the trajectory starts and
ends at rest at "home"; the robot reaches the k-th approach point ("q", "distance" back along the
beam) at ``arrive[k]``, descends along the beam to the scan pose, dwells, and is back at the
approach point at ``leave[k]``. Plans written before it existed read with ``approach`` None. Files written
before "pose" and "loss" existed (q, "config": {"branch", "axis_angle", "inverse_condition"} and a
reason text per patch) are read into the same types.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from robots.fields import integer, number, number_array, string
from robots.files import atomic_write_text, read_json, to_jsonable

from .coverage.patch import Patch
from .errors import PlanInputError, bad_input
from .losses import Loss, LossReason
from .motion.approach import Approach
from .motion.reach import PlannedPose
from .motion.trajectory import JointTrajectory
from .motion.transitions import TransitionRecord
from .motion.validate import ValidationReport

if TYPE_CHECKING:
    from robots.typing import PathLike

PLAN_SCHEMA = "oct6d.plan/1"

#: the texts of the patch-level loss reasons (planner.losses.LossReason)
REASONS = tuple(r.value for r in LossReason)


@dataclass
class PlannedPatch:
    """One patch of a plan: its geometry, and either the pose chosen for it or why it is lost.

    patch : the geometric :class:`planner.coverage.Patch` (footprint, nominal pose).
    pose : the :class:`planner.motion.PlannedPose` the robot scans it from, None when lost.
    loss : the :class:`planner.losses.Loss` when the patch is not planned, else None.
    """

    patch: Patch
    pose: PlannedPose | None = None
    loss: Loss | None = None

    @property
    def id(self) -> int:
        return self.patch.id

    @property
    def center(self) -> np.ndarray:
        return self.patch.center

    @property
    def normal(self) -> np.ndarray:
        return self.patch.normal

    @property
    def depth_offset(self) -> float:
        return self.patch.depth_offset

    @property
    def rot_tolerance(self) -> float:
        return self.patch.rot_tolerance

    @property
    def parent(self) -> int | None:
        return self.patch.parent

    @property
    def face_ids(self) -> np.ndarray:
        return self.patch.face_ids

    @property
    def coverage(self) -> float:
        return self.patch.coverage

    @property
    def q(self) -> np.ndarray | None:
        """(6,) joints of the chosen pose (rad), None when the patch is lost."""
        return None if self.pose is None else self.pose.joints

    @property
    def H_o_rw(self) -> np.ndarray:
        """The scan pose: the chosen one when planned, else the patch's nominal pose."""
        return self.patch.H_o_rw if self.pose is None else self.pose.H_o_rw

    @property
    def fov(self) -> float:
        """Scan field side (m) of the chosen pose, else of the footprint."""
        return self.patch.fov if self.pose is None else self.pose.fov

    @property
    def reason(self) -> str:
        """"" when planned, else the loss in words."""
        return "" if self.loss is None else str(self.loss)

    def to_dict(self) -> dict:
        d = self.patch.to_dict()
        d["patch_H_o_rw"] = d["H_o_rw"]
        d.update({"H_o_rw": np.asarray(self.H_o_rw, float).tolist(), "q": None if self.q is None else
                  np.asarray(self.q, float).tolist(), "reason": self.reason,
                  "pose": None if self.pose is None else {k: v for k, v in self.pose.to_dict().items()
                                                          if k not in ("joints", "H_o_rw")},
                  "loss": None if self.loss is None else self.loss.to_dict()})
        return d

    @classmethod
    def from_dict(cls, d: dict, fov: float) -> PlannedPatch:
        patch = Patch.from_dict({**d, "H_o_rw": d.get("patch_H_o_rw", d["H_o_rw"]), "fov": d.get("fov", fov)})
        pose = None
        if d.get("q") is not None:  # the joints and the scan pose are stored once, as "q" and "H_o_rw"
            extra = d.get("pose") or {}
            cfg = d.get("config") or {}  # written before PlannedPose existed
            branch = extra.get("branch", cfg.get("branch", [0, 0, 0]))
            pose = PlannedPose.from_dict({"joints": d["q"], "H_o_rw": d["H_o_rw"],
                                          "branch": list(np.ravel(branch))[:3],
                                          "turn": extra.get("turn", cfg.get("axis_angle", 0.0)),
                                          "fov": extra.get("fov", patch.fov),
                                          "inverse_condition": extra.get("inverse_condition",
                                                                         cfg.get("inverse_condition", np.nan)),
                                          **{k: extra[k] for k in ("tilt", "shift", "score") if k in extra}})
        loss = None
        if d.get("loss") is not None:
            loss = Loss.from_dict(d["loss"])
        elif d.get("reason"):
            loss = Loss.from_dict(str(d["reason"]))
        return cls(patch, pose, loss)


# field -> kind: "str", "num" (finite), "num?" (NaN/inf kept), "int", "arr" (finite numbers), "arr?", "ints";
# a trailing "|null" allows null. Fields not listed are kept as they are (free-form sections).
_PLAN_FIELDS = {"robot": "str", "strategy": "str", "fov": "num", "overlap": "num", "dwell": "num",
                "cycle_time": "num?", "order": "ints", "scan_times": "arr?"}
_PATCH_FIELDS = {"id": "int", "center": "arr", "normal": "arr", "H_o_rw": "arr", "rot_tolerance": "num?",
                 "coverage": "num?", "face_ids": "ints", "depth_offset": "num", "q": "arr|null", "reason": "str|null",
                 "parent": "int|null", "fov": "num", "patch_H_o_rw": "arr"}
_POSE_FIELDS = {"branch": "ints", "turn": "num", "fov": "num", "inverse_condition": "num?", "tilt": "num",
                "shift": "num", "score": "num?"}
_LOSS_FIELDS = {"reason": "str", "detail": "str", "joint": "int|null", "distance_m": "num?|null"}
_TRAJECTORY_FIELDS = {"kind": "str", "breakpoints": "arr", "coefficients": "arr"}
_APPROACH_FIELDS = {"home": "arr", "distance": "num", "q": "arr", "arrive": "arr", "leave": "arr"}


def _check_field(value, kind: str, where: str) -> None:
    if kind.endswith("|null"):
        if value is None:
            return
        kind = kind[:-5]
    check = {"str": lambda: string(value, where, PlanInputError),
             "num": lambda: number(value, where, PlanInputError),
             "num?": lambda: number(value, where, PlanInputError, finite=False),
             "int": lambda: integer(value, where, PlanInputError),
             "arr": lambda: number_array(value, where, PlanInputError),
             "arr?": lambda: number_array(value, where, PlanInputError, finite=False),
             "ints": lambda: [integer(v, f"{where}[{i}]", PlanInputError)
                              for i, v in enumerate(number_array(value, where, PlanInputError).ravel().tolist())]}
    check[kind]()


def _check_fields(d, fields: dict, where: str) -> None:
    """The JSON types of a plan document's fields, before any conversion (no silent coercion)."""
    if not isinstance(d, dict):
        raise bad_input(PlanInputError, where, type(d).__name__, "expected a JSON object")
    for key, kind in fields.items():
        if key in d:
            _check_field(d[key], kind, f"{where}.{key}")


def check_plan_document(d: dict, source: str) -> None:
    """Refuse a plan document whose fields have the wrong JSON types, naming the field."""
    _check_fields(d, _PLAN_FIELDS, source)
    if not isinstance(d.get("patches"), list):
        raise bad_input(PlanInputError, f"{source}.patches", type(d.get("patches")).__name__,
                        "the plan file is incomplete or malformed: expected a list of patches")
    for i, p in enumerate(d["patches"]):
        _check_fields(p, _PATCH_FIELDS, f"{source}.patches[{i}]")
        for key, fields, other in (("pose", _POSE_FIELDS, ()), ("loss", _LOSS_FIELDS, (str,))):
            v = p.get(key)
            if isinstance(v, dict):
                _check_fields(v, fields, f"{source}.patches[{i}].{key}")
            elif v is not None and not isinstance(v, other):
                raise bad_input(PlanInputError, f"{source}.patches[{i}].{key}", v, "expected a JSON object or null")
    if d.get("trajectory") is not None:
        _check_fields(d["trajectory"], _TRAJECTORY_FIELDS, f"{source}.trajectory")
    if d.get("approach") is not None:
        _check_fields(d["approach"], _APPROACH_FIELDS, f"{source}.approach")
        n = len(d.get("order", []))
        for key, shape in (("home", (6,)), ("q", (n, 6)), ("arrive", (n,)), ("leave", (n,))):
            if key not in d["approach"] or np.shape(d["approach"][key]) != shape:
                raise bad_input(PlanInputError, f"{source}.approach.{key}", np.shape(d["approach"].get(key)),
                                f"expected shape {shape} (one row per entry of order)")
    if not isinstance(d.get("tool"), dict):
        raise bad_input(PlanInputError, f"{source}.tool", d.get("tool"),
                        "the plan file is incomplete or malformed: expected {\"H_og\": 4x4, \"H_cg\": 4x4}")
    for key, v in d["tool"].items():
        number_array(v, f"{source}.tool.{key}", PlanInputError)
    unreachable = d.get("unreachable", [])
    if not isinstance(unreachable, list):
        raise bad_input(PlanInputError, f"{source}.unreachable", unreachable, "expected a list of [patch id, reason]")
    for i, u in enumerate(unreachable):
        if not (isinstance(u, list) and len(u) == 2 and isinstance(u[1], str)):
            raise bad_input(PlanInputError, f"{source}.unreachable[{i}]", u, "expected [patch id, reason]")
        integer(u[0], f"{source}.unreachable[{i}][0]", PlanInputError)


@dataclass
class CoveragePlan:
    """A coverage scan plan: scan poses, their order, the timed joint trajectory and its checks.

    patches : every patch, planned or not (:class:`PlannedPatch`: geometry + pose or loss).
    order : patch ids in visiting order (planned patches only).
    trajectory : timed joint trajectory from the first to the last scan pose (dwells included), or None
        when fewer than one patch is planned.
    scan_times : (len(order),) s, time at which each scan pose is reached; the robot dwells ``dwell`` s there.
    dwell : acquisition dwell per scan pose (s).
    cycle_time : total duration (s) = trajectory.duration.
    coverage : coverage figures ({"roi_area_m2", "coverage", "planned_coverage", "patches_total",
        "patches_planned", "losses_by_reason", ...}).
    robot : robot name; tool : {"H_og": 4x4, "H_cg": 4x4}.
    strategy : "6d" | "translation"; fov (m): the largest scan field; overlap (fraction).
    ordering : tour figures ({"tour_cost_s", "nn_cost_s", "ratio", ...}).
    transitions : every transition tried (:class:`planner.motion.transitions.TransitionRecord`).
    validation : the independent check (:class:`planner.motion.ValidationReport`), None if not run.
    settings : planning parameters used (by settings group).
    stage_times : wall time (``<stage>_s``) and this process's CPU time (``<stage>_cpu_s``) per planning stage
        and in total (s).
    approach : the home configuration and the approach / retract along the beam of every scan pose
        (:class:`planner.motion.approach.Approach`), None for plans made without them.
    """

    patches: list[PlannedPatch]
    order: list[int]
    trajectory: JointTrajectory | None
    scan_times: np.ndarray
    dwell: float
    cycle_time: float
    coverage: dict
    robot: str
    tool: dict
    strategy: str
    fov: float
    overlap: float
    ordering: dict = field(default_factory=dict)
    transitions: list[TransitionRecord] = field(default_factory=list)
    validation: ValidationReport | None = None
    settings: dict = field(default_factory=dict)
    stage_times: dict = field(default_factory=dict)
    approach: Approach | None = None

    def __post_init__(self):
        # plans built by hand (tests, tools) may give the validation and transitions as their dicts
        if isinstance(self.validation, dict):
            self.validation = ValidationReport.from_dict(self.validation) if self.validation else None
        self.transitions = [TransitionRecord.from_dict(t) if isinstance(t, dict) else t for t in self.transitions]

    @property
    def valid(self) -> bool:
        """True when the independent validation passed."""
        return self.validation is not None and bool(self.validation.valid)

    @property
    def losses(self) -> list[tuple[int, Loss]]:
        """[(patch id, Loss)] of the patches not planned."""
        return [(p.id, p.loss) for p in self.patches if p.loss is not None]

    @property
    def unreachable(self) -> list[tuple[int, str]]:
        """[(patch id, reason text)] of the patches not planned (the reason without its details)."""
        return [(i, loss.reason.value) for i, loss in self.losses]

    def patch(self, pid: int) -> PlannedPatch:
        """The patch with id ``pid``."""
        for p in self.patches:
            if p.id == pid:
                return p
        raise bad_input(PlanInputError, "patch id", pid, f"ids in this plan are {[p.id for p in self.patches][:20]}")

    def scan_joints(self) -> np.ndarray:
        """(len(order), 6) joint angles of the scan poses in visiting order (rad)."""
        return np.array([self.patch(i).q for i in self.order], float).reshape(-1, 6)

    def scan_poses(self) -> np.ndarray:
        """(len(order), 4, 4) OCT-frame poses H_o_rw in visiting order."""
        return np.array([self.patch(i).H_o_rw for i in self.order], float).reshape(-1, 4, 4)

    def scan_fovs(self) -> np.ndarray:
        """(len(order),) scan field side (m) of each scan pose in visiting order."""
        return np.array([self.patch(i).fov for i in self.order], float)

    def to_dict(self) -> dict:
        return {"schema": PLAN_SCHEMA, "robot": self.robot, "strategy": self.strategy, "fov": float(self.fov),
                "overlap": float(self.overlap), "tool": _jsonable(self.tool),
                "patches": [p.to_dict() for p in self.patches], "order": [int(i) for i in self.order],
                "trajectory": None if self.trajectory is None else self.trajectory.to_dict(),
                "scan_times": _list(self.scan_times), "dwell": float(self.dwell), "cycle_time": float(self.cycle_time),
                "unreachable": [[int(i), str(r)] for i, r in self.unreachable],
                "coverage": _jsonable(self.coverage), "ordering": _jsonable(self.ordering),
                "transitions": _jsonable([t.to_dict() for t in self.transitions]),
                "validation": None if self.validation is None else _jsonable(self.validation.to_dict()),
                "settings": _jsonable(self.settings), "stage_times": _jsonable(self.stage_times),
                "approach": None if self.approach is None else self.approach.to_dict()}

    @classmethod
    def from_dict(cls, d: dict, source: str = "plan") -> CoveragePlan:
        if not isinstance(d, dict) or d.get("schema") != PLAN_SCHEMA:
            raise bad_input(PlanInputError, f"{source}: schema", d.get("schema") if isinstance(d, dict) else type(d),
                            f"expected a plan file with schema '{PLAN_SCHEMA}'")
        check_plan_document(d, source)
        try:
            tool = {k: np.asarray(v, float) for k, v in d["tool"].items()}
            fov = float(d["fov"])
            patches = [PlannedPatch.from_dict(p, fov) for p in d["patches"]]
            lost = {p.id for p in patches if p.loss is not None}
            for i, r in d.get("unreachable", []):  # files whose patches carry no reason
                if int(i) not in lost:
                    p = next(p for p in patches if p.id == int(i))
                    p.loss = Loss.from_dict(str(r))
            val = d.get("validation")
            return cls(patches=patches, order=[int(i) for i in d["order"]],
                       trajectory=None if d["trajectory"] is None else JointTrajectory.from_dict(d["trajectory"]),
                       scan_times=np.asarray(d["scan_times"], float), dwell=float(d["dwell"]),
                       cycle_time=float(d["cycle_time"]), coverage=d.get("coverage", {}), robot=str(d["robot"]),
                       tool=tool, strategy=str(d["strategy"]), fov=fov, overlap=float(d["overlap"]),
                       ordering=d.get("ordering", {}),
                       transitions=[TransitionRecord.from_dict(t) for t in d.get("transitions", [])],
                       validation=None if not val else ValidationReport.from_dict(val),
                       settings=d.get("settings", {}), stage_times=d.get("stage_times", {}),
                       approach=None if d.get("approach") is None else Approach.from_dict(d["approach"]))
        except (KeyError, TypeError, ValueError, AttributeError, StopIteration) as e:
            if isinstance(e, PlanInputError):
                raise
            raise bad_input(PlanInputError, f"{source}: field", repr(e),
                            "the plan file is incomplete or malformed; re-create it with planner.save_plan") from None

    def save(self, path: PathLike) -> Path:
        return save_plan(self, path)


def save_plan(plan: CoveragePlan, path: PathLike) -> Path:
    """Write ``plan`` as JSON to ``path`` atomically (temp file in the same folder + os.replace), without
    indentation: the trajectory (~10^5 pieces: tens of MB for a long plan) is written by the compiled encoder,
    which Python's indenting one is ~3x slower than; its lists of finite floats skip the numpy conversion."""
    path = Path(path)
    if path.is_dir():
        raise bad_input(PlanInputError, "path", str(path), "give a file name such as plan.json, not a folder")
    d = plan.to_dict()
    body = {k: v if k == "trajectory" else to_jsonable(v, keep_nonfinite=True) for k, v in d.items()}
    return atomic_write_text(path, json.dumps(body))


def load_plan(path: PathLike) -> CoveragePlan:
    """Read a plan JSON written by :func:`save_plan`."""
    path = Path(path)
    d = read_json(path, "plan file", PlanInputError)
    return CoveragePlan.from_dict(d, source=str(path))


def _list(a):
    return np.asarray(a, float).tolist()


def _jsonable(x):
    """Plain JSON types; plans keep NaN / inf (written as JSON NaN / Infinity), as they always have."""
    return to_jsonable(x, keep_nonfinite=True)
